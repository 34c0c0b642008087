"""Losses of the autolabeler (paper appendix; Frustum PointNets' formulation) and the
batched paired 3D IoU that supervises the IoU head."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import torch
import torch.nn.functional as F

from wlst import _core
from wlst.errors import InvalidInputError
from wlst.models.autolabeler.coder import BoxCoder
from wlst.models.autolabeler.config import AutolabelerConfig, StageLossWeights
from wlst.models.autolabeler.nets import NetOutput, StageOutput

__all__ = ["BoxLoss", "box_loss", "huber", "paired_iou_3d"]


def paired_iou_3d(a: npt.ArrayLike, b: npt.ArrayLike) -> npt.NDArray[np.float32]:
    """3D IoU of matched rows: ``out[i] = IoU(a[i], b[i])`` for ``(B, 7)`` boxes.

    Computed in one :func:`wlst._core.iou_sparse_pairs` call in O(B log B), not as the
    diagonal of a B x B matrix: each pair is moved rigidly (same translation for both boxes,
    which leaves their IoU unchanged) so that ``b[i]`` sits at ``(i * spacing, 0, 0)``, with
    ``spacing`` larger than any pair's extent, so no two pairs overlap and the core's spatial
    index returns exactly the overlapping diagonal pairs. Rows with a non-finite box get 0.
    """
    pa = np.asarray(a, np.float64).reshape(-1, 7).copy()
    pb = np.asarray(b, np.float64).reshape(-1, 7).copy()
    if pa.shape != pb.shape:
        raise InvalidInputError(f"paired_iou_3d: shapes differ {pa.shape} vs {pb.shape}")
    n = len(pa)
    out = np.zeros(n, np.float32)
    ok = np.isfinite(pa).all(1) & np.isfinite(pb).all(1) & (pa[:, 3:6] > 0).all(1) & (pb[:, 3:6] > 0).all(1)
    if not ok.any():
        return out
    idx = np.nonzero(ok)[0]
    pa, pb = pa[idx], pb[idx]
    pa[:, :3] -= pb[:, :3]
    pb[:, :3] = 0.0
    half_diag = 0.5 * np.maximum(np.linalg.norm(pa[:, 3:6], axis=1), np.linalg.norm(pb[:, 3:6], axis=1))
    reach = np.linalg.norm(pa[:, :3], axis=1) + 2 * half_diag
    spacing = 2.0 * float(reach.max()) + 1.0
    shift = np.arange(len(idx), dtype=np.float64) * spacing
    pa[:, 0] += shift
    pb[:, 0] += shift
    rows, cols, vals = _core.iou_sparse_pairs(pa, pb, kind="3d", min_iou=0.0)
    diag = rows == cols
    out[idx[rows[diag]]] = vals[diag]
    return out


def huber(x: torch.Tensor, delta: float) -> torch.Tensor:
    """Elementwise Huber of non-negative errors (Frustum PointNets' ``huber_loss``)."""
    x = x.abs()
    quad = torch.clamp(x, max=delta)
    return 0.5 * quad**2 + delta * (x - quad)


@dataclass(frozen=True)
class BoxLoss:
    """The box-net loss of a batch and its parts (scalars; ``total`` is back-propagated).

    Attributes:
        total: ``iou_weight * sum_i L_iou_i + box_weight * sum_i L_box_i``.
        box: per stage ``L_box_i``.
        iou: per stage ``L_iou_i`` (BCE of the IoU head against the true 3D IoU).
        mean_iou: per stage, the mean true 3D IoU of its decoded boxes with the targets.
    """

    total: torch.Tensor
    box: tuple[torch.Tensor, ...]
    iou: tuple[torch.Tensor, ...]
    mean_iou: tuple[float, ...]


def _stage_box_loss(coder: BoxCoder, stage: StageOutput, target: torch.Tensor, w: StageLossWeights) -> torch.Tensor:
    """``L_box`` of one stage: ``target`` (B, 7) expressed in the stage's input frame."""
    t = coder.encode(target)
    head = stage.head
    l_centre = huber(torch.linalg.vector_norm(head.centre - target[:, :3], dim=1), 2.0).mean()
    l_hcls = F.cross_entropy(head.heading_scores, t.heading_cls)
    l_scls = F.cross_entropy(head.size_scores, t.size_cls)
    hres, sres = coder.residuals_at(head, t)
    l_hreg = huber(hres - t.heading_res, 1.0).mean()
    l_sreg = huber(torch.linalg.vector_norm(sres - t.size_res, dim=1), 1.0).mean()
    return (
        w.centre * l_centre
        + w.heading_cls * l_hcls
        + w.heading_reg * l_hreg
        + w.size_cls * l_scls
        + w.size_reg * l_sreg
    )


def _to_stage_frame(gt: torch.Tensor, stage: StageOutput) -> torch.Tensor:
    """Express frustum-frame boxes ``gt`` (B, 7) in the stage's input frame."""
    d = gt[:, :3] - stage.frame_centre
    c, s = torch.cos(-stage.frame_heading), torch.sin(-stage.frame_heading)
    x = c * d[:, 0] - s * d[:, 1]
    y = s * d[:, 0] + c * d[:, 1]
    h = torch.remainder(gt[:, 6] - stage.frame_heading + math.pi, 2 * math.pi) - math.pi
    return torch.stack([x, y, d[:, 2], gt[:, 3], gt[:, 4], gt[:, 5], h], dim=1)


def box_loss(config: AutolabelerConfig, coder: BoxCoder, out: NetOutput, gt: torch.Tensor) -> BoxLoss:
    """The box-net loss ``L = L_iou + w (L_box_1 + L_box_2)`` for frustum-frame targets ``gt``
    (B, 7); the IoU heads regress (BCE) the true 3D IoU of their stage's decoded box."""
    weights = (config.stage1, config.stage2)
    boxes: list[torch.Tensor] = []
    ious: list[torch.Tensor] = []
    means: list[float] = []
    gt_np = gt.detach().cpu().double().numpy()
    for i, stage in enumerate(out.stages):
        target = _to_stage_frame(gt, stage)
        boxes.append(_stage_box_loss(coder, stage, target, weights[min(i, 1)]))
        true_iou = paired_iou_3d(stage.box.detach().cpu().double().numpy(), gt_np)
        t = torch.from_numpy(true_iou).to(stage.iou_logit.device, stage.iou_logit.dtype)
        ious.append(F.binary_cross_entropy_with_logits(stage.iou_logit, t))
        means.append(float(true_iou.mean()) if len(true_iou) else 0.0)
    total = config.iou_weight * torch.stack(ious).sum() + config.box_weight * torch.stack(boxes).sum()
    return BoxLoss(total, tuple(boxes), tuple(ious), tuple(means))
