"""Fusion baselines: NMS, Bayesian (ProbEn), detector-only, autolabeler-only."""

from __future__ import annotations

from types import ModuleType

import numpy as np
import pytest

from wlst.errors import ConfigError, InvalidInputError
from wlst.fusion import (
    AutolabelerOnly,
    BayesianFusion,
    BayesianFusionConfig,
    BoxFusion,
    ConsistencyFusion,
    DetectorOnly,
    FusionInputs,
    FusionResult,
    FusionStrategy,
    NmsFusion,
    NmsFusionConfig,
    SingleSourceConfig,
    Source,
    bayesian_score,
)
from wlst.fusion.baselines import _nms_numpy, nms_bev


def frame(det, ds, aut, as_) -> FusionInputs:  # type: ignore[no-untyped-def]
    """A frame with one front camera and no 2D boxes (the baselines do not need them)."""
    p = np.zeros((1, 3, 4))
    p[0, 2, 3] = 1.0
    return FusionInputs(
        np.asarray(det, float).reshape(-1, 7),
        np.asarray(ds, float),
        np.asarray(aut, float).reshape(-1, 7),
        np.asarray(as_, float),
        np.zeros(len(as_), np.int64),  # every autolabeler box from the one 2D box
        np.array([[0.0, 0.0, 10.0, 10.0]]),
        np.array([0]),
        p,
        np.array([[100.0, 100.0]]),
    )


A = [10.0, 0.0, 0.8, 4.0, 1.8, 1.6, 0.1]
A2 = [10.3, 0.1, 0.8, 4.1, 1.8, 1.6, 0.12]
B = [25.0, 5.0, 0.8, 4.0, 1.8, 1.6, 0.0]
C = [40.0, -5.0, 0.8, 4.0, 1.8, 1.6, 0.0]


def check_result(r: FusionResult, x: FusionInputs, t: float) -> None:
    """Invariants every strategy's result satisfies."""
    n = len(r)
    assert r.boxes.shape == (n, 7) and r.scores.shape == (n,) and r.probs.shape == (n,)
    assert r.source.dtype == np.int8 and r.det_index.dtype == np.int64 and r.aut_index.dtype == np.int64
    assert r.det_probs.shape == (len(x.det_boxes),) and r.aut_probs.shape == (len(x.aut_boxes),)
    assert (r.scores >= np.float32(t) - 1e-6).all()
    src = r.source
    assert ((src == Source.DETECTOR) <= (r.aut_index == -1)).all()
    assert ((src == Source.AUTOLABELER) <= (r.det_index == -1)).all()
    assert ((src == Source.BOTH) <= ((r.det_index >= 0) & (r.aut_index >= 0))).all()
    assert (r.det_index < len(x.det_boxes)).all() and (r.aut_index < len(x.aut_boxes)).all()
    assert r.counts.n_out == n and r.counts.n_det == len(x.det_boxes) and r.counts.n_aut == len(x.aut_boxes)
    assert r.counts.n_matched - r.counts.n_dropped_matched == int((src == Source.BOTH).sum())


def brute_nms(boxes: np.ndarray, scores: np.ndarray, thr: float, ref: ModuleType) -> list[int]:
    """Textbook NMS with shapely BEV IoU."""
    from shapely.geometry import MultiPoint

    polys = [MultiPoint([tuple(c[:2]) for c in ref.box_corners(b)]).convex_hull for b in boxes]
    order = sorted(range(len(boxes)), key=lambda i: (-scores[i], i))
    keep: list[int] = []
    for i in order:
        ok = True
        for k in keep:
            inter = polys[i].intersection(polys[k]).area
            iou = inter / (polys[i].area + polys[k].area - inter)
            if iou > thr:
                ok = False
                break
        if ok:
            keep.append(i)
    return keep


def test_nms_matches_brute_force(ref: ModuleType, scenes: ModuleType) -> None:
    rng = np.random.default_rng(0)
    for _ in range(5):
        gt = scenes.cars(rng, 20, reach=20)
        boxes = np.concatenate([gt, scenes.jitter(rng, gt, 0.6, 0.1, 0.2), scenes.jitter(rng, gt, 1.0, 0.1, 0.4)])
        scores = rng.uniform(0, 1, len(boxes))
        want = brute_nms(boxes, scores, 0.1, ref)
        assert len(want) < len(boxes)
        assert nms_bev(boxes, scores, 0.1).tolist() == want
        assert _nms_numpy(boxes, scores, 0.1).tolist() == want
    assert nms_bev(np.zeros((0, 7)), np.zeros(0), 0.1).shape == (0,)


def test_nms_fusion_union() -> None:
    x = frame([A, C], [0.9, 0.5], [A2, B], [0.8, 0.7])
    r = NmsFusion()(x)
    check_result(r, x, 0.6)
    # A (0.9) suppresses its autolabeler twin A2; B survives alone; C is below the threshold
    assert len(r) == 2
    np.testing.assert_array_equal(r.boxes, np.array([A, B]))
    assert r.source.tolist() == [Source.BOTH, Source.AUTOLABELER]
    assert r.det_index.tolist() == [0, -1] and r.aut_index.tolist() == [0, 1]
    np.testing.assert_allclose(r.scores, [0.9, 0.7], atol=1e-7)
    c = r.counts
    assert (c.n_matched, c.n_dropped_det, c.n_dropped_aut) == (1, 1, 1)
    # with the autolabeler box higher, the autolabeler box is kept
    y = frame([A], [0.7], [A2], [0.95])
    r = NmsFusion()(y)
    np.testing.assert_array_equal(r.boxes, np.array([A2]))
    assert r.source.tolist() == [Source.BOTH] and r.det_index.tolist() == [0]
    # a huge IoU threshold suppresses nothing
    r = NmsFusion(NmsFusionConfig(iou_threshold=0.99))(x)
    assert len(r) == 3 and r.counts.n_matched == 0


def test_bayesian_score_rule() -> None:
    assert bayesian_score(0.9, 0.8) == pytest.approx(0.72 / (0.72 + 0.02))
    s = np.linspace(0.05, 0.95, 10)
    np.testing.assert_allclose(bayesian_score(s, 0.5), s)  # an uninformative partner
    np.testing.assert_allclose(bayesian_score(s, s[::-1]), bayesian_score(s[::-1], s))
    # a prior pi: p = (s1 s2 / pi) / (s1 s2 / pi + (1 - s1)(1 - s2) / (1 - pi))
    pi = 0.2
    want = (0.6 * 0.7 / pi) / (0.6 * 0.7 / pi + 0.4 * 0.3 / (1 - pi))
    assert bayesian_score(0.6, 0.7, prior=pi) == pytest.approx(want)
    np.testing.assert_allclose(bayesian_score(pi, 0.77, prior=pi), 0.77)
    assert np.isfinite(bayesian_score([0.0, 1.0], [1.0, 1.0])).all()


def test_bayesian_fusion_boxes() -> None:
    d = [10.0, 0.0, 0.8, 4.0, 1.8, 1.6, 0.1]
    a = [10.5, 0.0, 0.8, 4.0, 1.8, 1.6, 0.1 + np.pi - 0.05]  # the same box, pointing back
    x = frame([d, C], [0.9, 0.65], [a, B], [0.6, 0.3])
    r = BayesianFusion()(x)
    check_result(r, x, 0.6)
    assert r.source.tolist() == [Source.BOTH, Source.DETECTOR]
    assert r.scores[0] == pytest.approx(bayesian_score(0.9, 0.6)[()], abs=1e-6)
    assert r.boxes[0, 0] == pytest.approx((0.9 * 10 + 0.6 * 10.5) / 1.5)
    assert r.boxes[0, 6] == pytest.approx(0.1 - 0.6 / 1.5 * 0.05)  # aligned, not averaged across pi
    assert r.scores[1] == pytest.approx(0.65)  # unmatched: own score
    assert r.counts.n_dropped_aut == 1  # B at 0.3
    m = BayesianFusion(BayesianFusionConfig(box_fusion=BoxFusion.MAX_SCORE))(x)
    np.testing.assert_array_equal(m.boxes[0], d)
    # two weak agreeing boxes can pass the threshold together: 0.55 and 0.58 fuse to 0.63
    w = BayesianFusion()(frame([d], [0.55], [a], [0.58]))
    assert len(w) == 1 and w.scores[0] > 0.6
    with pytest.raises(InvalidInputError, match="det_scores"):
        BayesianFusion()(frame([d], [1.5], [], []))
    with pytest.raises(ConfigError, match="prior"):
        BayesianFusionConfig(prior=1.0)


def test_single_source() -> None:
    x = frame([A, C], [0.9, 0.5], [A2, B], [0.8, 0.55])
    d = DetectorOnly()(x)
    check_result(d, x, 0.6)
    assert d.det_index.tolist() == [0] and d.source.tolist() == [Source.DETECTOR]
    a = AutolabelerOnly()(x)
    check_result(a, x, 0.6)
    assert a.aut_index.tolist() == [0] and a.source.tolist() == [Source.AUTOLABELER]
    d2 = DetectorOnly(SingleSourceConfig(score_threshold=0.4, det_min_score=0.6))(x)
    assert d2.det_index.tolist() == [0] and d2.counts.n_det_prefiltered == 1


def test_every_strategy_on_random_frames(scenes: ModuleType) -> None:
    rng = np.random.default_rng(2)
    xs = [scenes.random_frame(rng) for _ in range(12)]
    strategies: list[FusionStrategy] = [ConsistencyFusion(), NmsFusion(), BayesianFusion(), DetectorOnly(), AutolabelerOnly()]
    total = 0
    for s in strategies:
        assert isinstance(s, FusionStrategy)
        outs = s.fuse_batch(xs)
        assert len(outs) == len(xs)
        for x, r in zip(xs, outs):
            check_result(r, x, 0.6)
            total += len(r)
    assert total > 50
