"""Evaluate a detector's outputs on a target domain, the way the paper reports it.

* KITTI-like targets (a front camera with a KITTI ``label_2``): predictions are kept in the
  front camera's field of view, converted to camera-frame KITTI annotations and scored with
  the official protocol (:func:`wlst.eval.kitti_eval`): Car, ``standard`` overlaps
  (BEV and 3D @0.7), **moderate**, AP R40.
* Ring-view targets (nuScenes-, Waymo-like, 360° ground truth): :func:`wlst.eval.ring_eval`
  over the whole ring at IoU 0.7 and 0.5, overall and by range (0-30, 30-50, 50+ m), within
  the detector's evaluated range (``eval_range``: ground truths and detections whose BEV
  centre lies outside the detector's x / y point range are left out, as ST3D / OpenPCDet
  drop the boxes outside ``POINT_CLOUD_RANGE``).

Every score carries, beside the headline numbers (moderate / overall @0.7 and @0.5), the
paper's appendix detail (:attr:`TargetScore.detail`): ``detail["iou_0.7" | "iou_0.5"]["bev" |
"3d"][column]`` with columns ``easy`` / ``moderate`` / ``hard`` (KITTI) or ``all`` / ``0-30``
/ ``30-50`` / ``50-inf`` (ring).

Ground truth is read separately from the weakly-labelled frames: the caller passes frames
*with* 3D labels for evaluation only; self-training never sees them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from wlst.data.frame import Frame
from wlst.errors import InvalidInputError

if TYPE_CHECKING:  # pragma: no cover
    from wlst.selftrain.methods import ExperimentConfig

__all__ = ["KITTI_COLUMNS", "RING_COLUMNS", "TargetScore", "eval_range", "evaluate_on_target", "protocol_text",
           "ring_eval_inputs"]

Protocol = Literal["kitti", "ring"]

#: Columns of :attr:`TargetScore.detail` per protocol.
KITTI_COLUMNS = ("easy", "moderate", "hard")
RING_COLUMNS = ("all", "0-30", "30-50", "50-inf")
#: IoU keys of :attr:`TargetScore.detail` (Car 0.7, and the 0.5 set of the paper's appendix).
DETAIL_IOUS = ("iou_0.7", "iou_0.5")


def eval_range(cfg: ExperimentConfig) -> tuple[float, float, float, float] | None:
    """The BEV range ``(x_min, y_min, x_max, y_max)`` a ring-view target is scored in: the
    detector's point range (None for KITTI-protocol targets, scored in the camera's view)."""
    if cfg.data.target_protocol != "ring":
        return None
    r = cfg.detector.point_range
    return (float(r[0]), float(r[1]), float(r[3]), float(r[4]))


def protocol_text(protocol: str, eval_range: Sequence[float] | None = None) -> str:
    """One line saying what a score of ``protocol`` covers (printed with every table)."""
    if protocol == "kitti":
        return "KITTI protocol: front-camera field of view, AP R40, Car"
    where = "the whole ring"
    if eval_range is not None:
        x0, y0, x1, y1 = (float(v) for v in eval_range)
        where = f"the ring within the detector's range x [{x0:g}, {x1:g}] m, y [{y0:g}, {y1:g}] m"
    return f"ring view: {where}, no difficulty split, AP R40, Car"


@dataclass(frozen=True)
class TargetScore:
    """AP (percent, R40) of one evaluation: ``ap_bev`` / ``ap_3d`` at IoU 0.7 (and 0.5),
    moderate (KITTI) or overall (ring); ``detail[iou][metric][column]`` every difficulty or
    range bin (see the module docstring; empty for scores cached by older versions)."""

    ap_bev: float
    ap_3d: float
    ap_bev_05: float
    ap_3d_05: float
    protocol: str
    num_frames: int
    detail: dict[str, Any] = field(default_factory=dict)


def _car_gt(frame: Frame) -> np.ndarray:
    return frame.boxes3d[frame.car_mask()]


def evaluate_on_target(
    gt_frames: Sequence[Frame],
    pred_boxes: Sequence[np.ndarray],
    pred_scores: Sequence[np.ndarray],
    protocol: Protocol,
    kitti_labels: Sequence[object] | None = None,
    eval_range: Sequence[float] | None = None,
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
        eval_range: ``"ring"`` only: ``(x_min, y_min, x_max, y_max)`` metres (the
            detector's point range); ground truths and detections whose BEV centre lies
            outside are left out. None: the whole ring.
    """
    from wlst.eval import filter_fov, kitti_eval, lidar_boxes_to_kitti

    n = len(gt_frames)
    if len(pred_boxes) != n or len(pred_scores) != n:
        raise InvalidInputError(f"evaluate_on_target: {n} frames, {len(pred_boxes)} predictions, {len(pred_scores)} scores")
    if protocol == "ring":
        return _ring_score(gt_frames, pred_boxes, pred_scores, eval_range)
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
    detail = {iou: {m: {d: res.get("Car", setting, m, d, "AP_R40") for d in KITTI_COLUMNS} for m in ("bev", "3d")}
              for iou, setting in zip(DETAIL_IOUS, ("standard", "loose"))}
    return TargetScore(
        detail["iou_0.7"]["bev"]["moderate"], detail["iou_0.7"]["3d"]["moderate"],
        detail["iou_0.5"]["bev"]["moderate"], detail["iou_0.5"]["3d"]["moderate"],
        "kitti", n, detail,
    )


def _inside(boxes: np.ndarray, eval_range: Sequence[float] | None) -> np.ndarray:
    """(N,) bool: BEV centre inside ``(x_min, y_min, x_max, y_max)`` (all True for None)."""
    if eval_range is None:
        return np.ones(len(boxes), bool)
    x0, y0, x1, y1 = (float(v) for v in eval_range)
    return (boxes[:, 0] >= x0) & (boxes[:, 0] <= x1) & (boxes[:, 1] >= y0) & (boxes[:, 1] <= y1)


def ring_eval_inputs(gt_frames: Sequence[Frame], pred_boxes: Sequence[np.ndarray], pred_scores: Sequence[np.ndarray],
                     eval_range: Sequence[float] | None) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """What a ring-view target's evaluation scores: per frame the Car ground truth (M_f, 7),
    the detections (N_f, 7) and their scores (N_f,), each cut to ``eval_range``
    (``(x_min, y_min, x_max, y_max)`` metres of BEV centre, unified LiDAR frame; None: all)."""
    if eval_range is not None and (len(eval_range) != 4 or not (eval_range[0] < eval_range[2] and eval_range[1] < eval_range[3])):
        raise InvalidInputError(f"evaluate_on_target: eval_range must be (x_min, y_min, x_max, y_max), got {eval_range!r}")
    gts, dets, scores = [], [], []
    for f, b, s in zip(gt_frames, pred_boxes, pred_scores):
        g = _car_gt(f)
        gts.append(g[_inside(g, eval_range)])
        bb, ss = np.asarray(b).reshape(-1, 7), np.asarray(s).reshape(-1)
        keep = _inside(bb, eval_range)
        dets.append(bb[keep])
        scores.append(ss[keep])
    return gts, dets, scores


def _ring_score(gt_frames: Sequence[Frame], pred_boxes: Sequence[np.ndarray], pred_scores: Sequence[np.ndarray],
                eval_range: Sequence[float] | None) -> TargetScore:
    from wlst.eval import ring_eval

    gts, dets, scores = ring_eval_inputs(gt_frames, pred_boxes, pred_scores, eval_range)
    r = ring_eval(gts, dets, scores, iou=(0.7, 0.5))
    detail = {iou: {m: {c: r.get(float(iou[4:]), m, c) for c in r.ranges} for m in ("bev", "3d")} for iou in DETAIL_IOUS}
    return TargetScore(detail["iou_0.7"]["bev"]["all"], detail["iou_0.7"]["3d"]["all"],
                       detail["iou_0.5"]["bev"]["all"], detail["iou_0.5"]["3d"]["all"], "ring", len(gt_frames), detail)
