"""Affine transforms and projections of point arrays.

The map runs in the Rust core (:func:`wlst._core.affine_points`: one pass over the points,
no temporaries); each coordinate is ``((a0 x + a1 y) + a2 z) + t`` in float64, bit for bit
the numpy expression ``m[i, 0] * x + m[i, 1] * y + m[i, 2] * z + m[i, 3]`` on float64
columns (``tests/geometry/test_transform.py``). ``(N, 3) @ (3, 3)`` through BLAS, with its tiny inner
dimension, is slower and oversubscribes threads inside DataLoader workers.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from wlst import _core
from wlst.errors import InvalidInputError

__all__ = ["affine_points", "affine_xyz", "project_xyz"]


def _float_points(points: npt.ArrayLike) -> npt.NDArray[np.floating]:
    a = np.asarray(points)
    if a.dtype not in (np.float32, np.float64):
        a = a.astype(np.float64)
    return a


def affine_xyz(points: npt.ArrayLike, matrix: npt.ArrayLike, dtype: type = np.float32) -> npt.NDArray[np.floating]:
    """``(N, 3)`` = ``matrix[:3, :3] @ p + matrix[:3, 3]`` for the x, y, z of ``(N, >=3)``
    points; ``matrix`` is (3, 4) or (4, 4) (a fourth row is ignored). Computed in float64,
    returned as ``dtype`` (float32 or float64); NaN / inf coordinates propagate."""
    if dtype not in (np.float32, np.float64):
        raise InvalidInputError(f"argument 'dtype': must be numpy.float32 or numpy.float64, got {dtype!r}")
    return _core.affine_points(_float_points(points), matrix, float64=dtype is np.float64)


def affine_points(points: npt.ArrayLike, matrix: npt.ArrayLike) -> npt.NDArray[np.float32]:
    """A float32 copy of ``(N, C >= 3)`` points with their x, y, z mapped by ``matrix`` ((3, 4)
    or (4, 4), as :func:`affine_xyz`) and the other columns (intensity, ...) copied."""
    return _core.affine_points(_float_points(points), matrix, keep_columns=True)


def project_xyz(
    points: npt.NDArray[np.floating], lidar_to_image: npt.NDArray[np.floating]
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """``(u, v, depth)`` (each (N,)) of ``(N, >=3)`` points under a (3, 4) projection;
    ``u, v`` are inf/NaN where depth is 0."""
    h = np.asarray(affine_xyz(points, lidar_to_image, dtype=np.float64), dtype=np.float64)
    d = h[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u, v = h[:, 0] / d, h[:, 1] / d
    return u, v, d
