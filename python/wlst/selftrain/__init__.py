"""Self-training: pseudo-label store, ST3D machinery and the WLST framework.

* :mod:`~wlst.selftrain.methods` — the methods of the paper's tables as typed configs and the
  :class:`~wlst.selftrain.methods.ExperimentConfig` that runs them;
* :mod:`~wlst.selftrain.framework` — :class:`~wlst.selftrain.framework.Experiment`, the thin
  facade over :mod:`~wlst.selftrain.context` (the run's context and model factories),
  :mod:`~wlst.selftrain.stages` (the stage graph, declared once; :mod:`~wlst.selftrain.parallel`
  runs it on worker processes), :mod:`~wlst.selftrain.pretrain`, :mod:`~wlst.selftrain.adapt`
  (one class per method, registered by kind), :mod:`~wlst.selftrain.evaluation` and
  :mod:`~wlst.selftrain.results`; every key of a run directory comes from
  :mod:`~wlst.selftrain.keys`; DDP-aware;
* :mod:`~wlst.selftrain.demo` — ``wlst demo``'s typed profiles (``TINY``, ``QUICK``, ``BENCH``, ``BENCH_LONG`` = ``DEFAULT``, ``FULL``);
* :mod:`~wlst.selftrain.run_dir`, :mod:`~wlst.selftrain.store`, :mod:`~wlst.selftrain.plots`,
  :mod:`~wlst.selftrain.report`, :mod:`~wlst.selftrain.services` — run directories,
  pseudo-label files (and KITTI export), figures, tables, ``log.txt`` and TensorBoard;
* :mod:`~wlst.selftrain.cli` — ``wlst pretrain / selftrain / pseudo-label / compare / demo``.

The torch-dependent modules are imported on use (``import wlst.selftrain`` stays light).
"""

from wlst.selftrain.st3d import ST3DConfig, greedy_match, memory_ensemble, triplet_partition
from wlst.selftrain.store import FramePseudoLabels, PseudoLabelSet, PseudoLabelStore

__all__ = [
    "FramePseudoLabels",
    "PseudoLabelSet",
    "PseudoLabelStore",
    "ST3DConfig",
    "greedy_match",
    "memory_ensemble",
    "triplet_partition",
]
