"""PointPillars with an IoU-prediction branch: the built-in, CPU-trainable anchor-based detector.

Architecture: :class:`~wlst.models.detector.pillars.PillarEncoder` (dynamic pillars, scatter
max) -> :class:`~wlst.models.detector.pillars.BEVBackbone` (2D CNN + FPN-style upsampling)
-> :class:`AnchorHead`: per BEV cell and anchor (one car size, headings 0 and pi/2) a
classification logit, a 7-d residual box (SECOND coding, sine-difference heading loss), a
direction-bin classifier and an **IoU logit** whose sigmoid predicts the 3D IoU of the decoded
box with its ground truth (trained with BCE against ``wlst._core.iou_3d`` of the detached
decoded box, as SECOND-IoU). The box confidence is ``cls^(1-a) * iou^a``.

With ``PointPillarsConfig.refine`` set, a point-based second stage
(:mod:`~wlst.models.detector.refine`) refines the first stage's post-NMS boxes and replaces
their IoU score (off by default).

Why anchors (and not centres) for the main detector: the anchor formulation is SECOND-IoU's,
the paper's second detector, and it makes ST3D's triplet partition exact and cheap — an anchor
is positive / negative / ignored by its rotated BEV IoU with target boxes / ignore boxes
(``wlst._core.iou_sparse_pairs``), so uncertain pseudo labels remove exactly the anchors they
overlap from the classification loss. With one object class and two anchors per cell the
head is as small as a centre head. The centre-based alternative is
:class:`~wlst.models.detector.centerpoint.CenterPillars`.

Targets whose centre lies outside the detector's ``point_range`` are treated as ignore boxes
(their border anchors are not taught "background").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt
import torch
import torch.nn.functional as F
from torch import nn

from wlst import _core
from wlst.models.detector.api import Detections, DetectionTarget, DetectorBatch
from wlst.models.detector.config import AnchorHeadConfig, PointPillarsConfig
from wlst.models.detector.dsnorm import convert_to_dsnorm
from wlst.models.detector.losses import (
    apply_direction,
    decode_residual,
    direction_target,
    encode_residual,
    sigmoid_focal_loss,
    sin_difference,
)
from wlst.models.detector.pillars import BEVBackbone, PillarEncoder, _init_bias
from wlst.models.detector.postprocess import boxes_to_numpy, nms_bev, postprocess
from wlst.models.detector.refine import RefineHead, frame_seed, jitter_boxes, refine_detections, refine_losses

__all__ = ["AnchorAssignment", "AnchorHead", "PointPillars", "assign_anchors", "split_targets_by_range"]


@dataclass(frozen=True)
class AnchorAssignment:
    """Anchor labels of one frame.

    Attributes:
        labels: (K,) int64: 1 foreground, 0 background, -1 ignored.
        gt_index: (K,) int64 index into the target boxes of each foreground anchor (-1 else).
    """

    labels: npt.NDArray[np.int64]
    gt_index: npt.NDArray[np.int64]


def assign_anchors(anchors: npt.NDArray[np.float64], target: DetectionTarget, cfg: AnchorHeadConfig) -> AnchorAssignment:
    """ST3D-style triplet assignment of (K, 7) anchors to a target.

    * BEV IoU >= ``pos_iou`` with a target box, or being a target box's best anchor: foreground
      (assigned to the target box of highest IoU);
    * ``neg_iou <= IoU < pos_iou``: ignored; BEV IoU > ``ignore_iou`` with an ignore box and
      not foreground: ignored;
    * everything else: background.
    """
    k = len(anchors)
    labels = np.zeros(k, np.int64)
    gt_index = np.full(k, -1, np.int64)
    gts = target.boxes
    if len(gts):
        r, c, v = _core.iou_sparse_pairs(anchors, gts, "bev", 0.0)
        if len(r):
            # per anchor: best target (sort by IoU ascending so the last write wins)
            order = np.argsort(v, kind="stable")
            best_iou = np.zeros(k, np.float32)
            best_gt = np.full(k, -1, np.int64)
            best_iou[r[order]] = v[order]
            best_gt[r[order]] = c[order]
            labels[(best_iou >= cfg.neg_iou) & (best_iou < cfg.pos_iou)] = -1
            pos = best_iou >= cfg.pos_iou
            labels[pos] = 1
            gt_index[pos] = best_gt[pos]
            # per target: its best anchor(s) are foreground whatever their IoU
            gt_best = np.zeros(len(gts), np.float32)
            np.maximum.at(gt_best, c, v)
            tie = v >= gt_best[c] - 1e-6
            labels[r[tie]] = 1
            gt_index[r[tie]] = c[tie]
    if len(target.ignore_boxes):
        r, _, _ = _core.iou_sparse_pairs(anchors, target.ignore_boxes, "bev", cfg.ignore_iou)
        ign = r[labels[r] != 1]
        labels[ign] = -1
    return AnchorAssignment(labels, gt_index)


def split_targets_by_range(target: DetectionTarget, point_range: tuple[float, ...]) -> DetectionTarget:
    """Move target boxes whose BEV centre is outside ``point_range`` to the ignore boxes."""
    b = target.boxes
    inside = (b[:, 0] >= point_range[0]) & (b[:, 0] < point_range[3]) & \
             (b[:, 1] >= point_range[1]) & (b[:, 1] < point_range[4])
    if inside.all():
        return target
    return DetectionTarget(b[inside], np.concatenate([target.ignore_boxes, b[~inside]]))


class AnchorHead(nn.Module):
    """1x1-conv anchor head: per anchor cls / box residual / direction bins / IoU logits."""

    def __init__(self, cfg: AnchorHeadConfig, in_channels: int) -> None:
        super().__init__()
        self.cfg = cfg
        a = len(cfg.rotations)
        self.num_anchors = a
        self.conv_cls = nn.Conv2d(in_channels, a, 1)
        self.conv_box = nn.Conv2d(in_channels, a * 7, 1)
        self.conv_dir = nn.Conv2d(in_channels, a * cfg.num_dir_bins, 1)
        self.conv_iou = nn.Conv2d(in_channels, a, 1)
        _init_bias(self.conv_cls, -math.log((1 - 0.01) / 0.01))
        nn.init.normal_(self.conv_box.weight, std=0.001)
        _init_bias(self.conv_box, 0.0)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(B, C, H, W) -> cls (B, K), box (B, K, 7), dir (B, K, bins), iou (B, K), K = H W A,
        ordered (row y, column x, anchor).

        The four 1x1 convolutions run as one linear map over the channels-last features (one
        matrix product instead of four im2col convolutions; the parameters stay the four
        convolutions')."""
        b = x.shape[0]
        convs = (self.conv_cls, self.conv_box, self.conv_dir, self.conv_iou)
        weight = torch.cat([c.weight for c in convs]).flatten(1)
        bias = torch.cat([c.bias for c in convs if c.bias is not None])
        y = nn.functional.linear(x.permute(0, 2, 3, 1), weight, bias)
        a, bins = self.num_anchors, self.cfg.num_dir_bins
        cls, box, d, iou = y.split([a, 7 * a, bins * a, a], dim=3)
        return cls.reshape(b, -1), box.reshape(b, -1, 7), d.reshape(b, -1, bins), iou.reshape(b, -1)


class PointPillars(nn.Module):
    """The anchor-based pillar detector; implements :class:`~wlst.models.detector.api.Detector`.

    ``forward(batch)`` is :meth:`loss` (so that ``DistributedDataParallel`` can wrap the model);
    run :meth:`predict` under ``model.eval()`` (see
    :func:`~wlst.models.detector.train.predict_frames`).
    """

    def __init__(self, cfg: PointPillarsConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg = cfg or PointPillarsConfig.small()
        self.encoder = PillarEncoder(cfg.pillars)
        self.backbone = BEVBackbone(cfg.backbone, cfg.pillars.out_channels)
        self.head = AnchorHead(cfg.head, self.backbone.out_channels)
        #: the optional second stage (None unless ``cfg.refine`` is set)
        self.refine_head = RefineHead(cfg.refine) if cfg.refine is not None else None
        self._anchor_cache: dict[tuple[int, int], npt.NDArray[np.float64]] = {}
        if cfg.dsnorm:
            convert_to_dsnorm(self)

    # --- anchors --------------------------------------------------------------------------
    def anchors(self, h: int, w: int) -> npt.NDArray[np.float64]:
        """(h * w * A, 7) float64 anchors of an (h, w) head feature map (row y, column x, anchor)."""
        key = (h, w)
        if key not in self._anchor_cache:
            p = self.cfg.pillars
            s = self.cfg.backbone.out_stride
            cx = p.point_range[0] + (np.arange(w) + 0.5) * p.pillar_size[0] * s
            cy = p.point_range[1] + (np.arange(h) + 0.5) * p.pillar_size[1] * s
            rot = np.asarray(self.cfg.head.rotations, np.float64)
            yy, xx, rr = np.meshgrid(cy, cx, rot, indexing="ij")
            a = np.empty(yy.shape + (7,))
            a[..., 0], a[..., 1], a[..., 2] = xx, yy, self.cfg.head.anchor_z
            a[..., 3:6] = self.cfg.head.anchor_size
            a[..., 6] = rr
            self._anchor_cache[key] = a.reshape(-1, 7)
        return self._anchor_cache[key]

    def _raw(self, batch: DetectorBatch) -> tuple[torch.Tensor, ...]:
        feat = self.backbone(self.encoder(batch.points))
        # losses and box decoding run in float32 even when the network runs under autocast
        cls, box, d, iou = (t.float() for t in self.head(feat))
        anchors = torch.from_numpy(self.anchors(feat.shape[2], feat.shape[3])).to(device=feat.device, dtype=torch.float32)
        return cls, box, d, iou, anchors

    # --- training step --------------------------------------------------------------------
    def forward(self, batch: DetectorBatch, part_weights: tuple[float, float, float] | None = None
                ) -> dict[str, torch.Tensor]:
        """Same as :meth:`loss`."""
        return self.loss(batch, part_weights)

    def loss(self, batch: DetectorBatch, part_weights: tuple[float, float, float] | None = None
             ) -> dict[str, torch.Tensor]:
        """Scalar losses of a labelled batch: ``loss`` (total), ``cls``, ``box``, ``dir``, ``iou``,
        and ``num_pos`` (foreground anchors, detached, for logging).

        ``part_weights`` = (w_cls, w_box, w_quality) scale the total's three groups on top of the
        head's weights: classification; box regression with the direction classifier; the IoU
        branch together with the second stage's losses (ST3D++'s ``SEP_LOSS_WEIGHTS`` = RPN cls,
        RPN box incl. direction, RoI head; the IoU branch is SECOND-IoU's IoU head here). None:
        all 1 (the total is computed exactly as without the argument)."""
        hc = self.cfg.head
        cls, box, d, iou, anchors = self._raw(batch)
        anchors_np = anchors.detach().double().cpu().numpy()
        dev = cls.device
        labels, gts, gt_rows, in_range = [], [], [], []
        for b, t in enumerate(batch.targets):
            t = split_targets_by_range(t, self.cfg.pillars.point_range)
            in_range.append(t)
            asg = assign_anchors(anchors_np, t, hc)
            labels.append(torch.from_numpy(asg.labels))
            pos = asg.labels == 1
            gts.append(torch.from_numpy(t.boxes[asg.gt_index[pos]]).float() if pos.any() else torch.zeros(0, 7))
            gt_rows.append((b, np.nonzero(pos)[0], asg.gt_index[pos], t.boxes))
        lab = torch.stack(labels).to(dev)
        valid = lab >= 0
        posm = lab == 1
        num_pos = posm.sum().clamp_min(1).to(cls.dtype)
        cls_t = posm.to(cls.dtype)
        l_cls = (sigmoid_focal_loss(cls, cls_t, hc.focal_alpha, hc.focal_gamma) * valid).sum() / num_pos

        b_idx = torch.cat([torch.full((len(r[1]),), r[0], dtype=torch.long) for r in gt_rows]).to(dev)
        a_idx = torch.cat([torch.from_numpy(r[1]) for r in gt_rows]).long().to(dev)
        gt = torch.cat(gts).to(dev)
        if len(a_idx):
            anc = anchors[a_idx]
            pred = box[b_idx, a_idx]
            tgt = encode_residual(gt, anc)
            p_s, t_s = sin_difference(pred, tgt)
            w = torch.tensor(hc.code_weights, dtype=pred.dtype, device=dev)
            l_box = (F.smooth_l1_loss(p_s, t_s, reduction="none", beta=1.0 / 9.0) * w).sum() / num_pos
            dir_t = direction_target(gt[:, 6], hc.dir_offset, hc.num_dir_bins)
            l_dir = F.cross_entropy(d[b_idx, a_idx], dir_t, reduction="sum") / num_pos
            with torch.no_grad():
                dec = decode_residual(pred.detach(), anc).double().cpu().numpy()
                dec[:, 3:6] = np.maximum(dec[:, 3:6], 1e-3)
                iou_t = np.empty(len(dec), np.float32)
                start = 0
                for _, rows, gidx, tb in gt_rows:
                    n = len(rows)
                    if n:
                        m = _core.iou_3d(dec[start:start + n], tb)
                        iou_t[start:start + n] = m[np.arange(n), gidx]
                    start += n
            iou_tt = torch.from_numpy(iou_t).to(dev, iou.dtype)
            l_iou = F.binary_cross_entropy_with_logits(iou[b_idx, a_idx], iou_tt, reduction="sum") / num_pos
        else:
            zero = box.sum() * 0.0 + d.sum() * 0.0 + iou.sum() * 0.0
            l_box = l_dir = l_iou = zero
        if part_weights is None:
            total = hc.cls_weight * l_cls + hc.box_weight * l_box + hc.dir_weight * l_dir + hc.iou_weight * l_iou
        else:
            w_cls, w_box, w_q = part_weights
            total = w_cls * hc.cls_weight * l_cls + w_box * (hc.box_weight * l_box + hc.dir_weight * l_dir) + \
                w_q * hc.iou_weight * l_iou
        out = {"cls": l_cls.detach(), "box": l_box.detach(), "dir": l_dir.detach(),
               "iou": l_iou.detach(), "num_pos": posm.sum().detach().to(cls.dtype)}
        if self.refine_head is not None:
            rc = self.refine_head.cfg
            rois = self._train_rois(batch, in_range, cls, box, d, anchors)
            rl = refine_losses(self.refine_head, batch.points, rois, in_range)
            if part_weights is None:
                total = total + rc.box_weight * rl["refine_box"] + rc.iou_weight * rl["refine_iou"]
            else:
                total = total + part_weights[2] * (rc.box_weight * rl["refine_box"] + rc.iou_weight * rl["refine_iou"])
            out.update({k: v.detach() for k, v in rl.items()})
        return {"loss": total, **out}

    def _decode(self, box: torch.Tensor, dir_logits: torch.Tensor, anchors: torch.Tensor) -> torch.Tensor:
        """(K, 7) boxes of ``anchors`` with their regressed residuals ``box`` (K, 7), the
        heading's direction taken from the direction classifier's (K, bins) logits."""
        hc = self.cfg.head
        dec = decode_residual(box, anchors)
        dec[:, 6] = apply_direction(dec[:, 6], dir_logits.argmax(-1), hc.dir_offset, hc.num_dir_bins)
        return dec

    def _train_rois(self, batch: DetectorBatch, targets: list[DetectionTarget], cls: torch.Tensor,
                    box: torch.Tensor, d: torch.Tensor, anchors: torch.Tensor) -> list[npt.NDArray[np.float64]]:
        """Per frame the second stage's (M_i, 7) training ROIs: the first stage's detached best
        boxes (top ``train_pre_nms`` anchors by classification, NMS at ``train_nms_iou``, at most
        ``train_rois`` kept) plus ``gt_copies`` jittered copies of every target box."""
        assert self.refine_head is not None
        rc = self.refine_head.cfg
        out = []
        for b, t in enumerate(targets):
            parts = []
            if rc.train_rois:
                with torch.no_grad():
                    top = torch.topk(cls[b].detach(), min(rc.train_pre_nms, cls.shape[1])).indices
                    bb = boxes_to_numpy(self._decode(box[b, top].detach(), d[b, top], anchors[top]))
                    score = torch.sigmoid(cls[b, top]).float().cpu().numpy()
                parts.append(bb[nms_bev(bb, score, rc.train_nms_iou, rc.train_rois)])
            if rc.gt_copies and len(t.boxes):
                rng = np.random.default_rng(frame_seed(batch.points[b]))
                parts.append(jitter_boxes(t.boxes, rc.gt_copies, rc, rng))
            out.append(np.concatenate(parts) if parts else np.zeros((0, 7)))
        return out

    # --- evaluation step ------------------------------------------------------------------
    @torch.no_grad()
    def predict(self, batch: DetectorBatch) -> list[Detections]:
        """Per frame, its detections after score threshold, top-k and rotated NMS; with the
        second stage enabled, those refined (:func:`~wlst.models.detector.refine.refine_detections`)."""
        dets = self.predict_rois(batch)
        if self.refine_head is None:
            return dets
        return refine_detections(self.refine_head, batch.points, dets, self.cfg.post)

    @torch.no_grad()
    def predict_rois(self, batch: DetectorBatch) -> list[Detections]:
        """The first stage's detections (score threshold, top-k, rotated NMS): the final
        detections of the single-stage detector, the ROIs of the second stage.

        With ``post.score_mode == "hybrid"`` and the second stage, the ROIs are ranked by the
        classification probability alone (as SECOND-IoU ranks its RPN proposals); the hybrid
        score is the second stage's, on its refined IoU: the first stage's IoU branch is
        trained on foreground anchors only, so on background it is uncalibrated, and ranking
        ROIs by ``0.9 iou + 0.1 cls`` let such boxes win the NMS (BEV recall @0.5 of the
        tiny test detector 0.96 -> 0.71)."""
        cls, box, d, iou, anchors = self._raw(batch)
        post = self.cfg.post
        if self.refine_head is not None and post.score_mode == "hybrid":
            post = replace(post, score_mode="product", score_iou_weight=0.0)
        out = []
        for b in range(len(batch)):
            prob = torch.sigmoid(cls[b])
            keep = torch.nonzero(prob >= post.score_thresh).squeeze(1)
            dec = self._decode(box[b, keep], d[b, keep], anchors[keep])
            out.append(postprocess(dec, prob[keep], torch.sigmoid(iou[b, keep]), post))
        return out
