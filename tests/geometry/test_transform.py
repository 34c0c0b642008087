"""``_core.affine_points`` (and ``wlst.data.points``) against the numpy expression it replaces."""

from __future__ import annotations

import numpy as np
import pytest

from wlst import _core
from wlst.data.points import affine_points, affine_xyz, project_xyz
from wlst.errors import InvalidInputError


def numpy_reference(points: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """(N, 3) float64: ``m[i, 0] * x + m[i, 1] * y + m[i, 2] * z + m[i, 3]`` per row ``i``."""
    m = np.asarray(matrix, np.float64)
    x, y, z = (points[:, k].astype(np.float64) for k in range(3))
    return np.stack([m[i, 0] * x + m[i, 1] * y + m[i, 2] * z + m[i, 3] for i in range(3)], 1)


def random_affine(rng: np.random.Generator, rows: int = 4) -> np.ndarray:
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    m = np.eye(4)
    m[:3, :3] = q * rng.uniform(0.5, 2.0)
    m[:3, 3] = rng.uniform(-50, 50, 3)
    return m[:rows]


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("rows", [3, 4])
@pytest.mark.parametrize("n", [0, 1, 8191, 8192, 20_001])
def test_bitwise_equal_to_numpy(dtype: type, rows: int, n: int) -> None:
    rng = np.random.default_rng(n + rows)
    pts = (rng.normal(size=(n, 5)) * 40).astype(dtype)
    m = random_affine(rng, rows)
    want = numpy_reference(pts, m)
    xyz64 = _core.affine_points(pts, m, float64=True)
    assert xyz64.dtype == np.float64 and xyz64.shape == (n, 3)
    np.testing.assert_array_equal(xyz64, want)
    xyz32 = _core.affine_points(pts, m)
    assert xyz32.dtype == np.float32
    np.testing.assert_array_equal(xyz32, want.astype(np.float32))
    full = _core.affine_points(pts, m, keep_columns=True)
    assert full.shape == (n, 5) and full.dtype == np.float32
    np.testing.assert_array_equal(full[:, :3], want.astype(np.float32))
    np.testing.assert_array_equal(full[:, 3:], pts[:, 3:].astype(np.float32))


def test_strided_input_and_wrappers() -> None:
    rng = np.random.default_rng(1)
    base = (rng.normal(size=(300, 8)) * 10).astype(np.float32)
    view = base[::3, 1:6]  # neither row- nor column-contiguous
    m = random_affine(rng)
    want = numpy_reference(view, m)
    np.testing.assert_array_equal(affine_xyz(view, m, dtype=np.float64), want)
    np.testing.assert_array_equal(affine_xyz(view, m), want.astype(np.float32))
    out = affine_points(view, m)
    np.testing.assert_array_equal(out[:, :3], want.astype(np.float32))
    np.testing.assert_array_equal(out[:, 3:], view[:, 3:])
    assert not np.shares_memory(out, base)
    # integer points are widened to float64 first
    ints = np.arange(12).reshape(4, 3)
    np.testing.assert_array_equal(affine_xyz(ints, m, dtype=np.float64), numpy_reference(ints.astype(np.float64), m))


def test_project_xyz_matches_the_pinhole_formula() -> None:
    rng = np.random.default_rng(2)
    pts = rng.uniform([2, -10, -2], [60, 10, 2], (500, 3))
    p = np.array([[700.0, -600.0, 5.0, 40.0], [350.0, 2.0, -700.0, 3.0], [1.0, 0.01, 0.02, 0.1]])
    u, v, d = project_xyz(pts, p)
    h = numpy_reference(pts, p)
    np.testing.assert_array_equal(d, h[:, 2])
    np.testing.assert_array_equal(u, h[:, 0] / h[:, 2])
    np.testing.assert_array_equal(v, h[:, 1] / h[:, 2])


def test_non_finite_points_propagate() -> None:
    pts = np.array([[np.nan, 0.0, 0.0], [1.0, np.inf, 0.0], [1.0, 2.0, 3.0]], np.float32)
    m = np.eye(4)
    m[0, 1] = 0.5
    out = _core.affine_points(pts, m, float64=True)
    with np.errstate(invalid="ignore"):
        want = numpy_reference(pts, m)
    np.testing.assert_array_equal(out, want)  # NaN where numpy has NaN (0 * nan included)
    assert np.isnan(out[0]).all() and np.isinf(out[1, :2]).all()
    np.testing.assert_array_equal(out[2], [2.0, 2.0, 3.0])


@pytest.mark.parametrize(
    ("points", "matrix", "match"),
    [
        (np.zeros((4, 2)), np.eye(4), "points"),
        (np.zeros(12), np.eye(4), "points"),
        (np.zeros((4, 3), np.int32), np.eye(4), "points.*dtype"),
        (np.zeros((4, 3)), np.eye(3), "matrix"),
        (np.zeros((4, 3)), np.eye(5, 4), "matrix"),
        (np.zeros((4, 3)), np.full((3, 4), np.nan), "matrix"),
        (np.zeros((4, 3)), np.array([["a"] * 4] * 3), "matrix"),
    ],
)
def test_bad_input_names_the_argument(points: np.ndarray, matrix: np.ndarray, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        _core.affine_points(points, matrix)


def test_bad_dtype_argument() -> None:
    with pytest.raises(InvalidInputError, match="dtype"):
        affine_xyz(np.zeros((2, 3)), np.eye(4), dtype=np.float16)
