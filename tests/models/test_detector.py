"""Detector interface and components: pillar scatter vs a loop oracle, box coding round trips,
anchor triplet assignment vs a dense-IoU oracle, NMS vs a reference, centre-head targets."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch
from detector_synth import TINY_RANGE, synth_frames, tiny_pillars_config

import wlst
from wlst.errors import ConfigError, InvalidInputError
from wlst.models.detector import (
    BackboneConfig,
    CenterPillars,
    CenterPillarsConfig,
    DetectionTarget,
    Detections,
    Detector,
    PillarConfig,
    PointPillars,
    PointPillarsConfig,
    make_batch,
    targets_from_frame,
)
from wlst.models.detector.centerpoint import gaussian_radius
from wlst.models.detector.losses import (
    apply_direction,
    decode_residual,
    direction_target,
    encode_residual,
    limit_period,
    sin_difference,
)
from wlst.models.detector.pillars import BEVBackbone, PillarEncoder
from wlst.models.detector.pointpillars import assign_anchors, split_targets_by_range
from wlst.models.detector.postprocess import combine_scores, nms_bev


@pytest.fixture(autouse=True)
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


# --- interface ------------------------------------------------------------------------------

def test_detections_validate_and_select():
    d = Detections(np.zeros((2, 7)) + [0, 0, 0, 4, 2, 1.5, 0], [0.9, 0.5], [0.8, 0.4], [0.95, 0.6])
    assert d.boxes.dtype == np.float64 and d.scores.dtype == np.float32 and len(d) == 2
    assert len(d.select(np.array([False, True]))) == 1
    assert len(Detections.empty()) == 0
    with pytest.raises(InvalidInputError, match="scores"):
        Detections(np.zeros((2, 7)), [0.9], [0.8, 0.4], [0.9, 0.6])
    with pytest.raises(InvalidInputError, match="boxes"):
        Detections(np.zeros((2, 6)), [0.9, 1], [0.8, 0.4], [0.9, 0.6])
    with pytest.raises(InvalidInputError, match="iou_scores"):
        Detections(np.zeros((1, 7)), [0.9], [np.nan], [0.9])
    with pytest.raises(InvalidInputError, match="ignore_boxes"):
        DetectionTarget(np.zeros((0, 7)), np.full((1, 7), np.inf))


def test_make_batch_and_protocol():
    frames = synth_frames(2)
    b = make_batch(frames)
    assert len(b) == 2 and b.points[0].dtype == torch.float32 and len(b.targets[0].boxes) == 0
    tg = [targets_from_frame(f) for f in frames]
    b = make_batch(frames, tg)
    assert b.targets[1].boxes.shape == (3, 7) and b.frame_ids == ("0", "1")
    with pytest.raises(InvalidInputError, match="targets"):
        make_batch(frames, tg[:1])
    bad = frames[0].__class__("x", "sim", np.array([[np.nan, 0, 0]], np.float32))
    with pytest.raises(InvalidInputError, match="frame x"):
        make_batch([bad])
    cp = tiny_pillars_config()
    for det in (PointPillars(cp), CenterPillars(CenterPillarsConfig(pillars=cp.pillars, backbone=cp.backbone))):
        assert isinstance(det, Detector)


def test_targets_from_frame_ignores_vans():
    f = synth_frames(1)[0]
    names = np.array(["Car", "Van", "Pedestrian"])
    g = f.__class__("v", "sim", f.points, f.boxes3d, names, np.zeros(3, np.int32))
    t = targets_from_frame(g)
    assert np.array_equal(t.boxes, f.boxes3d[:1]) and np.array_equal(t.ignore_boxes, f.boxes3d[1:2])


def test_presets():
    s, f = PointPillarsConfig.small(), PointPillarsConfig.full()
    assert s.pillars.grid_size == (160, 160)
    assert f.pillars.point_range == (-75.2, -75.2, -2.0, 75.2, 75.2, 4.0)
    assert f.pillars.grid_size[0] % f.backbone.total_stride == 0
    assert CenterPillarsConfig.full().pillars.point_range == f.pillars.point_range
    with pytest.raises(ConfigError, match="upsample"):
        BEVBackbone(BackboneConfig(layer_nums=(1, 1), layer_strides=(2, 2), num_filters=(8, 8),
                                   upsample_strides=(1, 1), num_upsample_filters=(8, 8)), 4)


# --- pillar encoder ---------------------------------------------------------------------------

def test_pillar_encoder_matches_loop_oracle():
    torch.manual_seed(0)
    cfg = PillarConfig(point_range=(0.0, -1.6, -2.0, 3.2, 1.6, 4.0), pillar_size=(0.8, 0.8), out_channels=5)
    enc = PillarEncoder(cfg).eval()
    with torch.no_grad():
        enc.norm.running_mean.uniform_(-0.1, 0.1)
        enc.norm.running_var.uniform_(0.5, 2.0)
    rng = np.random.default_rng(0)
    pts = [rng.uniform([-0.5, -2, -2.5, 0], [3.7, 2, 4.5, 1], (n, 4)).astype(np.float32) for n in (200, 60)]
    out = enc([torch.from_numpy(p) for p in pts]).detach().numpy()
    nx, ny = cfg.grid_size
    assert out.shape == (2, 5, ny, nx)
    w = enc.linear.weight.detach().numpy()
    bn = enc.norm
    scale = (bn.weight / torch.sqrt(bn.running_var + bn.eps)).detach().numpy()
    shift = (bn.bias - bn.running_mean * bn.weight / torch.sqrt(bn.running_var + bn.eps)).detach().numpy()
    for b, p in enumerate(pts):
        p = p[:, :3]
        lo, hi = np.array(cfg.point_range[:3]), np.array(cfg.point_range[3:])
        p = p[((p >= lo) & (p < hi)).all(1)]
        want = np.zeros((5, ny, nx), np.float32)
        for j in range(ny):
            for i in range(nx):
                m = (np.floor((p[:, 0] - lo[0]) / 0.8) == i) & (np.floor((p[:, 1] - lo[1]) / 0.8) == j)
                if not m.any():
                    continue
                q = p[m]
                centre = lo[:2] + (np.array([i, j]) + 0.5) * 0.8
                f = np.c_[q, q - q.mean(0), q[:, :2] - centre]
                h = np.maximum((f @ w.T) * scale + shift, 0)
                want[:, j, i] = h.max(0)
        np.testing.assert_allclose(out[b], want, rtol=1e-4, atol=1e-5)


def test_pillar_encoder_empty_and_gradients():
    enc = PillarEncoder(PillarConfig(point_range=TINY_RANGE, out_channels=4))
    out = enc([torch.zeros(0, 3), torch.tensor([[100.0, 0, 0]])])  # nothing in range
    assert out.shape == (2, 4, 60, 60) and float(out.abs().sum()) == 0.0
    p = torch.tensor([[1.0, 0.1, 0.2], [1.1, 0.15, 0.5]], requires_grad=True)
    enc([p]).sum().backward()
    assert p.grad is not None and torch.isfinite(p.grad).all()


def test_backbone_pads_to_stride():
    bb = BEVBackbone(BackboneConfig(layer_nums=(1, 1), layer_strides=(2, 2), num_filters=(4, 8),
                                    upsample_strides=(1, 2), num_upsample_filters=(3, 3)), 2)
    assert bb(torch.zeros(1, 2, 30, 18)).shape == (1, 6, 16, 10)


# --- box coding -------------------------------------------------------------------------------

def test_anchor_head_equals_its_four_convolutions():
    """The head's one linear map over channels-last features gives what its four 1x1
    convolutions give, in (row y, column x, anchor) order, and gradients reach all four."""
    from wlst.models.detector.config import AnchorHeadConfig
    from wlst.models.detector.pointpillars import AnchorHead

    torch.manual_seed(0)
    head = AnchorHead(AnchorHeadConfig(), 24)
    for c in (head.conv_cls, head.conv_box, head.conv_dir, head.conv_iou):
        torch.nn.init.normal_(c.weight)
        torch.nn.init.normal_(c.bias)
    x = torch.randn(2, 24, 5, 7)
    for inp in (x, x.contiguous(memory_format=torch.channels_last)):
        cls, box, d, iou = head(inp)
        b, a, nb = 2, head.num_anchors, head.cfg.num_dir_bins
        want = [torch.nn.functional.conv2d(x, c.weight, c.bias).permute(0, 2, 3, 1)
                for c in (head.conv_cls, head.conv_box, head.conv_dir, head.conv_iou)]
        torch.testing.assert_close(cls, want[0].reshape(b, -1), rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(box, want[1].reshape(b, -1, 7), rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(d, want[2].reshape(b, -1, nb), rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(iou, want[3].reshape(b, -1), rtol=1e-5, atol=1e-5)
        assert cls.shape == (b, 5 * 7 * a)
    (cls.sum() + box.sum() + d.sum() + iou.sum()).backward()
    assert all(c.weight.grad is not None and c.weight.grad.abs().sum() > 0
               for c in (head.conv_cls, head.conv_box, head.conv_dir, head.conv_iou))


def test_residual_round_trip_and_direction():
    rng = np.random.default_rng(1)
    n = 500
    anchors = torch.tensor(np.c_[rng.uniform(0, 50, (n, 2)), rng.uniform(0, 2, n), np.tile([3.9, 1.6, 1.56], (n, 1)),
                                 rng.choice([0, math.pi / 2], n)])
    boxes = torch.tensor(np.c_[rng.uniform(0, 50, (n, 2)), rng.uniform(0, 2, n), rng.uniform(0.5, 6, (n, 3)),
                               rng.uniform(-4, 4, n)])
    t = encode_residual(boxes, anchors)
    torch.testing.assert_close(decode_residual(t, anchors), boxes)
    # a heading known only modulo pi is restored exactly by its direction bin
    dl = direction_target(boxes[:, 6], math.pi / 4, 2)
    flipped = boxes[:, 6] + math.pi * torch.tensor(rng.integers(-2, 3, n), dtype=torch.float64)
    rec = apply_direction(flipped, dl, math.pi / 4, 2)
    torch.testing.assert_close(limit_period(rec - boxes[:, 6], 0.5, 2 * math.pi), torch.zeros(n, dtype=torch.float64),
                               atol=1e-9, rtol=0)
    p, q = sin_difference(boxes, boxes + torch.tensor([0, 0, 0, 0, 0, 0, 0.3], dtype=torch.float64))
    torch.testing.assert_close(p[:, 6] - q[:, 6], torch.full((n,), math.sin(-0.3), dtype=torch.float64))


# --- anchor assignment -------------------------------------------------------------------------

def _assign_oracle(anchors, target, cfg):
    labels = np.zeros(len(anchors), np.int64)
    gidx = np.full(len(anchors), -1)
    if len(target.boxes):
        iou = wlst.iou_bev(anchors, target.boxes)
        best = iou.max(1)
        arg = iou.argmax(1)
        labels[(best >= cfg.neg_iou) & (best < cfg.pos_iou)] = -1
        labels[best >= cfg.pos_iou] = 1
        gidx[best >= cfg.pos_iou] = arg[best >= cfg.pos_iou]
        for j in range(len(target.boxes)):
            col = iou[:, j]
            if col.max() > 0:
                tie = col >= col.max() - 1e-6
                labels[tie] = 1
                gidx[tie] = j
    if len(target.ignore_boxes):
        ig = (wlst.iou_bev(anchors, target.ignore_boxes) > cfg.ignore_iou).any(1) & (labels != 1)
        labels[ig] = -1
    return labels, gidx


def test_assign_anchors_matches_dense_oracle_and_ignores():
    det = PointPillars(tiny_pillars_config())
    anchors = det.anchors(30, 30)
    cfg = det.cfg.head
    for trial in range(5):
        f = synth_frames(1, seed=trial)[0]
        ign = f.boxes3d[:1] if trial % 2 else np.zeros((0, 7))
        t = DetectionTarget(f.boxes3d[1:] if trial % 2 else f.boxes3d, ign)
        a = assign_anchors(anchors, t, cfg)
        want_l, want_g = _assign_oracle(anchors, t, cfg)
        assert np.array_equal(a.labels, want_l)
        pos = want_l == 1
        # where two targets tie for one anchor either is a valid assignment; here none tie
        assert np.array_equal(a.gt_index[pos], want_g[pos])
        assert len(set(a.gt_index[a.labels == 1])) == len(t.boxes)  # every target has a foreground anchor
        if len(ign):
            near = wlst.iou_bev(anchors, ign)[:, 0] > cfg.ignore_iou
            assert near.any() and (a.labels[near] == -1).all()


def test_out_of_range_targets_become_ignored():
    b = np.array([[5, 0, 0.8, 4, 1.7, 1.5, 0], [30, 0, 0.8, 4, 1.7, 1.5, 0]], float)
    t = split_targets_by_range(DetectionTarget(b), TINY_RANGE)
    assert np.array_equal(t.boxes, b[:1]) and np.array_equal(t.ignore_boxes, b[1:])


# --- NMS and scoring ------------------------------------------------------------------------------

def _nms_reference(boxes, scores, thr):
    order = list(np.argsort(-scores, kind="stable"))
    keep = []
    while order:
        i = order.pop(0)
        keep.append(i)
        order = [j for j in order if wlst.iou_bev(boxes[i:i + 1], boxes[j:j + 1])[0, 0] <= thr]
    return np.array(keep, np.int64)


@pytest.mark.parametrize("seed", range(4))
def test_nms_matches_reference(seed):
    rng = np.random.default_rng(seed)
    n = 60
    b = np.c_[rng.uniform(0, 12, (n, 2)), np.zeros(n), rng.uniform(1, 4, (n, 2)), np.ones(n), rng.uniform(-3, 3, n)]
    s = rng.permutation(n).astype(np.float32) / n  # distinct scores
    for thr in (0.01, 0.3, 0.7):
        want = _nms_reference(b, s, thr)
        assert np.array_equal(nms_bev(b, s, thr), want)
        assert np.array_equal(nms_bev(b, s, thr, max_keep=3), want[:3])
    assert len(nms_bev(np.zeros((0, 7)), np.zeros(0, np.float32), 0.1)) == 0


def test_combine_scores():
    c, i = torch.tensor([0.81, 0.5]), torch.tensor([0.25, 0.5])
    torch.testing.assert_close(combine_scores(c, i, 0.5), torch.tensor([0.45, 0.5]))
    torch.testing.assert_close(combine_scores(c, i, 1.0), i)
    torch.testing.assert_close(combine_scores(c, i, 0.0), c)
    # ST3D++'s hybrid score: (1 - w) cls + w iou
    torch.testing.assert_close(combine_scores(c, i, 0.9, "hybrid"), torch.tensor([0.306, 0.5]))


def test_hybrid_score_mode_ranks_by_the_st3dpp_criterion():
    from wlst.selftrain.st3dpp import ST3DPPConfig, hybrid_score

    torch.manual_seed(0)
    cfg = tiny_pillars_config()
    cfg = dataclasses.replace(cfg, post=dataclasses.replace(cfg.post, score_thresh=0.0, score_mode="hybrid",
                                                            score_iou_weight=0.8))
    from wlst.models.detector import RefineConfig

    for c in (cfg, dataclasses.replace(cfg, refine=RefineConfig())):  # also the refined IoU of the second stage
        model = PointPillars(c).eval()
        d = model.predict(make_batch(synth_frames(1)))[0]
        assert len(d) > 0 and np.all(np.diff(d.scores) <= 0)
        np.testing.assert_allclose(d.scores, hybrid_score(d.iou_scores, d.cls_scores, ST3DPPConfig(0.8, 0.2)),
                                   rtol=1e-5)


# --- centre head --------------------------------------------------------------------------------

def test_gaussian_radius_keeps_overlap():
    # shifting a box's corners by the radius keeps IoU >= min_overlap (case 1 of CornerNet)
    for h, w in ((6.0, 2.5), (3.0, 3.0), (12.0, 5.0)):
        r = float(gaussian_radius(h, w, 0.1))
        assert r > 0
        inter = max(h - r, 0) * max(w - r, 0)
        assert inter / (2 * h * w - inter) >= 0.1 - 1e-9


def test_center_targets_peaks_and_ignore():
    cp = tiny_pillars_config()
    det = CenterPillars(CenterPillarsConfig(pillars=cp.pillars, backbone=cp.backbone))
    boxes = np.array([[5.0, 1.0, 0.8, 4, 1.7, 1.5, 0.3]])
    ign = np.array([[14.0, -4.0, 0.8, 4, 1.7, 1.5, 0.0]])
    heat, wt, flat = det._targets(boxes, ign, 30, 30)
    j, i = divmod(int(flat[0]), 30)
    assert (i, j) == (int(5.0 // 0.64), int((1.0 + 9.6) // 0.64)) and heat[j, i] == 1.0
    assert heat.max() == 1.0 and (heat == 1).sum() == 1 and heat[j, i + 1] > 0
    ji, ii = int((-4.0 + 9.6) // 0.64), int(14.0 // 0.64)
    assert wt[ji, ii] == 0.0 and wt[j, i] == 1.0 and wt.mean() > 0.9
