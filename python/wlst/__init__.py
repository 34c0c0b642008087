"""wlst: weakly-supervised domain adaptation of LiDAR 3D object detectors.

Box convention everywhere: ``(x, y, z, dx, dy, dz, heading)`` in the LiDAR frame, metres,
``z`` at the box centre, heading in radians counter-clockwise from +x (see
:mod:`wlst.boxes`).

The geometry kernels live in the Rust extension :mod:`wlst._core` and are re-exported here
and in :mod:`wlst.geometry`.
"""

from __future__ import annotations

from wlst import _core
from wlst._core import (
    frustum_points,
    get_num_threads,
    hull_box_iou,
    iou_3d,
    iou_bev,
    iou_sparse_pairs,
    nms_bev,
    nms_bev_batched,
    points_in_boxes,
    points_in_boxes_count,
    project_corners,
    set_num_threads,
)
from wlst.errors import (
    CheckpointError,
    ConfigError,
    DataFormatError,
    InvalidInputError,
    WlstError,
)

__version__: str = _core.__version__

__all__ = [
    "__version__",
    "CheckpointError",
    "ConfigError",
    "DataFormatError",
    "InvalidInputError",
    "WlstError",
    "frustum_points",
    "get_num_threads",
    "hull_box_iou",
    "iou_3d",
    "iou_bev",
    "iou_sparse_pairs",
    "nms_bev",
    "nms_bev_batched",
    "points_in_boxes",
    "points_in_boxes_count",
    "project_corners",
    "set_num_threads",
]
