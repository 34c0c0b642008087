"""Box parameterisation of the box nets (Frustum PointNets style), in torch.

A box-head output row of ``3 + 2 NH + 4 NS`` numbers (39 for 12 heading bins and 3 size
templates) is laid out as::

    [0:3]                centre (x, y, z), metres, in the stage's input frame
    [3 : 3+NH]           heading-bin scores
    [3+NH : 3+2NH]       heading residuals, normalised by half a bin (pi / NH)
    [3+2NH : 3+2NH+NS]   size-template scores
    [3+2NH+NS : ]        size residuals (NS x 3), normalised by the template size

Heading bin ``k`` is centred on ``k * 2 pi / NH``; a heading ``h`` falls in the bin whose
centre is nearest, with residual in ``[-pi/NH, pi/NH)``. A size ``(l, w, h)`` takes the
template nearest in L2 on ``lwh``; its residual is ``(size - template) / template``.
Box layout everywhere is :mod:`wlst.boxes`' ``(x, y, z, dx, dy, dz, heading)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

__all__ = ["BoxCoder", "BoxHeadOutput", "BoxTargets"]


@dataclass(frozen=True)
class BoxHeadOutput:
    """The split box-head output of a batch (B rows).

    Attributes:
        centre: (B, 3) metres.
        heading_scores: (B, NH).
        heading_res: (B, NH), normalised.
        size_scores: (B, NS).
        size_res: (B, NS, 3), normalised.
    """

    centre: torch.Tensor
    heading_scores: torch.Tensor
    heading_res: torch.Tensor
    size_scores: torch.Tensor
    size_res: torch.Tensor


@dataclass(frozen=True)
class BoxTargets:
    """Encoded ground truth of a batch: ``heading_cls`` (B,) int64, ``heading_res`` (B,)
    normalised, ``size_cls`` (B,) int64, ``size_res`` (B, 3) normalised."""

    heading_cls: torch.Tensor
    heading_res: torch.Tensor
    size_cls: torch.Tensor
    size_res: torch.Tensor


class BoxCoder:
    """Encoder/decoder between boxes and the box-head parameterisation."""

    def __init__(self, num_heading_bins: int, templates: tuple[tuple[float, float, float], ...]) -> None:
        self.nh = int(num_heading_bins)
        self.ns = len(templates)
        self.templates = torch.tensor(templates, dtype=torch.float32)  # (NS, 3)
        self.bin_width = 2 * math.pi / self.nh

    @property
    def dim(self) -> int:
        """Length of a box-head output row."""
        return 3 + 2 * self.nh + 4 * self.ns

    def split(self, out: torch.Tensor) -> BoxHeadOutput:
        """Split ``(B, dim)`` head outputs into their named parts."""
        nh, ns = self.nh, self.ns
        return BoxHeadOutput(
            centre=out[:, 0:3],
            heading_scores=out[:, 3 : 3 + nh],
            heading_res=out[:, 3 + nh : 3 + 2 * nh],
            size_scores=out[:, 3 + 2 * nh : 3 + 2 * nh + ns],
            size_res=out[:, 3 + 2 * nh + ns :].reshape(-1, ns, 3),
        )

    def encode(self, boxes: torch.Tensor) -> BoxTargets:
        """Encode ``(B, 7)`` boxes (heading any real value) as classification + residuals."""
        h = torch.remainder(boxes[:, 6], 2 * math.pi)
        shifted = torch.remainder(h + self.bin_width / 2, 2 * math.pi)
        hcls = torch.clamp((shifted / self.bin_width).floor().long(), 0, self.nh - 1)
        hres = (shifted - (hcls.to(shifted.dtype) * self.bin_width + self.bin_width / 2)) / (self.bin_width / 2)
        tpl = self.templates.to(boxes.device, boxes.dtype)
        size = boxes[:, 3:6]
        scls = torch.cdist(size, tpl).argmin(dim=1)
        sres = (size - tpl[scls]) / tpl[scls]
        return BoxTargets(hcls, hres, scls, sres)

    def decode(self, out: BoxHeadOutput) -> torch.Tensor:
        """Decode head outputs to ``(B, 7)`` boxes using the arg-max bin and template.

        The heading is wrapped to ``[-pi, pi)``.
        """
        b = out.centre.shape[0]
        ar = torch.arange(b, device=out.centre.device)
        hcls = out.heading_scores.argmax(dim=1)
        h = hcls.to(out.centre.dtype) * self.bin_width + out.heading_res[ar, hcls] * (self.bin_width / 2)
        h = torch.remainder(h + math.pi, 2 * math.pi) - math.pi
        scls = out.size_scores.argmax(dim=1)
        tpl = self.templates.to(out.centre.device, out.centre.dtype)[scls]
        size = tpl * (1 + out.size_res[ar, scls])
        size = torch.clamp(size, min=0.05)
        return torch.cat([out.centre, size, h[:, None]], dim=1)

    def residuals_at(self, out: BoxHeadOutput, targets: BoxTargets) -> tuple[torch.Tensor, torch.Tensor]:
        """The predicted residuals at the *target* bin / template: (B,) heading, (B, 3) size."""
        b = out.centre.shape[0]
        ar = torch.arange(b, device=out.centre.device)
        return out.heading_res[ar, targets.heading_cls], out.size_res[ar, targets.size_cls]
