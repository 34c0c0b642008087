"""Scoring and rotated NMS shared by the built-in heads.

The final confidence of a box is ``cls^(1-a) * iou^a`` (``a = PostProcessConfig.score_iou_weight``):
the IoU branch's quality estimate weights the classification probability (``a = 1`` is
SECOND-IoU's pure IoU confidence). NMS is greedy by that score on rotated BEV IoU, computed by
the Rust core (``wlst._core.nms_bev`` where present, else greedy over ``wlst._core.iou_bev``).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import torch

from wlst import _core
from wlst.boxes import wrap_angle
from wlst.models.detector.api import Detections
from wlst.models.detector.config import PostProcessConfig

__all__ = ["combine_scores", "nms_bev", "postprocess"]


def combine_scores(cls_prob: torch.Tensor, iou_prob: torch.Tensor, weight: float) -> torch.Tensor:
    """``cls^(1-weight) * iou^weight`` (inputs in [0, 1])."""
    return cls_prob.clamp_min(1e-12).pow(1.0 - weight) * iou_prob.clamp_min(1e-12).pow(weight)


def _nms_greedy(boxes: npt.NDArray[np.float64], iou_threshold: float) -> npt.NDArray[np.int64]:
    iou = _core.iou_bev(boxes, boxes)
    n = len(boxes)
    suppressed = np.zeros(n, bool)
    keep = []
    for i in range(n):
        if suppressed[i]:
            continue
        keep.append(i)
        suppressed |= iou[i] > iou_threshold
    return np.asarray(keep, np.int64)


def nms_bev(boxes: npt.NDArray[np.float64], scores: npt.NDArray[np.float32], iou_threshold: float) -> npt.NDArray[np.int64]:
    """Indices of the boxes kept by greedy rotated-BEV NMS, in descending score order.

    ``boxes`` (N, 7), ``scores`` (N,); a box is suppressed by a kept, higher-scored box with
    BEV IoU > ``iou_threshold``.
    """
    if len(boxes) == 0:
        return np.zeros(0, np.int64)
    core_nms = getattr(_core, "nms_bev", None)
    if core_nms is not None:
        return np.asarray(core_nms(boxes, scores, iou_threshold), np.int64)
    order = np.argsort(-scores, kind="stable")
    return order[_nms_greedy(np.ascontiguousarray(boxes[order]), iou_threshold)]


def postprocess(boxes: torch.Tensor, cls_prob: torch.Tensor, iou_prob: torch.Tensor,
                cfg: PostProcessConfig) -> Detections:
    """One frame's decoded candidates -> :class:`Detections`.

    Args:
        boxes: (K, 7) decoded boxes, unified LiDAR frame.
        cls_prob: (K,) classification probabilities.
        iou_prob: (K,) predicted IoU in [0, 1].
        cfg: thresholds (see :class:`~wlst.models.detector.config.PostProcessConfig`).
    """
    with torch.no_grad():
        keep = cls_prob >= cfg.score_thresh
        boxes, cls_prob, iou_prob = boxes[keep], cls_prob[keep], iou_prob[keep]
        score = combine_scores(cls_prob, iou_prob, cfg.score_iou_weight)
        if len(score) > cfg.pre_nms_top_k:
            top = torch.topk(score, cfg.pre_nms_top_k).indices
            boxes, cls_prob, iou_prob, score = boxes[top], cls_prob[top], iou_prob[top], score[top]
        b = boxes.detach().double().cpu().numpy()
        b[:, 3:6] = np.maximum(b[:, 3:6], 1e-3)
        b[:, 6] = wrap_angle(b[:, 6])
        s = score.float().cpu().numpy()
        k = nms_bev(b, s, cfg.nms_iou)[: cfg.max_detections]
        return Detections(b[k], s[k], iou_prob.float().cpu().numpy()[k], cls_prob.float().cpu().numpy()[k])
