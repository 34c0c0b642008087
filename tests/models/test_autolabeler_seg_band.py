"""The ignored band around pseudo boxes in the autolabeler's segmentation refresh: labels -1
exactly in the grown box's shell (checked against an explicit box-frame reference) and
ignored by the loss (it equals cross-entropy over the other points; an all-ignored batch
trains nothing). What the band does to a self-training run is measured on the default demo
(docs/demo-results.md)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from wlst.config import FieldError
from wlst.errors import InvalidInputError
from wlst.models.autolabeler import Autolabeler, AutolabelerConfig, FinetuneConfig, FrustumTargets, extract_frustums
from wlst.models.autolabeler.frustum import FrustumSet, to_lidar
from wlst.models.autolabeler.synthetic import synthetic_frames

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def frames() -> list:
    return synthetic_frames(8, seed=5, density=1500.0)


def _box_frame_within(xyz: np.ndarray, box: np.ndarray, grow: float) -> np.ndarray:
    """Reference: strictly inside ``box`` grown by ``grow`` on every side, in its own frame."""
    d = xyz[:, :3] - box[:3]
    c, s = np.cos(box[6]), np.sin(box[6])
    lx, ly = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
    return (np.abs(lx) < box[3] / 2 + grow) & (np.abs(ly) < box[4] / 2 + grow) & (np.abs(d[:, 2]) < box[5] / 2 + grow)


def _targets(frame, shrink: np.ndarray | None = None) -> FrustumTargets:  # type: ignore[no-untyped-def]
    link = np.asarray(frame.box2d_to_box3d)
    boxes = np.asarray(frame.boxes3d, np.float64)[link].copy()
    if shrink is not None:
        boxes[:, 3:6] -= shrink
    return FrustumTargets(np.arange(len(link)), boxes, np.ones(len(link), bool))


@pytest.mark.parametrize("margin", [0.0, 0.15, 0.4])
def test_labels_mark_the_band_around_the_box(frames: list, margin: float) -> None:
    cfg = AutolabelerConfig(num_points=256, num_mask_points=64)
    f = frames[0]
    tg = _targets(f, shrink=np.array([0.4, 0.2, 0.3]))
    fs, _ = extract_frustums(f, cfg, np.random.default_rng(0), targets=tg, ignore_margin=margin)
    assert fs is not None and fs.labels is not None and fs.boxes is not None
    n_band = 0
    for j in range(len(fs)):
        pts = to_lidar(np.concatenate([fs.points[j], np.ones((cfg.num_points, 4))], 1), np.full(cfg.num_points, fs.rot[j]))
        box = tg.boxes[int(np.nonzero(tg.box2d_index == fs.box2d_index[j])[0][0])]
        inside = _box_frame_within(pts, box, 0.0)
        band = _box_frame_within(pts, box, margin) & ~inside
        expect = np.where(inside, 1, np.where(band, -1, 0))
        np.testing.assert_array_equal(fs.labels[j], expect)
        n_band += int(band.sum())
    assert (n_band > 0) == (margin > 0)


def test_bad_margin_names_the_argument(frames: list) -> None:
    cfg = AutolabelerConfig(num_points=64, num_mask_points=32)
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(InvalidInputError, match="ignore_margin"):
            extract_frustums(frames[0], cfg, np.random.default_rng(0), targets=_targets(frames[0]), ignore_margin=bad)
    with pytest.raises(FieldError, match="seg_ignore_margin"):
        FinetuneConfig(seg_ignore_margin=-1.0)
    assert FinetuneConfig().seg_ignore_margin == 0.0  # the release's rule by default


def test_seg_step_ignores_band_points(frames: list) -> None:
    """The loss equals plain cross-entropy over the labelled points only, and a batch whose
    points are all ignored trains nothing."""
    torch.manual_seed(0)
    cfg = AutolabelerConfig(num_points=128, num_mask_points=64)
    al = Autolabeler(cfg)
    fs, _ = extract_frustums(frames[1], cfg, np.random.default_rng(1), targets=_targets(frames[1], np.full(3, 0.3)),
                             ignore_margin=0.3)
    assert fs is not None and fs.labels is not None and (fs.labels == -1).any()
    al._set_mode("ft_seg")
    state = {k: v.clone() for k, v in al.net.seg.state_dict().items()}
    opt = torch.optim.SGD(al.net.seg.parameters(), lr=0.0)
    torch.manual_seed(0)  # the same dropout draws in both forward passes
    loss, _, n = al._seg_step(fs, opt)
    al.net.seg.load_state_dict(state)
    al._set_mode("ft_seg")
    torch.manual_seed(0)
    with torch.no_grad():
        logits = al.net.seg(torch.from_numpy(fs.points))
    lab = torch.from_numpy(fs.labels)
    keep = lab >= 0
    ref = torch.nn.functional.cross_entropy(logits[keep], lab[keep])
    assert n == len(fs) and loss == pytest.approx(float(ref), rel=1e-4)
    all_ignored = FrustumSet(fs.points, fs.n_unique, fs.keys, fs.rot, fs.frame_index, fs.box2d_index,
                             np.full_like(fs.labels, -1), fs.boxes, fs.seg_ok)
    opt = torch.optim.Adam(al.net.seg.parameters(), lr=1e-2)
    before = {k: v.clone() for k, v in al.net.seg.state_dict().items()}
    assert al._seg_step(all_ignored, opt) == (0.0, 0.0, 0)
    for k, v in al.net.seg.state_dict().items():
        torch.testing.assert_close(v, before[k], rtol=0, atol=0)
