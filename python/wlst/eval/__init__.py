"""Evaluation: the official KITTI protocol, ring-view evaluation for 360-degree targets,
field-of-view filtering, the closed gap, and pseudo-label quality.

* :func:`kitti_eval` — AP_R40 / AP_R11 for bbox / bev / 3d / aos, easy / moderate / hard,
  both overlap settings, agreeing with the Python KITTI devkit (:mod:`wlst.eval.kitti`).
* :func:`ring_eval` — the same AP computation over the full scan in the LiDAR frame, no
  difficulty split, optional range bins (:mod:`wlst.eval.ring`).
* :class:`KittiAnnotations` and the label / result file readers, and
  :func:`lidar_boxes_to_kitti` to turn LiDAR boxes into camera-frame annotations.
* :func:`fov_mask` / :func:`filter_fov`, :func:`closed_gap`.
* ``pseudo_label_quality`` / ``pseudo_label_report`` / ``pseudo_label_bias`` (from
  :mod:`wlst.eval.pseudo_labels`, imported on first use).
"""

from __future__ import annotations

from typing import Any

from wlst.eval.annotations import (
    KittiAnnotations,
    KittiLabelLike,
    lidar_boxes_to_kitti,
    read_image_set,
    read_kitti_label_dir,
    read_kitti_label_file,
    read_kitti_result_dir,
    write_kitti_result_file,
)
from wlst.eval.kitti import CLASS_NAMES, MIN_OVERLAPS, KittiEvalResult, kitti_eval
from wlst.eval.metrics import closed_gap, filter_fov, fov_mask
from wlst.eval.ring import RingEvalResult, ring_eval

__all__ = [
    "CLASS_NAMES",
    "MIN_OVERLAPS",
    "KittiAnnotations",
    "KittiEvalResult",
    "KittiLabelLike",
    "RingEvalResult",
    "closed_gap",
    "filter_fov",
    "fov_mask",
    "kitti_eval",
    "lidar_boxes_to_kitti",
    "read_image_set",
    "read_kitti_label_dir",
    "read_kitti_label_file",
    "read_kitti_result_dir",
    "ring_eval",
    "write_kitti_result_file",
]

_LAZY = {name: "wlst.eval.pseudo_labels" for name in
         ("pseudo_label_quality", "pseudo_label_report", "pseudo_label_bias", "PseudoLabelQuality", "PseudoLabelReport",
          "PseudoLabelBias")}


def __getattr__(name: str) -> Any:
    """Lazily export the pseudo-label quality helpers (their module is optional)."""
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module 'wlst.eval' has no attribute {name!r}")
    import importlib

    try:
        return getattr(importlib.import_module(mod), name)
    except ModuleNotFoundError as e:
        if e.name != mod:
            raise
        raise AttributeError(f"module 'wlst.eval' has no attribute {name!r} ({mod} is not installed)") from None
