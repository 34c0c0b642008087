"""The autolabeler's networks: PointNet segmentation, two box-regression PointNets, and the
pipeline between them (mask gathering, mask coordinate, cascade frame).

Layer sizes are the paper's appendix (see ``docs/REFERENCE.md``):

* segmentation: shared MLP 64-64-64-128-1024 (BN + ReLU), global max-pool, the 64-d output of
  the second layer concatenated with the 1024-d global feature (1088), MLP 512-256-128-128
  (BN + ReLU), dropout 0.5, and a last linear layer to 2 logits (background, foreground);
* box net: shared MLP 128-128-256-512, max-pool, box head FC 512-256-39 and IoU head
  FC 256-256-1 (BN + ReLU on all but the last layer of each head).

Shared MLPs are per-point linear layers on ``(B * N, C)`` rows (the same maths as the 1x1
convolutions of the original code). In eval mode each linear + batch-norm pair runs as one
folded affine map, and the 1088-wide layer is computed as ``W_local f_64 + W_global g`` with
the global term once per frustum; both are exact rewrites of the same function.

Frames (all per frustum): the *frustum frame* is the unified LiDAR frame rotated about z (see
:mod:`wlst.models.autolabeler.frustum`); the first box net sees the foreground points minus
their centroid (mask coordinate) and predicts the centre relative to it; the second sees them
in the first box's frame (translated to its centre, rotated by minus its heading) and
predicts a residual box.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from wlst.models.autolabeler.coder import BoxCoder, BoxHeadOutput
from wlst.models.autolabeler.config import AutolabelerConfig

__all__ = ["AutolabelerNet", "BoxNet", "NetOutput", "SegNet", "StageOutput", "plain_box_net", "plain_segment"]


def _has_fused_linear() -> bool:
    try:
        return bool(torch.backends.mkldnn.is_available()) and hasattr(torch.ops.mkldnn, "_linear_pointwise")
    except (AttributeError, RuntimeError):  # pragma: no cover - builds without oneDNN
        return False


#: oneDNN's fused linear + bias + ReLU (used by torch's own inductor backend on CPU); it
#: skips addmm's bias broadcast copy and the separate ReLU pass over large activations.
_FUSED_LINEAR = _has_fused_linear()

#: Per dtype: whether oneDNN can build the fused primitive on this CPU. bfloat16 needs
#: AVX512-BF16 / AMX on some oneDNN builds (an AVX2-only CPU raises "could not create a
#: primitive descriptor"), so each dtype is probed once, on first use, and falls back to
#: ``addmm`` + ReLU where the probe fails.
_FUSED_OK: dict[torch.dtype, bool] = {}


def _fused_linear_ok(dtype: torch.dtype) -> bool:
    ok = _FUSED_OK.get(dtype)
    if ok is None:
        ok = _FUSED_LINEAR
        if ok:
            x = torch.ones(2, 3, dtype=dtype)
            w, b = torch.ones(4, 3, dtype=dtype), torch.zeros(4, dtype=dtype)
            try:
                y = torch.ops.mkldnn._linear_pointwise(x, w, b, "relu", [], "")
                ok = bool(torch.allclose(y.float(), torch.full((2, 4), 3.0)))
            except RuntimeError:
                ok = False
        _FUSED_OK[dtype] = ok
    return ok


def linear_relu(x: torch.Tensor, w: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``relu(x @ w.T + b)`` for inference: ``x`` (M, C_in), ``w`` (C_out, C_in), ``b`` (C_out,)."""
    if x.device.type == "cpu" and not torch.is_grad_enabled() and _fused_linear_ok(x.dtype):
        return torch.ops.mkldnn._linear_pointwise(x, w, b, "relu", [], "")
    return torch.relu_(torch.addmm(b, x, w.t()))


class FCBN(nn.Module):
    """Linear (no bias) + BatchNorm1d + ReLU over rows ``(M, C_in) -> (M, C_out)``.

    In eval mode the batch norm is folded into the linear map (one ``addmm``); inside
    :meth:`AutolabelerNet.frozen` the folded weights are computed once, in the chosen dtype.
    """

    def __init__(self, cin: int, cout: int) -> None:
        super().__init__()
        self.linear = nn.Linear(cin, cout, bias=False)
        self.bn = nn.BatchNorm1d(cout)
        self.frozen_wb: tuple[torch.Tensor, torch.Tensor] | None = None

    def folded(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(W' (C_out, C_in), b')`` with ``x W'^T + b' == bn(linear(x))`` in eval mode."""
        if self.frozen_wb is not None:
            return self.frozen_wb
        var, mean = self.bn.running_var, self.bn.running_mean
        assert var is not None and mean is not None  # track_running_stats is on
        s = self.bn.weight / torch.sqrt(var + self.bn.eps)
        return self.linear.weight * s[:, None], self.bn.bias - mean * s

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.training:
            return F.relu(self.bn(self.linear(x)))
        w, b = self.folded()
        return linear_relu(x, w, b)


class Affine(nn.Linear):
    """A plain last layer (``nn.Linear``) that follows :meth:`AutolabelerNet.frozen`'s dtype."""

    frozen_wb: tuple[torch.Tensor, torch.Tensor] | None = None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.frozen_wb is not None and not self.training:
            w, b = self.frozen_wb
            return torch.addmm(b, x, w.t())
        return super().forward(x)


def _mlp(sizes: list[int]) -> nn.Sequential:
    return nn.Sequential(*[FCBN(a, b) for a, b in zip(sizes[:-1], sizes[1:])])


class SegNet(nn.Module):
    """PointNet foreground segmentation: ``(B, N, C_in)`` points -> ``(B, N, 2)`` logits."""

    def __init__(self, in_channels: int, dropout: float = 0.5) -> None:
        super().__init__()
        self.local = _mlp([in_channels, 64, 64])  # layers 1-2: the 64-d point feature
        self.glob = _mlp([64, 64, 128, 1024])  # layers 3-5, then max-pool
        self.cat = FCBN(1088, 512)  # [64-d local, 1024-d global] -> 512
        self.head = _mlp([512, 256, 128, 128])
        self.dropout = nn.Dropout(dropout)
        self.out = Affine(128, 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, n, c = x.shape
        f64 = self.local(x.reshape(b * n, c))
        g = self.glob(f64).reshape(b, n, 1024).amax(dim=1)  # (B, 1024)
        if self.training:
            w = self.cat.linear.weight
            y = (f64 @ w[:, :64].t()).reshape(b, n, 512) + (g @ w[:, 64:].t())[:, None]
            y = F.relu(self.cat.bn(y.reshape(b * n, 512)))
        else:
            wf, bf = self.cat.folded()  # (512, 1088)
            yg = torch.addmm(bf, g, wf[:, 64:].t())  # (B, 512), once per frustum
            y = (f64 @ wf[:, :64].t()).reshape(b, n, 512).add_(yg[:, None])
            y = torch.relu_(y.reshape(b * n, 512))
        y = self.dropout(self.head(y))
        return self.out(y).reshape(b, n, 2)


class BoxNet(nn.Module):
    """Box-regression PointNet: ``(B, M, C_in)`` object points -> box-head ``(B, D)`` and IoU
    logit ``(B,)``."""

    def __init__(self, in_channels: int, box_dim: int) -> None:
        super().__init__()
        self.mlp = _mlp([in_channels, 128, 128, 256, 512])
        self.box_head = nn.Sequential(FCBN(512, 512), FCBN(512, 256), Affine(256, box_dim))
        self.iou_head = nn.Sequential(FCBN(512, 256), FCBN(256, 256), Affine(256, 1))

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        b, m, c = x.shape
        g = self.mlp(x.reshape(b * m, c)).reshape(b, m, 512).amax(dim=1)
        return self.box_head(g).float(), self.iou_head(g)[:, 0].float()


@dataclass(frozen=True)
class StageOutput:
    """One box net's prediction for a batch.

    Attributes:
        head: split box-head output (centre in the stage's input frame).
        iou_logit: (B,) IoU-head logit (sigmoid = predicted 3D IoU of ``box``).
        box: (B, 7) the decoded box of this stage in the frustum frame (after composing with
            the previous stage).
        frame_centre: (B, 3) origin of the stage's input frame in the frustum frame.
        frame_heading: (B,) rotation of the stage's input frame (0 for stage 1).
    """

    head: BoxHeadOutput
    iou_logit: torch.Tensor
    box: torch.Tensor
    frame_centre: torch.Tensor
    frame_heading: torch.Tensor


@dataclass(frozen=True)
class NetOutput:
    """Output of :meth:`AutolabelerNet.forward_boxes`: the stages (1 or 2) and the mask size."""

    stages: tuple[StageOutput, ...]
    mask_count: torch.Tensor  # (B,) foreground points found (after the empty-mask fallback)

    @property
    def final(self) -> StageOutput:
        """The last stage (the autolabeler's answer)."""
        return self.stages[-1]


def _rotz(xy: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """Rotate ``(..., 2)`` by ``angle`` (broadcast over the leading dims) counter-clockwise."""
    c, s = torch.cos(angle), torch.sin(angle)
    x, y = xy[..., 0], xy[..., 1]
    return torch.stack([c * x - s * y, s * x + c * y], dim=-1)


class AutolabelerNet(nn.Module):
    """Segmentation + box nets of one autolabeler (see the module docstring for frames)."""

    def __init__(self, config: AutolabelerConfig) -> None:
        super().__init__()
        self.config = config
        self.coder = BoxCoder(config.num_heading_bins, config.templates)
        cin = config.in_channels
        self.seg = SegNet(cin, config.dropout)
        self.box1 = BoxNet(cin, self.coder.dim)
        self.box2 = BoxNet(cin, self.coder.dim) if config.cascade else None
        self.compute_dtype = torch.float32

    @contextlib.contextmanager
    def frozen(self, dtype: torch.dtype = torch.float32) -> Iterator[None]:
        """Inference context: eval mode, every layer's folded weights computed once in
        ``dtype`` (float32 or bfloat16) and the networks run in that dtype. Restores the
        previous state on exit."""
        was_training = self.training
        self.eval()
        layers = [m for m in self.modules() if isinstance(m, (FCBN, Affine))]
        with torch.no_grad():
            for m in layers:
                w, b = m.folded() if isinstance(m, FCBN) else (m.weight, m.bias)
                m.frozen_wb = (w.to(dtype).contiguous(), b.to(dtype).contiguous())
        self.compute_dtype = dtype
        try:
            yield
        finally:
            for m in layers:
                m.frozen_wb = None
            self.compute_dtype = torch.float32
            self.train(was_training)

    def segment(self, points: torch.Tensor) -> torch.Tensor:
        """(B, N, 2) float32 segmentation logits of (B, N, C) frustum points."""
        return self.seg(points.to(self.compute_dtype)).float()

    def foreground(self, logits: torch.Tensor, n_unique: torch.Tensor) -> torch.Tensor:
        """(B, N) bool mask of the distinct points predicted foreground.

        Rows are ``[distinct points..., duplicates...]``: only the first ``n_unique`` entries
        count. A frustum with no predicted foreground falls back to all its points.
        """
        n = logits.shape[1]
        distinct = torch.arange(n, device=logits.device)[None] < n_unique[:, None]
        fg = (logits[..., 1] > logits[..., 0]) & distinct
        empty = ~fg.any(dim=1)
        return torch.where(empty[:, None], distinct, fg)

    def gather(self, points: torch.Tensor, mask: torch.Tensor, keys: torch.Tensor, count: int | None) -> torch.Tensor:
        """Gather ``count`` object points per frustum from ``mask`` (B, N).

        The masked points are put in the random order of ``keys`` (B, N) and repeated
        cyclically when fewer than ``count`` (sampling with replacement that keeps every point).
        ``count=None`` uses ``min(num_mask_points, max mask size)``: the same max-pooled
        features as ``num_mask_points`` with fewer duplicates (inference).
        """
        m = mask.sum(dim=1)
        if count is None:
            count = int(min(self.config.num_mask_points, int(m.max())))
        order = torch.argsort(keys + (~mask).to(keys.dtype) * 2.0, dim=1)
        pos = torch.arange(count, device=points.device)[None] % m[:, None]
        idx = order.gather(1, pos)
        return points.gather(1, idx[..., None].expand(-1, -1, points.shape[2]))

    def forward_boxes(
        self, points: torch.Tensor, mask: torch.Tensor, keys: torch.Tensor, count: int | None = None
    ) -> NetOutput:
        """Run the box nets on the masked points.

        Args:
            points: (B, N, C) frustum-frame points (xyz metres, then optional rgb).
            mask: (B, N) bool foreground of distinct points (:meth:`foreground`).
            keys: (B, N) float random keys ordering the gather.
            count: points per frustum for the box nets (None: see :meth:`gather`).
        """
        cfg = self.config
        mf = mask.to(points.dtype)
        m = mask.sum(dim=1)
        xyz_sum = (points[..., :3] * mf[..., None]).sum(dim=1)
        centroid = xyz_sum / m[:, None].to(points.dtype)
        obj = self.gather(points, mask, keys, count)  # (B, M, C)
        b = points.shape[0]
        zeros = torch.zeros(b, device=points.device, dtype=points.dtype)
        origin = centroid if cfg.mask_transform else torch.zeros_like(centroid)
        if cfg.absolute_z:
            origin = torch.cat([origin[:, :2], torch.zeros_like(origin[:, 2:])], dim=1)
        x1 = torch.cat([obj[..., :3] - origin[:, None], obj[..., 3:]], dim=2)
        out1, iou1 = self.box1(x1.to(self.compute_dtype))
        head1 = self.coder.split(out1)
        box1 = self.coder.decode(head1)
        box1 = torch.cat([box1[:, :3] + origin, box1[:, 3:]], dim=1)
        stages = [StageOutput(head1, iou1, box1, origin, zeros)]
        if self.box2 is not None:
            c1 = box1[:, :3].detach()
            if cfg.absolute_z:
                c1 = torch.cat([c1[:, :2], torch.zeros_like(c1[:, 2:])], dim=1)
            h1 = box1[:, 6].detach()
            local = obj[..., :3] - c1[:, None]
            local_xy = _rotz(local[..., :2], -h1[:, None])
            x2 = torch.cat([local_xy, local[..., 2:3], obj[..., 3:]], dim=2)
            out2, iou2 = self.box2(x2.to(self.compute_dtype))
            head2 = self.coder.split(out2)
            res = self.coder.decode(head2)
            cxy = c1[:, :2] + _rotz(res[:, :2], h1)
            h = torch.remainder(h1 + res[:, 6] + math.pi, 2 * math.pi) - math.pi
            box2 = torch.cat([cxy, c1[:, 2:3] + res[:, 2:3], res[:, 3:6], h[:, None]], dim=1)
            stages.append(StageOutput(head2, iou2, box2, c1, h1))
        return NetOutput(tuple(stages), m)


def _plain_fcbn(m: nn.Module, h: torch.Tensor) -> torch.Tensor:
    assert isinstance(m, FCBN) and m.bn.running_mean is not None and m.bn.running_var is not None
    return F.relu(F.batch_norm(F.linear(h, m.linear.weight), m.bn.running_mean, m.bn.running_var,
                               m.bn.weight, m.bn.bias, False, 0.0, m.bn.eps))


def plain_segment(net: AutolabelerNet, x: torch.Tensor) -> torch.Tensor:
    """The appendix's segmentation net transcribed plainly, eval-mode statistics: separate
    linear and batch-norm ops and the explicit 1088-wide concatenation of the 64-d point
    feature with the broadcast global feature. ``(B, N, C)`` -> ``(B, N, 2)`` logits.

    Not used by the autolabeler: it is the independent reference of the tests and the
    baseline of ``benches/bench_autolabeler.py``.
    """
    seg = net.seg
    b, n, c = x.shape
    h = x.reshape(b * n, c)
    for m in seg.local:
        h = _plain_fcbn(m, h)
    f64 = h
    for m in seg.glob:
        h = _plain_fcbn(m, h)
    g = h.reshape(b, n, 1024).amax(1)
    cat = torch.cat([f64.reshape(b, n, 64), g[:, None].expand(b, n, 1024)], 2).reshape(b * n, 1088)
    h = _plain_fcbn(seg.cat, cat)
    for m in seg.head:
        h = _plain_fcbn(m, h)
    return F.linear(h, seg.out.weight, seg.out.bias).reshape(b, n, 2)


def plain_box_net(net: BoxNet, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """:class:`BoxNet` transcribed plainly (see :func:`plain_segment`): ``(B, M, C)`` ->
    (box-head ``(B, D)``, IoU logit ``(B,)``)."""
    b, m, c = x.shape
    h = x.reshape(b * m, c)
    for layer in net.mlp:
        h = _plain_fcbn(layer, h)
    g = h.reshape(b, m, 512).amax(1)
    box = net.box_head[2](_plain_fcbn(net.box_head[1], _plain_fcbn(net.box_head[0], g)))
    iou = net.iou_head[2](_plain_fcbn(net.iou_head[1], _plain_fcbn(net.iou_head[0], g)))
    return box, iou[:, 0]
