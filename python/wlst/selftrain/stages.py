"""The stage graph of an experiment, declared once, and its sequential runner.

:func:`build_graph` turns a config into :class:`Stage` objects: the pre-trainings the
configured methods need (:meth:`~wlst.selftrain.adapt.base.Method.requires`) and one stage per
method. Each stage has a key (:mod:`wlst.selftrain.keys`), its dependencies, an estimated
cost, what it writes (the prefix of its training records and how many) and a ``run(ctx)``.
:func:`run_sequential` runs them in order in this process (every rank under torchrun);
:func:`wlst.selftrain.parallel.run_stages` runs the same graph on worker processes. Every
stage is resumable and records itself done in ``state.json``, so a killed run resumes at
the first unfinished stage (and inside it at its first unfinished step).

Costs are detector frame passes: source pre-training ``epochs x frames``; the autolabeler
half a pass per frame and epoch; ST3D 1.1 and WLST 1.6 passes per target frame and epoch
(pseudo-labelling, and WLST's autolabeler labelling and re-training); an evaluation 0.2 per
validation frame — ratios measured on the full demo profile.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from wlst.errors import ConfigError
from wlst.selftrain import keys
from wlst.selftrain.adapt import FUSION_BUILDERS, FrameCounts, method_class, run_method
from wlst.selftrain.context import RunContext
from wlst.selftrain.evaluation import eval_step, result_dir
from wlst.selftrain.methods import ExperimentConfig
from wlst.selftrain.pretrain import AUTOLABELER, DETECTOR_KINDS, pretrained_autolabeler, pretrained_detector

__all__ = ["PRETRAIN_STAGES", "PretrainSpec", "Stage", "build_graph", "frame_counts", "priorities",
           "register_pretrain", "run_sequential"]


@dataclass(frozen=True)
class Stage:
    """One schedulable stage.

    Attributes:
        key: ``pretrain/ros``, ``pretrain/sn``, ``pretrain/autolabeler`` or ``method/<name>``.
        deps: keys of the stages that must be done first.
        cost: estimated work (frame passes); orders the ready stages of ``--jobs``.
        train_records: how many training records it writes in all (progress bars).
        run: runs (or resumes, or skips when done) the stage in a context.
    """

    key: str
    deps: tuple[str, ...]
    cost: float
    train_records: int
    run: Callable[[RunContext], Any]

    @property
    def scope(self) -> str:
        """The prefix of the stage's step keys (:func:`keys.scope_of`)."""
        return keys.scope_of(self.key)

    @property
    def train_prefix(self) -> str:
        """The prefix of every training record key the stage writes."""
        return keys.train_prefix(self.scope)


def frame_counts(ctx: RunContext) -> FrameCounts:
    """The frame counts of the context's domains."""
    d = ctx.data
    return FrameCounts(len(d.source_train()), len(d.target_train()), len(d.target_val()))


@dataclass(frozen=True)
class PretrainSpec:
    """A pre-training stage a method may require: its cost, its training records, its run."""

    cost: Callable[[ExperimentConfig, FrameCounts], float]
    records: Callable[[ExperimentConfig], int]
    run: Callable[[RunContext], Any]


#: Pre-training stages by stage key, in the order they are planned (one registration each).
PRETRAIN_STAGES: dict[str, PretrainSpec] = {}


def register_pretrain(key: str, spec: PretrainSpec) -> PretrainSpec:
    """Register pre-training stage ``key`` (returns ``spec``)."""
    PRETRAIN_STAGES[key] = spec
    return spec


def _pretrain_detector_stage(kind: str) -> Callable[[RunContext], Any]:
    def run(ctx: RunContext) -> Any:
        ck = pretrained_detector(ctx, kind)
        return eval_step(ctx, keys.eval_step(f"pretrained_{kind}"), ck, result_dir(ctx, f"pretrained_{kind}", 0))

    return run


for _kind in DETECTOR_KINDS:
    register_pretrain(keys.pretrain_stage(_kind), PretrainSpec(
        lambda cfg, n: cfg.pretrain.epochs * n.source + 0.2 * n.val, lambda cfg: cfg.pretrain.epochs,
        _pretrain_detector_stage(_kind)))
register_pretrain(AUTOLABELER, PretrainSpec(
    lambda cfg, n: 0.5 * (cfg.autolabeler.train.seg_epochs + cfg.autolabeler.train.box_epochs) * n.source,
    lambda cfg: cfg.autolabeler.train.seg_epochs + cfg.autolabeler.train.box_epochs, pretrained_autolabeler))


def _method_stage(name: str) -> Callable[[RunContext], Any]:
    return lambda ctx: run_method(ctx, name)


def build_graph(cfg: ExperimentConfig, n: FrameCounts | None = None) -> list[Stage]:
    """The stages of ``cfg.methods``: the pre-trainings they need (in the order of
    :data:`PRETRAIN_STAGES`), then the methods in config order. ``n`` sizes the costs
    (default 1 frame each)."""
    n = n or FrameCounts()
    methods: list[Stage] = []
    for name in cfg.methods:
        m = cfg.method(name)
        cls = method_class(m)
        if m.selftrain == "wlst" and m.fusion not in FUSION_BUILDERS:
            raise ConfigError(f"method {name!r}: unknown fusion {m.fusion!r}; known: {', '.join(FUSION_BUILDERS)}")
        methods.append(Stage(keys.method_stage(name), cls.requires(cfg, m), cls.cost(cfg, m, n),
                             cls.train_records(cfg, m), _method_stage(name)))
    need = {d for s in methods for d in s.deps}
    unknown = need - set(PRETRAIN_STAGES)
    if unknown:
        raise ConfigError(f"methods depend on unknown stages {sorted(unknown)}; known: {list(PRETRAIN_STAGES)}")
    pre = [Stage(k, (), spec.cost(cfg, n), spec.records(cfg), spec.run) for k, spec in PRETRAIN_STAGES.items()
           if k in need]
    return pre + methods


def priorities(stages: Sequence[Stage]) -> dict[str, float]:
    """Longest path of estimated cost from each stage to the end of the graph (itself included)."""
    succ: dict[str, list[str]] = {s.key: [] for s in stages}
    for s in stages:
        for d in s.deps:
            succ[d].append(s.key)
    cost = {s.key: s.cost for s in stages}
    memo: dict[str, float] = {}

    def prio(k: str) -> float:
        if k not in memo:
            memo[k] = cost[k] + max((prio(s) for s in succ[k]), default=0.0)
        return memo[k]

    return {s.key: prio(s.key) for s in stages}


def run_sequential(stages: Sequence[Stage], ctx: RunContext) -> None:
    """Run every stage in order in this process (dependencies come first in
    :func:`build_graph`'s order)."""
    done: set[str] = set()
    for s in stages:
        missing = [d for d in s.deps if d not in done]
        if missing:
            raise ConfigError(f"stage {s.key} runs before its dependencies {missing}")
        s.run(ctx)
        done.add(s.key)
