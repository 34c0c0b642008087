"""Training and inference loops for any :class:`~wlst.models.detector.api.Detector` that is a
``torch.nn.Module``.

:func:`train_detector` — AdamW (Adam with decoupled weight decay, OpenPCDet's
``adam_onecycle``) with a one-cycle schedule (cosine, momentum cycled in beta1), gradient
clipping, frame augmentations from :mod:`wlst.data.augment` (default: the standard world flip /
rotation / scaling; add ``ObjectScaling`` for ROS, ``StatisticalNormalization`` for SN, or a
``Curriculum`` for CDA), tqdm progress bars, an atomic checkpoint every epoch
(``out_dir/last.safetensors`` + ``out_dir/detector_config.json``) and exact resumption.

Targets travel through the augmentations as boxes of the frame: with ``targets=None`` the
frame's own labelled boxes (all classes, so object augmentations see every object); with
explicit targets (pseudo labels) the target boxes are named ``config.class_name`` and the
ignore boxes :data:`IGNORE_NAME`. After augmentation the target is split back by name.

Determinism: the data order of epoch ``e`` is ``DistributedSampler(seed=config.seed)`` with
``set_epoch(e)`` and the augmentation of sample ``i`` in epoch ``e`` draws from
``numpy.random.default_rng([seed, e, i])``, so no RNG state has to be carried across epochs:
a run resumed from any epoch checkpoint produces the same weights as an uninterrupted one
(on CPU, same thread count). Under ``torchrun`` the model is wrapped in DDP (gloo on CPU,
nccl on GPU), each rank trains on its sampler shard and only rank 0 writes files.

:func:`predict_frames` runs the evaluation step over frames in eval mode.
"""

from __future__ import annotations

import functools
import inspect
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import torch
from torch import nn
from tqdm import tqdm

from wlst.config import to_dict
from wlst.data.augment import (
    Augmentation,
    Compose,
    Curriculum,
    ObjectScaling,
    RandomFlip,
    StatisticalNormalization,
    WorldRotation,
    WorldScaling,
)
from wlst.data.frame import Frame
from wlst.errors import CheckpointError, ConfigError, InvalidInputError
from wlst.models.detector.api import DEFAULT_CLASS, Detections, DetectionTarget, DetectorBatch, make_batch
from wlst.models.detector.dsnorm import use_domain
from wlst.train import distributed as D
from wlst.train.batchnorm import freeze_batchnorm
from wlst.train.checkpoint import atomic_write_json, load_checkpoint, save_checkpoint

__all__ = [
    "IGNORE_NAME",
    "DetectorTrainConfig",
    "SourceAssistConfig",
    "TrainResult",
    "augmented_sample",
    "default_augmentation",
    "predict_frames",
    "train_detector",
]

#: Class name that carries a target's ignore boxes through the frame augmentations.
IGNORE_NAME = "__ignore__"

CHECKPOINT_NAME = "last.safetensors"
CONFIG_NAME = "detector_config.json"


def default_augmentation(ros: tuple[float, float] | None = None,
                         sn_delta: tuple[float, float, float] | None = None,
                         class_name: str = DEFAULT_CLASS) -> Compose:
    """The standard source augmentations.

    Object level first (only where asked): statistical normalisation of ``class_name`` boxes
    by ``sn_delta`` metres (the SN baseline), then random object scaling in ``ros`` (ST3D's
    ROS, e.g. (0.7, 0.95) for Waymo -> KITTI); then the world augmentations: flip across the
    x axis (p = 0.5), rotation in +-pi/4 and scaling in [0.95, 1.05] about the origin.
    """
    steps: list[Augmentation] = []
    if sn_delta is not None:
        steps.append(StatisticalNormalization(sn_delta, classes=(class_name,)))
    if ros is not None:
        steps.append(ObjectScaling(ros[0], ros[1], classes=(class_name,)))
    steps += [RandomFlip(), WorldRotation(math.pi / 4), WorldScaling(0.95, 1.05)]
    return Compose(tuple(steps))


@dataclass(frozen=True)
class DetectorTrainConfig:
    """Training settings.

    Attributes:
        epochs: passes over the data.
        batch_size: frames per step and process.
        lr: peak learning rate of the one-cycle schedule.
        weight_decay: AdamW decoupled weight decay.
        pct_start / div_factor / final_div_factor: one-cycle shape (OpenPCDet's defaults).
        betas: (base, max) momentum cycled in Adam's beta1.
        grad_clip: max global gradient norm.
        seed: data order and augmentation seed.
        num_threads: ``torch.set_num_threads`` for the run (None: leave as is).
        augment: frame augmentation pipeline (a :class:`~wlst.data.augment.Compose`, or a
            :class:`~wlst.data.augment.Curriculum` whose ``at_epoch(e)`` pipeline is used in
            epoch ``e``), or None for none.
        class_name / ignore_names: ground-truth classes to detect / to ignore when targets
            are derived from frame labels (``targets=None``).
        bf16: run the network under ``torch.autocast`` in bfloat16 (about 1.5-2x faster on
            CPUs with AVX512-BF16 / AMX, and on GPUs); losses and box decoding stay float32.
        skip_empty: a sample whose target holds no box (neither to detect nor ignored) after
            augmentation is replaced by another frame's, drawn from the frames whose target
            has boxes (OpenPCDet's ``DatasetTemplate`` re-draws such samples, and so do ST3D
            and WLST built on it). Without it a self-training round trains every frame the
            pseudo-labeller left empty as pure background, which drives a weak detector's
            confidence down and its pseudo-labels to nothing in the next round. Where no
            frame has a box at all, samples are used as they are.
        freeze_batchnorm: train with every batch norm in evaluation mode: it normalises with
            the running statistics the model came with, which stay as they are (its scale and
            shift still train), as detectors are fine-tuned on small batches (detectron2's
            ``FrozenBatchNorm``). For fine-tuning a pre-trained model; off for training from
            scratch.
        keep_epoch_checkpoints: also keep ``epoch_XXX.safetensors`` per epoch.
        progress: tqdm progress bars (rank 0).
    """

    epochs: int = 20
    batch_size: int = 4
    lr: float = 3e-3
    weight_decay: float = 0.01
    pct_start: float = 0.4
    div_factor: float = 10.0
    final_div_factor: float = 100.0
    betas: tuple[float, float] = (0.85, 0.95)
    grad_clip: float = 10.0
    seed: int = 0
    num_threads: int | None = None
    augment: Compose | Curriculum | None = field(default_factory=default_augmentation)
    class_name: str = DEFAULT_CLASS
    ignore_names: tuple[str, ...] = ("Van",)
    bf16: bool = False
    skip_empty: bool = True
    freeze_batchnorm: bool = False
    keep_epoch_checkpoints: bool = False
    progress: bool = True

    def __post_init__(self) -> None:
        if self.epochs < 0 or self.batch_size < 1 or self.lr <= 0 or self.grad_clip <= 0:
            raise ConfigError("DetectorTrainConfig: epochs >= 0, batch_size >= 1, lr > 0, grad_clip > 0 required")


@dataclass(frozen=True)
class TrainResult:
    """What :func:`train_detector` returns.

    Attributes:
        history: per epoch (including epochs restored from a checkpoint), the mean of every
            loss term plus ``epoch``, ``lr`` (at the epoch's end) and ``seconds``.
        seconds: wall time of this call.
        frames_per_second: training throughput of this call (this process).
        checkpoint: path of the last checkpoint (None without ``out_dir``).
    """

    history: list[dict[str, float]]
    seconds: float
    frames_per_second: float
    checkpoint: Path | None


def augmented_sample(frame: Frame, target: DetectionTarget | None, augment: Augmentation | None,
                     rng: np.random.Generator, class_name: str = DEFAULT_CLASS,
                     ignore_names: Sequence[str] = ("Van",)) -> tuple[Frame, DetectionTarget]:
    """One training sample: ``frame`` and its target after ``augment``.

    ``target=None`` uses the frame's labels (``class_name`` boxes to detect, ``ignore_names``
    ignored); an explicit target replaces the frame's boxes (named ``class_name`` and
    :data:`IGNORE_NAME`) so that the augmentation moves them with the points.
    """
    if target is not None:
        m, k = len(target.boxes), len(target.ignore_boxes)
        frame = replace(
            frame, boxes3d=np.concatenate([target.boxes, target.ignore_boxes]).reshape(-1, 7),
            names=np.array([class_name] * m + [IGNORE_NAME] * k, dtype="<U16"),
            difficulty=np.full(m + k, -1, np.int32),
            box2d_to_box3d=np.full(len(frame.boxes2d), -1, np.int32))
    if augment is not None:
        frame = augment(frame, rng)
    names = np.asarray(frame.names)
    tgt = DetectionTarget(frame.boxes3d[names == class_name],
                          frame.boxes3d[np.isin(names, [*ignore_names, IGNORE_NAME])])
    return frame, tgt


#: Re-draws of an empty sample before it is used as it is (``skip_empty``).
MAX_REDRAWS = 20


def _has_boxes(t: DetectionTarget) -> bool:
    return len(t.boxes) + len(t.ignore_boxes) > 0


def _sample(data: Sequence[Frame], targets: Sequence[DetectionTarget] | None, i: int, epoch: int,
            cfg: DetectorTrainConfig, candidates: npt.NDArray[np.int64] | None = None) -> tuple[Frame, DetectionTarget]:
    """Sample ``i`` of ``epoch``; with ``cfg.skip_empty``, an empty one is re-drawn (seeded by
    ``(seed, epoch, i)``) from ``candidates`` (None: every frame; empty: no re-draw)."""
    aug = cfg.augment.at_epoch(epoch) if isinstance(cfg.augment, Curriculum) else cfg.augment
    return _draw(data, targets, i, aug, np.random.default_rng([cfg.seed, epoch, i]), cfg, candidates)


def _draw(data: Sequence[Frame], targets: Sequence[DetectionTarget] | None, i: int, aug: Augmentation | None,
          rng: np.random.Generator, cfg: DetectorTrainConfig,
          candidates: npt.NDArray[np.int64] | None) -> tuple[Frame, DetectionTarget]:
    """Frame ``i`` augmented with ``rng``, re-drawn while empty (see :func:`_sample`)."""
    frame, tgt = augmented_sample(data[i], targets[i] if targets is not None else None, aug, rng,
                                  cfg.class_name, cfg.ignore_names)
    n = len(data) if candidates is None else len(candidates)
    tries = 0
    while cfg.skip_empty and not _has_boxes(tgt) and n > 0 and tries < MAX_REDRAWS:
        j = int(rng.integers(n)) if candidates is None else int(candidates[rng.integers(n)])
        frame, tgt = augmented_sample(data[j], targets[j] if targets is not None else None, aug, rng,
                                      cfg.class_name, cfg.ignore_names)
        tries += 1
    return frame, tgt


#: Seed stream of the source batches of source-assisted training (apart from the target's
#: ``(seed, epoch, i)`` streams).
SOURCE_STREAM = 7919


@dataclass(frozen=True)
class SourceAssistConfig:
    """Source-assisted training (ST3D++'s source-assisted self-denoised training, SASD;
    ``BASELINES.md`` 1.5): every step also trains on a labelled **source** batch.

    One step: gradients zeroed -> forward / backward of a source batch with the model's DSNorm
    layers in the source domain -> forward / backward of the target batch in the target
    domain -> gradient clipping of the sum -> one optimiser step. The two batches are separate
    passes (never concatenated), so each normalises by its own statistics. An epoch is one pass
    over the target frames; the source frames cycle on their own (a fresh permutation per
    pass, seeded by ``(seed, pass)``), the source sample at global position ``p`` augmented
    with ``default_rng([seed, SOURCE_STREAM, p])``: resumable like the target stream.

    Attributes:
        augment: the source batches' augmentation (ROS or SN, then world augmentations); a
            :class:`~wlst.data.augment.Curriculum` is taken at the epoch like the target's.
        batch_size: source frames per step and process (None: the target batch size; ST3D++
            uses one ``--batch_size`` for both loaders).
        source_weight / target_weight: lambda_s / lambda_t of ``L = lambda_s L_src + lambda_t
            L_tar`` (ST3D++: ``SRC/TAR.LOSS_WEIGHT`` = 1.0).
        source_part_weights / target_part_weights: (classification, box + direction, IoU +
            second stage) weights handed to the detector's ``loss(batch, part_weights)``
            (ST3D++'s ``SEP_LOSS_WEIGHTS``); None: the plain loss.
        use_grad: back-propagate the source loss (ST3D++'s ``SRC.USE_GRAD``, True in every
            released config); False: the source batch only updates the source statistics.
    """

    augment: Compose | Curriculum | None = field(default_factory=default_augmentation)
    batch_size: int | None = None
    source_weight: float = 1.0
    target_weight: float = 1.0
    source_part_weights: tuple[float, float, float] | None = None
    target_part_weights: tuple[float, float, float] | None = None
    use_grad: bool = True

    def __post_init__(self) -> None:
        if self.batch_size is not None and self.batch_size < 1:
            raise ConfigError(f"SourceAssistConfig.batch_size: must be >= 1 or None, got {self.batch_size}")
        for name in ("source_weight", "target_weight"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"SourceAssistConfig.{name}: must be finite and >= 0, got {v}")
        for name in ("source_part_weights", "target_part_weights"):
            w = getattr(self, name)
            if w is not None and (len(w) != 3 or not all(math.isfinite(x) and x >= 0 for x in w)):
                raise ConfigError(f"SourceAssistConfig.{name}: need 3 finite weights >= 0, got {w}")


@functools.lru_cache(maxsize=4)
def _source_order(seed: int, cycle: int, n: int) -> npt.NDArray[np.int64]:
    return np.random.default_rng([seed, SOURCE_STREAM, cycle]).permutation(n)


def _source_samples(frames: Sequence[Frame], global_step: int, info: D.DistInfo, bs: int, epoch: int,
                    cfg: DetectorTrainConfig, sa: SourceAssistConfig) -> list[tuple[Frame, DetectionTarget]]:
    """The source batch of ``global_step`` on this rank (see :class:`SourceAssistConfig`)."""
    n = len(frames)
    aug = sa.augment.at_epoch(epoch) if isinstance(sa.augment, Curriculum) else sa.augment
    out = []
    for j in range(bs):
        pos = (global_step * info.world_size + info.rank) * bs + j
        cycle, k = divmod(pos, n)
        i = int(_source_order(cfg.seed, cycle, n)[k])
        out.append(_draw(frames, None, i, aug, np.random.default_rng([cfg.seed, SOURCE_STREAM, pos]), cfg, None))
    return out


def _assisted_losses(net: nn.Module, core: nn.Module, batch: DetectorBatch, src_batch: DetectorBatch,
                     sa: SourceAssistConfig, cfg: DetectorTrainConfig, device_type: str) -> dict[str, torch.Tensor]:
    """Forward / backward of the source batch (source domain), then of the target batch
    (target domain); the gradients add up (the caller zeroes them before and steps after).
    Returns the target's loss terms, ``target_loss``, ``source_<term>`` and ``loss`` =
    lambda_t L_tar + lambda_s L_src (detached)."""
    kw_s = {} if sa.source_part_weights is None else {"part_weights": sa.source_part_weights}
    kw_t = {} if sa.target_part_weights is None else {"part_weights": sa.target_part_weights}
    with use_domain(core, "source"):
        with torch.set_grad_enabled(sa.use_grad), \
                torch.autocast(device_type, dtype=torch.bfloat16, enabled=cfg.bf16):
            ls = net(src_batch, **kw_s)
        if sa.use_grad:
            (sa.source_weight * ls["loss"]).backward()
    with use_domain(core, "target"):
        with torch.autocast(device_type, dtype=torch.bfloat16, enabled=cfg.bf16):
            lt = net(batch, **kw_t)
        (sa.target_weight * lt["loss"]).backward()
    out = {k: v.detach() for k, v in lt.items()}
    out["target_loss"] = out["loss"]
    out["loss"] = sa.target_weight * out["target_loss"] + sa.source_weight * ls["loss"].detach()
    out.update({f"source_{k}": v.detach() for k, v in ls.items()})
    return out


def _resolved(model: nn.Module, cfg: DetectorTrainConfig) -> dict[str, Any]:
    mcfg = getattr(model, "cfg", None)
    return {"model_class": type(model).__name__, "model": to_dict(mcfg) if mcfg is not None else None,
            "train": to_dict(cfg)}


def train_detector(
    model: nn.Module,
    frames_or_dataset: Sequence[Frame],
    targets: Sequence[DetectionTarget] | None = None,
    config: DetectorTrainConfig | None = None,
    out_dir: str | Path | None = None,
    resume: bool = False,
    on_epoch_end: Callable[[int, dict[str, float]], None] | None = None,
    source_frames: Sequence[Frame] | None = None,
    source: SourceAssistConfig | None = None,
) -> TrainResult:
    """Train ``model`` (a Detector ``nn.Module`` whose ``forward`` is its ``loss``).

    Args:
        model: the detector, initialised (seed torch before building it for reproducibility).
        frames_or_dataset: indexable frames (a list, or a dataset with ``__len__`` /
            ``__getitem__`` returning :class:`~wlst.data.frame.Frame`).
        targets: per frame, its :class:`DetectionTarget` (e.g. pseudo labels with ignored
            boxes); None derives them from the frames' labels (``config.class_name`` /
            ``config.ignore_names``).
        config: :class:`DetectorTrainConfig` (default settings if None).
        out_dir: where ``last.safetensors`` and ``detector_config.json`` go (None: no files).
        resume: continue from ``out_dir/last.safetensors`` if it exists (the stored train
            config must equal ``config``).
        on_epoch_end: called on rank 0 as ``on_epoch_end(epoch, stats)`` after each epoch's
            checkpoint is written (1-based epoch).
        source_frames: labelled source frames for source-assisted training (None: target
            only, the plain loop); their targets come from their labels.
        source: how the source batches train (:class:`SourceAssistConfig`; default settings
            when ``source_frames`` is given). The history then also holds ``target_loss``
            and ``source_<term>``; ``loss`` is the weighted sum.

    Returns:
        A :class:`TrainResult`. The model is left in train mode with the final weights.

    Raises:
        ConfigError: ``resume`` with a checkpoint of a different train, model or source config;
            part weights for a model whose ``loss`` takes none.
        InvalidInputError: ``targets`` of the wrong length, an empty dataset, ``source``
            without (or with empty) ``source_frames``.
    """
    cfg = config or DetectorTrainConfig()
    n = len(frames_or_dataset)
    if n == 0:
        raise InvalidInputError("train_detector: no frames")
    if targets is not None and len(targets) != n:
        raise InvalidInputError(f"train_detector: {n} frames but {len(targets)} targets")
    sa = _check_source(model, source_frames, source)
    if cfg.num_threads is not None:
        torch.set_num_threads(cfg.num_threads)
    info = D.init_distributed()
    net = D.wrap_ddp(model, info)
    core = D.unwrap(net)
    params = [p for p in core.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=cfg.lr, betas=(cfg.betas[1], 0.999), weight_decay=cfg.weight_decay)
    sampler: torch.utils.data.DistributedSampler[int] = torch.utils.data.DistributedSampler(
        range(n), num_replicas=info.world_size, rank=info.rank,  # type: ignore[arg-type]
        shuffle=True, seed=cfg.seed, drop_last=False)
    steps_per_epoch = math.ceil(len(sampler) / cfg.batch_size)
    total = max(cfg.epochs * steps_per_epoch, 1)
    sched = torch.optim.lr_scheduler.OneCycleLR(
        opt, max_lr=cfg.lr, total_steps=total, pct_start=cfg.pct_start, div_factor=cfg.div_factor,
        final_div_factor=cfg.final_div_factor, base_momentum=cfg.betas[0], max_momentum=cfg.betas[1])

    out = Path(out_dir) if out_dir is not None else None
    resolved = _resolved(core, cfg)
    if sa is not None:
        resolved["source"] = to_dict(sa)
    history: list[dict[str, float]] = []
    start_epoch = 0
    ck_path = out / CHECKPOINT_NAME if out is not None else None
    if resume and ck_path is not None and ck_path.exists():
        ck = load_checkpoint(ck_path, map_location=info.device)
        stored = ck.meta.get("resolved", {})
        if {k: v for k, v in stored.get("train", {}).items() if k != "progress"} != \
                {k: v for k, v in resolved["train"].items() if k != "progress"} or \
                stored.get("model") != resolved["model"] or stored.get("source") != resolved.get("source"):
            raise ConfigError(f"{ck_path}: checkpoint was written with another train/model config "
                              "(or source-assisted settings); "
                              "use a new out_dir or the same config")
        core.load_state_dict(ck.model_state)
        try:
            opt.load_state_dict(ck.optimizer_state["optimizer"])
            sched.load_state_dict(ck.optimizer_state["scheduler"])
        except (KeyError, TypeError, ValueError) as e:
            raise CheckpointError(f"{ck_path}: optimizer state does not fit ({e})") from None
        start_epoch = int(ck.meta["epoch"])
        history = list(ck.meta.get("history", []))
    if out is not None and info.is_main:
        atomic_write_json(out / CONFIG_NAME, resolved)

    # frames whose (explicit) target has boxes: where empty samples are re-drawn from
    candidates = None if targets is None else np.flatnonzero([_has_boxes(t) for t in targets]).astype(np.int64)
    t_start = time.perf_counter()
    frames_seen = 0
    net.train()
    if cfg.freeze_batchnorm:
        freeze_batchnorm(core)
    for epoch in range(start_epoch, cfg.epochs):
        t0 = time.perf_counter()
        sampler.set_epoch(epoch)
        order = list(sampler)
        sums: dict[str, float] = {}
        bar = tqdm(range(steps_per_epoch), desc=f"detector epoch {epoch + 1}/{cfg.epochs}",
                   disable=not (cfg.progress and info.is_main), leave=False)
        for step in bar:
            idx = order[step * cfg.batch_size:(step + 1) * cfg.batch_size]
            samples = [_sample(frames_or_dataset, targets, i, epoch, cfg, candidates) for i in idx]
            batch = make_batch([s[0] for s in samples], [s[1] for s in samples])
            if sa is None:
                with torch.autocast(info.device.type, dtype=torch.bfloat16, enabled=cfg.bf16):
                    losses = net(batch)
                opt.zero_grad(set_to_none=True)
                losses["loss"].backward()
            else:
                assert source_frames is not None
                src = _source_samples(source_frames, epoch * steps_per_epoch + step, info,
                                      sa.batch_size or cfg.batch_size, epoch, cfg, sa)
                opt.zero_grad(set_to_none=True)
                losses = _assisted_losses(net, core, batch, make_batch([s[0] for s in src], [s[1] for s in src]),
                                          sa, cfg, info.device.type)
            nn.utils.clip_grad_norm_(params, cfg.grad_clip)
            opt.step()
            sched.step()
            frames_seen += len(idx)
            for k, v in losses.items():
                sums[k] = sums.get(k, 0.0) + float(v.detach())
            bar.set_postfix(loss=f"{float(losses['loss'].detach()):.3f}")
        D.broadcast_buffers(core, info)  # every rank ends the epoch with rank 0's BN statistics
        stats = {k: v / steps_per_epoch for k, v in sums.items()}
        stats.update(epoch=float(epoch + 1), lr=float(sched.get_last_lr()[0]), seconds=time.perf_counter() - t0)
        history.append(stats)
        if out is not None and info.is_main:
            meta = {"epoch": epoch + 1, "history": history, "resolved": resolved}
            state = {"optimizer": opt.state_dict(), "scheduler": sched.state_dict()}
            save_checkpoint(ck_path, core.state_dict(), state, meta)  # type: ignore[arg-type]
            if cfg.keep_epoch_checkpoints:
                save_checkpoint(out / f"epoch_{epoch + 1:03d}.safetensors", core.state_dict(), state, meta)
        D.barrier(info)
        if on_epoch_end is not None and info.is_main:
            on_epoch_end(epoch + 1, stats)
    secs = time.perf_counter() - t_start
    return TrainResult(history, secs, frames_seen / secs if secs > 0 else 0.0, ck_path)


def _check_source(model: nn.Module, frames: Sequence[Frame] | None,
                  source: SourceAssistConfig | None) -> SourceAssistConfig | None:
    if frames is None:
        if source is not None:
            raise InvalidInputError("train_detector: 'source' given without 'source_frames'")
        return None
    if len(frames) == 0:
        raise InvalidInputError("train_detector: 'source_frames' is empty")
    sa = source or SourceAssistConfig()
    if sa.source_part_weights is not None or sa.target_part_weights is not None:
        loss = getattr(D.unwrap(model), "loss", None)
        if loss is None or "part_weights" not in inspect.signature(loss).parameters:
            raise ConfigError(f"SourceAssistConfig part weights: {type(D.unwrap(model)).__name__}.loss takes no "
                              "'part_weights'; leave source_part_weights / target_part_weights None")
    return sa


def predict_frames(model: nn.Module, frames: Sequence[Frame], batch_size: int = 4,
                   progress: bool = False, bf16: bool = False) -> list[Detections]:
    """Detections for every frame (eval mode, no gradients); the model's mode is restored.

    Args:
        model: a Detector ``nn.Module`` (DDP-wrapped or not).
        frames: indexable frames.
        batch_size: frames per forward pass.
        progress: show a tqdm bar.
        bf16: run the network under bfloat16 autocast (see :class:`DetectorTrainConfig`).
    """
    core = D.unwrap(model)
    was_training = core.training
    core.eval()
    out: list[Detections] = []
    try:
        for s in tqdm(range(0, len(frames), batch_size), desc="detect", disable=not progress, leave=False):
            batch: DetectorBatch = make_batch([frames[i] for i in range(s, min(s + batch_size, len(frames)))])
            dev = next(iter(core.parameters()), torch.empty(0)).device
            with torch.autocast(dev.type, dtype=torch.bfloat16, enabled=bf16):
                out.extend(core.predict(batch))  # type: ignore[operator]
    finally:
        core.train(was_training)
    return out
