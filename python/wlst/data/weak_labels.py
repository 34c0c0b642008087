"""2D weak labels made by projecting 3D boxes into cameras (nuScenes has no 2D labels).

For one 3D box and one camera: the box (a convex polytope) is clipped at the camera's near
plane (so corners behind the camera cannot wrap around through infinity), its remaining
vertices are projected, their convex hull is clipped to the image, and the bounding
rectangle of what is left is the 2D box. A box is visible in a camera when that clipped hull
has positive width and height. The hull comes from :func:`wlst._core.project_corners`.

(mmdetection3d's nuScenes converter drops the corners behind the camera instead of clipping
the edges at the near plane; for boxes entirely in front of the camera both rules agree.)
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from wlst import _core
from wlst.boxes import as_boxes
from wlst.data.frame import Camera

__all__ = ["project_boxes_to_image", "weak_labels_from_boxes", "NEAR_PLANE"]

#: Default near-plane depth (metres, the third homogeneous coordinate) for clipping.
NEAR_PLANE = 0.1


def project_boxes_to_image(
    boxes: npt.ArrayLike,
    lidar_to_image: npt.ArrayLike,
    image_size: tuple[int, int],
    near: float = NEAR_PLANE,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.bool_]]:
    """2D boxes of ``(N, 7)`` LiDAR boxes in one camera (near-clipped hull, image-clipped).

    Args:
        boxes: (N, 7) boxes in the same LiDAR frame as ``lidar_to_image`` expects.
        lidar_to_image: (3, 4) projection (depth is the third homogeneous coordinate).
        image_size: ``(width, height)`` pixels; the hull is clipped to ``[0, w] x [0, h]``.
        near: near-plane depth (metres, > 0) at which the box is clipped.

    Returns:
        ``rects`` (N, 4) float64 ``(x1, y1, x2, y2)`` (NaN where not visible) and
        ``visible`` (N,) bool (the clipped hull has positive width and height).
    """
    b = as_boxes(boxes)
    w, h = float(image_size[0]), float(image_size[1])
    _, offsets, verts = _core.project_corners(b, lidar_to_image, near=near, image_size=(w, h))
    rects = np.full((len(b), 4), np.nan)
    visible = np.zeros(len(b), bool)
    for i in range(len(b)):
        v = verts[offsets[i]:offsets[i + 1]]
        if len(v) == 0:
            continue
        lo, hi = v.min(0), v.max(0)
        if hi[0] > lo[0] and hi[1] > lo[1]:
            rects[i] = (lo[0], lo[1], hi[0], hi[1])
            visible[i] = True
    return rects, visible


def weak_labels_from_boxes(
    boxes: npt.ArrayLike,
    cameras: Sequence[Camera],
    near: float = NEAR_PLANE,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int32], npt.NDArray[np.int32]]:
    """One 2D box per visible (box, camera) pair, cameras in order, boxes in order within each.

    Returns ``boxes2d`` (K, 4), ``camera_index`` (K,) int32 into ``cameras`` and
    ``box_index`` (K,) int32 into ``boxes``. Visibility depends only on the geometry
    (never on how many LiDAR points a box holds).
    """
    b = as_boxes(boxes)
    out_r, out_c, out_b = [], [], []
    for ci, cam in enumerate(cameras):
        r, vis = project_boxes_to_image(b, cam.lidar_to_image, cam.image_size, near)
        idx = np.flatnonzero(vis)
        out_r.append(r[idx])
        out_c.append(np.full(len(idx), ci, np.int32))
        out_b.append(idx.astype(np.int32))
    if not out_r:
        return np.zeros((0, 4)), np.zeros(0, np.int32), np.zeros(0, np.int32)
    return np.concatenate(out_r), np.concatenate(out_c), np.concatenate(out_b)
