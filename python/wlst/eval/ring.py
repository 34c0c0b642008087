"""Ring-view evaluation for 360-degree targets (nuScenes, Waymo, simulated scans).

The KITTI protocol's matching and AP computation (:mod:`wlst.eval.matching`) over the full
scan, in the LiDAR frame, for the ``bev`` and ``3d`` overlaps, without the KITTI difficulty
split (no height / occlusion / truncation rules, no DontCare), optionally split by range.

Range bins: the range of a box is the BEV distance ``hypot(x, y)`` of its centre from the
LiDAR origin; a bin ``[lo, hi)`` counts the ground truths inside it and treats those outside
it as *ignored* (a detection matching one is neither a true nor a false positive), and the
detections outside it likewise as ignored (never false positives; a ground truth inside
the bin that only they match counts neither way) — the devkit's ignore semantics, so boxes
straddling a bin edge are not punished on either side.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from wlst.boxes import as_boxes
from wlst.errors import InvalidInputError
from wlst.eval.matching import N_SAMPLE_PTS, MatchInputs, ap_r11, ap_r40, evaluate_curve
from wlst.eval.overlaps import frame_sparse_iou

__all__ = ["RingEvalResult", "ring_eval", "DEFAULT_RANGE_BINS"]

#: Default range bins, metres.
DEFAULT_RANGE_BINS: tuple[tuple[float, float], ...] = ((0.0, 30.0), (30.0, 50.0), (50.0, float("inf")))
RING_METRICS = ("bev", "3d")
RECALLS = ("AP_R40", "AP_R11")

F64 = npt.NDArray[np.float64]


def _bin_label(lo: float, hi: float) -> str:
    return f"{lo:g}-{hi:g}"


@dataclass(frozen=True, eq=False)
class RingEvalResult:
    """The result of :func:`ring_eval`.

    Attributes:
        ious: the IoU thresholds, e.g. ``(0.7, 0.5)``.
        ranges: the range labels: ``"all"`` then one per bin (``"0-30"``, ``"30-50"``,
            ``"50-inf"``).
        ap: (n_iou, 2 metrics (bev, 3d), n_ranges, 2 recalls (AP_R40, AP_R11)) percent.
        precision: (n_iou, 2, n_ranges, 41) interpolated precision curves.
        num_gt: (n_ranges,) counted ground truths per range.
    """

    ious: tuple[float, ...]
    ranges: tuple[str, ...]
    ap: F64
    precision: F64
    num_gt: npt.NDArray[np.int64]

    def get(self, iou: float = 0.7, metric: str = "3d", range_label: str = "all", recall: str = "AP_R40") -> float:
        """One AP value in percent."""
        try:
            i = [round(x, 6) for x in self.ious].index(round(float(iou), 6))
            idx = (i, RING_METRICS.index(metric), self.ranges.index(range_label), RECALLS.index(recall))
        except ValueError:
            raise InvalidInputError(f"RingEvalResult.get: no entry for ({iou}, {metric!r}, {range_label!r}, {recall!r})") from None
        return float(self.ap[idx])

    def to_dict(self) -> dict[str, Any]:
        """Nested ``result["iou_0.7"][metric][range][recall]`` in percent (JSON-ready)."""
        return {
            f"iou_{iou:g}": {
                m: {r: {rc: float(self.ap[ii, mi, ri, k]) for k, rc in enumerate(RECALLS)} for ri, r in enumerate(self.ranges)}
                for mi, m in enumerate(RING_METRICS)
            }
            for ii, iou in enumerate(self.ious)
        }

    def table(self) -> str:
        """A plain-text table: one line per IoU, metric and range, AP_R40 and AP_R11."""
        lines = [f"{'IoU':>5} {'metric':>6} {'range':>8} {'#gt':>7} {'AP_R40':>8} {'AP_R11':>8}"]
        for ii, iou in enumerate(self.ious):
            for mi, m in enumerate(RING_METRICS):
                for ri, r in enumerate(self.ranges):
                    lines.append(f"{iou:>5.2f} {m:>6} {r:>8} {int(self.num_gt[ri]):>7d} "
                                 f"{self.ap[ii, mi, ri, 0]:>8.4f} {self.ap[ii, mi, ri, 1]:>8.4f}")
        return "\n".join(lines) + "\n"


def ring_eval(
    gt_boxes_per_frame: Sequence[npt.ArrayLike],
    pred_boxes: Sequence[npt.ArrayLike],
    pred_scores: Sequence[npt.ArrayLike],
    iou: Sequence[float] | float = (0.7, 0.5),
    range_bins: Sequence[tuple[float, float]] | None = DEFAULT_RANGE_BINS,
) -> RingEvalResult:
    """AP over the full scan for one class, in the LiDAR frame.

    Args:
        gt_boxes_per_frame: per frame, (M_f, 7) ground-truth boxes of the evaluated class
            (:mod:`wlst.boxes` convention; any one LiDAR frame per scan, metres).
        pred_boxes: per frame, (N_f, 7) detections in the same frame.
        pred_scores: per frame, (N_f,) scores.
        iou: minimum IoU (``> iou`` matches), one value or several; used for bev and 3d.
        range_bins: ``(lo, hi)`` metre bins ``[lo, hi)`` of the BEV centre range, or None
            for the whole scan only ("all" is always reported).

    Raises:
        InvalidInputError: on misaligned frames, bad boxes (shape, NaN, negative size),
            non-finite scores, IoU outside (0, 1) or an empty / reversed range bin.
    """
    n = len(gt_boxes_per_frame)
    if len(pred_boxes) != n or len(pred_scores) != n:
        raise InvalidInputError(
            f"ring_eval: {n} ground-truth frames, {len(pred_boxes)} prediction frames, {len(pred_scores)} score frames")
    ious = tuple(float(x) for x in ([iou] if isinstance(iou, (int, float)) else iou))
    if not ious or any(not (0.0 < x < 1.0) for x in ious):
        raise InvalidInputError(f"ring_eval: 'iou' values must lie in (0, 1), got {ious}")
    bins = tuple((float(lo), float(hi)) for lo, hi in (range_bins or ()))
    for lo, hi in bins:
        if not (lo >= 0 and hi > lo) or np.isnan(lo) or np.isnan(hi):
            raise InvalidInputError(f"ring_eval: range bin ({lo}, {hi}) must satisfy 0 <= lo < hi")
    gts = [as_boxes(np.asarray(b, np.float64).reshape(-1, 7), f"gt_boxes_per_frame[{i}]") for i, b in enumerate(gt_boxes_per_frame)]
    dets = [as_boxes(np.asarray(b, np.float64).reshape(-1, 7), f"pred_boxes[{i}]") for i, b in enumerate(pred_boxes)]
    scores = []
    for i, (s, d) in enumerate(zip(pred_scores, dets)):
        a = np.asarray(s, np.float64).reshape(-1)
        if a.shape != (len(d),):
            raise InvalidInputError(f"ring_eval: pred_scores[{i}] has shape {a.shape}, expected ({len(d)},)")
        if not np.isfinite(a).all():
            raise InvalidInputError(f"ring_eval: pred_scores[{i}] contains NaN or inf")
        scores.append(a)
    g = np.concatenate(gts).astype(np.float64, copy=False) if gts else np.zeros((0, 7))
    p = np.concatenate(dets).astype(np.float64, copy=False) if dets else np.zeros((0, 7))
    s_all = np.concatenate(scores) if scores else np.zeros(0)
    g_frame = np.repeat(np.arange(n), [len(x) for x in gts]).astype(np.int64)
    p_frame = np.repeat(np.arange(n), [len(x) for x in dets]).astype(np.int64)
    g_range = np.hypot(g[:, 0], g[:, 1])
    p_range = np.hypot(p[:, 0], p[:, 1])
    labels = ("all",) + tuple(_bin_label(lo, hi) for lo, hi in bins)
    limits = ((0.0, np.inf),) + bins
    zeros_alpha_g, zeros_alpha_p = np.zeros(len(g)), np.zeros(len(p))
    ap = np.zeros((len(ious), len(RING_METRICS), len(labels), len(RECALLS)))
    prec = np.zeros((len(ious), len(RING_METRICS), len(labels), N_SAMPLE_PTS))
    num_gt = np.zeros(len(labels), np.int64)
    for mi, kind in enumerate(RING_METRICS):
        di, gi, v = frame_sparse_iou(p, p_frame, g, g_frame, kind)
        for ri, (lo, hi) in enumerate(limits):
            if ri == 0:
                ig_g = np.zeros(len(g), np.int8)
                ig_d = np.zeros(len(p), np.int8)
            else:
                ig_g = np.where((g_range >= lo) & (g_range < hi), 0, 1).astype(np.int8)
                ig_d = np.where((p_range >= lo) & (p_range < hi), 0, 1).astype(np.int8)
            nv = int((ig_g == 0).sum())
            num_gt[ri] = nv
            for ii, thr in enumerate(ious):
                keep = v > thr
                m = MatchInputs(
                    pair_det=di[keep], pair_gt=gi[keep], pair_overlap=v[keep], gt_frame=g_frame, ignored_gt=ig_g,
                    gt_alpha=zeros_alpha_g, det_score=s_all, ignored_det=ig_d, det_alpha=zeros_alpha_p,
                    det_absorbed=None, num_valid_gt=nv,
                )
                curve, _ = evaluate_curve(m)
                prec[ii, mi, ri] = curve
                ap[ii, mi, ri] = (ap_r40(curve), ap_r11(curve))
    return RingEvalResult(ious=ious, ranges=labels, ap=ap, precision=prec, num_gt=num_gt)
