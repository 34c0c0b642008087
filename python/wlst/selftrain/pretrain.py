"""Source pre-training stages: the detector plain (Source Only), with ROS or with SN, and the
autolabeler.

Each is a resumable stage of the graph (:mod:`wlst.selftrain.stages`; keys
:func:`~wlst.selftrain.keys.pretrain_stage`), shared by every method that starts from it
(a method names the ones it needs in :meth:`~wlst.selftrain.adapt.base.Method.requires`).
A detector pre-training stage also evaluates its checkpoint on the target (Source Only's
number), so that the evaluation is cached for every method starting from it.

Checkpoints: ``checkpoints/detector_<kind>/last.safetensors`` and
``checkpoints/autolabeler_source/autolabeler.safetensors``.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from wlst.errors import ConfigError
from wlst.selftrain import keys
from wlst.selftrain.context import RunContext

__all__ = ["AUTOLABELER", "DETECTOR_KINDS", "autolabeler_checkpoint", "autolabeler_trainable", "detector_checkpoint", "pretrain_augment",
           "pretrained_autolabeler", "pretrained_detector"]

#: The detector pre-trainings: plain (the world augmentations only: the papers' Source Only),
#: ROS (random object scaling: where ST3D, ST3D++ and WLST start), SN (statistical
#: normalisation).
DETECTOR_KINDS: tuple[str, ...] = ("plain", "ros", "sn")
#: Stage key of the autolabeler's pre-training.
AUTOLABELER = keys.pretrain_stage("autolabeler")


def detector_checkpoint(ctx: RunContext, kind: str) -> Path:
    """Where the ``kind`` pre-trained detector's weights are (whether or not trained yet)."""
    return ctx.run.checkpoints / f"detector_{kind}" / "last.safetensors"


def autolabeler_checkpoint(ctx: RunContext) -> Path:
    """Where the source-trained autolabeler is (whether or not trained yet)."""
    return ctx.run.checkpoints / "autolabeler_source" / "autolabeler.safetensors"


def pretrain_augment(ctx: RunContext, kind: str) -> Any:
    """Source pre-training pipeline: ROS or SN on the cars (nothing for ``plain``), then the
    world augmentations."""
    from wlst.data.augment import Compose, ObjectScaling, StatisticalNormalization

    cfg = ctx.cfg
    if kind == "plain":
        return Compose(tuple(cfg.pretrain.world_augmentations()))
    if kind == "ros":
        obj: Any = ObjectScaling(cfg.ros_range[0], cfg.ros_range[1], classes=("Car",))
    elif kind == "sn":
        obj = StatisticalNormalization(ctx.data.sn_delta(), classes=("Car",))
    else:
        raise ConfigError(f"unknown pre-training kind {kind!r}; known: {', '.join(DETECTOR_KINDS)}")
    return Compose((obj, *cfg.pretrain.world_augmentations()))


def pretrained_detector(ctx: RunContext, kind: str) -> Path:
    """Checkpoint of the source-pre-trained detector (a :data:`DETECTOR_KINDS` name); trains it
    first unless done (resumable)."""
    from wlst.models.detector.train import train_detector

    if kind not in DETECTOR_KINDS:
        raise ConfigError(f"unknown pre-training kind {kind!r}; known: {', '.join(DETECTOR_KINDS)}")
    out = detector_checkpoint(ctx, kind).parent
    key = keys.pretrain_stage(kind)

    def fn() -> dict[str, Any]:
        src = ctx.data.source_train()
        ctx.info(f"[pretrain] detector ({kind}) on the source ({len(src)} frames, {ctx.cfg.pretrain.epochs} epochs)")
        t0 = time.perf_counter()
        model = ctx.new_detector()
        tcfg = ctx.cfg.pretrain.train_config(pretrain_augment(ctx, kind), seed=ctx.cfg.seed, progress=ctx.progress)
        res = train_detector(model, src, None, tcfg, out_dir=out, resume=True, on_epoch_end=ctx.train_logger(key))
        ctx.backfill(key, res.history)
        extra = {"sn_delta": list(ctx.data.sn_delta())} if kind == "sn" else {}
        return {"seconds": time.perf_counter() - t0, "fps": res.frames_per_second, **extra}

    ctx.collective(key, fn)
    return detector_checkpoint(ctx, kind)


def autolabeler_trainable(kind: str) -> bool:
    """Whether autolabeler kind ``kind`` is trained (unknown kinds: yes; the context checks them)."""
    from wlst.selftrain.context import AUTOLABELER_KINDS

    k = AUTOLABELER_KINDS.get(kind)
    return k is None or k.trainable


def pretrained_autolabeler(ctx: RunContext, kind: str | None = None) -> Path:
    """Checkpoint of the source-pre-trained autolabeler (rank 0; resumable). A non-trainable
    ``kind`` (FGR) has no stage: it is saved as it is, once, to
    ``checkpoints/autolabeler_<kind>/autolabeler.json``."""
    kind = kind or ctx.cfg.autolabeler.kind
    if not ctx.autolabeler_kind(kind).trainable:
        from wlst.train import distributed as D

        path = ctx.run.checkpoints / f"autolabeler_{kind}" / "autolabeler.json"
        if ctx.main and not path.exists():
            ctx.new_autolabeler(kind).save(path)
        D.barrier(ctx.dist)
        return path
    out = autolabeler_checkpoint(ctx).parent

    def fn() -> dict[str, Any]:
        ctx.info(f"[pretrain] autolabeler on the source ({len(ctx.data.source_train())} frames)")
        t0 = time.perf_counter()
        al = ctx.new_autolabeler()
        train = replace(ctx.cfg.autolabeler.train, seed=ctx.cfg.seed, progress=ctx.progress)
        logs = al.fit(ctx.data.source_train(), train, checkpoint_dir=out, resume=True)
        ctx.phase_logs(AUTOLABELER, logs)
        return {"seconds": time.perf_counter() - t0}

    ctx.on_main(AUTOLABELER, fn)
    return autolabeler_checkpoint(ctx)
