"""Pseudo-label quality: recall and precision at a 3D IoU threshold (paper's "Pseudo-label
Analysis" table), for the detector, autolabeler and fused sets; and the systematic error of a
set's boxes (:func:`pseudo_label_bias`: mean signed size and height errors, mean centre
distance, of the boxes that found their car in the bird's-eye view).

Matching is one-to-one per frame, greedy by descending rotated 3D IoU (``wlst._core.iou_3d``),
a pair counting when its IoU is ``>= iou`` (compared in float32). A prediction is a true
positive when matched; a duplicate of an already matched box is a false positive, so
``recall = TP / n_gt`` and ``precision = TP / n_pred``. With ``one_to_one=False`` a ground-truth
box counts as recalled when any prediction reaches the threshold and a prediction as correct
when it reaches it with any ground-truth box (duplicates then count as correct).

Boxes are ``(N, 7)`` in one frame per list entry, the same frame for predictions and ground
truth (e.g. the unified LiDAR frame; see :mod:`wlst.boxes`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from wlst import _core
from wlst.boxes import as_boxes
from wlst.errors import InvalidInputError

__all__ = ["PseudoLabelBias", "PseudoLabelQuality", "PseudoLabelReport", "pseudo_label_bias", "pseudo_label_quality",
           "pseudo_label_report"]


@dataclass(frozen=True)
class PseudoLabelQuality:
    """Recall / precision of one set of boxes over frames.

    Attributes:
        recall: matched ground-truth boxes / ``n_gt`` (NaN when ``n_gt == 0``).
        precision: correct predictions / ``n_pred`` (NaN when ``n_pred == 0``).
        n_pred: predictions over all frames.
        n_gt: ground-truth boxes over all frames.
        n_tp_gt: ground-truth boxes matched.
        n_tp_pred: predictions counted correct (equal to ``n_tp_gt`` one-to-one).
        iou: the 3D IoU threshold.
    """

    recall: float
    precision: float
    n_pred: int
    n_gt: int
    n_tp_gt: int
    n_tp_pred: int
    iou: float


def _boxes(b: npt.ArrayLike, name: str) -> npt.NDArray[np.float64]:
    """Checked (N, 7) float64 boxes; an empty input of any shape is (0, 7)."""
    return as_boxes(np.zeros((0, 7)) if np.size(b) == 0 else b, name).astype(np.float64, copy=False)


def _greedy_pairs(iou: npt.NDArray[np.floating], thr: np.float32) -> list[tuple[int, int]]:
    """One-to-one ``(pred, gt)`` pairs with ``iou >= thr``, greedy by descending IoU (ties by
    prediction, then ground-truth index)."""
    r, c = np.nonzero(iou >= thr)
    order = np.lexsort((c, r, -iou[r, c]))
    used_p = np.zeros(iou.shape[0], bool)
    used_g = np.zeros(iou.shape[1], bool)
    pairs = []
    for k in order:
        if not used_p[r[k]] and not used_g[c[k]]:
            used_p[r[k]] = used_g[c[k]] = True
            pairs.append((int(r[k]), int(c[k])))
    return pairs


def _frame_counts(pred: npt.NDArray[np.float64], gt: npt.NDArray[np.float64], thr: np.float32, one_to_one: bool) -> tuple[int, int]:
    """(matched gt, correct predictions) of one frame."""
    if len(pred) == 0 or len(gt) == 0:
        return 0, 0
    iou = _core.iou_3d(pred, gt)
    if not one_to_one:
        ok = iou >= thr
        return int(ok.any(0).sum()), int(ok.any(1).sum())
    tp = len(_greedy_pairs(iou, thr))
    return tp, tp


def _check_pair_args(pred: Sequence[npt.ArrayLike], gt: Sequence[npt.ArrayLike], iou: float, name: str) -> None:
    if len(pred) != len(gt):
        raise InvalidInputError(f"argument 'gt_boxes_per_frame': {len(gt)} frames, but 'pred_boxes_per_frame' has {len(pred)}")
    if not (math.isfinite(iou) and 0.0 < iou <= 1.0):
        raise InvalidInputError(f"argument '{name}': must be in (0, 1], got {iou}")


def pseudo_label_quality(
    pred_boxes_per_frame: Sequence[npt.ArrayLike],
    gt_boxes_per_frame: Sequence[npt.ArrayLike],
    iou: float = 0.7,
    one_to_one: bool = True,
) -> PseudoLabelQuality:
    """Recall and precision of predicted boxes against ground truth at 3D IoU ``>= iou``.

    Args:
        pred_boxes_per_frame: per frame, (N_i, 7) predicted boxes (pseudo-labels).
        gt_boxes_per_frame: per frame, (G_i, 7) ground-truth boxes; same length.
        iou: 3D IoU threshold (paper: 0.7).
        one_to_one: greedy one-to-one matching (duplicates are false positives).

    Raises:
        InvalidInputError: the two lists differ in length, a frame's boxes are not (N, 7),
            or ``iou`` is not in (0, 1].
    """
    _check_pair_args(pred_boxes_per_frame, gt_boxes_per_frame, iou, "iou")
    thr = np.float32(iou)
    n_pred = n_gt = tp_g = tp_p = 0
    for i, (p, g) in enumerate(zip(pred_boxes_per_frame, gt_boxes_per_frame)):
        pb = _boxes(p, f"pred_boxes_per_frame[{i}]")
        gb = _boxes(g, f"gt_boxes_per_frame[{i}]")
        a, b = _frame_counts(pb, gb, thr, one_to_one)
        n_pred += len(pb)
        n_gt += len(gb)
        tp_g += a
        tp_p += b
    return PseudoLabelQuality(
        recall=tp_g / n_gt if n_gt else float("nan"),
        precision=tp_p / n_pred if n_pred else float("nan"),
        n_pred=n_pred,
        n_gt=n_gt,
        n_tp_gt=tp_g,
        n_tp_pred=tp_p,
        iou=float(iou),
    )


@dataclass(frozen=True)
class PseudoLabelBias:
    """Systematic error of a set of boxes: means over the predictions matched one-to-one to a
    ground-truth box at BEV IoU ``>= bev_iou`` (NaN when none is).

    Attributes:
        n_matched: matched pairs.
        centre_error: mean bird's-eye-view distance of the box centres (m).
        dz: mean signed error of the centre height, prediction - ground truth (m).
        dl / dw / dh: mean signed errors of length, width, height (m): negative means the
            boxes are smaller than the cars.
        bev_iou: the BEV IoU threshold of the matching.
    """

    n_matched: int
    centre_error: float
    dz: float
    dl: float
    dw: float
    dh: float
    bev_iou: float


def pseudo_label_bias(
    pred_boxes_per_frame: Sequence[npt.ArrayLike],
    gt_boxes_per_frame: Sequence[npt.ArrayLike],
    bev_iou: float = 0.5,
) -> PseudoLabelBias:
    """Mean centre distance and mean signed z / size errors of predicted boxes that found
    their car: each frame's predictions are matched one-to-one to its ground truth, greedily
    by descending rotated BEV IoU (``wlst._core.iou_bev``), a pair counting at ``>= bev_iou``.
    A set whose recall at 3D IoU 0.7 is low although its boxes sit on the cars (this BEV
    matching) has a size or height bias, which re-training a detector on it passes on.

    Args:
        pred_boxes_per_frame: per frame, (N_i, 7) boxes ``(x, y, z, dx, dy, dz, heading)``.
        gt_boxes_per_frame: per frame, (G_i, 7) ground-truth boxes in the same frame; same length.
        bev_iou: BEV IoU threshold of a match, in (0, 1].

    Raises:
        InvalidInputError: the two lists differ in length, a frame's boxes are not (N, 7),
            or ``bev_iou`` is not in (0, 1].
    """
    _check_pair_args(pred_boxes_per_frame, gt_boxes_per_frame, bev_iou, "bev_iou")
    thr = np.float32(bev_iou)
    diffs: list[npt.NDArray[np.float64]] = []
    for i, (p, g) in enumerate(zip(pred_boxes_per_frame, gt_boxes_per_frame)):
        pb = _boxes(p, f"pred_boxes_per_frame[{i}]")
        gb = _boxes(g, f"gt_boxes_per_frame[{i}]")
        if len(pb) == 0 or len(gb) == 0:
            continue
        pairs = _greedy_pairs(_core.iou_bev(pb, gb), thr)
        if pairs:
            pi, gi = (np.array(x) for x in zip(*pairs))
            d = pb[pi, :6] - gb[gi, :6]
            diffs.append(np.column_stack([np.hypot(d[:, 0], d[:, 1]), d[:, 2:6]]))
    if not diffs:
        nan = float("nan")
        return PseudoLabelBias(0, nan, nan, nan, nan, nan, float(bev_iou))
    m = np.concatenate(diffs).mean(0)
    return PseudoLabelBias(sum(len(d) for d in diffs), float(m[0]), float(m[1]), float(m[2]), float(m[3]), float(m[4]),
                           float(bev_iou))


@dataclass(frozen=True)
class PseudoLabelReport:
    """The three rows of the paper's pseudo-label analysis."""

    detector: PseudoLabelQuality
    autolabeler: PseudoLabelQuality
    fused: PseudoLabelQuality

    def table(self) -> str:
        """A plain-text table: set, recall, precision (percent), counts."""
        head = f"{'pseudo-labels':<14} {'recall@' + format(self.fused.iou, 'g'):>11} {'precision':>10} {'n_pred':>7} {'n_gt':>6}"
        rows = [head]
        for name, q in (("detector", self.detector), ("autolabeler", self.autolabeler), ("fused", self.fused)):
            rows.append(f"{name:<14} {100 * q.recall:>11.2f} {100 * q.precision:>10.2f} {q.n_pred:>7d} {q.n_gt:>6d}")
        return "\n".join(rows)


def pseudo_label_report(
    detector: Sequence[npt.ArrayLike],
    autolabeler: Sequence[npt.ArrayLike],
    fused: Sequence[npt.ArrayLike],
    gt: Sequence[npt.ArrayLike],
    iou: float = 0.7,
) -> PseudoLabelReport:
    """:func:`pseudo_label_quality` of the three sets against the same ground truth."""
    return PseudoLabelReport(
        detector=pseudo_label_quality(detector, gt, iou),
        autolabeler=pseudo_label_quality(autolabeler, gt, iou),
        fused=pseudo_label_quality(fused, gt, iou),
    )
