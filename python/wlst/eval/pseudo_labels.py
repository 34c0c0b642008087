"""Pseudo-label quality: recall and precision at a 3D IoU threshold (paper's "Pseudo-label
Analysis" table), for the detector, autolabeler and fused sets.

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

__all__ = ["PseudoLabelQuality", "PseudoLabelReport", "pseudo_label_quality", "pseudo_label_report"]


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


def _frame_counts(pred: npt.NDArray[np.float64], gt: npt.NDArray[np.float64], thr: np.float32, one_to_one: bool) -> tuple[int, int]:
    """(matched gt, correct predictions) of one frame."""
    if len(pred) == 0 or len(gt) == 0:
        return 0, 0
    iou = _core.iou_3d(pred, gt)
    if not one_to_one:
        ok = iou >= thr
        return int(ok.any(0).sum()), int(ok.any(1).sum())
    r, c = np.nonzero(iou >= thr)
    order = np.lexsort((c, r, -iou[r, c]))
    used_p = np.zeros(len(pred), bool)
    used_g = np.zeros(len(gt), bool)
    tp = 0
    for k in order:
        if not used_p[r[k]] and not used_g[c[k]]:
            used_p[r[k]] = used_g[c[k]] = True
            tp += 1
    return tp, tp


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
    if len(pred_boxes_per_frame) != len(gt_boxes_per_frame):
        raise InvalidInputError(
            f"argument 'gt_boxes_per_frame': {len(gt_boxes_per_frame)} frames, "
            f"but 'pred_boxes_per_frame' has {len(pred_boxes_per_frame)}"
        )
    if not (math.isfinite(iou) and 0.0 < iou <= 1.0):
        raise InvalidInputError(f"argument 'iou': must be in (0, 1], got {iou}")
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
