"""Point-based ROI refinement: the optional second stage of
:class:`~wlst.models.detector.pointpillars.PointPillars` (PointRCNN / PV-RCNN style, plain
PyTorch, enabled by ``PointPillarsConfig.refine``, see
:class:`~wlst.models.detector.config.RefineConfig`).

Why: the single-stage pillar head localises cars well in BEV but regresses nearly the mean car
size (0.32 m pillars, one 1x1 conv per anchor); a PointNet that sees the raw points of a box in
the box's own frame reads its extents directly (a max-pool of linear functions of canonical
coordinates *is* the extent along a direction).

Per ROI ``r = (x, y, z, dx, dy, dz, heading)`` (unified LiDAR frame, metres / radians):

1. **Canonicalise** (:func:`canonical_points`): a point ``p`` of the frame is expressed in the
   ROI's frame as ``R(-heading) (p - centre)`` — ROI centre at the origin, ROI heading along +x.
2. **Gather** (:func:`gather_roi_points`): the points inside the ROI enlarged by
   ``cfg.enlarge`` metres on each side, for all ROIs at once (the ROI-frame x and y of all N
   points in all M ROIs come from one ``(2M, 2) x (2, N)`` matmul, then an ``(M, N)`` inside
   mask; overlapping ROIs each get their points; no loop over ROIs); ``cfg.num_points`` of
   them are drawn uniformly with replacement (a ``torch.Generator`` makes the draw
   deterministic). An empty ROI gets zero points and its ``empty`` flag set (never an error).
3. **PointNet** (:class:`RefineHead`): per point ``(x, y, z)`` metres and ``(x, y, z)`` divided
   by the ROI's half size, a shared MLP, max-pool; with the ROI's log size, log point count, the
   sensor's direction and range in the ROI frame and the empty flag, an MLP outputs a 7-d
   residual and an IoU logit.
4. **Residuals** in the ROI frame (:func:`encode_roi_residual`): centre offset rotated into the
   ROI frame over the ROI's BEV diagonal (x, y) and over its height (z), log size ratios and the
   heading delta wrapped to [-pi/2, pi/2); the heading is regressed with the first stage's
   sine-difference loss, so a box and its pi-flipped twin (the same box) cost the same and the
   refined box keeps the ROI's direction.

Training (:func:`refine_losses`): ROIs are the first stage's detached boxes plus jittered copies
of the target boxes (:func:`jitter_boxes`). Each ROI is matched to the target box of highest 3D
IoU (:func:`assign_rois`); ROIs with IoU >= ``cfg.fg_iou`` are regressed (``refine_box``,
smooth L1); every ROI's IoU logit is trained with BCE against the true 3D IoU of its *refined*
box with its matched target (``wlst._core.iou_3d``), 0 for ROIs that overlap no target
(``refine_iou``) — unlike the first stage's IoU branch (foreground anchors only) the refined IoU
is calibrated on background too. ROIs on ignore boxes get no loss.

Inference (:func:`refine_detections`): the first stage's post-NMS boxes are refined, their IoU
score replaced by the refined one, ``scores = cls^(1-a) * iou^a`` recomputed, re-sorted and
NMS'd again.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import torch
import torch.nn.functional as F
from torch import nn

from wlst import _core
from wlst.boxes import wrap_angle
from wlst.models.detector.api import Detections, DetectionTarget
from wlst.models.detector.config import PostProcessConfig, RefineConfig
from wlst.models.detector.losses import limit_period, sin_difference
from wlst.models.detector.postprocess import combine_scores, nms_bev

__all__ = [
    "NUM_ROI_EXTRAS",
    "RefineHead",
    "RoiAssignment",
    "RoiPoints",
    "assign_rois",
    "canonical_points",
    "decode_roi_residual",
    "encode_roi_residual",
    "frame_seed",
    "gather_roi_points",
    "jitter_boxes",
    "refine_detections",
    "refine_losses",
    "refined_iou_targets",
]

#: per-ROI scalars appended to the pooled point feature: log size (3), log point count,
#: sensor direction in the ROI frame (2), sensor range / 50 m, empty flag
NUM_ROI_EXTRAS = 8


def canonical_points(points: torch.Tensor, rois: torch.Tensor) -> torch.Tensor:
    """Points in ROI frames, ``R(-heading) (p - centre)`` (ROI centre at the origin, ROI heading
    along +x), metres; leading dimensions broadcast: ``points`` (..., >=3) and ``rois`` (..., 7)
    -> (..., 3). For every point of a frame in every ROI: ``canonical_points(p[None], r[:, None])``
    -> (M, N, 3)."""
    d = points[..., :3] - rois[..., :3]
    c = torch.cos(rois[..., 6])
    s = torch.sin(rois[..., 6])
    x = c * d[..., 0] + s * d[..., 1]
    y = -s * d[..., 0] + c * d[..., 1]
    return torch.stack([x, y, d[..., 2]], -1)


@dataclass(frozen=True)
class RoiPoints:
    """The sampled points of M ROIs.

    Attributes:
        points: (M, K, 3) float32 canonical coordinates (ROI frame, metres); all zero for an
            empty ROI.
        count: (M,) int64 points inside each enlarged ROI (before sampling).
    """

    points: torch.Tensor
    count: torch.Tensor

    @property
    def empty(self) -> torch.Tensor:
        """(M,) bool: ROIs without a point."""
        return self.count == 0


#: Frames with more points than this are first cut (on the CPU) to the points inside any
#: enlarged ROI (+ :data:`_PREFILTER_MARGIN`) by the Rust core's BEV-binned
#: ``points_in_boxes``; the exact test then runs on those only. The result is the same (the
#: cut keeps a superset of every ROI's points, in their order); the dense ``(M, N)`` test over
#: the whole frame was 40 % of a training step of the demo's detector.
_PREFILTER_MIN_POINTS = 2048
_PREFILTER_MARGIN = 0.01


def _candidates(pts: torch.Tensor, rois: torch.Tensor, half: torch.Tensor) -> torch.Tensor:
    """(N', ) int64 indices (ascending) of the points of ``pts`` (N, 3) inside at least one of
    the ROIs with half sizes ``half`` (M, 3) grown by :data:`_PREFILTER_MARGIN`."""
    from wlst._core import points_in_boxes

    grown = torch.cat([rois[:, :3], 2 * (half + _PREFILTER_MARGIN), rois[:, 6:7]], 1)
    inside = points_in_boxes(pts.detach().numpy(), grown.detach().numpy())
    return torch.from_numpy(np.flatnonzero(inside >= 0))


def gather_roi_points(points: torch.Tensor, rois: torch.Tensor, enlarge: Sequence[float], num_points: int,
                      generator: torch.Generator | None = None) -> RoiPoints:
    """Sample ``num_points`` canonical points per ROI, uniformly with replacement among the
    points inside the ROI enlarged by ``enlarge = (ex, ey, ez)`` metres on each side.

    Args:
        points: (N, >=3) float points of one frame (unified LiDAR frame).
        rois: (M, 7) float ROIs of that frame.
        enlarge: margins along the ROI's x, y, z axes.
        num_points: K.
        generator: CPU ``torch.Generator`` of the draw (None: torch's global RNG).
    """
    m, k = rois.shape[0], num_points
    dev = rois.device
    with torch.autocast(dev.type, enabled=False):
        pts = points[:, :3].to(device=dev, dtype=torch.float32)
        rois = rois.float()
        half = rois[:, 3:6] / 2 + torch.tensor(list(enlarge), dtype=torch.float32, device=dev)
        if dev.type == "cpu" and m > 0 and len(pts) > _PREFILTER_MIN_POINTS:
            pts = pts[_candidates(pts, rois, half)]
        # ROI-frame x and y of every point for every ROI by one (2M, 2) x (2, N) matmul:
        # x' = c px + s py - (c cx + s cy), y' = -s px + c py - (-s cx + c cy)
        c, s = torch.cos(rois[:, 6]), torch.sin(rois[:, 6])
        rot = torch.cat([torch.stack([c, s], 1), torch.stack([-s, c], 1)])  # (2M, 2)
        lxy = rot @ pts[:, :2].T - (rot * rois[:, :2].repeat(2, 1)).sum(1, keepdim=True)
        lz = pts[None, :, 2] - rois[:, 2:3]
        inside = (lxy[:m].abs() <= half[:, :1]) & (lxy[m:].abs() <= half[:, 1:2]) & (lz.abs() <= half[:, 2:3])
        r_idx, p_idx = inside.nonzero(as_tuple=True)  # row-major: sorted by ROI
        count = torch.bincount(r_idx, minlength=m)
        u = torch.rand((m, k), generator=generator).to(dev)
        if len(r_idx) == 0:
            return RoiPoints(pts.new_zeros(m, k, 3), count)
        offset = torch.cumsum(count, 0) - count
        pick = torch.minimum((u * count[:, None]).long(), (count - 1).clamp_min(0)[:, None])
        flat = (offset[:, None] + pick).clamp_max(len(r_idx) - 1).reshape(-1)
        rr, pp = r_idx[flat], p_idx[flat]
        out = torch.stack([lxy[rr, pp], lxy[rr + m, pp], lz[rr, pp]], -1).reshape(m, k, 3)
        out = out * (count > 0)[:, None, None].to(out.dtype)
    return RoiPoints(out, count)


def encode_roi_residual(boxes: torch.Tensor, rois: torch.Tensor) -> torch.Tensor:
    """(M, 7) boxes relative to (M, 7) ROIs -> (M, 7) residuals in the ROI frame (module doc)."""
    diag = torch.sqrt(rois[:, 3] ** 2 + rois[:, 4] ** 2)
    c, s = torch.cos(rois[:, 6]), torch.sin(rois[:, 6])
    dx, dy = boxes[:, 0] - rois[:, 0], boxes[:, 1] - rois[:, 1]
    t = torch.empty_like(boxes)
    t[:, 0] = (c * dx + s * dy) / diag
    t[:, 1] = (-s * dx + c * dy) / diag
    t[:, 2] = (boxes[:, 2] - rois[:, 2]) / rois[:, 5]
    t[:, 3:6] = torch.log(boxes[:, 3:6].clamp_min(1e-3) / rois[:, 3:6])
    t[:, 6] = limit_period(boxes[:, 6] - rois[:, 6], 0.5, math.pi)
    return t


def decode_roi_residual(t: torch.Tensor, rois: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`encode_roi_residual` (up to the pi ambiguity of the heading: the
    decoded heading is ``roi heading + t[:, 6]``)."""
    diag = torch.sqrt(rois[:, 3] ** 2 + rois[:, 4] ** 2)
    c, s = torch.cos(rois[:, 6]), torch.sin(rois[:, 6])
    lx, ly = t[:, 0] * diag, t[:, 1] * diag
    x = rois[:, 0] + c * lx - s * ly
    y = rois[:, 1] + s * lx + c * ly
    z = rois[:, 2] + t[:, 2] * rois[:, 5]
    size = rois[:, 3:6] * torch.exp(t[:, 3:6].clamp(-4.0, 4.0))
    r = rois[:, 6] + t[:, 6]
    return torch.cat([x[:, None], y[:, None], z[:, None], size, r[:, None]], 1)


def jitter_boxes(boxes: npt.NDArray[np.float64], copies: int, cfg: RefineConfig,
                 rng: np.random.Generator) -> npt.NDArray[np.float64]:
    """``copies`` noisy copies of each (G, 7) box -> (G * copies, 7): Gaussian centre noise
    ``cfg.jitter_centre`` metres, multiplicative size noise ``1 + N(0, cfg.jitter_size)``
    (clipped to [0.5, 1.5]), heading noise ``cfg.jitter_heading`` radians."""
    b = np.repeat(np.asarray(boxes, np.float64).reshape(-1, 7), copies, axis=0)
    n = len(b)
    b[:, :3] += rng.normal(0.0, 1.0, (n, 3)) * np.asarray(cfg.jitter_centre)
    b[:, 3:6] *= np.clip(1.0 + rng.normal(0.0, cfg.jitter_size, (n, 3)), 0.5, 1.5)
    b[:, 6] += rng.normal(0.0, cfg.jitter_heading, n)
    return b


def frame_seed(points: torch.Tensor) -> int:
    """A deterministic 32-bit seed from a frame's points (its count and first 64 points): the
    training draws depend on the (augmented) frame only, so no RNG state crosses epochs."""
    head = np.ascontiguousarray(points[:64].detach().cpu().numpy(), dtype=np.float32)
    return zlib.crc32(head.tobytes(), len(points) & 0xFFFFFFFF)


@dataclass(frozen=True)
class RoiAssignment:
    """Targets of one frame's M ROIs.

    Attributes:
        gt_index: (M,) int64 target box of highest 3D IoU (-1: the ROI overlaps none).
        roi_iou: (M,) float32 that 3D IoU.
        fg: (M,) bool: regressed (``roi_iou >= fg_iou``).
        valid: (M,) bool: gets any loss (False: on an ignore box and not foreground).
    """

    gt_index: npt.NDArray[np.int64]
    roi_iou: npt.NDArray[np.float32]
    fg: npt.NDArray[np.bool_]
    valid: npt.NDArray[np.bool_]


def assign_rois(rois: npt.NDArray[np.float64], target: DetectionTarget, cfg: RefineConfig) -> RoiAssignment:
    """Match (M, 7) ROIs to ``target`` (see :class:`RoiAssignment`)."""
    m = len(rois)
    gt_index = np.full(m, -1, np.int64)
    roi_iou = np.zeros(m, np.float32)
    if m and len(target.boxes):
        iou = _core.iou_3d(rois, target.boxes)
        gt_index = iou.argmax(1).astype(np.int64)
        roi_iou = iou[np.arange(m), gt_index].astype(np.float32)
        gt_index[roi_iou <= 0] = -1
    fg = roi_iou >= cfg.fg_iou
    valid = np.ones(m, bool)
    if m and len(target.ignore_boxes):
        on_ignore = _core.iou_bev(rois, target.ignore_boxes).max(1) > cfg.ignore_iou
        valid &= ~(on_ignore & ~fg)
    return RoiAssignment(gt_index, roi_iou, fg, valid)


def refined_iou_targets(refined: npt.NDArray[np.float64], assignment: RoiAssignment,
                        target: DetectionTarget) -> npt.NDArray[np.float32]:
    """(M,) IoU-branch targets of one frame: the 3D IoU (``wlst._core.iou_3d``) of each
    refined (M, 7) box with its ROI's matched target box, 0 for ROIs that overlap no target."""
    out = np.zeros(len(refined), np.float32)
    has = np.nonzero(assignment.gt_index >= 0)[0]
    if len(has):
        b = np.array(refined[has], np.float64)
        b[:, 3:6] = np.maximum(b[:, 3:6], 1e-3)
        out[has] = _core.iou_3d(b, target.boxes)[np.arange(len(has)), assignment.gt_index[has]]
    return out


class RefineHead(nn.Module):
    """PointNet ROI head: (M, K, 6) point features + (M, NUM_ROI_EXTRAS) ROI scalars ->
    (M, 7) residuals (:func:`encode_roi_residual` coding) and (M,) IoU logits."""

    def __init__(self, cfg: RefineConfig) -> None:
        super().__init__()
        self.cfg = cfg
        layers: list[nn.Module] = []
        cin = 6
        for w in cfg.point_mlp:
            layers += [nn.Linear(cin, w, bias=False), nn.BatchNorm1d(w, eps=1e-3, momentum=0.1), nn.ReLU(inplace=True)]
            cin = w
        self.point_mlp = nn.Sequential(*layers)
        layers = []
        cin += NUM_ROI_EXTRAS
        for w in cfg.head_mlp:
            layers += [nn.Linear(cin, w, bias=False), nn.BatchNorm1d(w, eps=1e-3, momentum=0.1), nn.ReLU(inplace=True)]
            cin = w
        self.head_mlp = nn.Sequential(*layers)
        self.box_out = nn.Linear(cin, 7)
        self.iou_out = nn.Linear(cin, 1)
        nn.init.normal_(self.box_out.weight, std=0.001)
        nn.init.zeros_(self.box_out.bias)  # starts as the identity refinement

    def features(self, points: Sequence[torch.Tensor], rois: Sequence[torch.Tensor],
                 generators: Sequence[torch.Generator | None]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Per frame its (N_i, >=3) points and (M_i, 7) ROIs -> point features (sum M_i, K, 6),
        ROI scalars (sum M_i, NUM_ROI_EXTRAS) and the empty flags (sum M_i,) bool, in float32."""
        cfg = self.cfg
        dev = next(self.parameters()).device
        feats, extras, empties = [], [], []
        with torch.autocast(dev.type, enabled=False):
            for p, r, g in zip(points, rois, generators):
                r = r.to(device=dev, dtype=torch.float32)
                if len(r) == 0:
                    continue
                rp = gather_roi_points(p, r, cfg.enlarge, cfg.num_points, g)
                half = (r[:, 3:6] / 2).clamp_min(1e-3)
                feats.append(torch.cat([rp.points, rp.points / half[:, None, :]], -1))
                c, s = torch.cos(r[:, 6]), torch.sin(r[:, 6])
                vx, vy = -(c * r[:, 0] + s * r[:, 1]), -(-s * r[:, 0] + c * r[:, 1])  # sensor in ROI frame
                rng = torch.sqrt(vx ** 2 + vy ** 2).clamp_min(1e-3)
                empty = rp.empty
                extras.append(torch.stack([
                    torch.log(r[:, 3].clamp_min(1e-3)), torch.log(r[:, 4].clamp_min(1e-3)),
                    torch.log(r[:, 5].clamp_min(1e-3)), torch.log1p(rp.count.float()) / 8.0,
                    vx / rng, vy / rng, rng / 50.0, empty.float()], 1))
                empties.append(empty)
        if not feats:
            k = cfg.num_points
            return (torch.zeros(0, k, 6, device=dev), torch.zeros(0, NUM_ROI_EXTRAS, device=dev),
                    torch.zeros(0, dtype=torch.bool, device=dev))
        return torch.cat(feats), torch.cat(extras), torch.cat(empties)

    def forward(self, feats: torch.Tensor, extras: torch.Tensor, empty: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(M, K, 6), (M, E), (M,) -> residuals (M, 7) and IoU logits (M,), float32."""
        m, k, c = feats.shape
        h = self.point_mlp(feats.reshape(m * k, c)).reshape(m, k, -1).amax(1)
        h = h * (~empty)[:, None].to(h.dtype)  # an empty ROI's pooled feature is zero
        h = torch.cat([h, extras.to(h.dtype)], 1)
        if self.training and len(h) == 1:  # batch norm needs two rows: the row and its copy
            h = self.head_mlp(h.expand(2, -1))[:1]
        else:
            h = self.head_mlp(h)
        return self.box_out(h).float(), self.iou_out(h).float().squeeze(1)


def _zero(head: RefineHead) -> torch.Tensor:
    return sum((p.sum() * 0.0 for p in head.parameters()), torch.zeros(()))


def refine_losses(head: RefineHead, points: Sequence[torch.Tensor], rois: Sequence[npt.NDArray[np.float64]],
                  targets: Sequence[DetectionTarget]) -> dict[str, torch.Tensor]:
    """The second stage's losses on a batch.

    Args:
        head: the refinement head.
        points: per frame its (N_i, >=3) points (unified LiDAR frame).
        rois: per frame (M_i, 7) float64 training ROIs (detached first-stage boxes plus
            jittered target copies).
        targets: per frame its target (boxes in the detector's range; ignore boxes).

    Returns:
        ``refine_box`` (smooth L1 over the foreground ROIs' 7 residuals, heading as sine
        difference, averaged over foreground ROIs), ``refine_iou`` (BCE of the IoU logit against
        the refined box's 3D IoU with its matched target, 0 on ROIs overlapping none, averaged
        over valid ROIs), both float32 scalars, plus ``refine_fg`` (foreground ROIs, detached).
    """
    cfg = head.cfg
    gens = [torch.Generator().manual_seed(frame_seed(p)) for p in points]
    asg = [assign_rois(r, t, cfg) for r, t in zip(rois, targets)]
    feats, extras, empty = head.features(points, [torch.from_numpy(np.asarray(r, np.float32)) for r in rois], gens)
    dev = feats.device
    if len(feats) == 0:
        z = _zero(head).to(dev)
        return {"refine_box": z, "refine_iou": z, "refine_fg": torch.zeros((), device=dev)}
    res, iou_logit = head(feats, extras, empty)
    roi_t = torch.from_numpy(np.concatenate([np.asarray(r, np.float32).reshape(-1, 7) for r in rois])).to(dev)
    fg = torch.from_numpy(np.concatenate([a.fg for a in asg])).to(dev)
    valid = torch.from_numpy(np.concatenate([a.valid for a in asg])).to(dev)
    # matched target box of every ROI (zeros where none)
    gt_rows = []
    for r, a, t in zip(rois, asg, targets):
        g = np.zeros((len(r), 7), np.float32)
        g[:, 3:6] = 1.0
        has = a.gt_index >= 0
        g[has] = t.boxes[a.gt_index[has]]
        gt_rows.append(g)
    gt = torch.from_numpy(np.concatenate(gt_rows)).to(dev)
    n_fg = int(fg.sum())
    if n_fg:
        p_s, t_s = sin_difference(res[fg], encode_roi_residual(gt[fg], roi_t[fg]))
        l_box = F.smooth_l1_loss(p_s, t_s, reduction="none", beta=1.0 / 9.0).sum() / n_fg
    else:
        l_box = res.sum() * 0.0
    with torch.no_grad():
        refined = decode_roi_residual(res.detach(), roi_t).double().cpu().numpy()
        splits = np.cumsum([len(r) for r in rois])[:-1]
        iou_t = np.concatenate([refined_iou_targets(b, a, t) for b, a, t in zip(np.split(refined, splits), asg, targets)])
    iou_tt = torch.from_numpy(iou_t).to(dev)
    n_valid = max(int(valid.sum()), 1)
    l_iou = (F.binary_cross_entropy_with_logits(iou_logit, iou_tt, reduction="none") * valid).sum() / n_valid
    return {"refine_box": l_box, "refine_iou": l_iou, "refine_fg": torch.tensor(float(n_fg), device=dev)}


@torch.no_grad()
def refine_detections(head: RefineHead, points: Sequence[torch.Tensor], dets: Sequence[Detections],
                      post: PostProcessConfig) -> list[Detections]:
    """Refine each frame's first-stage detections (their boxes are the ROIs).

    The boxes are replaced by the refined ones; with ``cfg.score_uses_refined_iou`` the
    ``iou_scores`` become the refined IoU and ``scores = cls^(1-a) * iou^a``
    (``a = post.score_iou_weight``); then the frame is re-sorted and NMS'd again
    (``post.nms_iou``, ``post.max_detections``). Returns one :class:`Detections` per frame.
    """
    cfg = head.cfg
    rois = [torch.from_numpy(np.asarray(d.boxes, np.float32)) for d in dets]
    gens = [torch.Generator().manual_seed(cfg.seed) for _ in dets]
    feats, extras, empty = head.features(points, rois, gens)
    if len(feats) == 0:
        return list(dets)
    res, iou_logit = head(feats, extras, empty)
    refined_all = decode_roi_residual(res, torch.cat(rois).to(res.device)).double().cpu().numpy()
    iou_all = torch.sigmoid(iou_logit).cpu()
    out, start = [], 0
    for d in dets:
        n = len(d)
        if n == 0:
            out.append(d)
            continue
        b = refined_all[start:start + n]
        b[:, 3:6] = np.maximum(b[:, 3:6], 1e-3)
        b[:, 6] = wrap_angle(b[:, 6])
        cls = torch.from_numpy(d.cls_scores)
        if cfg.score_uses_refined_iou:
            iou = iou_all[start:start + n]
            score = combine_scores(cls, iou, post.score_iou_weight, post.score_mode).numpy().astype(np.float32)
            iou_np = iou.numpy().astype(np.float32)
        else:
            score, iou_np = d.scores, d.iou_scores
        k = nms_bev(b, score, post.nms_iou, post.max_detections)
        out.append(Detections(b[k], score[k], iou_np[k], d.cls_scores[k]))
        start += n
    return out
