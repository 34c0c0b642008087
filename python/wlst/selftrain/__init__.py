"""Self-training: pseudo-label store, ST3D machinery and the WLST framework."""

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
