"""Statistics of ``wlst benchmark``: means over seeds, paired differences with a t-interval,
and the evaluation noise by a bootstrap over evaluation frames.

No scipy at run time: the two-sided 95 % Student-t quantiles are tabulated
(:data:`T975`, degrees of freedom 1-30; beyond, the Cornish-Fisher expansion in 1/df to the
second order, within 1e-3 of the exact quantile).
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["T975", "CarModerateScorer", "bootstrap_kitti_ap", "bootstrap_ring_ap", "mean_std", "paired_difference", "t975"]

#: ``t_{0.975, df}`` for df = 1..30 (Student's t, two-sided 95 %).
T975: tuple[float, ...] = (
    12.7062, 4.3027, 3.1824, 2.7764, 2.5706, 2.4469, 2.3646, 2.3060, 2.2622, 2.2281,
    2.2010, 2.1788, 2.1604, 2.1448, 2.1314, 2.1199, 2.1098, 2.1009, 2.0930, 2.0860,
    2.0796, 2.0739, 2.0687, 2.0639, 2.0595, 2.0555, 2.0518, 2.0484, 2.0452, 2.0423,
)


def t975(df: int) -> float:
    """The 97.5 % quantile of Student's t with ``df >= 1`` degrees of freedom."""
    if df < 1:
        raise ValueError(f"t975: degrees of freedom must be >= 1, got {df}")
    if df <= len(T975):
        return T975[df - 1]
    z = 1.959963984540054
    return z + (z**3 + z) / (4 * df) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * df**2)


def mean_std(values: Sequence[float]) -> dict[str, Any]:
    """``{"mean", "std", "n", "values"}``: the mean and the sample standard deviation (n - 1;
    None for a single value) of ``values``."""
    v = [float(x) for x in values]
    if not v:
        return {"mean": None, "std": None, "n": 0, "values": []}
    return {"mean": statistics.fmean(v), "std": statistics.stdev(v) if len(v) > 1 else None, "n": len(v),
            "values": v}


def paired_difference(a: Sequence[float], b: Sequence[float]) -> dict[str, Any]:
    """Per-seed differences ``a - b`` (same seeds, same order): their mean, sample std and
    95 % t-interval of the mean (``ci95``: [lo, hi], None for fewer than two seeds)."""
    if len(a) != len(b):
        raise ValueError(f"paired_difference: {len(a)} and {len(b)} values; the seeds must pair up")
    d = [float(x) - float(y) for x, y in zip(a, b)]
    out = mean_std(d)
    out["ci95"] = None
    if len(d) > 1:
        half = t975(len(d) - 1) * out["std"] / math.sqrt(len(d))
        out["ci95"] = [out["mean"] - half, out["mean"] + half]
    return out


class CarModerateScorer:
    """Car AP R40 @0.7 (``standard`` overlaps, moderate) for BEV and 3D of any resampling of a
    fixed set of frames, equal to :func:`wlst.eval.kitti_eval` on the resampled frame lists:
    the per-frame overlaps and ignore flags are computed once (by kitti_eval's own helpers)
    and only the two matchings are re-run per resample (18x fewer curves than kitti_eval).

    Args:
        gt / pred: per frame, the KITTI ground truth and the detections (with scores).
    """

    def __init__(self, gt: Sequence[Any], pred: Sequence[Any]) -> None:
        from wlst.eval import kitti as K
        from wlst.eval.overlaps import camera_boxes_to_wlst, frame_sparse_iou

        if len(gt) != len(pred) or not gt:
            raise ValueError(f"CarModerateScorer: {len(gt)} ground-truth frames and {len(pred)} prediction frames")
        g, p = K._flatten(list(gt), with_score=False), K._flatten(list(pred), with_score=True)
        d = K.DIFFICULTIES.index("moderate")
        self.g, self.p, self.n = g, p, len(gt)
        self.ig_g, _ = K._ignored_gt(g, "Car", d)
        self.ig_d = K._ignored_det(p, "Car", d)
        rel = np.flatnonzero(np.isin(g.names, ["car", "van"]))
        dc = p.raw_names == "DontCare"
        cam_p = camera_boxes_to_wlst(p.location, np.where(dc[:, None], 0.0, p.dims_hwl), p.rotation_y)
        cam_g = camera_boxes_to_wlst(g.location[rel], g.dims_hwl[rel], g.rotation_y[rel])
        self.pairs: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        for kind in ("bev", "3d"):
            di, gi, v = frame_sparse_iou(cam_p, p.frame, cam_g, g.frame[rel], kind)
            gi = rel[gi]
            keep = (self.ig_g[gi] != -1) & (self.ig_d[di] != -1) & (v > K.MIN_OVERLAPS["standard"]["Car"][1])
            di, gi, v = di[keep], gi[keep], v[keep]
            order = np.argsort(p.frame[di], kind="stable")  # pairs grouped by frame, order kept inside
            self.pairs[kind] = (di[order], gi[order], v[order])
        self.g_start, self.g_count = _ranges(g.frame, self.n)
        self.d_start, self.d_count = _ranges(p.frame, self.n)

    def score(self, idx: Sequence[int] | np.ndarray) -> dict[str, float]:
        """``{"bev", "3d"}`` AP (percent) of the frames ``idx`` (repeats allowed), in that order."""
        from wlst.eval.matching import MatchInputs, ap_r40, evaluate_curve

        idx = np.asarray(idx, np.int64)
        g_map, g_new, _ = _gather(self.g_start, self.g_count, idx)
        d_map, d_new, _ = _gather(self.d_start, self.d_count, idx)
        ig_g, ig_d = self.ig_g[g_map], self.ig_d[d_map]
        out = {}
        for kind, (pd_, pg_, pv_) in self.pairs.items():
            ps, pc = _ranges(self.p.frame[pd_], self.n)
            pmap, _, k_of = _gather(ps, pc, idx)
            # shift each replicated pair's indices from its original frame to its new position
            f = idx[k_of]
            det = pd_[pmap] - self.d_start[f] + d_new[k_of]
            gt = pg_[pmap] - self.g_start[f] + g_new[k_of]
            m = MatchInputs(pair_det=det, pair_gt=gt, pair_overlap=pv_[pmap],
                            gt_frame=np.repeat(np.arange(len(idx)), self.g_count[idx]), ignored_gt=ig_g,
                            gt_alpha=self.g.alpha[g_map], det_score=self.p.score[d_map], ignored_det=ig_d,
                            det_alpha=self.p.alpha[d_map], det_absorbed=None, num_valid_gt=int((ig_g == 0).sum()))
            out[kind] = ap_r40(evaluate_curve(m)[0])
        return out


def _ranges(frame: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(start, count) per frame of a frame-sorted index array."""
    count = np.bincount(frame, minlength=n).astype(np.int64)
    return np.cumsum(count) - count, count


def _gather(start: np.ndarray, count: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rows of frames ``idx`` concatenated in that order: (original row of each new row,
    first new row of each position k of ``idx``, position k of each new row)."""
    c = count[idx]
    new_start = np.cumsum(c) - c
    k_of = np.repeat(np.arange(len(idx)), c)
    rows = start[idx][k_of] + np.arange(int(c.sum())) - new_start[k_of]
    return rows, new_start, k_of


def bootstrap_kitti_ap(gt: Sequence[Any], pred: Sequence[Any], resamples: int = 200, seed: int = 0,
                       metrics: tuple[str, ...] = ("bev", "3d")) -> dict[str, dict[str, float]]:
    """The evaluation noise of Car AP R40 @0.7 (moderate): ``resamples`` times, draw the
    evaluation frames with replacement (``numpy.random.default_rng(seed)``) and score the
    resampled set (:class:`CarModerateScorer`, equal to :func:`wlst.eval.kitti_eval` on it).

    Args:
        gt: per evaluation frame, the KITTI ground truth (e.g. :func:`wlst.eval.read_kitti_label_dir`).
        pred: per frame, the detections (same camera frame, with scores).
        resamples: bootstrap resamples (>= 2).
        seed: seed of the frame draws (the same seed draws the same frames for every method).
        metrics: ``"bev"`` and/or ``"3d"``.

    Returns:
        ``{metric: {"ap": AP on all frames, "std": bootstrap std (n - 1), "mean": mean of the
        resampled APs}}``, in percent.
    """
    n = len(gt)
    if n != len(pred) or n == 0:
        raise ValueError(f"bootstrap_kitti_ap: {n} ground-truth frames and {len(pred)} prediction frames")
    if resamples < 2:
        raise ValueError(f"bootstrap_kitti_ap: resamples must be >= 2, got {resamples}")
    scorer = CarModerateScorer(gt, pred)
    full = scorer.score(np.arange(n))
    rng = np.random.default_rng(seed)
    draws = [scorer.score(rng.integers(0, n, n)) for _ in range(resamples)]
    return {m: {"ap": full[m], "std": float(np.std([d[m] for d in draws], ddof=1)),
                "mean": float(np.mean([d[m] for d in draws]))} for m in metrics}


def bootstrap_ring_ap(gts: Sequence[Any], dets: Sequence[Any], scores: Sequence[Any], resamples: int = 200,
                      seed: int = 0, metrics: tuple[str, ...] = ("bev", "3d")) -> dict[str, dict[str, float]]:
    """The evaluation noise of a ring-view target's Car AP R40 @0.7 (whole ring): as
    :func:`bootstrap_kitti_ap`, each resample scored by :func:`wlst.eval.ring_eval` on the
    drawn frames.

    Args:
        gts / dets / scores: per evaluation frame, the (M_f, 7) ground truth, (N_f, 7)
            detections and (N_f,) scores that were scored
            (:func:`~wlst.selftrain.evaluation.read_ring_results`).
        resamples / seed / metrics: as :func:`bootstrap_kitti_ap`.

    Returns:
        ``{metric: {"ap", "std", "mean"}}`` in percent, as :func:`bootstrap_kitti_ap`.
    """
    from wlst.eval import ring_eval

    n = len(gts)
    if n != len(dets) or n != len(scores) or n == 0:
        raise ValueError(f"bootstrap_ring_ap: {n} ground-truth frames, {len(dets)} prediction frames, "
                         f"{len(scores)} score frames")
    if resamples < 2:
        raise ValueError(f"bootstrap_ring_ap: resamples must be >= 2, got {resamples}")

    def score(idx: np.ndarray) -> dict[str, float]:
        r = ring_eval([gts[i] for i in idx], [dets[i] for i in idx], [scores[i] for i in idx], iou=0.7, range_bins=None)
        return {m: r.get(0.7, m, "all") for m in ("bev", "3d")}

    full = score(np.arange(n))
    rng = np.random.default_rng(seed)
    draws = [score(rng.integers(0, n, n)) for _ in range(resamples)]
    return {m: {"ap": full[m], "std": float(np.std([d[m] for d in draws], ddof=1)),
                "mean": float(np.mean([d[m] for d in draws]))} for m in metrics}


def seed_table(per_seed: Mapping[int, Mapping[str, Any]], methods: Sequence[str]) -> dict[str, Any]:
    """Per method, mean/std over seeds of ``ap_bev`` / ``ap_3d`` from per-seed
    ``results.json`` contents (seeds missing a method are left out of its statistics)."""
    out: dict[str, Any] = {}
    for m in methods:
        rows = [r["methods"][m] for _, r in sorted(per_seed.items()) if m in r.get("methods", {})]
        out[m] = {k: mean_std([r[k] for r in rows if r.get(k) is not None]) for k in ("ap_bev", "ap_3d")}
    return out
