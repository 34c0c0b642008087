"""The methods of the paper's tables as typed configs, and the experiment config that runs them.

Methods (:data:`METHODS`; each is a :class:`MethodConfig`, copy and edit with
``dataclasses.replace``, or pick another by name with ``--method``):

======================  ===============  ==================================================
name                    starts from      self-training
======================  ===============  ==================================================
source_only             ROS pre-training none: the pre-trained detector on the target
sn                      SN pre-training  none (statistical normalisation with the target's
                                         mean car size — a weak label: the mean, not boxes)
st3d                    ROS pre-training ST3D: triplet partition, memory ensemble + voting,
                                         curriculum data augmentation (CDA)
st3d_sn                 SN pre-training  ST3D
wlst                    ROS pre-training WLST: detector + autolabeler pseudo-labels fused by
                                         the consistency fusion; both models re-trained, CDA
oracle                  —                the detector trained on target ground truth
wlst_nms, wlst_bayesian,  ROS            WLST with another fusion (the paper's Tab. VI
wlst_clocs,                              ablation): NMS, Bayesian (ProbEn), CLOCs3D (trained
wlst_detector_only,                      on the source), detector-only, autolabeler-only
wlst_autolabeler_only
wlst_released           ROS pre-training WLST as in the authors' released code: fusion preset
                                         :meth:`ConsistencyFusionConfig.released`, pseudo-
                                         labels every 10 epochs, the autolabeler re-trained
                                         on its own boxes with confidence >= 0.6
wlst_fgr                ROS pre-training WLST with the FGR autolabeler (geometry, not
                                         trained; consistency fusion without autolabeler
                                         scores)
st3dpp                  ROS pre-training ST3D++: hybrid criterion, memory ensemble + voting,
                                         DSNorm, source-assisted training, CDA (the task's
                                         released ``*_ros_car`` settings)
st3dpp_sn               SN pre-training  ST3D++ with the ``*_sn_car`` settings
======================  ===============  ==================================================

Update intervals: WLST and its variants use ``selftrain.update_every`` (paper: 5, the task
settings' value and the default; the demo profiles scale it with their short schedules),
ST3D the task settings' interval for the detector (``st3d.update_every``; 2 for the built-in
detectors), ST3D++ its variant's (:mod:`wlst.selftrain.task_settings`).

The detector is swappable too (:class:`DetectorChoice`: PointPillars with an IoU branch, or
the centre-based CenterPillars), for the paper's detector-agnostic table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

from wlst.config import (
    FieldError,
    check_bool,
    check_choice,
    check_int,
    check_interval,
    check_number,
    check_numbers,
)
from wlst.errors import ConfigError
from wlst.fusion.consistency import ConsistencyFusionConfig
from wlst.models.autolabeler.config import AutolabelerConfig
from wlst.models.detector.config import CenterPillarsConfig, PointPillarsConfig
from wlst.models.detector.train import DetectorTrainConfig
from wlst.selftrain.names import ALL_METHODS, FUSIONS
from wlst.selftrain.st3d import ST3DConfig
from wlst.selftrain.task_settings import TaskSettings, settings_for

if TYPE_CHECKING:  # pragma: no cover
    from torch import nn

__all__ = [
    "ALL_METHODS",
    "DATA_FORMATS",
    "DataConfig",
    "DetectorChoice",
    "DetectorSchedule",
    "ExperimentConfig",
    "FusionName",
    "METHODS",
    "MethodConfig",
    "MethodName",
    "SelfTrainSchedule",
    "bf16_is_fast",
    "method_for",
    "ring_view_detector",
]

MethodName = Literal["source_only", "sn", "st3d", "st3d_sn", "wlst", "oracle"]
FusionName = Literal["consistency", "nms", "bayesian", "clocs", "detector_only", "autolabeler_only"]


@dataclass(frozen=True)
class MethodConfig:
    """One method of the comparison.

    Attributes:
        name: the method's key in results (``results.json`` ``methods[name]``) and in the run
            directory's state.
        init: the pre-trained detector it starts from: ``"plain"`` (source training with the
            world augmentations only: the papers' Source Only), ``"ros"`` (random object
            scaling), ``"sn"`` (statistical normalisation) or ``"none"`` (oracle: trained from
            scratch on the target's ground truth).
        selftrain: ``"none"``, ``"st3d"``, ``"st3dpp"``, ``"wlst"`` or ``"oracle"``.
        fusion: WLST's pseudo-label fusion.
        fusion_preset: consistency-fusion thresholds: the experiment's ``consistency``
            config (``"paper"``) or :meth:`ConsistencyFusionConfig.released`.
        autolabeler_labels: what the autolabeler is re-trained on in WLST: the ``"fused"``
            labels (paper) or its ``"own"`` boxes with confidence >= ``own_min_score``
            (released code).
        own_min_score: confidence threshold of ``autolabeler_labels="own"``.
        update_every: pseudo-label update interval in epochs; None: the schedule's.
        autolabeler_kind: WLST: the autolabeler (a ``context.AUTOLABELER_KINDS`` name, e.g.
            ``"fgr"``); None: the run's ``autolabeler.kind``.
        unlabelled_2d: WLST: what an object with a 2D box but no kept pseudo-label is for
            the detector's re-training: ``"ignore"`` (default: its autolabeler box becomes an
            ignore box, neither foreground nor background — the paper's Fig. 2(c): an object
            exists in the frustum of a false negative) or ``"background"`` (everything not in
            the fused set is background, the plain reading of training on L).
    """

    name: str
    init: Literal["plain", "ros", "sn", "none"]
    selftrain: Literal["none", "st3d", "st3dpp", "wlst", "oracle"]
    fusion: FusionName = "consistency"
    fusion_preset: Literal["paper", "released"] = "paper"
    autolabeler_labels: Literal["fused", "own"] = "fused"
    own_min_score: float = 0.6
    update_every: int | None = None
    unlabelled_2d: Literal["ignore", "background"] = "ignore"
    autolabeler_kind: str | None = None

    def __post_init__(self) -> None:
        check_choice(self, "init", ("plain", "ros", "sn", "none"))
        # the kinds and fusions are open registries (selftrain.adapt: register_method /
        # register_fusion): the graph resolves them before any work and names the known ones
        for name in ("selftrain", "fusion"):
            v = getattr(self, name)
            if not (isinstance(v, str) and v.isidentifier()):
                raise FieldError(type(self).__name__, name, f"must be a registered name, got {v!r}")
        check_choice(self, "fusion_preset", ("paper", "released"))
        check_choice(self, "autolabeler_labels", ("fused", "own"))
        check_number(self, "own_min_score", 0, 1)
        check_int(self, "update_every", 1, optional=True)
        check_choice(self, "unlabelled_2d", ("ignore", "background"))


def _methods() -> dict[str, MethodConfig]:
    out = {
        # Source Only "directly evaluates the source domain pre-trained model" (the paper; the
        # ST3D papers' Source Only rows have no ROS): ROS is where the self-training starts
        "source_only": MethodConfig("source_only", "plain", "none"),
        "sn": MethodConfig("sn", "sn", "none"),
        "st3d": MethodConfig("st3d", "ros", "st3d"),
        "st3d_sn": MethodConfig("st3d_sn", "sn", "st3d"),
        "wlst": MethodConfig("wlst", "ros", "wlst"),
        "oracle": MethodConfig("oracle", "none", "oracle"),
    }
    for fu in FUSIONS[1:]:
        out[f"wlst_{fu}"] = MethodConfig(f"wlst_{fu}", "ros", "wlst", fusion=fu)  # type: ignore[arg-type]
    out["wlst_background"] = MethodConfig("wlst_background", "ros", "wlst", unlabelled_2d="background")
    out["wlst_released"] = MethodConfig("wlst_released", "ros", "wlst", fusion_preset="released",
                                        autolabeler_labels="own", update_every=10)
    out["wlst_fgr"] = MethodConfig("wlst_fgr", "ros", "wlst", autolabeler_kind="fgr")
    out["st3dpp"] = MethodConfig("st3dpp", "ros", "st3dpp")
    out["st3dpp_sn"] = MethodConfig("st3dpp_sn", "sn", "st3dpp")
    out["source_only_ros"] = MethodConfig("source_only_ros", "ros", "none")
    return out


#: Every built-in method by name.
METHODS: dict[str, MethodConfig] = _methods()


def method_for(method: str, fusion: str | None = None) -> str:
    """The method name for ``--method M [--fusion F]``: ``wlst`` with a fusion other than the
    consistency fusion is ``wlst_<fusion>``; other methods take no fusion."""
    if method not in METHODS:
        raise ConfigError(f"unknown method {method!r}; known: {', '.join(METHODS)}")
    if fusion is None or fusion == "consistency":
        return method
    if fusion not in FUSIONS:
        raise ConfigError(f"unknown fusion {fusion!r}; known: {', '.join(FUSIONS)}")
    if method != "wlst":
        raise ConfigError(f"--fusion applies to --method wlst only, not {method!r}")
    return f"wlst_{fusion}"


@dataclass(frozen=True)
class SelfTrainSchedule:
    """Re-training on the target.

    Attributes:
        epochs: total self-training epochs (paper: 50).
        update_every: pseudo-labels are regenerated every this many epochs (paper: 5;
            released code: 10; ST3D: 4 for PV-RCNN, 2 for SECOND-IoU).
        lr: peak learning rate of the one-cycle envelope over all epochs (paper: Adam 1e-3).
            Each round trains with its own short one-cycle whose peak follows a cosine
            envelope from ``lr`` (first round) to ``lr / 10`` (last round).
        batch_size: frames per step.
        cda_epochs: curriculum milestones (epochs) where augmentation ranges widen.
        cda_factor: widening factor per milestone (x1.2 compounding).
        object_scaling / object_rotation / world_rotation / world_scaling: the base target
            augmentation ranges (REFERENCE: [0.95, 1.05], +-0.385 rad with p = 0.8,
            +-pi/4, [0.97, 1.03]) that CDA widens.
        autolabeler_seg_epochs / autolabeler_box_epochs: the autolabeler's re-training per
            round (segmentation refresh, then box nets): 2 + 5, the "few epochs" of the
            release (:class:`~wlst.models.autolabeler.FinetuneConfig`'s defaults). One box epoch
            is too few: the first fine-tuning epoch, with the batch norms moving to the target's
            statistics, makes the autolabeler worse before the next ones make it better (on the
            full demo profile's round-0 fused labels, R @0.7 of its target boxes 26.9 -> 14.5 % after
            1 + 1 epochs, -> 35.9 % after 2 + 5), and with 1 + 1 per round WLST's autolabeler
            and detector ran away together there (``docs/demo-results.md``).
        freeze_batchnorm: the detector's re-training keeps its batch norms in evaluation mode:
            they normalise with the pre-trained detector's running statistics, which stay as
            they are (scales and shifts still train; :attr:`~wlst.models.detector.train.
            DetectorTrainConfig.freeze_batchnorm`). In training mode a round of small target
            batches replaces those statistics, and the detector does not survive the change:
            re-estimated on the 60 target frames alone (no weight changed) the bench-long ROS
            detector falls from 59.26 to 2.01 AP_3D. One ST3D round from it (bench-long
            waymo-kitti, seeds 0-3; ``docs/demo-results.md``) on every ground-truth car:
            60.50 -> 69.75 AP_3D (mean) with the statistics frozen; on ST3D's pseudo-labels
            45.81 -> 53.37. Off: the released code's training-mode batch norms.
    """

    epochs: int = 50
    update_every: int = 5
    lr: float = 1e-3
    batch_size: int = 4
    cda_epochs: tuple[int, ...] = (10, 20, 30, 40)
    cda_factor: float = 1.2
    object_scaling: tuple[float, float] = (0.95, 1.05)
    object_rotation: float = 0.385
    object_rotation_p: float = 0.8
    world_rotation: float = 0.7853981633974483
    world_scaling: tuple[float, float] = (0.97, 1.03)
    autolabeler_seg_epochs: int = 2
    autolabeler_box_epochs: int = 5
    freeze_batchnorm: bool = True

    def __post_init__(self) -> None:
        check_int(self, "epochs", 1)
        check_int(self, "update_every", 1)
        check_number(self, "lr", 0, lo_open=True)
        check_int(self, "batch_size", 1)
        check_numbers(self, "cda_epochs", 0, integer=True)
        check_number(self, "cda_factor", 0, lo_open=True)
        check_interval(self, "object_scaling", 0, lo_open=True)
        check_number(self, "object_rotation", 0, math.pi)
        check_number(self, "object_rotation_p", 0, 1)
        check_number(self, "world_rotation", 0, math.pi)
        check_interval(self, "world_scaling", 0, lo_open=True)
        check_int(self, "autolabeler_seg_epochs", 0)
        check_int(self, "autolabeler_box_epochs", 0)
        check_bool(self, "freeze_batchnorm")

    def rounds_for(self, update_every: int | None = None) -> int:
        """Number of pseudo-label rounds with interval ``update_every`` (default: the
        schedule's); the last round may be shorter."""
        k = update_every or self.update_every
        return -(-self.epochs // k)

    @property
    def rounds(self) -> int:
        """Number of pseudo-label rounds."""
        return self.rounds_for()


#: Dataset formats a domain can have (:attr:`DataConfig.source_format`).
DATA_FORMATS = ("kitti", "waymo", "nuscenes")


@dataclass(frozen=True)
class DataConfig:
    """Where the source and target domains are and how to read and score them.

    Attributes:
        source_root / target_root: dataset folders (KITTI layout, the multi-camera
            Waymo-converter layout, or a nuScenes folder).
        source_format / target_format: ``"kitti"`` (:class:`wlst.data.KittiDataset`),
            ``"waymo"`` (:class:`wlst.data.WaymoKittiDataset`) or ``"nuscenes"`` (mmdet3d
            info JSON ``<root>/<split>.json`` / ``<root>/infos/<split>.json`` /
            ``<root>/infos/<split>/*.json`` read by :class:`wlst.data.NuScenesInfoDataset`,
            else the devkit tables ``<root>/<nuscenes_version>/`` read by
            :class:`wlst.data.NuScenesDataset`, the split's scenes from the devkit's
            ``create_splits_scenes``); see :func:`wlst.selftrain.context.open_reader`.
        nuscenes_version: the devkit tables of a ``"nuscenes"`` domain without info JSON.
        target_protocol: ``"kitti"`` (front-camera FoV, KITTI rules, moderate) or ``"ring"``.
        source_split / train_split / val_split: ``ImageSets`` names of the source training
            frames and of the target's training (weakly-labelled) and evaluation frames.
        max_source_frames / max_target_frames / max_val_frames: cap the frames used (0: all).
        fov_points_only: KITTI-format domains keep only the points inside the camera's field
            of view (OpenPCDet's ``FOV_POINTS_ONLY``, on in the KITTI configs ST3D and WLST
            train with). KITTI labels, and its 2D boxes, cover only objects in the image: with
            the whole scan, every car behind or beside the camera (three quarters of the
            points of the simulated ``kitti_like`` scans) is trained as background by the
            oracle and by WLST, whose pseudo-labels need a 2D box. Waymo-format domains keep
            their whole scan (their labels cover it). Measured on the full demo profile (README):
            with the crop the oracle is 5.2 AP_3D lower (cars at the image edge keep part of
            their points) and WLST 3.3 higher; the target stages run 40-50 % faster.
    """

    source_root: str
    target_root: str
    source_format: Literal["kitti", "waymo", "nuscenes"] = "waymo"
    target_format: Literal["kitti", "waymo", "nuscenes"] = "kitti"
    target_protocol: Literal["kitti", "ring"] = "kitti"
    source_split: str = "train"
    train_split: str = "train"
    val_split: str = "val"
    max_source_frames: int = 0
    max_target_frames: int = 0
    max_val_frames: int = 0
    fov_points_only: bool = True
    nuscenes_version: str = "v1.0-trainval"

    def __post_init__(self) -> None:
        for name in ("source_root", "target_root", "source_split", "train_split", "val_split", "nuscenes_version"):
            v = getattr(self, name)
            if not isinstance(v, str) or not v.strip():
                raise FieldError(type(self).__name__, name, f"must be a non-empty string, got {v!r}")
        for name in ("source_split", "train_split", "val_split"):
            if "/" in getattr(self, name) or getattr(self, name) in (".", ".."):
                raise FieldError(type(self).__name__, name, f"must be an ImageSets name, got {getattr(self, name)!r}")
        check_choice(self, "source_format", DATA_FORMATS)
        check_choice(self, "target_format", DATA_FORMATS)
        check_choice(self, "target_protocol", ("kitti", "ring"))
        for name in ("max_source_frames", "max_target_frames", "max_val_frames"):
            check_int(self, name, 0)
        check_bool(self, "fov_points_only")


@dataclass(frozen=True)
class DetectorSchedule:
    """Detector training settings of source pre-training and the oracle (and, for the fields
    :class:`SelfTrainSchedule` does not set, of target re-training).

    Attributes:
        epochs: passes over the data.
        batch_size: frames per step and process.
        lr: peak learning rate of the AdamW one-cycle schedule.
        weight_decay / grad_clip: AdamW decoupled weight decay, max gradient norm.
        flip / world_rotation / world_scaling: world augmentations (flip across the x axis with
            p = 0.5, rotation in +-``world_rotation`` rad, scaling in ``world_scaling``).
        bf16: bfloat16 autocast of training and inference; None (default): when it is fast
            here (:func:`bf16_is_fast`: a CUDA device, or a CPU with AVX512-BF16 / AMX).
        num_threads: ``torch.set_num_threads`` while training (None: leave as is).
        skip_empty: re-draw training samples without any box, as OpenPCDet does
            (:attr:`~wlst.models.detector.train.DetectorTrainConfig.skip_empty`); in
            self-training these are the frames the pseudo-labeller left empty.
    """

    epochs: int = 20
    batch_size: int = 4
    lr: float = 3e-3
    weight_decay: float = 0.01
    grad_clip: float = 10.0
    flip: bool = True
    world_rotation: float = math.pi / 4
    world_scaling: tuple[float, float] = (0.95, 1.05)
    bf16: bool | None = None
    num_threads: int | None = None
    skip_empty: bool = True

    def __post_init__(self) -> None:
        check_int(self, "epochs", 0)
        check_int(self, "batch_size", 1)
        check_number(self, "lr", 0, lo_open=True)
        check_number(self, "weight_decay", 0)
        check_number(self, "grad_clip", 0, lo_open=True)
        check_bool(self, "flip")
        check_number(self, "world_rotation", 0, math.pi)
        check_interval(self, "world_scaling", 0, lo_open=True)
        check_bool(self, "bf16", optional=True)
        check_int(self, "num_threads", 1, optional=True)
        check_bool(self, "skip_empty")

    def world_augmentations(self) -> tuple[Any, ...]:
        """The world augmentation steps (:mod:`wlst.data.augment`)."""
        from wlst.data.augment import RandomFlip, WorldRotation, WorldScaling

        steps: list[Any] = [RandomFlip()] if self.flip else []
        return (*steps, WorldRotation(self.world_rotation), WorldScaling(*self.world_scaling))

    def train_config(self, augment: Any, *, seed: int, progress: bool, epochs: int | None = None,
                     lr: float | None = None, batch_size: int | None = None,
                     freeze_batchnorm: bool = False) -> DetectorTrainConfig:
        """The :class:`DetectorTrainConfig` of one training call with pipeline ``augment``."""
        return DetectorTrainConfig(
            epochs=self.epochs if epochs is None else epochs, batch_size=batch_size or self.batch_size,
            lr=lr or self.lr, weight_decay=self.weight_decay, grad_clip=self.grad_clip, seed=seed,
            num_threads=self.num_threads, augment=augment, bf16=self.use_bf16(), skip_empty=self.skip_empty,
            freeze_batchnorm=freeze_batchnorm, progress=progress)

    def use_bf16(self) -> bool:
        """``bf16`` resolved for this machine."""
        return bf16_is_fast() if self.bf16 is None else bool(self.bf16)


def bf16_is_fast() -> bool:
    """Whether bfloat16 autocast speeds the detector up here: training on a CUDA device
    (:func:`wlst.train.distributed.default_device`), or on a CPU whose flags
    (``/proc/cpuinfo``) include ``avx512_bf16`` or ``amx_bf16`` (measured on such a CPU: 0.11 s
    instead of 0.18 s of CPU per training frame of the small PointPillars)."""
    from wlst.train import distributed as D

    if D.current().device.type == "cuda":
        return True
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    flags = set(line.split(":", 1)[1].split())
                    return bool(flags & {"avx512_bf16", "amx_bf16"})
    except OSError:
        pass
    return False


@dataclass(frozen=True)
class DetectorChoice:
    """Which detector every method uses (same for all methods of a run).

    Attributes:
        arch: ``"pointpillars"`` (anchor head with an IoU branch, the default),
            ``"centerpillars"`` (centre heat-map head with an IoU branch) or ``"openpcdet"``
            (an OpenPCDet model, e.g. PV-RCNN or SECOND-IoU, through
            :class:`~wlst.models.detector.openpcdet.OpenPCDetDetector`; needs ``pcdet``).
        pointpillars / centerpillars: the model configs (only the chosen one is used).
        openpcdet_cfg: ``arch = "openpcdet"``: the OpenPCDet model config YAML (e.g.
            ``OpenPCDet/tools/cfgs/kitti_models/pv_rcnn.yaml``).
        openpcdet_ckpt: optional OpenPCDet checkpoint (``.pth``) to start from.
        openpcdet_z_offset: metres added to z from wlst's unified frame into the model's
            (-1.6 for a model trained on raw KITTI; 0 with ST3D's ``SHIFT_COOR``).
    """

    arch: Literal["pointpillars", "centerpillars", "openpcdet"] = "pointpillars"
    pointpillars: PointPillarsConfig = field(default_factory=PointPillarsConfig.small)
    centerpillars: CenterPillarsConfig = field(default_factory=CenterPillarsConfig.small)
    openpcdet_cfg: str = ""
    openpcdet_ckpt: str = ""
    openpcdet_z_offset: float = 0.0

    def __post_init__(self) -> None:
        check_choice(self, "arch", ("pointpillars", "centerpillars", "openpcdet"))

    def build(self) -> nn.Module:
        """A freshly initialised detector (seed torch before calling for reproducibility)."""
        if self.arch == "pointpillars":
            from wlst.models.detector.pointpillars import PointPillars

            return PointPillars(self.pointpillars)
        if self.arch == "centerpillars":
            from wlst.models.detector.centerpoint import CenterPillars

            return CenterPillars(self.centerpillars)
        raise ConfigError(f"DetectorChoice.arch: unknown {self.arch!r}")

    @property
    def point_range(self) -> tuple[float, ...]:
        """(x_min, y_min, z_min, x_max, y_max, z_max) of the chosen detector."""
        m = self.pointpillars if self.arch == "pointpillars" else self.centerpillars
        return tuple(m.pillars.point_range)


@dataclass(frozen=True)
class ExperimentConfig:
    """Everything one comparison run needs (serialised as the run's ``config.json``).

    Attributes:
        data: the two domains.
        detector: the detector (architecture and model config).
        pretrain: detector training schedule of source pre-training and the oracle.
        ros_range: random object scaling on the source (REFERENCE: Waymo->KITTI (0.7, 0.95)).
        sn_delta: SN size delta (dl, dw, dh) metres; None: target mean car size - source mean
            car size, the target mean from its label statistics (the one weak statistic SN
            uses; computed once and logged).
        autolabeler: the autolabeler's model and schedules.
        selftrain: re-training schedule.
        st3d: ST3D thresholds and memory settings.
        consistency: consistency fusion thresholds and variants.
        task: the task's name in tables (default ``"<source folder>-><target folder>"``).
        task_settings: the paper task whose settings the run uses
            (:func:`wlst.selftrain.task_settings.settings_for`: ``"waymo-kitti"``,
            ``"nuscenes-kitti"``, ``"waymo-nuscenes"``). The CLI and ``wlst demo`` copy its
            ROS range, ST3D thresholds and interval and the autolabeler's object scaling into
            this config before the ``--set`` overrides (:mod:`wlst.selftrain.task_config`).
        task_table: the resolved settings of ``task_settings`` (written to ``config.json``;
            ST3D++ reads its variants here, override with ``--set task_table.<key>=...``);
            None: :func:`settings_for` of ``task_settings``.
        quality_iou: 3D IoU of the pseudo-label recall / precision analysis (paper: 0.7).
        export_kitti: also write every pseudo-label round as KITTI label files
            (``pseudo_labels/<method>/kitti/round_XXX/<frame>.txt``).
        bev_figures: write a BEV figure of the pseudo-labels of one frame per round.
        methods: the methods to run, in order (not part of a run's identity: another method
            may be run later in the same run directory).
        seed: global seed.
    """

    data: DataConfig
    detector: DetectorChoice = field(default_factory=DetectorChoice)
    pretrain: DetectorSchedule = field(default_factory=DetectorSchedule)
    ros_range: tuple[float, float] = (0.7, 0.95)
    sn_delta: tuple[float, float, float] | None = None
    autolabeler: AutolabelerConfig = field(default_factory=AutolabelerConfig)
    selftrain: SelfTrainSchedule = field(default_factory=SelfTrainSchedule)
    st3d: ST3DConfig = field(default_factory=ST3DConfig)
    consistency: ConsistencyFusionConfig = field(default_factory=ConsistencyFusionConfig)
    task: str = ""
    task_settings: str = "waymo-kitti"
    task_table: TaskSettings | None = None
    quality_iou: float = 0.7
    export_kitti: bool = False
    bev_figures: bool = True
    methods: tuple[str, ...] = ALL_METHODS
    seed: int = 0

    def __post_init__(self) -> None:
        unknown = [m for m in self.methods if m not in METHODS]
        if unknown:
            raise FieldError(type(self).__name__, "methods", f"unknown {unknown}; known: {list(METHODS)}")
        check_interval(self, "ros_range", 0, lo_open=True)
        check_numbers(self, "sn_delta", size=3, optional=True)
        if not isinstance(self.task, str) or len(self.task) > 200 or not self.task.isprintable():
            raise FieldError(type(self).__name__, "task",
                             f"must be a one-line name (at most 200 characters), got {self.task!r}")
        try:
            name = settings_for(self.task_settings).name if isinstance(self.task_settings, str) else None
        except ConfigError as e:
            raise FieldError(type(self).__name__, "task_settings", str(e)) from None
        if name is None:
            raise FieldError(type(self).__name__, "task_settings", f"must be a task name, got {self.task_settings!r}")
        object.__setattr__(self, "task_settings", name)  # the canonical name ("W->K" -> "waymo-kitti")
        if self.task_table is not None and self.task_table.name != name:
            raise FieldError(type(self).__name__, "task_table",
                             f"holds the settings of {self.task_table.name!r}, not of task_settings {name!r}")
        check_number(self, "quality_iou", 0, 1, lo_open=True)
        check_bool(self, "export_kitti")
        check_bool(self, "bev_figures")
        check_int(self, "seed", 0, 2**32 - 1)

    def method(self, name: str) -> MethodConfig:
        """The config of method ``name``."""
        try:
            return METHODS[name]
        except KeyError:
            raise ConfigError(f"unknown method {name!r}; known: {', '.join(METHODS)}") from None

    def settings(self) -> TaskSettings:
        """The task settings of the run: :attr:`task_table`, else those of :attr:`task_settings`."""
        return self.task_table if self.task_table is not None else settings_for(self.task_settings)

    def consistency_for(self, m: MethodConfig) -> ConsistencyFusionConfig:
        """The consistency-fusion thresholds method ``m`` uses."""
        return ConsistencyFusionConfig.released() if m.fusion_preset == "released" else self.consistency


def ring_view_detector(cfg: ExperimentConfig,
                       point_range: tuple[float, float, float, float, float, float] | None = None) -> ExperimentConfig:
    """``cfg`` with a 360-degree detector when its target is scored ring-view
    (``data.target_protocol == "ring"``) and its detector sees only the front (``x_min >= 0``,
    e.g. the ``small`` presets): the same networks and pillar size over ``point_range``
    (``(x_min, y_min, z_min, x_max, y_max, z_max)`` metres, LiDAR frame; default the paper's
    range :data:`~wlst.models.detector.config.PAPER_RANGE`, [-75.2, 75.2] m in x and y,
    [-2, 4] m in z). Otherwise ``cfg`` unchanged. (A ring target's ground truth surrounds the
    car, and ``ring_eval`` scores the detector's whole range.)"""
    from dataclasses import replace

    from wlst.models.detector.config import PAPER_RANGE

    d = cfg.detector
    if cfg.data.target_protocol != "ring" or d.arch == "openpcdet" or d.point_range[0] < 0:
        return cfg
    rng = PAPER_RANGE if point_range is None else tuple(float(v) for v in point_range)

    def widen(m: Any) -> Any:
        return replace(m, pillars=replace(m.pillars, point_range=rng))

    return replace(cfg, detector=replace(d, pointpillars=widen(d.pointpillars), centerpillars=widen(d.centerpillars)))
