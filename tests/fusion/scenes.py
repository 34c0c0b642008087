"""Synthetic fusion frames for the tests and the benchmark: pinhole cameras around the car,
ground-truth cars, 2D labels from their projections, and noisy detector / autolabeler boxes
(plus false positives), so that every rule of the fusion is exercised near its threshold."""

from __future__ import annotations

import math

import numpy as np

from wlst.fusion import FusionInputs

#: LiDAR (x forward, y left, z up) -> camera (x right, y down, z forward).
_AXES = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


def camera(yaw: float = 0.0, f: float = 720.0, size: tuple[float, float] = (1242.0, 375.0), height: float = 1.6) -> np.ndarray:
    """(3, 4) lidar_to_image of a pinhole camera at ``height`` m looking along ``yaw``."""
    c, s = math.cos(yaw), math.sin(yaw)
    rz = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # world -> camera-yawed frame
    r = _AXES @ rz
    t = -r @ np.array([0.0, 0.0, height])
    k = np.array([[f, 0.0, size[0] / 2], [0.0, f, size[1] / 2], [0.0, 0.0, 1.0]])
    return k @ np.c_[r, t]


def front_camera() -> tuple[np.ndarray, np.ndarray]:
    """One front camera: (1, 3, 4) and (1, 2)."""
    return camera()[None], np.array([[1242.0, 375.0]])


def ring(n: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` cameras spread evenly around the car."""
    p = np.stack([camera(2 * math.pi * i / n, f=560.0, size=(1600.0, 900.0)) for i in range(n)])
    return p, np.tile([1600.0, 900.0], (n, 1))


def jitter(rng: np.random.Generator, b: np.ndarray, pos: float, size: float, yaw: float) -> np.ndarray:
    """Noisy copies of boxes (centre, relative size, heading noise)."""
    out = np.array(b, np.float64, copy=True).reshape(-1, 7)
    out[:, :3] += rng.normal(0.0, pos, (len(out), 3)) * np.array([1.0, 1.0, 0.3])
    out[:, 3:6] *= np.exp(rng.normal(0.0, size, (len(out), 3)))
    out[:, 6] += rng.normal(0.0, yaw, len(out))
    return out


def cars(rng: np.random.Generator, n: int, reach: float = 45.0) -> np.ndarray:
    """``n`` car-sized boxes on the ground within ``reach`` metres."""
    b = np.empty((n, 7))
    b[:, 0] = rng.uniform(-reach, reach, n)
    b[:, 1] = rng.uniform(-reach / 2, reach / 2, n)
    b[:, 3] = rng.uniform(3.5, 5.0, n)
    b[:, 4] = rng.uniform(1.6, 2.0, n)
    b[:, 5] = rng.uniform(1.4, 1.8, n)
    b[:, 2] = b[:, 5] / 2
    b[:, 6] = rng.uniform(-math.pi, math.pi, n)
    return b


def corners(b: np.ndarray) -> np.ndarray:
    """(8, 3) corners of one box."""
    c, s = math.cos(b[6]), math.sin(b[6])
    out = []
    for sx in (-0.5, 0.5):
        for sy in (-0.5, 0.5):
            for sz in (-0.5, 0.5):
                lx, ly = sx * b[3], sy * b[4]
                out.append((b[0] + c * lx - s * ly, b[1] + s * lx + c * ly, b[2] + sz * b[5]))
    return np.array(out)


def label_2d(gt: np.ndarray, p: np.ndarray, sizes: np.ndarray, rng: np.random.Generator, noise: float = 4.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """2D labels: the bounding rectangle of each car's image-clipped projection in every
    camera that sees it (noise in pixels). Returns (boxes2d (K, 4), camera (K,), gt index (K,))."""
    boxes, cams, src = [], [], []
    for c in range(len(p)):
        for i in range(len(gt)):
            h = np.c_[corners(gt[i]), np.ones(8)] @ p[c].T
            if (h[:, 2] <= 0.5).any():
                continue  # labels only for cars fully in front of this camera
            u, v = h[:, 0] / h[:, 2], h[:, 1] / h[:, 2]
            x1, y1 = max(u.min(), 0.0), max(v.min(), 0.0)
            x2, y2 = min(u.max(), sizes[c, 0]), min(v.max(), sizes[c, 1])
            if x2 - x1 < 8 or y2 - y1 < 8:
                continue
            r = np.array([x1, y1, x2, y2]) + rng.normal(0.0, noise, 4)
            r[2], r[3] = max(r[2], r[0] + 1), max(r[3], r[1] + 1)
            boxes.append(r)
            cams.append(c)
            src.append(i)
    return (np.array(boxes).reshape(-1, 4), np.array(cams, np.int64), np.array(src, np.int64))


def random_frame(rng: np.random.Generator, n_cars: int | None = None, n_cams: int | None = None) -> FusionInputs:
    """A frame with realistic overlaps: most cars detected (jittered), some autolabelled from
    their 2D label (jittered), false positives in both sets, scores spread over [0.3, 1]."""
    n_cars = int(rng.integers(0, 14)) if n_cars is None else n_cars
    n_cams = int(rng.choice([1, 1, 2, 6])) if n_cams is None else n_cams
    p, sizes = front_camera() if n_cams == 1 else ring(n_cams)
    gt = cars(rng, n_cars)
    boxes2d, cam2d, src2d = label_2d(gt, p, sizes, rng)
    # detector: 85 % of the cars, jittered, plus false positives
    det = jitter(rng, gt[rng.random(n_cars) < 0.85], 0.25, 0.06, 0.08)
    det = np.concatenate([det, cars(rng, int(rng.integers(0, 5)))])
    # autolabeler: 70 % of the 2D labels, lifted to the jittered car, plus a few duplicates
    pick = np.nonzero(rng.random(len(boxes2d)) < 0.7)[0]
    aut = jitter(rng, gt[src2d[pick]], 0.2, 0.05, 0.05)
    aut_idx = pick
    if len(boxes2d) and rng.random() < 0.5:
        k = int(rng.integers(0, len(boxes2d)))
        aut = np.concatenate([aut, jitter(rng, gt[src2d[k : k + 1]], 0.8, 0.1, 0.3)])
        aut_idx = np.r_[aut_idx, k]
    return FusionInputs(
        det_boxes=det,
        det_scores=rng.uniform(0.3, 1.0, len(det)),
        aut_boxes=aut.reshape(-1, 7),
        aut_scores=rng.uniform(0.3, 1.0, len(aut)),
        aut_box2d_index=np.asarray(aut_idx, np.int64),
        boxes2d=boxes2d,
        box2d_camera=cam2d,
        lidar_to_image=p,
        image_sizes=sizes,
    )


def random_frame_with_gt(rng: np.random.Generator, n_cars: int | None = None) -> tuple[FusionInputs, np.ndarray]:
    """Like :func:`random_frame` but also returns the ground-truth boxes; detector scores are
    informative (higher for boxes close to a car), as a trained detector's would be."""
    from wlst import _core

    n_cars = int(rng.integers(1, 12)) if n_cars is None else n_cars
    p, sizes = front_camera()
    gt = cars(rng, n_cars)
    gt = gt[gt[:, 0] > 5] if (gt[:, 0] > 5).any() else gt
    boxes2d, cam2d, src2d = label_2d(gt, p, sizes, rng)
    det = np.concatenate([jitter(rng, gt, 0.25, 0.05, 0.05), cars(rng, int(rng.integers(0, 5)))])
    best = _core.iou_3d(det, gt).max(1) if len(gt) else np.zeros(len(det), np.float32)
    det_scores = np.clip(0.4 + 0.4 * best + rng.normal(0, 0.2, len(det)), 0.05, 0.99)
    aut = jitter(rng, gt[src2d], 0.1, 0.03, 0.03).reshape(-1, 7)
    best_a = _core.iou_3d(aut, gt).max(1) if len(aut) else np.zeros(0, np.float32)
    aut_scores = np.clip(0.3 + 0.6 * best_a + rng.normal(0, 0.1, len(aut)), 0.05, 0.99)
    return (
        FusionInputs(det, det_scores, aut, aut_scores, np.arange(len(aut)), boxes2d, cam2d, p, sizes),
        gt,
    )
