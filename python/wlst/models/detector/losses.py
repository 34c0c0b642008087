"""Box encodings and losses shared by the built-in heads (torch, any device).

Residual box coding (SECOND): for an anchor ``a = (xa, ya, za, dxa, dya, dza, ra)`` with
BEV diagonal ``da = sqrt(dxa^2 + dya^2)`` and a box ``g``::

    tx = (xg - xa) / da      ty = (yg - ya) / da      tz = (zg - za) / dza
    tdx = log(dxg / dxa)     tdy = log(dyg / dya)     tdz = log(dzg / dza)
    tr = rg - ra

The heading residual is regressed with SECOND's sine-difference trick
(:func:`sin_difference`), which is blind to a pi flip; a direction classifier resolves it
(:func:`direction_target`, :func:`apply_direction`).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

__all__ = [
    "apply_direction",
    "decode_residual",
    "direction_target",
    "encode_residual",
    "limit_period",
    "penalty_focal_loss",
    "sigmoid_focal_loss",
    "sin_difference",
]


def limit_period(x: torch.Tensor, offset: float = 0.5, period: float = math.pi) -> torch.Tensor:
    """Map ``x`` into ``[-offset * period, (1 - offset) * period)``."""
    return x - torch.floor(x / period + offset) * period


def encode_residual(boxes: torch.Tensor, anchors: torch.Tensor) -> torch.Tensor:
    """(K, 7) boxes relative to (K, 7) anchors -> (K, 7) residual targets (see module doc)."""
    da = torch.sqrt(anchors[:, 3] ** 2 + anchors[:, 4] ** 2)
    t = torch.empty_like(boxes)
    t[:, 0] = (boxes[:, 0] - anchors[:, 0]) / da
    t[:, 1] = (boxes[:, 1] - anchors[:, 1]) / da
    t[:, 2] = (boxes[:, 2] - anchors[:, 2]) / anchors[:, 5]
    t[:, 3:6] = torch.log(boxes[:, 3:6].clamp_min(1e-3) / anchors[:, 3:6])
    t[:, 6] = boxes[:, 6] - anchors[:, 6]
    return t


def decode_residual(t: torch.Tensor, anchors: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`encode_residual`: (..., 7) residuals + (..., 7) anchors -> boxes."""
    da = torch.sqrt(anchors[..., 3] ** 2 + anchors[..., 4] ** 2)
    x = t[..., 0] * da + anchors[..., 0]
    y = t[..., 1] * da + anchors[..., 1]
    z = t[..., 2] * anchors[..., 5] + anchors[..., 2]
    size = torch.exp(t[..., 3:6].clamp(max=4.0)) * anchors[..., 3:6]
    r = t[..., 6] + anchors[..., 6]
    return torch.cat([x[..., None], y[..., None], z[..., None], size, r[..., None]], -1)


def sin_difference(pred: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Replace the last column (heading) of ``pred`` / ``target`` by ``sin(p)cos(t)`` /
    ``cos(p)sin(t)`` so that an L1 loss on them is ``|sin(p - t)|``-like."""
    p = torch.sin(pred[..., 6:7]) * torch.cos(target[..., 6:7])
    q = torch.cos(pred[..., 6:7]) * torch.sin(target[..., 6:7])
    return torch.cat([pred[..., :6], p], -1), torch.cat([target[..., :6], q], -1)


def direction_target(heading: torch.Tensor, dir_offset: float, num_bins: int) -> torch.Tensor:
    """Direction-bin label (long) of box headings."""
    rot = limit_period(heading - dir_offset, 0.0, 2 * math.pi)
    return torch.floor(rot / (2 * math.pi / num_bins)).long().clamp(0, num_bins - 1)


def apply_direction(heading: torch.Tensor, dir_label: torch.Tensor, dir_offset: float, num_bins: int) -> torch.Tensor:
    """Fold a heading into the period of its bin, then place it in bin ``dir_label``."""
    period = 2 * math.pi / num_bins
    rot = limit_period(heading - dir_offset, 0.0, period)
    return rot + dir_offset + period * dir_label.to(heading.dtype)


def sigmoid_focal_loss(logits: torch.Tensor, target: torch.Tensor, alpha: float, gamma: float) -> torch.Tensor:
    """Element-wise sigmoid focal loss (Lin et al.), target in {0, 1}."""
    p = torch.sigmoid(logits)
    ce = F.binary_cross_entropy_with_logits(logits, target, reduction="none")
    pt = p * target + (1 - p) * (1 - target)
    w = (alpha * target + (1 - alpha) * (1 - target)) * (1 - pt).pow(gamma)
    return w * ce


def penalty_focal_loss(logits: torch.Tensor, heat: torch.Tensor, alpha: float = 2.0, beta: float = 4.0) -> torch.Tensor:
    """Element-wise CornerNet/CenterNet focal loss on a Gaussian heat map ``heat`` in [0, 1]
    (peaks == 1 are positives; elsewhere the negative loss is reduced by ``(1 - heat)^beta``)."""
    logp = F.logsigmoid(logits)
    log1mp = F.logsigmoid(-logits)
    p = torch.sigmoid(logits)
    pos = heat.ge(1.0 - 1e-6).to(logits.dtype)
    pos_loss = -(1 - p).pow(alpha) * logp
    neg_loss = -(1 - heat).pow(beta) * p.pow(alpha) * log1mp
    return pos * pos_loss + (1 - pos) * neg_loss
