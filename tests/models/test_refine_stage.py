"""The optional point-based second stage of PointPillars (wlst.models.detector.refine):
canonicalisation and point gathering vs slow numpy references, empty ROIs, residual coding,
ROI assignment with ignore boxes, IoU targets vs wlst.iou_3d, gradients, config JSON round
trip, and a short training on planted cars of varied sizes where the refined boxes' size error
is below the first stage's and a checkpoint with the stage reloads to the same predictions."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import torch
from detector_synth import car_surface_points, tiny_pillars_config

import wlst
from wlst.config import from_dict, to_dict
from wlst.data.frame import Frame
from wlst.errors import ConfigError
from wlst.models.detector import (
    DetectionTarget,
    Detections,
    DetectorTrainConfig,
    PointPillars,
    PointPillarsConfig,
    RefineConfig,
    make_batch,
    predict_frames,
    targets_from_frame,
    train_detector,
)
from wlst.models.detector.refine import (
    NUM_ROI_EXTRAS,
    RefineHead,
    assign_rois,
    canonical_points,
    decode_roi_residual,
    encode_roi_residual,
    frame_seed,
    gather_roi_points,
    jitter_boxes,
    refine_detections,
    refine_losses,
    refined_iou_targets,
)
from wlst.models.detector.postprocess import combine_scores
from wlst.train.checkpoint import load_checkpoint


@pytest.fixture(autouse=True)
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _np_canonical(points: np.ndarray, roi: np.ndarray) -> np.ndarray:
    """Slow reference: rotation matrix of -heading applied to p - centre, point by point."""
    c, s = np.cos(roi[6]), np.sin(roi[6])
    rot = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    return np.array([rot @ (p[:3] - roi[:3]) for p in points])


def _random_rois(rng: np.random.Generator, m: int) -> np.ndarray:
    return np.c_[rng.uniform(-10, 10, (m, 2)), rng.uniform(-1, 2, m), rng.uniform(2, 5, m),
                 rng.uniform(1, 2.5, m), rng.uniform(1, 2, m), rng.uniform(-4, 4, m)]


def test_canonical_points_match_numpy_reference():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-12, 12, (50, 4))
    rois = _random_rois(rng, 7)
    got = canonical_points(torch.from_numpy(pts)[None], torch.from_numpy(rois)[:, None]).numpy()
    assert got.shape == (7, 50, 3)
    for j, r in enumerate(rois):
        np.testing.assert_allclose(got[j], _np_canonical(pts, r), atol=1e-9)
    # a point at centre + length/2 along the heading lands on (+dx/2, 0, 0)
    r = rois[0]
    p = r[:3] + np.array([np.cos(r[6]), np.sin(r[6]), 0]) * r[3] / 2
    np.testing.assert_allclose(canonical_points(torch.from_numpy(p), torch.from_numpy(r)).numpy(), [r[3] / 2, 0, 0],
                               atol=1e-9)


def test_gather_samples_only_inside_points_and_counts_them():
    rng = np.random.default_rng(1)
    rois = _random_rois(rng, 6)
    # dense points around the ROIs plus uniform clutter; some ROIs overlap each other
    rois[1, :2] = rois[0, :2] + 0.5
    pts = np.concatenate([rng.normal(r[:3], [2, 2, 1], (300, 3)) for r in rois] + [rng.uniform(-15, 15, (500, 3))])
    enlarge = (0.4, 0.3, 0.2)
    g = torch.Generator().manual_seed(3)
    out = gather_roi_points(torch.from_numpy(pts).float(), torch.from_numpy(rois).float(), enlarge, 64, g)
    assert out.points.shape == (6, 64, 3) and out.count.dtype == torch.int64
    for j, r in enumerate(rois):
        local = _np_canonical(pts, r)
        half = r[3:6] / 2 + enlarge
        ref = local[(np.abs(local) <= half).all(1)]
        assert int(out.count[j]) == len(ref) > 0
        sampled = out.points[j].double().numpy()
        assert (np.abs(sampled) <= half + 1e-4).all()
        # every sample is one of the inside points
        dist = np.abs(sampled[:, None, :] - ref[None]).max(-1).min(1)
        assert dist.max() < 1e-4
    # deterministic given the generator, different for another seed
    again = gather_roi_points(torch.from_numpy(pts).float(), torch.from_numpy(rois).float(), enlarge, 64,
                              torch.Generator().manual_seed(3))
    assert torch.equal(again.points, out.points)
    other = gather_roi_points(torch.from_numpy(pts).float(), torch.from_numpy(rois).float(), enlarge, 64,
                              torch.Generator().manual_seed(4))
    assert not torch.equal(other.points, out.points)


def test_gather_prefilter_equals_the_dense_test(monkeypatch):
    """The Rust-core cut of a large frame to the points near any ROI changes nothing: same
    counts and the same sampled points as the dense (M, N) test over every point, also for
    points exactly on an enlarged ROI's faces and for many overlapping ROIs."""
    from wlst.models.detector import refine

    rng = np.random.default_rng(7)
    rois = _random_rois(rng, 40)
    rois[20:, :2] = rois[:20, :2] + rng.normal(0, 0.4, (20, 2))  # overlapping pairs
    enlarge = (0.6, 0.6, 0.3)
    pts = [rng.uniform([-5, -30, -3], [60, 30, 3], (20000, 3))]
    for r in rois[:10]:  # points on the enlarged faces (ROI frame) of some ROIs
        half = r[3:6] / 2 + enlarge
        local = rng.uniform(-half, half, (50, 3))
        local[:, 0] = half[0] * np.sign(local[:, 0])
        c, s = np.cos(r[6]), np.sin(r[6])
        pts.append(np.stack([c * local[:, 0] - s * local[:, 1] + r[0], s * local[:, 0] + c * local[:, 1] + r[1],
                             local[:, 2] + r[2]], 1))
    p = torch.from_numpy(np.concatenate(pts)).float()
    assert len(p) > refine._PREFILTER_MIN_POINTS
    fast = gather_roi_points(p, torch.from_numpy(rois).float(), enlarge, 64, torch.Generator().manual_seed(5))
    monkeypatch.setattr(refine, "_PREFILTER_MIN_POINTS", 10**9)
    dense = gather_roi_points(p, torch.from_numpy(rois).float(), enlarge, 64, torch.Generator().manual_seed(5))
    assert torch.equal(fast.count, dense.count) and int(dense.count.sum()) > 0
    torch.testing.assert_close(fast.points, dense.points, rtol=0, atol=1e-5)


def test_empty_roi_gives_zero_points_and_flag_and_no_crash():
    rng = np.random.default_rng(2)
    rois = np.array([[0, 0, 0.8, 4, 1.7, 1.5, 0.3], [80, 80, 0.8, 4, 1.7, 1.5, 0.0]])
    pts = torch.from_numpy(car_surface_points(rois[0], rng).astype(np.float32))
    out = gather_roi_points(pts, torch.from_numpy(rois).float(), (0.5, 0.5, 0.3), 32)
    assert out.empty.tolist() == [False, True] and int(out.count[1]) == 0
    assert torch.count_nonzero(out.points[1]) == 0
    # no point at all in the frame
    none = gather_roi_points(torch.zeros(0, 3), torch.from_numpy(rois).float(), (0.5, 0.5, 0.3), 32)
    assert none.empty.all() and none.points.shape == (2, 32, 3)
    head = RefineHead(RefineConfig(num_points=32)).eval()
    feats, extras, empty = head.features([pts], [torch.from_numpy(rois).float()], [None])
    assert feats.shape == (2, 32, 6) and extras.shape == (2, NUM_ROI_EXTRAS) and empty.tolist() == [False, True]
    res, iou = head(feats, extras, empty)
    assert torch.isfinite(res).all() and torch.isfinite(iou).all()
    det = Detections(rois, [0.9, 0.5], [0.8, 0.4], [0.9, 0.6])
    (ref,) = refine_detections(head, [pts], [det], PointPillarsConfig().post)
    assert np.isfinite(ref.boxes).all() and 1 <= len(ref) <= 2
    # frames without detections pass through
    (e,) = refine_detections(head, [pts], [Detections.empty()], PointPillarsConfig().post)
    assert len(e) == 0


def test_roi_residual_round_trip_and_pi_ambiguity():
    rng = np.random.default_rng(3)
    rois = torch.from_numpy(_random_rois(rng, 20))
    boxes = rois.clone()
    boxes[:, :3] += torch.from_numpy(rng.normal(0, 0.4, (20, 3)))
    boxes[:, 3:6] *= torch.from_numpy(rng.uniform(0.8, 1.2, (20, 3)))
    boxes[:, 6] += torch.from_numpy(rng.uniform(-1.2, 1.2, 20))
    t = encode_roi_residual(boxes, rois)
    back = decode_roi_residual(t, rois)
    torch.testing.assert_close(back[:, :6], boxes[:, :6])
    d = (back[:, 6] - boxes[:, 6]) % np.pi
    assert torch.all((d < 1e-9) | (d > np.pi - 1e-9))  # same box up to a pi flip
    # the centre offset is expressed in the ROI frame, normalised by the BEV diagonal
    c, s = torch.cos(rois[:, 6]), torch.sin(rois[:, 6])
    diag = torch.hypot(rois[:, 3], rois[:, 4])
    dx, dy = boxes[:, 0] - rois[:, 0], boxes[:, 1] - rois[:, 1]
    torch.testing.assert_close(t[:, 0] * diag, c * dx + s * dy)
    # a pi-flipped target is the same box: the same residual
    flipped = boxes.clone()
    flipped[:, 6] += np.pi
    torch.testing.assert_close(encode_roi_residual(flipped, rois), t)
    assert torch.all(t[:, 6].abs() <= np.pi / 2 + 1e-9)


def test_assign_rois_fg_ignore_and_iou_targets():
    gt = np.array([[10, 0, 0.8, 4, 1.7, 1.5, 0.2], [20, 5, 0.8, 4.2, 1.8, 1.6, 1.0]])
    ign = np.array([[10, -8, 0.8, 5, 2, 2, 0.0]])
    rois = np.array([
        gt[0] + [0.1, 0.05, 0, 0, 0, 0, 0.02],    # foreground of gt 0
        gt[1] + [1.6, 0.0, 0, 0, 0, 0, 0.0],       # overlaps gt 1 weakly: not foreground
        ign[0] + [0.2, 0, 0, 0, 0, 0, 0],           # on the ignore box: no loss
        [40, -10, 0.8, 4, 1.7, 1.5, 0.0],           # background
    ])
    cfg = RefineConfig(fg_iou=0.5)
    a = assign_rois(rois, DetectionTarget(gt, ign), cfg)
    ref = wlst.iou_3d(rois, gt)
    assert a.gt_index.tolist() == [0, 1, -1, -1]
    np.testing.assert_allclose(a.roi_iou, ref.max(1), atol=1e-6)
    assert a.fg.tolist() == [True, False, False, False]
    assert a.valid.tolist() == [True, True, False, True]
    # IoU targets: the refined box's 3D IoU with the matched box, 0 on background
    refined = rois + [0.05, 0, 0.02, 0.1, 0, 0, 0]
    t = refined_iou_targets(refined, a, DetectionTarget(gt, ign))
    r = wlst.iou_3d(refined, gt)
    np.testing.assert_allclose(t, [r[0, 0], r[1, 1], 0.0, 0.0], atol=1e-6)
    assert t[0] > 0.7


def test_jitter_is_seeded_and_near_the_box():
    gt = np.array([[10, 0, 0.8, 4, 1.7, 1.5, 0.2]])
    cfg = RefineConfig()
    a = jitter_boxes(gt, 50, cfg, np.random.default_rng(0))
    b = jitter_boxes(gt, 50, cfg, np.random.default_rng(0))
    np.testing.assert_array_equal(a, b)
    assert a.shape == (50, 7)
    assert 0.15 < np.std(a[:, 0]) < 0.45 and 0.05 < np.std(a[:, 3] / 4) < 0.15 and np.std(a[:, 6]) < 0.2
    assert frame_seed(torch.ones(5, 3)) == frame_seed(torch.ones(5, 3)) != frame_seed(torch.ones(6, 3))


def test_refine_losses_gradients_reach_the_head_only():
    rng = np.random.default_rng(4)
    gt = np.array([[8, 0, 0.75, 4.5, 1.9, 1.5, 0.4], [14, 4, 0.8, 3.6, 1.6, 1.6, -1.0]])
    pts = torch.from_numpy(np.concatenate([car_surface_points(g, rng) for g in gt]).astype(np.float32))
    cfg = replace(tiny_pillars_config(), refine=RefineConfig(num_points=32, train_rois=8))
    torch.manual_seed(0)
    model = PointPillars(cfg)
    t = DetectionTarget(gt)
    batch = make_batch([Frame("a", "sim", pts.numpy(), gt, np.array(["Car", "Car"]), np.ones(2, np.int32))], [t])
    rois = [np.concatenate([jitter_boxes(gt, 3, cfg.refine, rng), [[30, 5, 0.8, 4, 1.7, 1.5, 0]]])]
    assert model.refine_head is not None
    losses = refine_losses(model.refine_head, batch.points, rois, [t])
    assert losses["refine_box"].dtype == torch.float32 and float(losses["refine_fg"]) >= 1
    (losses["refine_box"] + losses["refine_iou"]).backward()
    for name, p in model.refine_head.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
    assert float(model.refine_head.box_out.weight.grad.abs().sum()) > 0
    assert float(model.refine_head.point_mlp[0].weight.grad.abs().sum()) > 0
    # the ROIs are detached: nothing flows into the first stage
    assert all(p.grad is None for p in model.backbone.parameters())
    # the full loss adds the refine keys, also under bf16 autocast (losses float32), and is
    # a function of the batch only (the draws are seeded from the frame)
    model.zero_grad()
    with torch.autocast("cpu", dtype=torch.bfloat16):
        full = model.loss(batch)
        again = model.loss(batch)
    assert {"refine_box", "refine_iou", "refine_fg", "cls", "box"} <= set(full)
    assert full["loss"].dtype == torch.float32 and torch.isfinite(full["loss"])
    assert float(full["refine_iou"]) == float(again["refine_iou"])
    full["loss"].backward()
    assert model.refine_head.iou_out.weight.grad is not None and model.head.conv_box.weight.grad is not None


def test_config_json_round_trip_and_validation():
    for cfg in (PointPillarsConfig.small(), replace(PointPillarsConfig.small(), refine=RefineConfig(num_points=64)),
                replace(PointPillarsConfig.full(), refine=RefineConfig(point_mlp=(16, 32), enlarge=(1.0, 0.5, 0.2),
                                                                       score_uses_refined_iou=False))):
        back = from_dict(PointPillarsConfig, json.loads(json.dumps(to_dict(cfg))))
        assert back == cfg
        assert (back.refine is None) == (cfg.refine is None)
    assert isinstance(back.refine, RefineConfig) and back.refine.enlarge == (1.0, 0.5, 0.2)
    assert PointPillars(PointPillarsConfig()).refine_head is None  # bare config: single stage
    assert PointPillarsConfig.small().refine == RefineConfig() == PointPillarsConfig.full().refine
    assert PointPillars(replace(PointPillarsConfig.small(), refine=None)).refine_head is None
    assert not any(k.startswith("refine") for k in PointPillars(tiny_pillars_config()).state_dict())
    with pytest.raises(ConfigError, match="num_points"):
        RefineConfig(num_points=0)
    with pytest.raises(ConfigError, match="fg_iou"):
        RefineConfig(fg_iou=0.0)


# --- a short training on planted cars of varied sizes ----------------------------------------

def _sized_frames(n: int, seed: int) -> list[Frame]:
    """Frames with 3 cars each whose sizes vary far more than the anchor's (length 3.2-5 m)."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        boxes: list[np.ndarray] = []
        while len(boxes) < 3:
            b = np.array([rng.uniform(3, 17), rng.uniform(-7.5, 7.5), 0.0, rng.uniform(3.2, 5.0),
                          rng.uniform(1.5, 2.0), rng.uniform(1.4, 1.9), rng.uniform(-np.pi, np.pi)])
            b[2] = b[5] / 2
            if all(np.hypot(b[0] - o[0], b[1] - o[1]) > 6.0 for o in boxes):
                boxes.append(b)
        arr = np.array(boxes)
        ground = np.c_[rng.uniform(0, 19.2, (1500, 2)) - [0, 9.6], rng.normal(0, 0.03, 1500)]
        pts = np.concatenate([ground] + [car_surface_points(b, rng, 300) for b in arr]).astype(np.float32)
        out.append(Frame(str(i), "sim", pts, arr, np.array(["Car"] * 3), np.ones(3, np.int32)))
    return out


def _matched(frames, dets):
    """Per detection matched to a car (3D IoU >= 0.3): |size error| (K, 3) and the IoU."""
    err, ious = [], []
    for f, d in zip(frames, dets):
        if len(d) == 0:
            continue
        m = wlst.iou_3d(d.boxes, f.boxes3d)
        j = m.argmax(1)
        ok = m[np.arange(len(d)), j] >= 0.3
        err.append(np.abs(d.boxes[ok, 3:6] - f.boxes3d[j[ok], 3:6]))
        ious.append(m[np.arange(len(d)), j][ok])
    return np.concatenate(err), np.concatenate(ious)


def test_refine_stage_learns_sizes_and_checkpoint_reloads(tmp_path):
    torch.manual_seed(0)
    frames = _sized_frames(16, seed=5)
    cfg = replace(tiny_pillars_config(), refine=RefineConfig(num_points=64, train_rois=16))
    model = PointPillars(cfg)
    # 50 epochs: at 30 the refined / first-stage length error ratio was 0.63-0.81 depending on
    # the float rounding of the thread count and torch version (0.44 at 50, one thread, torch 2.16)
    res = train_detector(model, frames, config=DetectorTrainConfig(epochs=50, batch_size=4, lr=5e-3, progress=False),
                         out_dir=tmp_path)
    first = np.mean([h["refine_box"] for h in res.history[:3]])
    last = np.mean([h["refine_box"] for h in res.history[-3:]])
    assert last < 0.6 * first
    model.eval()
    batch = make_batch(frames[:8])
    rois = model.predict_rois(batch)
    refined = model.predict(batch)
    e0, iou0 = _matched(frames[:8], rois)
    e1, iou1 = _matched(frames[:8], refined)
    assert len(e1) >= 12
    # the refined boxes' size error on the training cars is below the first stage's
    assert np.median(e1[:, 0]) < 0.8 * np.median(e0[:, 0])
    assert np.median(e1.sum(1)) < np.median(e0.sum(1))
    assert np.mean(iou1) > np.mean(iou0)
    d = refined[0]
    assert isinstance(d, Detections) and np.all(np.diff(d.scores) <= 0)
    assert np.all((d.iou_scores >= 0) & (d.iou_scores <= 1))
    np.testing.assert_allclose(d.scores, combine_scores(torch.from_numpy(d.cls_scores), torch.from_numpy(d.iou_scores),
                                                        0.5).numpy(), rtol=1e-4)
    # the refined IoU predicts the true IoU of the output boxes, background detections included
    pred_iou = np.concatenate([x.iou_scores for x in refined])
    true_iou = np.concatenate([wlst.iou_3d(x.boxes, f.boxes3d).max(1) for f, x in zip(frames[:8], refined)])
    assert np.corrcoef(pred_iou, true_iou)[0, 1] > 0.8
    if (true_iou < 0.3).any():
        assert pred_iou[true_iou < 0.3].mean() < 0.5 * pred_iou[true_iou >= 0.5].mean()
    # the checkpoint + config JSON rebuild the same two-stage detector
    stored = json.loads((tmp_path / "detector_config.json").read_text())
    cfg2 = from_dict(PointPillarsConfig, stored["model"])
    assert cfg2 == cfg
    model2 = PointPillars(cfg2)
    model2.load_state_dict(load_checkpoint(res.checkpoint).model_state)
    a = predict_frames(model, frames[:4])
    b = predict_frames(model2, frames[:4])
    for x, y in zip(a, b):
        np.testing.assert_allclose(x.boxes, y.boxes, atol=1e-5)
        np.testing.assert_allclose(x.scores, y.scores, atol=1e-6)
    # bf16 inference of the two stages: float64 boxes, close to float32 ones
    c = predict_frames(model2, frames[:4], bf16=True)
    assert all(x.boxes.dtype == np.float64 and np.isfinite(x.boxes).all() for x in c)
    e2, _ = _matched(frames[:4], c)
    assert np.median(e2[:, 0]) < np.median(e0[:, 0])
    # refining the boxes only keeps the first stage's confidence
    model2.refine_head.cfg = replace(model2.refine_head.cfg, score_uses_refined_iou=False)
    model2.eval()
    r2 = model2.predict(make_batch(frames[:1]))[0]
    f2 = model2.predict_rois(make_batch(frames[:1]))[0]
    assert len(r2) >= 1 and np.isin(r2.scores, f2.scores).all() and np.isin(r2.iou_scores, f2.iou_scores).all()
