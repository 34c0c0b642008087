"""Evaluate a detector's outputs on a target domain, the way the paper reports it.

* KITTI-like targets (a front camera with a KITTI ``label_2``): predictions are kept in the
  front camera's field of view, converted to camera-frame KITTI annotations and scored with
  the official protocol (:func:`wlst.eval.kitti_eval`): Car, ``standard`` overlaps
  (BEV and 3D @0.7), **moderate**, AP R40.
* Ring-view targets (nuScenes-, Waymo-like, 360° ground truth): :func:`wlst.eval.ring_eval`
  over the whole scan at IoU 0.7, all ranges.

Ground truth is read separately from the weakly-labelled frames: the caller passes frames
*with* 3D labels for evaluation only; self-training never sees them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from wlst.data.frame import Frame
from wlst.errors import InvalidInputError

__all__ = ["TargetScore", "evaluate_on_target"]

Protocol = Literal["kitti", "ring"]


@dataclass(frozen=True)
class TargetScore:
    """AP (percent) of one evaluation: ``ap_bev`` / ``ap_3d`` at IoU 0.7 (and 0.5)."""

    ap_bev: float
    ap_3d: float
    ap_bev_05: float
    ap_3d_05: float
    protocol: str
    num_frames: int


def _car_gt(frame: Frame) -> np.ndarray:
    return frame.boxes3d[frame.car_mask()]


def evaluate_on_target(
    gt_frames: Sequence[Frame],
    pred_boxes: Sequence[np.ndarray],
    pred_scores: Sequence[np.ndarray],
    protocol: Protocol,
    kitti_labels: Sequence[object] | None = None,
) -> TargetScore:
    """Score per-frame predictions (unified LiDAR frame) against the target ground truth.

    Args:
        gt_frames: the evaluation frames, with 3D labels and cameras (camera 0 is the front
            camera for the KITTI protocol).
        pred_boxes: per frame, (N, 7) predicted Car boxes.
        pred_scores: per frame, (N,) scores.
        protocol: ``"kitti"`` (front-camera FoV, KITTI rules, moderate) or ``"ring"``.
        kitti_labels: for ``"kitti"``, per frame the original KITTI annotations (with
            DontCare, Van, truncation, occlusion) as read by
            :func:`wlst.eval.read_kitti_label_dir`; when None, they are rebuilt from the frames'
            3D boxes (no DontCare regions).
    """
    from wlst.eval import filter_fov, kitti_eval, lidar_boxes_to_kitti, ring_eval

    n = len(gt_frames)
    if len(pred_boxes) != n or len(pred_scores) != n:
        raise InvalidInputError(f"evaluate_on_target: {n} frames, {len(pred_boxes)} predictions, {len(pred_scores)} scores")
    if protocol == "ring":
        gts = [_car_gt(f) for f in gt_frames]
        r = ring_eval(gts, [np.asarray(b).reshape(-1, 7) for b in pred_boxes],
                      [np.asarray(s).reshape(-1) for s in pred_scores], iou=(0.7, 0.5), range_bins=None)
        ap = r.ap  # (n_iou, 2 metrics (bev, 3d), n_ranges, 2 recalls)
        return TargetScore(float(ap[0, 0, 0, 0]), float(ap[0, 1, 0, 0]), float(ap[1, 0, 0, 0]), float(ap[1, 1, 0, 0]),
                           "ring", n)
    if protocol != "kitti":
        raise InvalidInputError(f"evaluate_on_target: protocol must be 'kitti' or 'ring', got {protocol!r}")
    gt_annos, pred_annos = [], []
    for i, f in enumerate(gt_frames):
        if not f.cameras:
            raise InvalidInputError(f"evaluate_on_target: frame {f.frame_id} has no camera for the KITTI protocol")
        cam = f.cameras[0]
        b, s = filter_fov(np.asarray(pred_boxes[i]).reshape(-1, 7), np.asarray(pred_scores[i]).reshape(-1), cam)
        pred_annos.append(lidar_boxes_to_kitti(b, cam, "Car", scores=s, frame_id=f.frame_id))
        if kitti_labels is not None:
            gt_annos.append(kitti_labels[i])
        else:
            gt_annos.append(lidar_boxes_to_kitti(f.boxes3d, cam, list(f.names), truncated=np.zeros(len(f.boxes3d)),
                                                 occluded=np.zeros(len(f.boxes3d)), frame_id=f.frame_id))
    res = kitti_eval(gt_annos, pred_annos, classes=("Car",))  # type: ignore[arg-type]
    return TargetScore(
        res.get("Car", "standard", "bev", "moderate", "AP_R40"),
        res.get("Car", "standard", "3d", "moderate", "AP_R40"),
        res.get("Car", "loose", "bev", "moderate", "AP_R40"),
        res.get("Car", "loose", "3d", "moderate", "AP_R40"),
        "kitti", n,
    )
