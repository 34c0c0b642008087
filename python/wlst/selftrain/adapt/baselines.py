"""The methods without pseudo-labels: Source Only / SN (the pre-trained detector on the
target) and the Oracle (the detector trained on the target's ground truth)."""

from __future__ import annotations

import time
from typing import Any

from wlst.selftrain import keys
from wlst.selftrain.adapt.base import FrameCounts, Method, register_method
from wlst.selftrain.evaluate import TargetScore
from wlst.selftrain.evaluation import eval_step, log_eval, result_dir
from wlst.selftrain.methods import ExperimentConfig, MethodConfig
from wlst.selftrain.pretrain import pretrained_detector

__all__ = ["Oracle", "SourceOnly"]


class SourceOnly(Method):
    """Source Only (``init = "plain"``; ``source_only_ros``: ``"ros"``) and SN (``init = "sn"``):
    the pre-trained detector, evaluated on the target."""

    def run(self) -> TargetScore:
        """The cached evaluation of the pre-trained detector."""
        init = self.m.init
        s = eval_step(self.ctx, keys.eval_step(f"pretrained_{init}"), pretrained_detector(self.ctx, init),
                      result_dir(self.ctx, self.name, 0))
        log_eval(self.ctx, self.name, 0, s)
        return s


class Oracle(Method):
    """The detector trained from scratch on the target's ground truth (the upper bound)."""

    @classmethod
    def requires(cls, cfg: ExperimentConfig, m: MethodConfig) -> tuple[str, ...]:
        """Nothing: it starts from scratch."""
        return ()

    @classmethod
    def cost(cls, cfg: ExperimentConfig, m: MethodConfig, n: FrameCounts) -> float:
        """Training epochs x target frames, plus the evaluation."""
        return cfg.pretrain.epochs * n.target + 0.2 * n.val

    @classmethod
    def train_records(cls, cfg: ExperimentConfig, m: MethodConfig) -> int:
        """One per epoch."""
        return cfg.pretrain.epochs

    def run(self) -> TargetScore:
        """Train on the target ground truth (step ``<name>/detector``), evaluate."""
        from wlst.data.augment import Compose
        from wlst.models.detector.train import train_detector

        ctx, cfg = self.ctx, self.ctx.cfg
        out = ctx.run.checkpoints / f"detector_{self.name}"
        step = self.step("detector")

        def fn() -> dict[str, Any]:
            frames = ctx.data.target_train_gt()
            ctx.info(f"[{self.name}] detector on the target ground truth ({len(frames)} frames)")
            t0 = time.perf_counter()
            model = ctx.new_detector()
            tcfg = cfg.pretrain.train_config(Compose(cfg.pretrain.world_augmentations()), seed=cfg.seed,
                                             progress=ctx.progress)
            res = train_detector(model, frames, None, tcfg, out_dir=out, resume=True, on_epoch_end=ctx.train_logger(step))
            ctx.backfill(step, res.history)
            return {"seconds": time.perf_counter() - t0}

        ctx.collective(step, fn)
        s = eval_step(ctx, keys.eval_step(self.name, "final"), out / "last.safetensors", result_dir(ctx, self.name, 0))
        log_eval(ctx, self.name, cfg.pretrain.epochs, s)
        return s


register_method("none", SourceOnly)
register_method("oracle", Oracle)
