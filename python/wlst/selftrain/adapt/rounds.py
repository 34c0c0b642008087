"""The self-training round loop shared by ST3D and WLST.

Each round ``r`` (every step resumable, keys ``<name>/round<r>/...``):

1. ``labels``: pseudo-labels of the target (inference sharded over ranks; rank 0 builds
   the set with the method's :meth:`SelfTraining.make_labels`, writes the store, scores the
   sets against the target ground truth — analysis only — and draws the BEV figure);
2. ``detector``: the detector re-trained ``update_every`` epochs with curriculum data
   augmentation (DDP under torchrun); a round without any positive pseudo-label keeps the
   detector's weights instead of training on pure background;
3. the method's :meth:`SelfTraining.after_detector` (WLST: the autolabeler's re-training);
4. the evaluation on the target validation split (``eval/<name>/round<r>``).

Learning rate: the paper re-trains 50 epochs with one Adam one-cycle schedule while the
pseudo-labels change every 5 epochs. Here each round is a separate
:func:`~wlst.models.detector.train.train_detector` call (checkpointed and resumed on its
own); its one-cycle peak follows a global cosine envelope from ``selftrain.lr`` at the first
round down to 10 % at the last (:func:`round_lr`).
"""

from __future__ import annotations

import abc
import math
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from wlst.data.frame import Frame
from wlst.fusion.labels import FramePseudoLabels
from wlst.selftrain import keys
from wlst.selftrain.adapt.base import FrameCounts, Method
from wlst.selftrain.context import RunContext
from wlst.selftrain.evaluate import TargetScore
from wlst.selftrain.evaluation import eval_step, log_eval, result_dir
from wlst.selftrain.methods import ExperimentConfig, MethodConfig
from wlst.selftrain.pretrain import pretrained_detector
from wlst.selftrain.store import PseudoLabelSet, PseudoLabelStore, export_kitti
from wlst.selftrain.views import frame_ids

__all__ = ["SelfTraining", "log_quality", "round_lr", "target_train_config"]


def round_lr(cfg: ExperimentConfig, r: int, rounds: int) -> float:
    """Peak learning rate of round ``r`` of ``rounds`` (cosine envelope, see the module docstring)."""
    frac = 0.0 if rounds <= 1 else r / (rounds - 1)
    return cfg.selftrain.lr * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * frac)))


def target_train_config(ctx: RunContext, epoch0: int, epochs: int, r: int, rounds: int) -> Any:
    """Detector training settings of round ``r`` (starting at epoch ``epoch0``): the target
    augmentation widened by CDA as at ``epoch0`` (object scaling of the positive pseudo boxes,
    object rotation, flip, world rotation and scaling), the round's learning-rate peak and seed,
    the batch norms frozen unless ``selftrain.freeze_batchnorm`` is off."""
    from wlst.data.augment import Compose, Curriculum, ObjectRotation, ObjectScaling, RandomFlip, WorldRotation, WorldScaling

    cfg = ctx.cfg
    s = cfg.selftrain
    base = Compose((ObjectScaling(s.object_scaling[0], s.object_scaling[1], classes=("Car",)),
                    ObjectRotation(s.object_rotation, p=s.object_rotation_p),
                    *((RandomFlip(),) if cfg.pretrain.flip else ()),
                    WorldRotation(s.world_rotation), WorldScaling(*s.world_scaling)))
    aug = Curriculum(base, epochs=s.cda_epochs, factor=s.cda_factor).at_epoch(epoch0)
    return cfg.pretrain.train_config(aug, seed=cfg.seed + 1000 * (r + 1), progress=ctx.progress, epochs=epochs,
                                     lr=round_lr(cfg, r, rounds), batch_size=s.batch_size,
                                     freeze_batchnorm=s.freeze_batchnorm)


def _pct_text(x: float) -> str:
    """A ratio as a 5-wide percentage, ``-`` where it is undefined (NaN: nothing to score), as
    in the tables."""
    return f"{'-':>5}" if x is None or not math.isfinite(x) else f"{100.0 * x:5.1f}"


def _pct(x: float) -> float:
    return float("nan") if x != x else 100.0 * float(x)


def _num(x: float) -> float | None:
    """``x``, or None for NaN (JSON has no NaN)."""
    return None if x != x else float(x)


#: BEV IoU at which a pseudo-label counts as on its car for the size-bias analysis
#: (:func:`wlst.eval.pseudo_labels.pseudo_label_bias`).
BIAS_BEV_IOU = 0.5


def _signed(x: float) -> str:
    return "-" if x != x else f"{x:+.2f}"


def log_quality(ctx: RunContext, method: str, r: int, target: Sequence[Frame], sets: dict[str, list[np.ndarray]]) -> None:
    """Record and log the recall / precision (3D IoU ``quality_iou``) of each pseudo-label set
    of round ``r`` against the target training ground truth, and its size bias (mean signed
    length / width / height / centre-height errors and centre distance of the boxes matched
    at BEV IoU :data:`BIAS_BEV_IOU`, record field ``size_bias``); analysis only."""
    from wlst.eval.pseudo_labels import pseudo_label_bias, pseudo_label_quality

    gt = ctx.data.quality_gt()
    for src, boxes in sets.items():
        inside = [b[ctx.data.fov(f, b)] for f, b in zip(target, boxes)]
        q = pseudo_label_quality(inside, gt, iou=ctx.cfg.quality_iou)
        bias = pseudo_label_bias(inside, gt, bev_iou=BIAS_BEV_IOU)
        ctx.metric(keys.quality_record(method, r, src),
                   {"kind": "pseudo_labels", "method": method, "round": r, "source": src,
                    "recall": _num(_pct(q.recall)), "precision": _num(_pct(q.precision)), "n_pred": q.n_pred,
                    "n_gt": q.n_gt,
                    "size_bias": {k: _num(v) if isinstance(v, float) else v for k, v in asdict(bias).items()}})
        ctx.info(f"[{method}] round {r} pseudo-labels {src:<11}: recall {_pct_text(q.recall)}  "
                 f"precision {_pct_text(q.precision)}  ({q.n_pred} boxes, {q.n_gt} gt); size bias l/w/h "
                 f"{_signed(bias.dl)}/{_signed(bias.dw)}/{_signed(bias.dh)} m, z {_signed(bias.dz)} m "
                 f"({bias.n_matched} on a car at BEV IoU {BIAS_BEV_IOU:g})")


def bev_figure(ctx: RunContext, name: str, r: int, target: Sequence[Frame], dets: Sequence[Any],
               auts: Sequence[Any] | None, plset: PseudoLabelSet) -> None:
    """BEV + camera figure of the pseudo-labels of the target frame with most ground truth."""
    from wlst.viz import save_fusion_figure

    gt = ctx.data.quality_gt()
    i = int(np.argmax([len(g) for g in gt])) if gt else 0
    if not len(target) or not target[i].cameras:
        return
    t = ctx.cfg.consistency.t_score
    det = dets[i].boxes[dets[i].scores >= t]
    aut = auts[i].boxes[auts[i].scores >= t] if auts is not None else None
    save_fusion_figure(ctx.run.plots / f"bev_{name}_round{r:03d}.png", target[i], det, aut,
                       plset.labels[i].positive_boxes, gt_boxes=gt[i])


class SelfTraining(Method):
    """Base of the pseudo-label methods: the round loop of the module docstring. A subclass
    gives :meth:`make_labels` (and optionally :meth:`infer`, :meth:`start`,
    :meth:`after_detector`)."""

    pseudo_labels: ClassVar[bool] = True
    #: Detector frame passes per target frame and epoch (pseudo-labelling included; measured
    #: on the full demo profile), for the stage costs.
    passes_per_epoch: ClassVar[float] = 1.1

    @classmethod
    def interval(cls, cfg: ExperimentConfig, m: MethodConfig) -> int:
        """Pseudo-label update interval (epochs) of method ``m``: its own ``update_every``,
        else the schedule's (``selftrain.update_every``; ST3D and ST3D++ take theirs from the
        task settings)."""
        return m.update_every or cfg.selftrain.update_every

    @classmethod
    def rounds(cls, cfg: ExperimentConfig, m: MethodConfig) -> int:
        """Pseudo-label rounds of method ``m``."""
        return cfg.selftrain.rounds_for(cls.interval(cfg, m))

    @classmethod
    def cost(cls, cfg: ExperimentConfig, m: MethodConfig, n: FrameCounts) -> float:
        """Re-training passes plus one evaluation per round."""
        return cls.passes_per_epoch * cfg.selftrain.epochs * n.target + 0.2 * n.val * cls.rounds(cfg, m)

    @classmethod
    def train_records(cls, cfg: ExperimentConfig, m: MethodConfig) -> int:
        """One per re-training epoch."""
        return cfg.selftrain.epochs

    def start(self) -> None:
        """Before round 0 (every rank): make sure the extra models the method needs exist."""

    def infer(self, target: Sequence[Frame]) -> Any:
        """Extra per-frame predictions of a round besides the detector's (every rank; None)."""
        return None

    @abc.abstractmethod
    def make_labels(self, r: int, target: Sequence[Frame], dets: Sequence[Any], extra: Any,
                    store: PseudoLabelStore) -> tuple[list[FramePseudoLabels], dict[str, list[np.ndarray]]]:
        """Rank 0: round ``r``'s pseudo-labels of every target frame, and the box sets whose
        quality is recorded (name -> per-frame (B, 7) boxes)."""

    def after_detector(self, r: int, rounds: int, store: PseudoLabelStore, plset: PseudoLabelSet) -> None:
        """After round ``r``'s detector re-training (WLST: the autolabeler's)."""

    def load(self, ckpt: Path) -> Any:
        """The detector of the self-training rounds with the weights of ``ckpt`` (eval mode;
        default :meth:`RunContext.load_detector`); pseudo-labelling, re-training and the
        rounds' evaluations use it."""
        return self.ctx.load_detector(ckpt)

    def train_setup(self, r: int, rounds: int, epoch0: int, epochs: int, plset: PseudoLabelSet
                    ) -> tuple[list[Any], Any, dict[str, Any]]:
        """Round ``r``'s re-training: the per-frame targets, the ``DetectorTrainConfig`` and
        extra keyword arguments of :func:`~wlst.models.detector.train.train_detector`."""
        from wlst.models.detector.api import DetectionTarget

        targets = [DetectionTarget(lab.positive_boxes, lab.ignored_boxes) for _, lab in plset]
        return targets, target_train_config(self.ctx, epoch0, epochs, r, rounds), {}

    def label_round(self, name: str, store: PseudoLabelStore, r: int, rounds: int, det_ck: Path) -> dict[str, Any]:
        """One pseudo-label round with the detector ``det_ck``, stored as round ``r`` of
        ``store`` and recorded under method name ``name`` (see the module docstring)."""
        ctx = self.ctx
        target = ctx.data.target_train()
        ctx.info(f"[{name}] round {r} (last {rounds - 1}): pseudo-labels on {len(target)} target frames")
        dets = ctx.predict(self.load(det_ck), target)
        extra = self.infer(target)
        if not ctx.main:
            return {}
        labels, sets = self.make_labels(r, target, dets, extra, store)
        plset = PseudoLabelSet(frame_ids(target), tuple(labels), r)
        store.save(plset)
        log_quality(ctx, name, r, target, sets)
        if ctx.cfg.export_kitti:
            export_kitti(plset, target, store.root / "kitti" / f"round_{r:03d}")
        if ctx.cfg.bev_figures:
            bev_figure(ctx, name, r, target, dets, extra, plset)
        return {"boxes": plset.num_boxes}

    def _retrain(self, r: int, rounds: int, det_ck: Path, epoch0: int, epochs: int, det_out: Path,
                 plset: PseudoLabelSet) -> dict[str, Any]:
        from wlst.models.detector.train import train_detector

        ctx = self.ctx
        step = self.step(f"round{r}")
        if not any(len(lab.positive_boxes) for _, lab in plset):
            # no foreground anywhere (at most ignored boxes): training on that only unlearns
            # the class, so the detector keeps its weights this round
            ctx.info(f"[{self.name}] round {r} (last {rounds - 1}): no positive pseudo-label on any target frame; "
                     "the detector keeps its weights this round")
            from wlst.atomic import atomic_write_bytes

            atomic_write_bytes(det_out / "last.safetensors", det_ck.read_bytes())
            return {"seconds": 0.0, "skipped": True}
        model = self.load(det_ck)
        model.train()
        targets, tcfg, extra = self.train_setup(r, rounds, epoch0, epochs, plset)
        res = train_detector(model, ctx.data.target_train(), targets, tcfg, out_dir=det_out, resume=True,
                             on_epoch_end=ctx.train_logger(step, epoch0), **extra)
        ctx.backfill(step, res.history, epoch0)
        return {"seconds": res.seconds}

    def run(self) -> TargetScore:
        """The round loop (see the module docstring)."""
        from tqdm.auto import tqdm

        ctx, m, sched = self.ctx, self.m, self.ctx.cfg.selftrain
        k = self.interval(ctx.cfg, m)
        rounds = sched.rounds_for(k)
        store = PseudoLabelStore(ctx.run.pseudo_labels / self.name)
        det = pretrained_detector(ctx, m.init)
        self.start()
        log_eval(ctx, self.name, 0, eval_step(ctx, keys.eval_step(f"pretrained_{m.init}"), det,
                                              result_dir(ctx, self.name, 0)))
        score: TargetScore | None = None
        for r in tqdm(range(rounds), desc=f"{self.name} rounds", disable=not ctx.progress):
            epoch0 = r * k
            epochs = min(k, sched.epochs - epoch0)
            det_out = ctx.run.checkpoints / self.name / f"round_{r:03d}"
            ctx.collective(self.step(f"round{r}", "labels"),
                           lambda r=r, det=det: self.label_round(self.name, store, r, rounds, det))  # type: ignore[misc]
            plset = store.load(r)
            ctx.collective(self.step(f"round{r}", "detector"),
                           lambda r=r, det=det, epoch0=epoch0, epochs=epochs, det_out=det_out, plset=plset:  # type: ignore[misc]
                           self._retrain(r, rounds, det, epoch0, epochs, det_out, plset))
            det = det_out / "last.safetensors"
            self.after_detector(r, rounds, store, plset)
            score = eval_step(ctx, keys.eval_step(self.name, f"round{r}"), det, result_dir(ctx, self.name, r + 1),
                              load=self.load)
            log_eval(ctx, self.name, epoch0 + epochs, score)
        assert score is not None
        return score
