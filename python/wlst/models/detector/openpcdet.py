"""Plugging an outside detector (e.g. OpenPCDet's PV-RCNN on a GPU) into wlst.

wlst never imports OpenPCDet; a user who has it installed builds the model the OpenPCDet way
and wraps it::

    from pcdet.models import build_network              # the user's OpenPCDet install
    from wlst.models.detector.openpcdet import OpenPCDetDetector
    net = build_network(model_cfg, num_class=1, dataset=pcdet_dataset).cuda()
    det = OpenPCDetDetector(net, num_point_features=4, z_offset=-1.6,
                            preprocess=lambda d: my_voxelize(d))   # e.g. pcdet's DataProcessor
    train_detector(det, frames, config=...)             # the wlst loops work unchanged
    dets = predict_frames(det, frames)

Anything else works the same way: implement the :class:`~wlst.models.detector.api.Detector`
protocol (``loss(batch) -> dict`` with a ``"loss"`` entry, ``predict(batch) ->
list[Detections]``) on an ``nn.Module`` whose ``forward`` is ``loss``.

Layout facts the converters encode (checked by the tests):

* **Boxes**: OpenPCDet's ``(x, y, z, dx, dy, dz, heading)`` is the same 7-dof layout as
  :mod:`wlst.boxes` — gravity centre, ``dx`` along the heading, heading CCW from +x in the
  LiDAR frame; its KITTI converter uses ``heading = -(ry + pi/2)`` like wlst's. Only two things
  differ in practice: OpenPCDet's KITTI/Waymo pipelines work in the **raw** sensor frame, so
  z moves by ``z_offset`` (``-z_shift`` of the dataset, e.g. -1.6 m for KITTI; 0 for a model
  trained with ST3D's ``SHIFT_COOR`` on the unified frame), and predicted headings are not
  wrapped (wlst wraps them to ``[-pi, pi)``).
* **Batch dict**: ``points`` (sum N_i, 1 + C) float32 with the **batch index in column 0**,
  then x, y, z and features (padded with zeros to ``num_point_features``); ``gt_boxes``
  (B, M_max, 8) float32 whose last column is the **1-based class id** (rows of zeros pad
  frames with fewer boxes); ``batch_size``; ``frame_id``. Ignore boxes travel as rows with
  the **negated** class id (ST3D's convention for ignored pseudo labels, which its assigner
  skips); set ``ignore_as_negative_class=False`` to drop them instead.
* **Outputs**: in training mode the model returns ``(ret_dict, tb_dict, disp_dict)`` with
  ``ret_dict["loss"]``; in eval mode ``(pred_dicts, recall_dict)`` with per frame
  ``pred_boxes`` (N, 7), ``pred_scores`` (N,), ``pred_labels`` (N,) 1-based and, for IoU-aware
  heads (ST3D's SECOND-IoU), ``pred_cls_scores`` / ``pred_iou_scores``. The adapter hides this
  mode-dependent return behind the two protocol methods.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt
import torch
from torch import nn

from wlst.boxes import as_boxes, wrap_angle
from wlst.errors import InvalidInputError
from wlst.models.detector.api import DetectionTarget, Detections, DetectorBatch

__all__ = [
    "OpenPCDetDetector",
    "from_openpcdet_boxes",
    "from_openpcdet_predictions",
    "from_openpcdet_targets",
    "to_openpcdet_batch",
    "to_openpcdet_boxes",
]


def to_openpcdet_boxes(boxes: npt.ArrayLike, z_offset: float = 0.0) -> npt.NDArray[np.float32]:
    """wlst (N, 7) boxes -> OpenPCDet (N, 7) float32 boxes (``z += z_offset``)."""
    b = as_boxes(boxes, "boxes").copy()
    b[:, 2] += z_offset
    return b.astype(np.float32)


def from_openpcdet_boxes(boxes: npt.ArrayLike, z_offset: float = 0.0) -> npt.NDArray[np.float64]:
    """OpenPCDet (N, 7) boxes -> wlst (N, 7) float64 (``z -= z_offset``, heading wrapped)."""
    b = as_boxes(boxes, "boxes").copy()
    b[:, 2] -= z_offset
    b[:, 6] = wrap_angle(b[:, 6])
    return b


def to_openpcdet_batch(batch: DetectorBatch, num_point_features: int = 4, z_offset: float = 0.0,
                       class_id: int = 1, ignore_as_negative_class: bool = True,
                       device: torch.device | str = "cpu") -> dict[str, Any]:
    """A :class:`DetectorBatch` as OpenPCDet's ``batch_dict`` (see the module docstring).

    Points keep their first ``num_point_features`` channels (zero-padded if fewer).
    """
    if num_point_features < 3:
        raise InvalidInputError("argument 'num_point_features': must be >= 3")
    rows = []
    for b, p in enumerate(batch.points):
        q = torch.zeros(len(p), 1 + num_point_features, dtype=torch.float32)
        q[:, 0] = b
        c = min(p.shape[1], num_point_features)
        q[:, 1:1 + c] = p[:, :c]
        q[:, 3] += z_offset
        rows.append(q)
    per_frame = []
    for t in batch.targets:
        g = np.c_[to_openpcdet_boxes(t.boxes, z_offset), np.full(len(t.boxes), class_id, np.float32)]
        if ignore_as_negative_class and len(t.ignore_boxes):
            ig = np.c_[to_openpcdet_boxes(t.ignore_boxes, z_offset), np.full(len(t.ignore_boxes), -class_id, np.float32)]
            g = np.concatenate([g, ig])
        per_frame.append(g.astype(np.float32))
    m = max([len(g) for g in per_frame] + [1])
    gt = np.zeros((len(batch), m, 8), np.float32)
    for b, g in enumerate(per_frame):
        gt[b, :len(g)] = g
    return {
        "points": torch.cat(rows).to(device) if rows else torch.zeros(0, 1 + num_point_features, device=device),
        "gt_boxes": torch.from_numpy(gt).to(device),
        "batch_size": len(batch),
        "frame_id": np.asarray(batch.frame_ids),
    }


def from_openpcdet_targets(gt_boxes: npt.ArrayLike | torch.Tensor, z_offset: float = 0.0,
                           class_id: int = 1) -> list[DetectionTarget]:
    """Inverse of the ``gt_boxes`` part of :func:`to_openpcdet_batch`: (B, M, 8) -> per-frame
    targets (class ``class_id`` rows are boxes, ``-class_id`` rows ignore boxes, all-zero rows
    padding, other classes dropped)."""
    g = gt_boxes.detach().cpu().numpy() if isinstance(gt_boxes, torch.Tensor) else np.asarray(gt_boxes)
    if g.ndim != 3 or g.shape[2] != 8:
        raise InvalidInputError(f"argument 'gt_boxes': expected shape (B, M, 8), got {g.shape}")
    out = []
    for f in g:
        lab = np.rint(f[:, 7]).astype(np.int64)
        out.append(DetectionTarget(from_openpcdet_boxes(f[lab == class_id, :7], z_offset),
                                   from_openpcdet_boxes(f[lab == -class_id, :7], z_offset)))
    return out


def _np(x: Any) -> npt.NDArray[Any]:
    return x.detach().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)


def from_openpcdet_predictions(pred_dicts: Sequence[Mapping[str, Any]], z_offset: float = 0.0,
                               class_id: int = 1) -> list[Detections]:
    """OpenPCDet ``pred_dicts`` -> per-frame :class:`Detections` of class ``class_id``.

    ``scores`` is ``pred_scores``; ``iou_scores`` / ``cls_scores`` are ``pred_iou_scores`` /
    ``pred_cls_scores`` when the head provides them, else ``pred_scores`` too (PV-RCNN's
    refinement score is already IoU-guided). Sorted by score, descending.
    """
    out = []
    for i, d in enumerate(pred_dicts):
        if "pred_boxes" not in d or "pred_scores" not in d:
            raise InvalidInputError(f"pred_dicts[{i}]: needs 'pred_boxes' and 'pred_scores'")
        boxes = _np(d["pred_boxes"]).reshape(-1, 7)
        score = _np(d["pred_scores"]).reshape(-1).astype(np.float32)
        labels = _np(d.get("pred_labels", np.full(len(score), class_id))).reshape(-1)
        iou = _np(d["pred_iou_scores"]).reshape(-1).astype(np.float32) if "pred_iou_scores" in d else score
        cls = _np(d["pred_cls_scores"]).reshape(-1).astype(np.float32) if "pred_cls_scores" in d else score
        keep = labels == class_id
        order = np.argsort(-score[keep], kind="stable")
        out.append(Detections(from_openpcdet_boxes(boxes[keep][order], z_offset), np.clip(score[keep][order], 0, 1),
                              np.clip(iou[keep][order], 0, 1), np.clip(cls[keep][order], 0, 1)))
    return out


class OpenPCDetDetector(nn.Module):
    """Wrap an OpenPCDet detector (any ``nn.Module`` with OpenPCDet's calling convention) as a
    wlst :class:`~wlst.models.detector.api.Detector`.

    Args:
        model: the OpenPCDet network (``build_network(...)``), on the device to run on.
        num_point_features: point channels the model expects (4 for KITTI: x, y, z, intensity).
        z_offset: metres added to z from the wlst unified frame into the model's frame.
        class_id: the model's 1-based label of Car.
        preprocess: applied to the batch dict before the model (e.g. OpenPCDet's voxelisation,
            ``DataProcessor``), since voxels are made by OpenPCDet's dataset, not its model.
        ignore_as_negative_class: pass ignore boxes as negated-class rows (ST3D) or drop them.
    """

    def __init__(self, model: nn.Module, num_point_features: int = 4, z_offset: float = 0.0, class_id: int = 1,
                 preprocess: Callable[[dict[str, Any]], dict[str, Any]] | None = None,
                 ignore_as_negative_class: bool = True) -> None:
        super().__init__()
        self.model = model
        self.num_point_features = num_point_features
        self.z_offset = z_offset
        self.class_id = class_id
        self.preprocess = preprocess
        self.ignore_as_negative_class = ignore_as_negative_class

    def _device(self) -> torch.device:
        p = next(iter(self.model.parameters()), None)
        return p.device if p is not None else torch.device("cpu")

    def _dict(self, batch: DetectorBatch) -> dict[str, Any]:
        d = to_openpcdet_batch(batch, self.num_point_features, self.z_offset, self.class_id,
                               self.ignore_as_negative_class, self._device())
        return self.preprocess(d) if self.preprocess is not None else d

    def forward(self, batch: DetectorBatch) -> dict[str, torch.Tensor]:
        """Same as :meth:`loss`."""
        return self.loss(batch)

    def loss(self, batch: DetectorBatch) -> dict[str, torch.Tensor]:
        """Run the wrapped model in training mode; ``loss`` is ``ret_dict["loss"].mean()``, the
        other entries are its numeric ``tb_dict`` values."""
        was = self.model.training
        self.model.train()
        try:
            ret, tb, _ = self.model(self._dict(batch))
        finally:
            self.model.train(was)
        out = {"loss": ret["loss"].mean()}
        for k, v in (tb or {}).items():
            if isinstance(v, (int, float)) or (isinstance(v, torch.Tensor) and v.numel() == 1):
                out[str(k)] = torch.as_tensor(v, dtype=torch.float32).detach()
        return out

    @torch.no_grad()
    def predict(self, batch: DetectorBatch) -> list[Detections]:
        """Run the wrapped model in eval mode and convert its ``pred_dicts``."""
        was = self.model.training
        self.model.eval()
        try:
            pred_dicts, _ = self.model(self._dict(batch))
        finally:
            self.model.train(was)
        return from_openpcdet_predictions(pred_dicts, self.z_offset, self.class_id)
