"""Ring-view evaluation: the devkit's matching and AP over the full scan in the LiDAR frame,
against the slow reference's per-frame statistics with shapely IoU."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from kitti_devkit_reference import get_thresholds, statistics

from wlst.errors import InvalidInputError
from wlst.eval import ring_eval


def _poly(b: np.ndarray) -> shapely.Polygon:
    c, s = math.cos(b[6]), math.sin(b[6])
    pts = [(b[0] + c * x - s * y, b[1] + s * x + c * y)
           for x, y in ((b[3] / 2, b[4] / 2), (-b[3] / 2, b[4] / 2), (-b[3] / 2, -b[4] / 2), (b[3] / 2, -b[4] / 2))]
    return shapely.Polygon(pts)


def _iou(d: np.ndarray, g: np.ndarray, metric: str) -> np.ndarray:
    out = np.zeros((len(d), len(g)))
    for j, a in enumerate(d):
        for i, b in enumerate(g):
            inter = _poly(a).intersection(_poly(b)).area
            if metric == "bev":
                out[j, i] = inter / (a[3] * a[4] + b[3] * b[4] - inter)
            else:
                zo = max(0.0, min(a[2] + a[5] / 2, b[2] + b[5] / 2) - max(a[2] - a[5] / 2, b[2] - b[5] / 2))
                out[j, i] = inter * zo / (np.prod(a[3:6]) + np.prod(b[3:6]) - inter * zo)
    return out


def reference_ap(gts, dets, scores, iou: float, metric: str, lo: float, hi: float) -> tuple[float, float]:
    frames = []
    for g, d, s in zip(gts, dets, scores):
        rg, rd = np.hypot(g[:, 0], g[:, 1]), np.hypot(d[:, 0], d[:, 1])
        ig_g = [0 if lo <= r < hi else 1 for r in rg]
        ig_d = [0 if lo <= r < hi else 1 for r in rd]
        gd = {"name": [""] * len(g), "alpha": np.zeros(len(g)), "bbox": np.zeros((len(g), 4))}
        dd = {"name": [""] * len(d), "alpha": np.zeros(len(d)), "bbox": np.zeros((len(d), 4)), "score": np.asarray(s)}
        frames.append((_iou(d, g, metric), gd, dd, ig_g, ig_d))
    n_valid = sum(f[3].count(0) for f in frames)
    sc = []
    for ov, gd, dd, ig_g, ig_d in frames:
        sc += statistics(ov, gd, dd, ig_g, ig_d, [], 1, iou, 0.0, False, False)[4]
    thr = get_thresholds(sc, n_valid) if n_valid else []
    prec = np.zeros(41)
    for t, th in enumerate(thr):
        tp = fp = 0
        for ov, gd, dd, ig_g, ig_d in frames:
            a, b, _, _, _ = statistics(ov, gd, dd, ig_g, ig_d, [], 1, iou, th, True, False)
            tp, fp = tp + a, fp + b
        prec[t] = tp / (tp + fp)
    for t in range(len(thr)):
        prec[t] = prec[t:].max()
    return sum(prec[1:]) / 40 * 100, sum(prec[0::4]) / 11 * 100


def random_ring(seed: int, n_frames: int = 20):
    rng = np.random.default_rng(seed)
    gts, dets, scores = [], [], []
    for _ in range(n_frames):
        k = int(rng.integers(0, 9))
        r, th = rng.uniform(3, 80, k), rng.uniform(-np.pi, np.pi, k)
        g = np.stack([r * np.cos(th), r * np.sin(th), rng.uniform(-1, 0, k), rng.uniform(3.5, 4.5, k),
                      rng.uniform(1.6, 2.0, k), rng.uniform(1.4, 1.7, k), rng.uniform(-np.pi, np.pi, k)], 1)
        keep = g[rng.random(k) < 0.8]
        d = keep + rng.normal(0, 0.15, keep.shape) * [1, 1, 0.3, 0.2, 0.1, 0.1, 0.1]
        exact = rng.random(len(d)) < 0.15
        d[exact] = keep[exact]
        n_fp = int(rng.integers(0, 4))
        fp = np.stack([rng.uniform(-70, 70, n_fp), rng.uniform(-70, 70, n_fp), np.full(n_fp, -0.5),
                       np.full(n_fp, 4.0), np.full(n_fp, 1.8), np.full(n_fp, 1.5), rng.uniform(-3, 3, n_fp)], 1)
        d = np.concatenate([d, fp]).reshape(-1, 7)
        gts.append(g)
        dets.append(d)
        scores.append(rng.integers(0, 10, len(d)) / 10)
    return gts, dets, scores


@pytest.mark.parametrize("seed", range(3))
def test_ring_matches_reference(seed: int) -> None:
    gts, dets, scores = random_ring(seed)
    res = ring_eval(gts, dets, scores, iou=(0.7, 0.5))
    assert res.ranges == ("all", "0-30", "30-50", "50-inf")
    assert res.num_gt[0] == sum(len(g) for g in gts) == res.num_gt[1:].sum()
    limits = [(0, np.inf), (0, 30), (30, 50), (50, np.inf)]
    for ii, iou in enumerate((0.7, 0.5)):
        for mi, metric in enumerate(("bev", "3d")):
            for ri, (lo, hi) in enumerate(limits):
                ref = reference_ap(gts, dets, scores, iou, metric, lo, hi)
                assert res.ap[ii, mi, ri] == pytest.approx(ref, abs=0.01), (iou, metric, lo, hi)


def test_ring_perfect_detections_give_100() -> None:
    gts, _, _ = random_ring(9, n_frames=60)
    scores = [np.linspace(1.0, 0.9, len(g)) for g in gts]
    res = ring_eval(gts, gts, scores, iou=0.7, range_bins=None)
    assert res.ranges == ("all",) and res.num_gt[0] > 150
    assert np.allclose(res.ap, 100.0)
    d = res.to_dict()
    assert d["iou_0.7"]["3d"]["all"] == {"AP_R40": 100.0, "AP_R11": 100.0}
    assert "all" in res.table()


def test_ring_range_bin_ignores_outside() -> None:
    """A false positive at 60 m costs AP in "all" and "50-inf" but not in "0-30"."""
    gts, dets, scores = [], [], []
    for f in range(50):
        g = np.array([[10.0 + 0.1 * f, 5.0, -0.5, 4.0, 1.8, 1.5, 0.2], [20.0, -8.0 + 0.1 * f, -0.5, 4.0, 1.8, 1.5, 1.0]])
        gts.append(g)
        dets.append(g.copy())
        scores.append(np.array([0.5, 0.4]) - 0.001 * f)
    gts.append(np.zeros((0, 7)))
    dets.append(np.array([[60.0, 0.0, -0.5, 4.0, 1.8, 1.5, 0.0]]))
    scores.append(np.array([0.9]))
    res = ring_eval(gts, dets, scores, iou=0.7)
    assert res.get(0.7, "3d", "0-30") == pytest.approx(100.0)
    assert res.get(0.7, "3d", "all") < 100.0 - 1e-6
    assert res.num_gt.tolist() == [100, 100, 0, 0]
    assert res.get(0.7, "bev", "50-inf") == 0.0  # no ground truth there


def test_ring_bad_inputs() -> None:
    g = [np.zeros((1, 7)) + [0, 0, 0, 4, 2, 1.5, 0]]
    with pytest.raises(InvalidInputError, match="frames"):
        ring_eval(g, [], [])
    with pytest.raises(InvalidInputError, match="pred_scores\\[0\\]"):
        ring_eval(g, g, [np.zeros(2)])
    with pytest.raises(InvalidInputError, match="iou"):
        ring_eval(g, g, [np.zeros(1)], iou=1.5)
    with pytest.raises(InvalidInputError, match="range bin"):
        ring_eval(g, g, [np.zeros(1)], range_bins=((30, 10),))
    with pytest.raises(InvalidInputError, match="NaN"):
        ring_eval(g, [np.full((1, 7), np.nan)], [np.zeros(1)])
    with pytest.raises(InvalidInputError, match="NaN"):
        ring_eval(g, g, [np.array([np.nan])])
