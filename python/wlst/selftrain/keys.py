"""Every key of a run directory, derived here and nowhere else.

Three kinds of keys name what a run has done (:class:`~wlst.selftrain.run_dir.RunDir`):

* **Stage keys** (``state.json`` ``done``): the schedulable stages of the graph
  (:mod:`wlst.selftrain.stages`): ``pretrain/plain``, ``pretrain/ros``, ``pretrain/sn``, ``pretrain/autolabeler``
  and ``method/<name>``. Each stage has a *scope*: the prefix of every step it records
  (``pretrain/ros`` for a pre-training, ``<name>`` for a method).
* **Step keys** (``state.json`` ``done``): the resumable steps inside a stage, ``<scope>/<part>/...``
  (``wlst/round0/labels``, ``wlst/round0/detector``, ``oracle/detector``), and the cached
  evaluations ``eval/...`` (:func:`eval_step`), shared by the methods that evaluate the same
  checkpoint.
* **Record keys** (``metrics.jsonl`` ``key``): training records ``train/<step>/<epoch or
  phase>`` (:func:`train`; so everything a stage trains is under ``train/<scope>/``,
  :func:`train_prefix`), evaluations ``eval/<method>/epoch<e>`` and pseudo-label quality
  ``pseudo_labels/<method>/round<r>/<source>``.
"""

from __future__ import annotations

__all__ = ["eval_record", "eval_step", "method_stage", "pretrain_stage", "quality_record", "scope_of", "step",
           "train", "train_prefix"]


def pretrain_stage(kind: str) -> str:
    """Stage key of a pre-training: ``"plain"``, ``"ros"``, ``"sn"`` (detector) or ``"autolabeler"``."""
    return f"pretrain/{kind}"


def method_stage(name: str) -> str:
    """Stage key of method ``name`` (its result, a :class:`~wlst.selftrain.results.MethodResult`)."""
    return f"method/{name}"


def scope_of(stage_key: str) -> str:
    """The scope of a stage (the prefix of its step keys): ``method/<name>`` -> ``<name>``,
    a pre-training -> its stage key."""
    kind, _, name = stage_key.partition("/")
    return name if kind == "method" else stage_key


def step(scope: str, *parts: str) -> str:
    """Key of a resumable step inside a stage of scope ``scope``."""
    return "/".join((scope, *parts))


def train(step_key: str, suffix: str = "") -> str:
    """Record key of a training record of step ``step_key`` (``suffix``: ``epoch3``, ``seg0``)."""
    return f"train/{step_key}/{suffix}" if suffix else f"train/{step_key}"


def train_prefix(scope: str) -> str:
    """Prefix of every training record key a stage of scope ``scope`` writes."""
    return f"train/{scope}/"


def eval_step(*parts: str) -> str:
    """Step key of a cached evaluation (``eval/pretrained_ros``, ``eval/wlst/round0``)."""
    return "/".join(("eval", *parts))


def eval_record(method: str, epoch: int) -> str:
    """Record key of method ``method``'s evaluation after ``epoch`` target epochs."""
    return f"eval/{method}/epoch{epoch}"


def quality_record(method: str, round_: int, source: str) -> str:
    """Record key of the quality of one pseudo-label set (``source``: detector, fused, ...)."""
    return f"pseudo_labels/{method}/round{round_}/{source}"
