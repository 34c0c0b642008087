"""Geometry kernels of wlst (the Rust core :mod:`wlst._core`), in one documented namespace.

Boxes are ``(N, 7)`` arrays ``(x, y, z, dx, dy, dz, heading)`` in the LiDAR frame, metres,
``z`` at the box centre, ``heading`` in radians counter-clockwise from +x about +z, ``dx``
the extent along the heading (see :mod:`wlst.boxes`). Points are ``(P, >=3)`` arrays whose
first three columns are LiDAR ``x, y, z`` in metres; further columns (intensity, ...) are
ignored.

Inputs
    float32 and float64 are accepted in any memory layout (C, Fortran, strided views;
    C-contiguous point clouds are read without a copy). Empty arrays are valid and give
    empty results of the right shape. Wrong ndim/shape/dtype, NaN or inf, negative box
    sizes and out-of-range parameters raise :class:`wlst.errors.InvalidInputError` (a
    ``ValueError``) naming the argument; the core never panics. Results are float32 unless
    stated (indices int64, point labels int32).

Precision
    Every pair (and every point) is computed in float64 relative to one box: IoU in the
    frame of the first box of the pair, points relative to the box centre. float32 inputs
    at real LiDAR ranges (70 m and more from the sensor) therefore lose nothing to
    cancellation; IoU agrees with float64 shapely to better than 1e-5. No containment
    margins are added anywhere.

Boundary rules
    - IoU: touching boxes -> 0, zero-size boxes -> 0 (never NaN), identical boxes and a
      heading offset of pi -> 1. 3D IoU is BEV overlap area x z-overlap / union volume.
    - NMS: boxes are visited by descending score, ties by ascending index (stable); a box
      is suppressed when its rotated BEV IoU with a kept box is strictly greater than
      ``iou_threshold`` (IoU exactly at the threshold survives). In
      :func:`nms_bev_batched`, ``pre_max``/``post_max`` apply per class and the merged
      result is sorted by score, so a global cap is a slice of it.
    - Points in boxes: strictly inside in the box frame, ``|lx| < dx/2``, ``|ly| < dy/2``,
      ``|z - cz| < dz/2``; points on a face are outside. :func:`points_in_boxes` gives each
      point the lowest index of the boxes containing it (or -1);
      :func:`points_in_boxes_count` counts a point for every box that contains it.
    - Frustums (:func:`frustum_points`): with ``h = lidar_to_image @ [x, y, z, 1]`` in
      float64, ``u = h0 / h2``, ``v = h1 / h2``, depth ``h2``, a point is in the 2D box
      ``(x1, y1, x2, y2)`` when ``x1 <= u < x2``, ``y1 <= v < y2`` and depth >
      ``min_depth`` (half-open, so adjacent boxes never share a point).
    - Projected hulls (:func:`project_corners`, :func:`hull_box_iou`): the 3D box is
      clipped by the near plane depth = ``near`` (edges crossing it contribute their
      intersection point; corners behind the camera never wrap around), the corners and
      crossings are projected, their convex hull is clipped to the image. ``mode="hull"``
      is the polygon's IoU with each 2D box, ``mode="hull_bbox"`` the IoU of its bounding
      rectangle (the authors' released code). Boxes behind the camera or outside the image
      give rows of 0; ``image_size=None`` skips the image clip.

Speed
    Disjoint pairs are rejected by their axis-aligned bounding rectangles (a sort-and-sweep
    broad phase) before any clipping; points are binned against a coarse BEV grid of the
    boxes. For sparse scenes :func:`iou_sparse_pairs` returns only the pairs with IoU >
    ``min_iou``, since writing a dense matrix is itself the cost floor.

Threads
    Kernels release the GIL and run on wlst's own rayon pool: :func:`set_num_threads` (0
    restores the default), else the ``WLST_NUM_THREADS`` environment variable, else the
    number of cores. The pool is rebuilt after ``fork``, so the kernels are safe inside
    PyTorch DataLoader workers. Results do not depend on the thread count.
"""

from __future__ import annotations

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

__all__ = [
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
