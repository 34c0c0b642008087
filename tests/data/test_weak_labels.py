"""Projected 2D boxes against an independent oracle: dense surface samples + shapely."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from wlst import boxes as B
from wlst.data import Camera
from wlst.data.weak_labels import project_boxes_to_image, weak_labels_from_boxes
from wlst.errors import InvalidInputError

K = np.array([[700.0, 0, 620, 0], [0, 700.0, 190, 0], [0, 0, 1, 0]])
# LiDAR (x forward, y left, z up) -> camera (x right, y down, z forward)
LIDAR_TO_CAM = np.array([[0.0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]])
M = K @ LIDAR_TO_CAM
SIZE = (1240, 380)
NEAR = 0.1


def oracle_rect(box: np.ndarray, n: int = 40) -> np.ndarray | None:
    """Sample the box's solid densely, keep samples at depth >= NEAR, project, hull
    (shapely), clip to the image (shapely): bounding rectangle, or None."""
    t = np.linspace(-0.5, 0.5, n)
    g = np.stack(np.meshgrid(t, t, t, indexing="ij"), -1).reshape(-1, 3)
    # the box's surface is enough (the solid's hull is the surface's hull)
    g = g[(np.abs(g) == 0.5).any(1)]
    c, s = np.cos(box[6]), np.sin(box[6])
    local = g * box[3:6]
    p = np.stack([box[0] + c * local[:, 0] - s * local[:, 1], box[1] + s * local[:, 0] + c * local[:, 1],
                  box[2] + local[:, 2]], 1)
    h = p @ M[:, :3].T + M[:, 3]
    h = h[h[:, 2] >= NEAR]
    if len(h) < 3:
        return None
    uv = h[:, :2] / h[:, 2:3]
    hull = shapely.convex_hull(shapely.multipoints(uv))
    clipped = shapely.intersection(hull, shapely.box(0, 0, *SIZE))
    if clipped.is_empty or clipped.area <= 0:
        return None
    return np.array(clipped.bounds)


@pytest.mark.parametrize("seed", range(3))
def test_rects_match_sampled_oracle(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 40
    b = np.empty((n, 7))
    b[:, 0] = rng.uniform(-3, 40, n)  # some straddle the camera plane or lie behind it
    b[:, 1] = rng.uniform(-15, 15, n)
    b[:, 2] = rng.uniform(-1.5, 0.5, n)
    b[:, 3:6] = rng.uniform(0.5, 5, (n, 3))
    b[:, 6] = rng.uniform(-np.pi, np.pi, n)
    rects, vis = project_boxes_to_image(b, M, SIZE, near=NEAR)
    checked = 0
    for i in range(n):
        ref = oracle_rect(b[i])
        if ref is None:
            assert not vis[i] or (rects[i, 2] - rects[i, 0]) * (rects[i, 3] - rects[i, 1]) < 50
            continue
        assert vis[i]
        # the sampled hull lies inside the exact one and tends to it: a few pixels (~1/40 of
        # the box's projected size near the camera)
        scale = max(ref[2] - ref[0], ref[3] - ref[1])
        assert (rects[i, :2] <= ref[:2] + 1e-6).all() and (rects[i, 2:] >= ref[2:] - 1e-6).all()
        np.testing.assert_allclose(rects[i], ref, atol=0.05 * scale + 1e-6)
        checked += 1
    assert checked >= 10
    assert np.isnan(rects[~vis]).all()


def test_box_behind_camera_is_invisible_and_straddling_is_clipped() -> None:
    behind = np.array([[-10.0, 0, 0, 4, 2, 1.5, 0]])
    r, v = project_boxes_to_image(behind, M, SIZE)
    assert not v[0]
    # a long box through the camera plane: its visible part reaches the image border
    straddle = np.array([[2.0, 0, -1, 10, 2, 1.5, 0]])
    r, v = project_boxes_to_image(straddle, M, SIZE)
    assert v[0] and r[0, 3] == pytest.approx(SIZE[1])  # bottom edge runs off the image


def test_weak_labels_one_per_visible_pair() -> None:
    cams = [Camera("front", M, SIZE), Camera("back", K @ (LIDAR_TO_CAM @ np.diag([-1.0, -1, 1, 1])), SIZE)]
    b = np.array([[15.0, 0, 0, 4, 2, 1.5, 0], [-15.0, 0, 0, 4, 2, 1.5, 0], [0.0, 30, 0, 4, 2, 1.5, 0]])
    r, cam, idx = weak_labels_from_boxes(b, cams)
    assert list(zip(cam.tolist(), idx.tolist())) == [(0, 0), (1, 1)]
    assert r.shape == (2, 4)
    with pytest.raises(InvalidInputError):
        project_boxes_to_image(b, M, SIZE, near=0.0)
    with pytest.raises(InvalidInputError):
        project_boxes_to_image(b[:, :6], M, SIZE)


def test_matches_box_corners_when_fully_in_view() -> None:
    b = np.array([[20.0, 1, -0.5, 4, 2, 1.5, 0.7]])
    r, v = project_boxes_to_image(b, M, SIZE)
    uv, d = B.project_points(B.box_corners(b)[0], M)
    assert (d > 0).all()
    np.testing.assert_allclose(r[0], [*uv.min(0), *uv.max(0)], atol=1e-9)
