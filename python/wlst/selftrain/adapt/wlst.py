"""WLST: the detector's and the autolabeler's pseudo-labels fused (any registered fusion,
:mod:`wlst.selftrain.adapt.fusions`); both models re-trained every round.

Per round, besides the fused set, the detector's and the autolabeler's own boxes are stored
(``pseudo_labels/<name>/{detector,autolabeler}/round_XXX.npz``) and all three sets scored.
Objects with a 2D box but no kept pseudo-label become ignore boxes
(:func:`wlst.fusion.labels.ignore_unlabelled`; ``unlabelled_2d = "background"`` turns it
off). The autolabeler is re-trained on the fused labels (paper) or on its own confident
boxes (released code, ``autolabeler_labels = "own"``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from wlst.data.frame import Frame
from wlst.fusion.labels import FramePseudoLabels, Source, ignore_unlabelled
from wlst.selftrain import keys
from wlst.selftrain.adapt.base import register_method
from wlst.selftrain.adapt.fusions import build_fusion
from wlst.selftrain.adapt.rounds import SelfTraining, round_lr
from wlst.selftrain.methods import ExperimentConfig, MethodConfig
from wlst.selftrain.pretrain import AUTOLABELER, autolabeler_trainable, pretrained_autolabeler, pretrained_detector
from wlst.selftrain.store import PseudoLabelSet, PseudoLabelStore
from wlst.selftrain.views import frame_ids

__all__ = ["WLST", "autolabeler_targets", "fuse"]


def fuse(strategy: Any, m: MethodConfig, t_score: float, target: Sequence[Frame], dets: Sequence[Any],
         auts: Sequence[Any]) -> tuple[list[FramePseudoLabels], dict[str, list[np.ndarray]]]:
    """Fuse each frame's detector and autolabeler boxes with ``strategy``; the fused labels
    (with WLST's ignore boxes unless ``m.unlabelled_2d == "background"``) and the three sets
    scored in the analysis (boxes with confidence >= ``t_score`` for the two inputs)."""
    from wlst.fusion import FusionInputs

    inputs = [FusionInputs.from_frame(f, d.boxes, d.scores, a.boxes, a.scores, a.box2d_index)
              for f, d, a in zip(target, dets, auts)]
    labels = [r.to_pseudo_labels() for r in strategy.fuse_batch(inputs)]
    if m.unlabelled_2d == "ignore":
        labels = [ignore_unlabelled(lab, a.boxes, a.scores) for lab, a in zip(labels, auts)]
    sets = {
        "detector": [d.boxes[d.scores >= t_score] for d in dets],
        "autolabeler": [a.boxes[a.scores >= t_score] for a in auts],
        "fused": [lab.positive_boxes for lab in labels],
    }
    return labels, sets


def autolabeler_targets(m: MethodConfig, store: PseudoLabelStore, r: int, plset: PseudoLabelSet
                        ) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """What the autolabeler is re-trained on after round ``r``: per frame boxes and scores."""
    if m.autolabeler_labels == "fused":
        return [lab.positive_boxes for _, lab in plset], [lab.scores[~lab.ignore] for _, lab in plset]
    # released code: the autolabeler's own boxes of this round with confidence >= own_min_score
    own = PseudoLabelStore(store.root / "autolabeler").load(r)
    keep = [lab.scores >= m.own_min_score for _, lab in own]
    return [lab.boxes[k] for (_, lab), k in zip(own, keep)], [lab.scores[k] for (_, lab), k in zip(own, keep)]


class WLST(SelfTraining):
    """WLST with the fusion ``config.fusion`` (see the module docstring)."""

    passes_per_epoch: ClassVar[float] = 1.6

    def __init__(self, ctx: Any, config: MethodConfig) -> None:
        super().__init__(ctx, config)
        self.aut: Path | None = None
        self.kind = config.autolabeler_kind or ctx.cfg.autolabeler.kind
        self.trained = ctx.autolabeler_kind(self.kind).trainable

    @classmethod
    def requires(cls, cfg: ExperimentConfig, m: MethodConfig) -> tuple[str, ...]:
        """The detector of ``m.init`` and the autolabeler's pre-training unless its kind is not
        trainable (CLOCs3D also learns from the ROS detector)."""
        out = [keys.pretrain_stage(m.init)]
        if autolabeler_trainable(m.autolabeler_kind or cfg.autolabeler.kind):
            out.append(AUTOLABELER)
        if m.fusion == "clocs" and m.init != "ros":
            out.append(keys.pretrain_stage("ros"))
        return tuple(out)

    @classmethod
    def train_records(cls, cfg: ExperimentConfig, m: MethodConfig) -> int:
        """The detector's epochs and the autolabeler's phases of every round (if it is trained)."""
        s = cfg.selftrain
        if not autolabeler_trainable(m.autolabeler_kind or cfg.autolabeler.kind):
            return s.epochs
        return s.epochs + cls.rounds(cfg, m) * (s.autolabeler_seg_epochs + s.autolabeler_box_epochs)

    def start(self) -> None:
        """The source autolabeler (and CLOCs3D's ROS detector)."""
        self.aut = pretrained_autolabeler(self.ctx, self.kind)
        if self.m.fusion == "clocs":
            pretrained_detector(self.ctx, "ros")

    def infer(self, target: Sequence[Frame]) -> Any:
        """The current autolabeler's boxes of every frame (sharded over ranks)."""
        if self.aut is None:
            self.aut = pretrained_autolabeler(self.ctx, self.kind)
        return self.ctx.autolabel(self.aut, target, self.kind)

    def make_labels(self, r: int, target: Sequence[Frame], dets: Sequence[Any], extra: Any,
                    store: PseudoLabelStore) -> tuple[list[FramePseudoLabels], dict[str, list[np.ndarray]]]:
        """Fuse; store the detector's and the autolabeler's own sets beside the fused one."""
        ctx = self.ctx
        auts = extra
        labels, sets = fuse(build_fusion(ctx, self.m), self.m, ctx.cfg.consistency_for(self.m).t_score,
                            target, dets, auts)
        if not ctx.autolabeler_kind(self.kind).scored:  # no confidence to threshold: all its boxes
            sets["autolabeler"] = [a.boxes for a in auts]
        ids = frame_ids(target)
        PseudoLabelStore(store.root / "detector").save(PseudoLabelSet(
            ids, tuple(FramePseudoLabels.from_boxes(d.boxes, d.scores) for d in dets), r))
        PseudoLabelStore(store.root / "autolabeler").save(PseudoLabelSet(
            ids, tuple(FramePseudoLabels.from_boxes(a.boxes, a.scores, source=np.full(len(a), Source.AUTOLABELER, np.int8))
                       for a in auts), r))
        return labels, sets

    def after_detector(self, r: int, rounds: int, store: PseudoLabelStore, plset: PseudoLabelSet) -> None:
        """Re-train the autolabeler on the round's targets (rank 0; step ``<name>/round<r>/autolabeler``);
        a non-trainable one (FGR) stays as it is."""
        if not self.trained:
            return
        ctx, sched = self.ctx, self.ctx.cfg.selftrain
        aut_ck = self.aut
        aut_out = ctx.run.checkpoints / self.name / f"autolabeler_round_{r:03d}"
        step = self.step(f"round{r}", "autolabeler")

        def fn() -> dict[str, Any]:
            from wlst.models.autolabeler.config import FinetuneConfig

            assert aut_ck is not None
            al = ctx.load_autolabeler(aut_ck)
            boxes, scores = autolabeler_targets(self.m, store, r, plset)
            fcfg: FinetuneConfig = replace(ctx.cfg.autolabeler.finetune, seg_epochs=sched.autolabeler_seg_epochs,
                                           box_epochs=sched.autolabeler_box_epochs, seed=ctx.cfg.seed,
                                           progress=ctx.progress)
            # the autolabeler keeps its own (lower) box learning rate, following the detector's
            # per-round envelope: the detector's 1e-3 peak degraded it (R@0.7 of its target
            # boxes 25 -> 14 in one round of the full demo profile)
            box_lr = fcfg.box_lr * round_lr(ctx.cfg, r, rounds) / sched.lr
            logs = al.finetune(ctx.data.target_train(), boxes, scores, config=fcfg, box_lr=box_lr, round_index=r)
            ctx.phase_logs(step, logs)
            aut_out.mkdir(parents=True, exist_ok=True)
            al.save(aut_out / "autolabeler.safetensors", meta={"round": r})
            return {}

        ctx.on_main(step, fn)
        self.aut = aut_out / "autolabeler.safetensors"


register_method("wlst", WLST)
