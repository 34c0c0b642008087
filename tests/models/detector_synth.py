"""Synthetic LiDAR-like frames for the detector tests: a noisy ground plane plus points on the
visible surfaces (roof and the two sides facing the sensor) of planted cars."""

from __future__ import annotations

import numpy as np

from wlst.data.frame import Frame
from wlst.models.detector import BackboneConfig, PillarConfig, PointPillarsConfig, PostProcessConfig

#: A tiny detector range (19.2 m x 19.2 m at 0.32 m pillars = a 60 x 60 grid).
TINY_RANGE = (0.0, -9.6, -2.0, 19.2, 9.6, 4.0)


def tiny_pillars_config() -> PointPillarsConfig:
    """A detector small enough to train in seconds on the test data."""
    return PointPillarsConfig(
        pillars=PillarConfig(point_range=TINY_RANGE, out_channels=16),
        backbone=BackboneConfig(layer_nums=(1, 1), layer_strides=(2, 2), num_filters=(16, 32),
                                upsample_strides=(1, 2), num_upsample_filters=(16, 16)),
        post=PostProcessConfig(score_thresh=0.05),
    )


def car_surface_points(box: np.ndarray, rng: np.random.Generator, n: int = 250) -> np.ndarray:
    """(n, 3) points on the roof and the sensor-facing sides of ``box`` (7,)."""
    x, y, z, dx, dy, dz, h = box
    c, s = np.cos(h), np.sin(h)
    # sensor direction in the box frame
    lx, ly = c * -x + s * -y, -s * -x + c * -y
    u = rng.uniform(-0.5, 0.5, (n, 3))
    face = rng.integers(0, 3, n)
    u[face == 0, 0] = 0.5 * np.sign(lx)
    u[face == 1, 1] = 0.5 * np.sign(ly)
    u[face == 2, 2] = 0.5
    loc = u * np.array([dx, dy, dz]) + rng.normal(0, 0.02, (n, 3))
    return np.stack([x + c * loc[:, 0] - s * loc[:, 1], y + s * loc[:, 0] + c * loc[:, 1], z + loc[:, 2]], 1)


def synth_frame(rng: np.random.Generator, frame_id: str = "0", n_cars: int = 3,
                xr: tuple[float, float] = (3.0, 17.0), yr: tuple[float, float] = (-7.5, 7.5)) -> Frame:
    """A frame with ``n_cars`` non-overlapping cars (names "Car") and 1500 ground points."""
    boxes: list[np.ndarray] = []
    while len(boxes) < n_cars:
        b = np.array([rng.uniform(*xr), rng.uniform(*yr), 0.0, rng.uniform(3.7, 4.3),
                      rng.uniform(1.55, 1.8), rng.uniform(1.45, 1.65), rng.uniform(-np.pi, np.pi)])
        b[2] = b[5] / 2
        if all(np.hypot(b[0] - o[0], b[1] - o[1]) > 5.5 for o in boxes):
            boxes.append(b)
    arr = np.array(boxes).reshape(-1, 7)
    ground = np.c_[rng.uniform(0, 19.2, (1500, 2)) - [0, 9.6], rng.normal(0, 0.03, 1500)]
    pts = np.concatenate([ground] + [car_surface_points(b, rng) for b in arr]).astype(np.float32)
    return Frame(frame_id, "sim", pts, arr, np.array(["Car"] * len(arr)), np.ones(len(arr), np.int32))


def synth_frames(n: int, seed: int = 0, n_cars: int = 3) -> list[Frame]:
    """``n`` frames from one seed."""
    rng = np.random.default_rng(seed)
    return [synth_frame(rng, str(i), n_cars) for i in range(n)]
