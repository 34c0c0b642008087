"""Random object scaling of the autolabeler's source frustums: one factor, or one per box axis
(checked against the explicit box-frame transform and the box's own corners)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wlst.boxes import box_corners
from wlst.models.autolabeler import AutolabelerConfig, FrustumTargets, extract_frustums
from wlst.models.autolabeler.config import AutolabelerTrainConfig
from wlst.models.autolabeler.frustum import points_in_box, scale_object
from wlst.models.autolabeler.synthetic import synthetic_frame

BOX = np.array([12.0, -3.0, 0.8, 4.0, 1.8, 1.6, 0.6])


def _points(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    corners = box_corners(BOX[None])[0]
    inside = corners.min(0) + rng.random((400, 3)) * (corners.max(0) - corners.min(0))
    bg = BOX[:3] + rng.normal(0, 3.0, (400, 3))
    xyz = np.concatenate([inside, bg])
    return xyz, points_in_box(xyz, BOX)


def _to_box_frame(xyz: np.ndarray, box: np.ndarray) -> np.ndarray:
    c, s = math.cos(box[6]), math.sin(box[6])
    d = xyz - (box[:3] - [0, 0, box[5] / 2])
    return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]])


def test_per_axis_scaling_scales_along_the_box_axes() -> None:
    rng = np.random.default_rng(0)
    xyz, inside = _points(rng)
    f = np.array([0.8, 1.1, 0.9])
    out, inside2, nb = scale_object(xyz, inside, BOX, f)
    np.testing.assert_allclose(nb[3:6], BOX[3:6] * f)
    np.testing.assert_allclose(nb[2] - nb[5] / 2, BOX[2] - BOX[5] / 2)  # bottom stays
    np.testing.assert_allclose(nb[[0, 1, 6]], BOX[[0, 1, 6]])
    # object points: box-frame coordinates (about the bottom centre) scaled per axis
    kept_obj = inside2.sum()
    assert kept_obj == inside.sum()
    np.testing.assert_allclose(_to_box_frame(out[inside2], nb), _to_box_frame(xyz[inside], BOX) * f, atol=1e-9)
    # background points inside the scaled box are removed, the others kept unchanged
    bg = xyz[~inside]
    covered = points_in_box(bg, nb)
    np.testing.assert_allclose(out[~inside2], bg[~covered])


def test_equal_factors_match_the_isotropic_scaling() -> None:
    rng = np.random.default_rng(1)
    xyz, inside = _points(rng)
    a = scale_object(xyz, inside, BOX, 0.85)
    b = scale_object(xyz, inside, BOX, np.full(3, 0.85))
    for x, y in zip(a, b):
        np.testing.assert_allclose(x, y, atol=1e-12)


@pytest.mark.parametrize("per_axis", [False, True])
def test_extract_frustums_draws_one_or_three_factors(per_axis: bool) -> None:
    frame = synthetic_frame(np.random.default_rng(3), num_cars=4)
    cfg = AutolabelerConfig(num_points=64, num_mask_points=32)
    link = np.asarray(frame.box2d_to_box3d)
    tg = FrustumTargets(np.arange(len(link)), np.asarray(frame.boxes3d, np.float64)[link], np.ones(len(link), bool))
    fs, _ = extract_frustums(frame, cfg, np.random.default_rng(0), targets=tg, scale_range=(0.7, 0.95), scale_per_axis=per_axis)
    assert fs is not None and fs.boxes is not None
    # the stored training boxes are the scaled ones: their sizes over the originals
    assert len(fs.boxes) >= 2
    ratio = fs.boxes[:, 3:6] / np.asarray(frame.boxes3d)[link[fs.box2d_index], 3:6]
    assert np.all((ratio >= 0.7 - 1e-9) & (ratio <= 0.95 + 1e-9))
    spread = ratio.max(1) - ratio.min(1)
    assert (spread.max() > 0.01) if per_axis else np.allclose(spread, 0.0)


def test_config_field_is_checked() -> None:
    from wlst.config import FieldError

    assert AutolabelerTrainConfig().object_scale_per_axis is False
    with pytest.raises(FieldError, match="object_scale_per_axis"):
        AutolabelerTrainConfig(object_scale_per_axis="yes")  # type: ignore[arg-type]
