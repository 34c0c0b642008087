"""Parsers for the KITTI object file formats: point clouds (``velodyne/*.bin``), label files
and the KITTI difficulty levels.

Calibration files are parsed by :mod:`wlst.calib`, label files by :mod:`wlst.kitti_labels`
(the one reader, shared with :mod:`wlst.eval`; :class:`KittiObjects` and
:func:`read_kitti_labels` are its names re-exported here). Every parser raises
:class:`~wlst.errors.DataFormatError` naming the file (and the line) on malformed input.
"""

from __future__ import annotations

import stat
from pathlib import Path

import numpy as np
import numpy.typing as npt

from wlst.errors import DataFormatError
from wlst.kitti_labels import KittiAnnotations, read_kitti_label_file

__all__ = [
    "KittiObjects",
    "read_points_bin",
    "check_points_bin",
    "read_kitti_labels",
    "kitti_difficulty",
    "DIFFICULTY_MIN_HEIGHT",
    "DIFFICULTY_MAX_OCCLUSION",
    "DIFFICULTY_MAX_TRUNCATION",
    "MAX_POINT_COORDINATE",
]

#: Largest plausible |x|, |y| or |z| of a LiDAR point in its sensor / vehicle frame, metres.
#: A point file read with the wrong ``num_features`` puts other channels (Waymo's
#: timestamps, ~1.6e15) into x, y, z; such values are reported instead of returned.
MAX_POINT_COORDINATE = 1e5

#: KITTI difficulty thresholds (easy, moderate, hard): minimum 2D box height (px), maximum
#: occlusion level, maximum truncation.
DIFFICULTY_MIN_HEIGHT = (40.0, 25.0, 25.0)
DIFFICULTY_MAX_OCCLUSION = (0, 1, 2)
DIFFICULTY_MAX_TRUNCATION = (0.15, 0.30, 0.50)


#: The objects of one label file: the one container of :mod:`wlst.kitti_labels`.
KittiObjects = KittiAnnotations

#: The one label reader (:func:`wlst.kitti_labels.read_kitti_label_file`).
read_kitti_labels = read_kitti_label_file


def check_points_bin(path: str | Path, num_features: int) -> int:
    """Number of points in a ``float32 (N, num_features)`` ``.bin`` file, from its size only.

    Raises :class:`~wlst.errors.DataFormatError` if the file is missing or its size is not a
    multiple of the point stride (a truncated file).
    """
    stride = 4 * num_features
    try:
        st = Path(path).stat()
    except OSError as e:
        raise DataFormatError(path, f"cannot read point cloud: {e.strerror or e}") from e
    if not stat.S_ISREG(st.st_mode):
        raise DataFormatError(path, "cannot read point cloud: not a regular file (a directory?)")
    size = st.st_size
    if size % stride:
        raise DataFormatError(
            path, f"truncated point cloud: {size} bytes is not a multiple of the {stride}-byte "
                  f"point stride ({num_features} float32 values per point)")
    return size // stride


def read_points_bin(path: str | Path, num_features: int) -> npt.NDArray[np.float32]:
    """Read a ``float32 (N, num_features)`` point file (KITTI 4, Waymo-KITTI 6, nuScenes 5).

    Returns a writable (N, num_features) float32 array. Raises
    :class:`~wlst.errors.DataFormatError` on an unreadable or truncated file, non-finite
    coordinates, or coordinates beyond :data:`MAX_POINT_COORDINATE` (the sign of a file read
    with the wrong ``num_features``).
    """
    n = check_points_bin(path, num_features)
    try:
        pts = np.fromfile(path, dtype="<f4").reshape(n, num_features)
    except (OSError, ValueError) as e:
        raise DataFormatError(path, f"cannot read point cloud: {getattr(e, 'strerror', None) or e}") from None
    xyz = pts[:, :3]
    # fast path: the two reductions propagate NaN and see any infinity, so a frame within
    # +-MAX_POINT_COORDINATE passes without the per-point checks below
    if n == 0 or (-MAX_POINT_COORDINATE <= xyz.min() and xyz.max() <= MAX_POINT_COORDINATE):
        return pts.astype(np.float32, copy=False)
    if not np.isfinite(xyz).all():
        bad = int(np.flatnonzero(~np.isfinite(xyz).all(1))[0])
        raise DataFormatError(path, f"point {bad} has a NaN or infinite coordinate")
    far = np.abs(xyz).max(1) > MAX_POINT_COORDINATE if n else np.zeros(0, bool)
    if far.any():
        bad = int(np.flatnonzero(far)[0])
        raise DataFormatError(path, f"point {bad} has a coordinate of {np.abs(xyz[bad]).max():.3g} m (beyond "
                                    f"{MAX_POINT_COORDINATE:.0e} m): not a file of {num_features} float32 values "
                                    "per point? (check num_features)")
    return pts.astype(np.float32, copy=False)


def kitti_difficulty(
    bbox: npt.ArrayLike, occluded: npt.ArrayLike, truncated: npt.ArrayLike
) -> npt.NDArray[np.int32]:
    """KITTI difficulty per object: 0 easy, 1 moderate, 2 hard, -1 none of them.

    ``bbox`` (K, 4) pixels (the height is ``y2 - y1``), ``occluded`` (K,), ``truncated``
    (K,). An object gets the easiest level whose height, occlusion and truncation limits
    (:data:`DIFFICULTY_MIN_HEIGHT` etc.) it meets.
    """
    b = np.asarray(bbox, dtype=np.float64).reshape(-1, 4)
    occ = np.asarray(occluded).reshape(-1)
    tr = np.asarray(truncated, dtype=np.float64).reshape(-1)
    h = b[:, 3] - b[:, 1]
    out = np.full(len(b), -1, np.int32)
    for level in (2, 1, 0):  # hardest first so easier levels overwrite
        ok = (h >= DIFFICULTY_MIN_HEIGHT[level]) & (occ <= DIFFICULTY_MAX_OCCLUSION[level]) \
            & (occ >= 0) & (tr <= DIFFICULTY_MAX_TRUNCATION[level])
        out[ok] = level
    return out
