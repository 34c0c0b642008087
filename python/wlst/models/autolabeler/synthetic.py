"""Small synthetic scenes for the autolabeler's tests and benchmarks (no simulator needed).

A scene is a flat ground (z = 0 in the unified frame), a few car-sized boxes standing on it,
a forward pinhole camera at height 1.6 m looking along LiDAR +x (KITTI-like intrinsics,
1242 x 375 px), LiDAR-like returns on the sensor-facing faces of each car (density falling
with range), ground returns, and some clutter. The 2D boxes are the image-clipped bounding
rectangles of the projected 3D boxes, linked to them through ``box2d_to_box3d``.
"""

from __future__ import annotations

import numpy as np

from wlst.boxes import box_corners
from wlst.data.frame import Camera, Frame

__all__ = ["synthetic_camera", "synthetic_frame", "synthetic_frames"]

_W, _H = 1242, 375
_CAM_Z = 1.6


def synthetic_camera() -> Camera:
    """The forward camera: camera x = -LiDAR y, camera y = -(z - 1.6), camera z = LiDAR x."""
    k = np.array([[720.0, 0.0, 620.0], [0.0, 720.0, 187.0], [0.0, 0.0, 1.0]])
    rt = np.array([[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, _CAM_Z], [1.0, 0.0, 0.0, 0.0]])
    l2c = np.eye(4)
    l2c[:3] = rt
    return Camera("image_2", k @ rt, (_W, _H), l2c)


def _surface_points(box: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` returns on the faces of ``box`` that face the sensor at (0, 0, 1.6)."""
    x, y, z, dx, dy, dz, h = box
    c, s = np.cos(h), np.sin(h)
    sensor_local = np.array([c * (0 - x) + s * (0 - y), -s * (0 - x) + c * (0 - y), _CAM_Z - z])
    faces = []
    for axis, half in ((0, dx / 2), (1, dy / 2), (2, dz / 2)):
        for sign in (-1.0, 1.0):
            if sign * sensor_local[axis] > half:
                faces.append((axis, sign))
    if not faces:
        return np.zeros((0, 3))
    out = rng.uniform(-0.5, 0.5, (n, 3)) * np.array([dx, dy, dz])
    pick = rng.integers(0, len(faces), n)
    for f, (axis, sign) in enumerate(faces):
        sel = pick == f
        out[sel, axis] = sign * [dx, dy, dz][axis] / 2
    out += rng.normal(0, 0.02, out.shape)
    wx = c * out[:, 0] - s * out[:, 1] + x
    wy = s * out[:, 0] + c * out[:, 1] + y
    return np.stack([wx, wy, out[:, 2] + z], 1)


def synthetic_frame(
    rng: np.random.Generator,
    frame_id: str = "000000",
    num_cars: int = 4,
    size_mean: tuple[float, float, float] = (3.9, 1.6, 1.5),
    density: float = 4000.0,
) -> Frame:
    """One synthetic frame with up to ``num_cars`` visible cars (see the module docstring).

    ``density`` scales the returns per car (``density / range`` points, at least 30).
    """
    cam = synthetic_camera()
    boxes: list[np.ndarray] = []
    tries = 0
    while len(boxes) < num_cars and tries < 200:
        tries += 1
        d = np.asarray(size_mean) * rng.uniform(0.9, 1.1, 3)
        x = rng.uniform(6.0, 40.0)
        y = rng.uniform(-0.35, 0.35) * x
        b = np.array([x, y, d[2] / 2, d[0], d[1], d[2], rng.uniform(-np.pi, np.pi)])
        if all(np.hypot(*(b[:2] - o[:2])) > 6.0 for o in boxes):
            boxes.append(b)
    b3 = np.array(boxes).reshape(-1, 7)
    pts = [
        _surface_points(b, max(30, int(density / np.hypot(b[0], b[1]))), rng) for b in b3
    ]
    gx = rng.uniform(2.0, 50.0, 6000)
    gy = rng.uniform(-0.6, 0.6, 6000) * gx
    pts.append(np.stack([gx, gy, rng.normal(0.0, 0.03, 6000)], 1))
    cx = rng.uniform(5.0, 50.0, 800)
    pts.append(np.stack([cx, rng.uniform(-0.6, 0.6, 800) * cx, rng.uniform(0.0, 3.0, 800)], 1))
    p = np.concatenate(pts)
    p = np.concatenate([p, rng.uniform(0, 1, (len(p), 1))], 1).astype(np.float32)
    # 2D boxes: bounding rectangles of the projected corners, clipped to the image
    corners = box_corners(b3)
    m = cam.lidar_to_image
    h = corners @ m[:, :3].T + m[:, 3]
    uv = h[..., :2] / h[..., 2:3]
    b2 = np.concatenate([uv.min(1), uv.max(1)], 1)
    b2[:, [0, 2]] = np.clip(b2[:, [0, 2]], 0, _W)
    b2[:, [1, 3]] = np.clip(b2[:, [1, 3]], 0, _H)
    ok = (h[..., 2] > 0.5).all(1) & (b2[:, 2] - b2[:, 0] > 4) & (b2[:, 3] - b2[:, 1] > 4)
    k = int(ok.sum())
    return Frame(
        frame_id=frame_id,
        dataset="sim",
        points=p,
        boxes3d=b3,
        names=np.array(["Car"] * len(b3), dtype="<U16"),
        difficulty=np.zeros(len(b3), np.int32),
        boxes2d=b2[ok],
        box2d_names=np.array(["Car"] * k, dtype="<U16"),
        box2d_camera=np.zeros(k, np.int32),
        box2d_to_box3d=np.nonzero(ok)[0].astype(np.int32),
        cameras=(cam,),
    )


def synthetic_frames(n: int, seed: int = 0, **kwargs: object) -> list[Frame]:
    """``n`` synthetic frames with ids ``"000000"...``; ``kwargs`` go to :func:`synthetic_frame`."""
    rng = np.random.default_rng(seed)
    return [synthetic_frame(rng, f"{i:06d}", **kwargs) for i in range(n)]  # type: ignore[arg-type]
