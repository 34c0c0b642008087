"""Typed configuration of the autolabeler (model, source training, target fine-tuning).

Values follow the paper's appendix and ``docs/REFERENCE.md`` (Autolabeler section); every
field says where its default comes from. Configs round-trip through JSON with
:func:`wlst.config.to_dict` / :func:`wlst.config.from_dict` and accept ``--set`` overrides
(:func:`wlst.config.apply_overrides`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from wlst.config import FieldError, check_bool, check_choice, check_int, check_interval, check_number

__all__ = [
    "AutolabelerConfig",
    "AutolabelerTrainConfig",
    "FinetuneConfig",
    "StageLossWeights",
    "TEMPLATES_LWH",
]

#: Size templates (length, width, height) in metres, from the paper's appendix.
TEMPLATES_LWH: tuple[tuple[float, float, float], ...] = ((3.9, 1.6, 1.56), (4.7, 2.1, 1.7), (10.0, 2.6, 3.2))


@dataclass(frozen=True)
class StageLossWeights:
    """Weights of one cascade stage's box loss ``L_box_i`` (appendix: ``w_{j,i}``).

    ``L_box_i = centre * L_centre + heading_cls * L_h-cls + heading_reg * L_h-reg
    + size_cls * L_s-cls + size_reg * L_s-reg``.
    ``centre`` (Huber, delta 2, on the centre distance) is not written in the paper's formula
    but in Frustum PointNets' losses that the paper adopts (REFERENCE.md). Frustum PointNets'
    corner loss is not used: the paper's formula has none.
    """

    centre: float = 1.0
    heading_cls: float = 1.0
    heading_reg: float = 1.0
    size_cls: float = 1.0
    size_reg: float = 1.0

    def __post_init__(self) -> None:
        for name in ("centre", "heading_cls", "heading_reg", "size_cls", "size_reg"):
            check_number(self, name, 0)


@dataclass(frozen=True)
class AutolabelerTrainConfig:
    """Source pre-training (:meth:`Autolabeler.fit`).

    Attributes:
        seg_epochs: epochs of the segmentation phase (the paper pre-trains 100 epochs).
        box_epochs: epochs of the box-net phase (segmentation frozen), 100 in the paper.
        batch_size: frustums per step (REFERENCE: 128).
        lr: Adam learning rate (paper: 1e-3).
        weight_decay: Adam weight decay (REFERENCE: 1e-4).
        lr_decay: factor applied every ``lr_decay_every`` epochs (REFERENCE: 0.7 every 5).
        lr_decay_every: epochs between decays.
        lr_floor: lower bound of the learning rate (REFERENCE: 1e-5).
        object_scale_range: random object scaling per source frustum: the object (points in
            its 3D box and the box) is scaled about its bottom centre by ``U(lo, hi)``;
            ``(1, 1)`` disables it. The default is the REFERENCE ROS range of Waymo->KITTI.
        object_scale_per_axis: draw the scaling factor for length, width and height apart
            (default False: one factor, as the paper's ROS, which keeps the source's box
            proportions: measured, the autolabeler then infers a car's height from its
            footprint with the source's proportions, ``docs/demo-results.md``).
        box2d_jitter: each 2D box edge moves by ``U(-j, j)`` times the box width (x edges) or
            height (y edges) before frustum extraction; 0 disables it.
        min_box2d_height: source 2D boxes lower than this (pixels) are not trained on
            (REFERENCE: Waymo boxes under 20 px dropped).
        min_object_points: source frustums whose 3D box holds fewer points are skipped (the
            source has 3D labels, so this leaks nothing; never applied to target frames).
        frames_per_chunk: frames whose frustums are extracted and shuffled together; bounds the
            memory (no dataset-wide frustum cache).
        seed: seed of sampling, augmentation, shuffling and dropout (per epoch, so resuming at
            an epoch boundary reproduces an uninterrupted run).
        progress: show tqdm progress bars.
    """

    seg_epochs: int = 100
    box_epochs: int = 100
    batch_size: int = 128
    lr: float = 1e-3
    weight_decay: float = 1e-4
    lr_decay: float = 0.7
    lr_decay_every: int = 5
    lr_floor: float = 1e-5
    object_scale_range: tuple[float, float] = (0.7, 0.95)
    object_scale_per_axis: bool = False
    box2d_jitter: float = 0.05
    min_box2d_height: float = 20.0
    min_object_points: int = 1
    frames_per_chunk: int = 64
    seed: int = 0
    progress: bool = True

    def __post_init__(self) -> None:
        check_int(self, "seg_epochs", 0)
        check_int(self, "box_epochs", 0)
        check_int(self, "batch_size", 2)  # batch normalisation
        check_number(self, "lr", 0, lo_open=True)
        check_number(self, "weight_decay", 0)
        check_number(self, "lr_decay", 0, 1, lo_open=True)
        check_int(self, "lr_decay_every", 1)
        check_number(self, "lr_floor", 0)
        check_interval(self, "object_scale_range", 0, lo_open=True)
        check_bool(self, "object_scale_per_axis")
        check_number(self, "box2d_jitter", 0, 0.5, hi_open=True)
        check_number(self, "min_box2d_height", 0)
        check_int(self, "min_object_points", 0)
        check_int(self, "frames_per_chunk", 1)
        check_int(self, "seed", 0, 2**32 - 1)
        check_bool(self, "progress")


@dataclass(frozen=True)
class FinetuneConfig:
    """Target re-training on pseudo-labels (:meth:`Autolabeler.finetune`).

    Attributes:
        seg_epochs: epochs of the segmentation refresh (REFERENCE: "a few", lr 1e-4).
        seg_lr: learning rate of the refresh.
        seg_min_score: a pseudo box is "confident" (its points become foreground labels of the
            refresh) when its score is >= this (the released code's threshold, 0.6).
        seg_ignore_margin: points outside a pseudo box but within this many metres of it
            (the box grown on every side) are ignored by the refresh's loss (label -1), as
            PointRCNN ignores a 0.2 m band around its boxes, so that a pseudo box a little
            too small does not teach the segmentation that the object's roof, wheels and
            ends are background. 0 (the default, the release's rule) turns the band off; on
            the full demo profile 0.2 m did not change WLST's outcome (``docs/demo-results.md``).
        freeze_batchnorm: re-train with every batch norm in evaluation mode: normalised with
            the running statistics of the source training, which stay as they are (scales and
            shifts still train), as detectors are often fine-tuned on small data (detectron2's
            ``FrozenBatchNorm``). Off by default: it removes the dip of the first fine-tuning
            epoch (on the full demo profile's round-0 fused labels R @0.7 of all its target boxes
            after 1 + 1 epochs 35.5 % instead of 14.5 %) but keeps the IoU head's source
            calibration, so more over-confident boxes pass the fusion's threshold, and WLST on
            the full demo profile ends no better (45.82 / 42.00 AP_3D with 1 + 1 / 2 + 5 epochs
            against 44.41 with training-mode batch norms and 2 + 5; ``docs/demo-results.md``).
        box_epochs: epochs of box-net re-training per call.
        box_lr: Adam learning rate of the box nets (the caller may pass a per-round value, e.g.
            a one-cycle schedule's). 1e-4, not the paper's peak 1e-3: a fresh Adam at a
            constant 1e-3 degraded a converged source model on ``waymo_like -> kitti_like``
            even with near-ground-truth targets (R@0.7 41 -> 20 on held-out frames), 1e-4
            improved it (41 -> 54).
        match_iou2d: a 2D box is matched to the pseudo box whose projected bounding rectangle
            has the highest IoU with it, if that IoU is >= this (one-to-one, greedy).
        batch_size, weight_decay, box2d_jitter, frames_per_chunk, seed, progress: as in
            :class:`AutolabelerTrainConfig`; object scaling is not applied on the target.
    """

    seg_epochs: int = 2
    seg_lr: float = 1e-4
    seg_min_score: float = 0.6
    seg_ignore_margin: float = 0.0
    freeze_batchnorm: bool = False
    box_epochs: int = 5
    box_lr: float = 1e-4
    match_iou2d: float = 0.5
    batch_size: int = 128
    weight_decay: float = 1e-4
    box2d_jitter: float = 0.05
    frames_per_chunk: int = 64
    seed: int = 0
    progress: bool = True

    def __post_init__(self) -> None:
        check_int(self, "seg_epochs", 0)
        check_number(self, "seg_lr", 0, lo_open=True)
        check_number(self, "seg_min_score", 0, 1)
        check_number(self, "seg_ignore_margin", 0)
        check_bool(self, "freeze_batchnorm")
        check_int(self, "box_epochs", 0)
        check_number(self, "box_lr", 0, lo_open=True)
        check_number(self, "match_iou2d", 0, 1)
        check_int(self, "batch_size", 2)  # batch normalisation
        check_number(self, "weight_decay", 0)
        check_number(self, "box2d_jitter", 0, 0.5, hi_open=True)
        check_int(self, "frames_per_chunk", 1)
        check_int(self, "seed", 0, 2**32 - 1)
        check_bool(self, "progress")


@dataclass(frozen=True)
class AutolabelerConfig:
    """The autolabeler model and its default training schedules.

    Attributes:
        num_points: points sampled per frustum (REFERENCE: 2048; with replacement when fewer).
        num_mask_points: points gathered from the predicted foreground for the box nets (1024).
        frustum_transform: rotate each frustum about z so the ray through its 2D box centre
            points along +x (component analysis switch 1).
        mask_transform: subtract the foreground centroid before the first box net and add it
            back to its centre (switch 2).
        absolute_z: the box nets see the object points' height in the unified LiDAR frame
            (ground near z = 0, ``wlst.calib``) instead of relative to the masked centroid
            (stage 1) or the first box's centre (stage 2), and predict the centre's z in that
            frame; x and y are transformed as usual. Not in the paper: with the centroid
            removed the nets no longer know where the ground is, and the masked points'
            lowest return (wheels, sills, occlusion) is a poor guide to a car's bottom, so
            they take the height from the source's proportions. Off by default: on the
            full demo profile it made the target boxes' height error -0.11 m instead of -0.19 m
            but their recall @0.7 21 % instead of 27 % (``docs/demo-results.md``).
        cascade: run the second box net in the first box's frame (switch 3); off = one stage.
        use_rgb: append the pixel colour (3 channels in [0, 1]) of each point's projection
            (off by default; the released code uses it). Frames without an image get zeros.
        classes: 2D-box class names that get a frustum (others are ignored).
        min_depth: frustum near plane (metres along the camera's depth).
        ray_depth: depth at which the 2D box centre is back-projected to define the ray.
        num_heading_bins: heading classes (12).
        templates: size templates (l, w, h), metres.
        stage1, stage2: loss weights of the two box nets (appendix values).
        box_weight: ``w`` in ``L = L_iou + w (L_box_1 + L_box_2)`` (2).
        iou_weight: weight of the IoU-head BCE (1).
        dropout: dropout before the last segmentation layer (0.5).
        inference_batch_size: frustums of ``num_points`` rows per forward pass in
            :meth:`Autolabeler.label_frames` (frustums with fewer distinct points share larger
            batches with the same row budget; 64 x 2048 rows take ~0.5 GB in float32).
        inference_precision: dtype of labelling: ``"float32"``, ``"bfloat16"``, or ``"auto"``
            = bfloat16 on a CPU with native bf16 dot products (AVX512-BF16 or AMX), else
            float32. On ``waymo_like -> kitti_like`` bf16 labels had the same quality as float32
            (mean IoU 0.591 both, R@0.7 42.7 vs 42.2) at half the time; the boxes differ by a
            few millimetres (median), rarely more where a bin or mask decision flips.
        seed: seed of the per-frame point sampling at inference (deterministic labels).
        train, finetune: default schedules.
        kind: which autolabeler the self-training framework builds
            (``wlst.selftrain.context.AUTOLABELER_KINDS``): ``"frustum_pointnet"`` (this
            model, the default); the other fields configure this kind only.
    """

    num_points: int = 2048
    num_mask_points: int = 1024
    frustum_transform: bool = True
    mask_transform: bool = True
    absolute_z: bool = False
    cascade: bool = True
    use_rgb: bool = False
    classes: tuple[str, ...] = ("Car",)
    min_depth: float = 0.5
    ray_depth: float = 100.0
    num_heading_bins: int = 12
    templates: tuple[tuple[float, float, float], ...] = TEMPLATES_LWH
    stage1: StageLossWeights = field(default_factory=StageLossWeights)
    stage2: StageLossWeights = field(
        default_factory=lambda: StageLossWeights(heading_cls=0.1, heading_reg=1.0, size_cls=0.1, size_reg=1.0)
    )
    box_weight: float = 2.0
    iou_weight: float = 1.0
    dropout: float = 0.5
    inference_batch_size: int = 64
    inference_precision: Literal["auto", "float32", "bfloat16"] = "auto"
    seed: int = 0
    train: AutolabelerTrainConfig = field(default_factory=AutolabelerTrainConfig)
    finetune: FinetuneConfig = field(default_factory=FinetuneConfig)
    kind: str = "frustum_pointnet"

    def __post_init__(self) -> None:
        check_int(self, "num_points", 1)
        check_int(self, "num_mask_points", 1)
        for name in ("frustum_transform", "mask_transform", "absolute_z", "cascade", "use_rgb"):
            check_bool(self, name)
        if not self.classes or not all(isinstance(c, str) and c for c in self.classes):
            raise FieldError(type(self).__name__, "classes", f"must be one or more class names, got {self.classes!r}")
        check_number(self, "min_depth", 0)
        check_number(self, "ray_depth", 0, lo_open=True)
        check_int(self, "num_heading_bins", 1)
        if not self.templates or any(not isinstance(t, (tuple, list)) or len(t) != 3
                                     or not all(isinstance(x, (int, float)) and 0 < x < float("inf") for x in t)
                                     for t in self.templates):
            raise FieldError(type(self).__name__, "templates",
                             f"need one or more positive (l, w, h) triples, got {self.templates!r}")
        check_number(self, "box_weight", 0)
        check_number(self, "iou_weight", 0)
        check_number(self, "dropout", 0, 1, hi_open=True)
        check_int(self, "inference_batch_size", 1)
        check_choice(self, "inference_precision", ("auto", "float32", "bfloat16"))
        check_int(self, "seed", 0, 2**32 - 1)

    @property
    def in_channels(self) -> int:
        """Per-point input channels: xyz (+ rgb)."""
        return 6 if self.use_rgb else 3

    @property
    def box_dim(self) -> int:
        """Box-head outputs: 3 centre + 2 NH heading + 4 NS size (39 for 12 bins, 3 templates)."""
        return 3 + 2 * self.num_heading_bins + 4 * len(self.templates)
