"""Point-to-pillar encoding and the 2D BEV backbone (PyTorch; one Rust helper on the CPU).

:class:`PillarEncoder` is a *dynamic* PointPillars encoder: every in-range point is assigned
to its pillar (no per-pillar point cap, no padding), decorated with its offsets from the
pillar's point mean and from the pillar centre, passed through a shared linear + BN + ReLU,
and max-pooled per pillar; the pillar features are scattered into a dense
``(B, C, ny, nx)`` BEV canvas (row = y, column = x).

Max-pooling: on the CPU, :func:`wlst._core.segment_argmax` finds the row of each pillar's
maximum (per channel) and how many rows tie for it; the pooling is then a gather of those
rows, and its backward pass writes one gradient per pillar and channel (autograd's
``scatter_reduce(..., "amax")`` backward compares all N x C features with their maxima
again: about 3x the time on the demo's 130k-point batches). Values and gradients are
``amax``'s: a positive maximum shared by k points gives each of them 1/k of the gradient, as
``amax`` does; of a zero maximum shared by several points (a channel the ReLU switched off)
the first one gets the share that ``amax`` spreads, which the ReLU's backward zeroes either
way. On other devices ``scatter_reduce(..., "amax")`` itself.

:class:`BEVBackbone` is the SECOND/PointPillars 2D CNN with FPN-style upsampling: strided
stages, each upsampled back to the head resolution with a transposed conv, concatenated.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from torch import nn

from wlst import _core
from wlst.errors import ConfigError
from wlst.models.detector.config import BackboneConfig, PillarConfig

__all__ = ["BEVBackbone", "PillarEncoder"]


def _init_bias(conv: nn.Conv2d, value: float) -> None:
    """Set a conv's bias to a constant (heads start from a prior)."""
    if conv.bias is not None:
        nn.init.constant_(conv.bias, value)


class PillarEncoder(nn.Module):
    """Points -> BEV pseudo-image.

    Input: per frame a (N_i, C) float32 tensor (unified LiDAR frame). Output:
    ``(B, out_channels, ny, nx)`` with ``(nx, ny) = cfg.grid_size``, in channels-last memory
    layout (the layout the CPU convolutions run fastest in; measured 1.2x on a training step of
    the ``small`` preset together with the fused head, ``benches/bench_detector.py``); cell ``[:, :, j, i]``
    covers ``x in [x_min + i sx, x_min + (i+1) sx)``, ``y in [y_min + j sy, ...)``.
    """

    _lo: torch.Tensor
    _hi: torch.Tensor
    _size: torch.Tensor

    def __init__(self, cfg: PillarConfig) -> None:
        super().__init__()
        if cfg.point_channels < 3:
            raise ConfigError("pillars.point_channels must be >= 3 (x, y, z)")
        self.cfg = cfg
        self.nx, self.ny = cfg.grid_size
        if self.nx <= 0 or self.ny <= 0:
            raise ConfigError(f"pillars: empty grid {cfg.grid_size} from range {cfg.point_range}")
        in_feat = cfg.point_channels + 3 + 2  # raw, offset from pillar mean, offset from centre
        self.linear = nn.Linear(in_feat, cfg.out_channels, bias=False)
        self.norm = nn.BatchNorm1d(cfg.out_channels, eps=1e-3, momentum=0.1)
        r = cfg.point_range
        self.register_buffer("_lo", torch.tensor(r[:3], dtype=torch.float32), persistent=False)
        self.register_buffer("_hi", torch.tensor(r[3:], dtype=torch.float32), persistent=False)
        self.register_buffer("_size", torch.tensor(cfg.pillar_size, dtype=torch.float32), persistent=False)

    def forward(self, points: Sequence[torch.Tensor]) -> torch.Tensor:
        dev = self._lo.device
        c = self.cfg.point_channels
        keys, feats = [], []
        n_cells = self.nx * self.ny
        for b, p in enumerate(points):
            p = p.to(dev)[:, :c]
            if p.shape[1] < c:
                raise ConfigError(f"points have {p.shape[1]} channels, the detector uses {c}")
            inside = ((p[:, :3] >= self._lo) & (p[:, :3] < self._hi)).all(1)
            p = p[inside]
            ij = ((p[:, :2] - self._lo[:2]) / self._size).long()
            ij[:, 0].clamp_(0, self.nx - 1)
            ij[:, 1].clamp_(0, self.ny - 1)
            keys.append(b * n_cells + ij[:, 1] * self.nx + ij[:, 0])
            feats.append(p)
        key = torch.cat(keys)
        pts = torch.cat(feats)
        bsz = len(points)
        canvas = pts.new_zeros(bsz * n_cells, self.cfg.out_channels)
        if len(key) == 0:
            return canvas.view(bsz, self.ny, self.nx, -1).permute(0, 3, 1, 2)
        uniq, inv = torch.unique(key, return_inverse=True)
        npil = len(uniq)
        count = torch.zeros(npil, device=dev).index_add_(0, inv, torch.ones_like(inv, dtype=torch.float32))
        mean = torch.zeros(npil, 3, device=dev).index_add_(0, inv, pts[:, :3]) / count[:, None]
        cell = uniq % n_cells
        centre = torch.stack([(cell % self.nx).float(), (cell // self.nx).float()], 1)
        centre = self._lo[:2] + (centre + 0.5) * self._size
        f = torch.cat([pts, pts[:, :3] - mean[inv], pts[:, :2] - centre[inv]], 1)
        h = torch.relu(self.norm(self.linear(f)))
        pooled = _max_pool(h, inv, npil)
        canvas = canvas.index_copy(0, uniq, pooled.to(canvas.dtype))
        return canvas.view(bsz, self.ny, self.nx, -1).permute(0, 3, 1, 2)


class _PillarMax(torch.autograd.Function):
    """Per-segment max of a ReLU output (see the module docstring), on the CPU."""

    @staticmethod
    def forward(ctx: Any, h: torch.Tensor, segment: torch.Tensor, n: int) -> torch.Tensor:
        rows_np, ties_np = _core.segment_argmax(h.detach().float().contiguous().numpy(), segment.numpy(), n)
        rows, ties = torch.from_numpy(rows_np), torch.from_numpy(ties_np)
        out = h.gather(0, rows)
        ctx.save_for_backward(h, segment, rows, ties, out)
        return out

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> tuple[torch.Tensor, None, None]:  # type: ignore[override]
        h, segment, rows, ties, out = ctx.saved_tensors
        # amax (include_self=False) splits the gradient over the rows equal to the maximum
        # and, where the maximum is 0, the zero it starts from
        share = grad / (ties + (out == 0)).to(grad.dtype)
        grad_h = torch.zeros_like(h).scatter_(0, rows, share)
        shared = (ties > 1) & (out != 0)
        if bool(shared.any()):
            seg_rows = torch.nonzero(shared.any(1)[segment]).squeeze(1)  # rows of such pillars
            s = segment[seg_rows]
            hit = shared[s] & (h[seg_rows] == out[s])
            grad_h[seg_rows] = torch.where(hit, share[s], grad_h[seg_rows])
        return grad_h, None, None


def _max_pool(h: torch.Tensor, segment: torch.Tensor, n: int) -> torch.Tensor:
    """(n, C) per-segment maxima of (N, C) ``h``, a ReLU output (rows in segments ``segment``,
    (N,) in ``0..n``, none empty); see the module docstring."""
    if h.device.type != "cpu":
        return h.new_zeros(n, h.shape[1]).scatter_reduce(
            0, segment[:, None].expand_as(h), h, reduce="amax", include_self=False)
    return _PillarMax.apply(h, segment, n)  # type: ignore[no-any-return]


def _conv_bn(cin: int, cout: int, stride: int = 1) -> list[nn.Module]:
    return [nn.Conv2d(cin, cout, 3, stride=stride, padding=1, bias=False),
            nn.BatchNorm2d(cout, eps=1e-3, momentum=0.1), nn.ReLU(inplace=True)]


class BEVBackbone(nn.Module):
    """(B, C_in, ny, nx) -> (B, sum(num_upsample_filters), ny / s, nx / s), ``s = cfg.out_stride``.

    The input is zero-padded on the bottom/right to a multiple of ``cfg.total_stride``.
    """

    def __init__(self, cfg: BackboneConfig, in_channels: int) -> None:
        super().__init__()
        n = len(cfg.layer_nums)
        if not (n == len(cfg.layer_strides) == len(cfg.num_filters) == len(cfg.upsample_strides)
                == len(cfg.num_upsample_filters)) or n == 0:
            raise ConfigError("backbone: layer_nums, layer_strides, num_filters, upsample_strides, "
                              "num_upsample_filters must be non-empty and of equal length")
        stride = 1
        out_strides = set()
        for s, u in zip(cfg.layer_strides, cfg.upsample_strides):
            stride *= s
            if u < 1 or stride % u:
                raise ConfigError(f"backbone: upsample stride {u} does not divide stage stride {stride}")
            out_strides.add(stride // u)
        if len(out_strides) != 1:
            raise ConfigError(f"backbone: stages upsample to different strides {sorted(out_strides)}")
        self.cfg = cfg
        self.blocks = nn.ModuleList()
        self.deblocks = nn.ModuleList()
        cin = in_channels
        for num, s, cout, u, cup in zip(cfg.layer_nums, cfg.layer_strides, cfg.num_filters,
                                        cfg.upsample_strides, cfg.num_upsample_filters):
            layers = _conv_bn(cin, cout, s)
            for _ in range(num):
                layers += _conv_bn(cout, cout)
            self.blocks.append(nn.Sequential(*layers))
            up: nn.Module = (nn.ConvTranspose2d(cout, cup, u, stride=u, bias=False) if u > 1
                             else nn.Conv2d(cout, cup, 1, bias=False))
            self.deblocks.append(nn.Sequential(up, nn.BatchNorm2d(cup, eps=1e-3, momentum=0.1), nn.ReLU(inplace=True)))
            cin = cout
        self.out_channels = sum(cfg.num_upsample_filters)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        t = self.cfg.total_stride
        ph, pw = (-x.shape[2]) % t, (-x.shape[3]) % t
        if ph or pw:
            x = nn.functional.pad(x, (0, pw, 0, ph))
        ups = []
        for blk, de in zip(self.blocks, self.deblocks):
            x = blk(x)
            ups.append(de(x))
        return torch.cat(ups, 1) if len(ups) > 1 else ups[0]
