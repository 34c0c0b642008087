"""Closed gap, field-of-view filtering, the overlap helpers and the lazy exports."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from kitti_devkit_reference import rotated_overlaps, to_devkit
from kitti_random import random_set

import wlst
import wlst.eval
from wlst.data import Camera
from wlst.errors import InvalidInputError
from wlst.eval import closed_gap, filter_fov, fov_mask
from wlst.eval.overlaps import camera_boxes_to_wlst, frame_sparse_iou, image_iou


def test_closed_gap() -> None:
    assert closed_gap(60.0, 40.0, 80.0) == pytest.approx(50.0)
    assert closed_gap(40.0, 40.0, 80.0) == 0.0 and closed_gap(80.0, 40.0, 80.0) == 100.0
    assert closed_gap(30.0, 40.0, 80.0) == pytest.approx(-25.0)
    with pytest.raises(InvalidInputError, match="undefined"):
        closed_gap(50.0, 40.0, 40.0)
    with pytest.raises(InvalidInputError, match="finite"):
        closed_gap(float("nan"), 40.0, 80.0)


def _camera() -> Camera:
    # LiDAR x forward -> camera z, LiDAR y left -> camera -x, LiDAR z up -> camera -y
    to_cam = np.array([[0.0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]])
    k = np.array([[700.0, 0, 600, 0], [0, 700, 180, 0], [0, 0, 1, 0]])
    return Camera("cam", k @ to_cam, (1200, 360), to_cam)


def test_fov_mask() -> None:
    cam = _camera()
    b = np.array([
        [20.0, 0.0, 0.0, 4, 2, 1.5, 0],     # straight ahead: in
        [-20.0, 0.0, 0.0, 4, 2, 1.5, 0],    # behind: out
        [10.0, 10.0, 0.0, 4, 2, 1.5, 0],    # u = 600 - 700 = -100: out
        [10.0, -8.0, 0.0, 4, 2, 1.5, 0],    # u = 600 + 560 = 1160: in
        [10.0, 0.0, 5.0, 4, 2, 1.5, 0],     # v = 180 - 350 < 0: out
        [0.0, 0.0, 0.0, 4, 2, 1.5, 0],      # at the camera: out
    ])
    assert fov_mask(b, cam).tolist() == [True, False, False, True, False, False]
    kept, s = filter_fov(b, np.arange(6.0), cam)
    assert s.tolist() == [0.0, 3.0] and kept.shape == (2, 7)
    with pytest.raises(InvalidInputError):
        filter_fov(b, np.arange(5.0), cam)


def test_image_iou_matches_brute_force() -> None:
    rng = np.random.default_rng(0)
    a = np.sort(rng.uniform(0, 100, (30, 2, 2)), axis=1).transpose(0, 2, 1).reshape(30, 4)[:, [0, 2, 1, 3]]
    b = np.sort(rng.uniform(0, 100, (20, 2, 2)), axis=1).transpose(0, 2, 1).reshape(20, 4)[:, [0, 2, 1, 3]]
    pa = shapely.box(a[:, 0], a[:, 1], a[:, 2], a[:, 3])
    pb = shapely.box(b[:, 0], b[:, 1], b[:, 2], b[:, 3])
    inter = shapely.area(shapely.intersection(pa[:, None], pb[None]))
    union = shapely.area(pa)[:, None] + shapely.area(pb)[None] - inter
    np.testing.assert_allclose(image_iou(a, b), inter / union, atol=1e-12)
    np.testing.assert_allclose(image_iou(a, b, "det"), inter / shapely.area(pa)[:, None], atol=1e-12)
    assert (inter > 0).sum() > 50


def test_camera_mapping_gives_the_devkit_overlaps() -> None:
    """Our rows through wlst.iou_bev / iou_3d equal shapely overlaps built with the devkit's
    own corner convention in the camera x-z plane and y-down heights."""
    gt, pred = random_set(11, n_frames=8)
    for g, p in zip(gt, pred):
        keep = g.names != "DontCare"
        g = g.select(keep)
        if not len(g) or not len(p):
            continue
        ours_bev = wlst.iou_bev(camera_boxes_to_wlst(p.location, p.dimensions_hwl, p.rotation_y),
                                camera_boxes_to_wlst(g.location, g.dimensions_hwl, g.rotation_y))
        ours_3d = wlst.iou_3d(camera_boxes_to_wlst(p.location, p.dimensions_hwl, p.rotation_y),
                              camera_boxes_to_wlst(g.location, g.dimensions_hwl, g.rotation_y))
        np.testing.assert_allclose(ours_bev, rotated_overlaps(to_devkit(p), to_devkit(g), 1), atol=1e-5)
        np.testing.assert_allclose(ours_3d, rotated_overlaps(to_devkit(p), to_devkit(g), 2), atol=1e-5)


def test_coincident_boxes_have_iou_one() -> None:
    """Where the devkit's CUDA kernel can return 0 or 1/3, ours returns 1."""
    loc = np.array([[1.84, 1.47, 8.41], [-16.53, 2.39, 58.49], [0.0, 1.6, 20.0]])
    hwl = np.array([[1.89, 0.48, 1.20], [1.67, 1.87, 3.69], [1.5, 1.6, 3.9]])
    ry = np.array([0.01, 1.57, np.pi / 2])
    b = camera_boxes_to_wlst(loc, hwl, ry)
    np.testing.assert_allclose(np.diag(wlst.iou_bev(b, b)), 1.0, atol=1e-6)
    np.testing.assert_allclose(np.diag(wlst.iou_3d(b, b)), 1.0, atol=1e-6)


def test_frame_packing_never_pairs_across_frames() -> None:
    rng = np.random.default_rng(1)
    n = 500  # frames whose boxes sit at the same place: only same-frame pairs may come out
    base = np.array([[10.0, 0, 0, 4, 2, 1.5, 0.3]])
    det = np.repeat(base, n, 0) + rng.normal(0, 0.1, (n, 7)) * [1, 1, 0, 0, 0, 0, 1]
    gt = np.repeat(base, n, 0)
    frames = np.arange(n)
    di, gi, v = frame_sparse_iou(det, frames, gt, frames, "bev")
    assert len(di) == n and (di == gi).all()
    np.testing.assert_allclose(v, np.diag(wlst.iou_bev(det, gt)), atol=1e-6)


def test_pseudo_label_quality_is_exported_lazily() -> None:
    import importlib

    try:
        importlib.import_module("wlst.eval.pseudo_labels")
    except ModuleNotFoundError:
        with pytest.raises(AttributeError, match="pseudo_label_quality"):
            wlst.eval.pseudo_label_quality  # noqa: B018
    else:
        assert callable(wlst.eval.pseudo_label_quality)
    with pytest.raises(AttributeError):
        wlst.eval.no_such_thing  # noqa: B018
