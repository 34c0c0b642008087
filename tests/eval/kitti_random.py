"""Random KITTI-like ground truth and detections that exercise every rule of the protocol
(neighbour classes, DontCare, occlusion / truncation / height boundaries, small detections,
class confusion, exact copies, duplicates and score ties)."""

from __future__ import annotations

import numpy as np

from wlst.eval import KittiAnnotations

NAMES = ["Car", "Van", "Pedestrian", "Person_sitting", "Cyclist", "Truck", "Misc", "DontCare"]
WEIGHTS = [0.42, 0.1, 0.13, 0.05, 0.08, 0.04, 0.04, 0.14]
SIZE_HWL = {
    "Car": (1.5, 1.6, 3.9), "Van": (2.2, 1.9, 5.0), "Pedestrian": (1.75, 0.65, 0.85),
    "Person_sitting": (1.25, 0.6, 0.8), "Cyclist": (1.75, 0.6, 1.75), "Truck": (3.2, 2.6, 10.0),
    "Misc": (1.8, 1.5, 3.0),
}
F = 700.0  # focal length, px


def _bbox_of(loc: np.ndarray, hwl: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    x, y, z = loc
    h, w, l = hwl
    u = 620 + F * x / z
    v2 = 180 + F * y / z
    bh = F * h / z
    bw = F * max(w, l) / z * rng.uniform(0.6, 1.0)
    return np.array([u - bw / 2, v2 - bh, u + bw / 2, v2])


def random_frame(rng: np.random.Generator, frame_id: str, max_obj: int = 8) -> tuple[KittiAnnotations, KittiAnnotations]:
    """One frame: (ground truth, detections)."""
    k = int(rng.integers(0, max_obj + 1))
    names = list(rng.choice(NAMES, size=k, p=WEIGHTS))
    rows = []
    for n in names:
        if n == "DontCare":
            x1, y1 = rng.uniform(0, 1100), rng.uniform(100, 300)
            rows.append((n, -1.0, -1, -10.0, [x1, y1, x1 + rng.uniform(10, 120), y1 + rng.uniform(10, 60)],
                         [-1.0, -1.0, -1.0], [-1000.0, -1000.0, -1000.0], -10.0))
            continue
        hwl = np.array(SIZE_HWL[n]) * rng.uniform(0.85, 1.15, 3)
        loc = np.array([rng.uniform(-12, 12), rng.uniform(1.4, 1.9), rng.uniform(6, 55)])
        ry = rng.uniform(-np.pi, np.pi)
        bbox = _bbox_of(loc, hwl, rng)
        r = rng.random()
        if r < 0.06:  # exactly at a height boundary
            bbox[3] = bbox[1] + rng.choice([40.0, 25.0])
        trunc = float(rng.choice([0.0, 0.0, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5, 0.7]))
        occ = int(rng.choice([0, 0, 1, 1, 2, 3]))
        alpha = float(ry - np.arctan2(loc[0], loc[2]))
        rows.append((n, trunc, occ, alpha, list(bbox), list(hwl), list(loc), ry))
    gt = _make(rows, frame_id, None)

    dets, scores = [], []
    for (n, trunc, occ, alpha, bbox, hwl, loc, ry) in rows:
        if n == "DontCare":
            if rng.random() < 0.6:  # a detection inside the DontCare region
                x1, y1, x2, y2 = bbox
                b = [x1 + 1, y1 + 1, x2 - rng.uniform(1, 8), y2 - 1]
                dloc = [rng.uniform(-12, 12), 1.6, rng.uniform(6, 55)]
                dets.append(("Car", 0.0, b, [1.5, 1.6, 3.9], dloc, rng.uniform(-3, 3)))
                scores.append(rng.integers(0, 20) / 10)
            continue
        r = rng.random()
        if r < 0.25:
            continue  # missed
        dname = n if rng.random() > 0.08 else str(rng.choice(["Car", "Pedestrian", "Cyclist"]))
        if r < 0.35:  # exact copy: coincident 2D and 3D boxes
            d = (dname, alpha, list(bbox), list(hwl), list(loc), ry)
        else:
            s = rng.uniform(0.02, 0.35)
            dloc = np.array(loc) + rng.normal(0, s, 3) * [1, 0.3, 1]
            dhwl = np.array(hwl) * rng.uniform(0.9, 1.1, 3)
            dry = ry + rng.normal(0, 0.15)
            db = np.array(bbox) + rng.normal(0, 6 * s / 0.35, 4)
            d = (dname, dry - np.arctan2(dloc[0], dloc[2]), list(db), list(dhwl), list(dloc), dry)
        dets.append(d)
        scores.append(rng.integers(0, 20) / 10)
        if rng.random() < 0.1:  # duplicate (same box, same score)
            dets.append(d)
            scores.append(scores[-1])
    for _ in range(int(rng.integers(0, 4))):  # false positives, some small
        n = str(rng.choice(["Car", "Car", "Pedestrian", "Cyclist"]))
        hwl = np.array(SIZE_HWL[n])
        loc = np.array([rng.uniform(-12, 12), 1.6, rng.uniform(6, 70)])
        ry = rng.uniform(-np.pi, np.pi)
        dets.append((n, ry - np.arctan2(loc[0], loc[2]), list(_bbox_of(loc, hwl, rng)), list(hwl), list(loc), ry))
        scores.append(rng.integers(0, 20) / 10)
    order = rng.permutation(len(dets))
    drows = [(dets[i][0], -1.0, -1, dets[i][1], dets[i][2], dets[i][3], dets[i][4], dets[i][5]) for i in order]
    pred = _make(drows, frame_id, np.array([scores[i] for i in order], float))
    return gt, pred


def _make(rows: list, frame_id: str, score: np.ndarray | None) -> KittiAnnotations:
    if not rows:
        return KittiAnnotations.empty(frame_id, with_score=score is not None)
    return KittiAnnotations(
        names=np.array([r[0] for r in rows]), truncated=np.array([r[1] for r in rows], float),
        occluded=np.array([r[2] for r in rows], np.int64), alpha=np.array([r[3] for r in rows], float),
        bbox=np.array([r[4] for r in rows], float), dimensions_hwl=np.array([r[5] for r in rows], float),
        location=np.array([r[6] for r in rows], float), rotation_y=np.array([r[7] for r in rows], float),
        score=score, frame_id=frame_id,
    )


def random_set(seed: int, n_frames: int = 30, max_obj: int = 8) -> tuple[list[KittiAnnotations], list[KittiAnnotations]]:
    rng = np.random.default_rng(seed)
    pairs = [random_frame(rng, f"{i:06d}", max_obj) for i in range(n_frames)]
    return [p[0] for p in pairs], [p[1] for p in pairs]
