"""Rotated BEV / 3D IoU against shapely and Monte-Carlo oracles."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

import wlst
from wlst.errors import InvalidInputError


def bev_corners(b: np.ndarray) -> np.ndarray:
    c, s = np.cos(b[:, 6]), np.sin(b[:, 6])
    hx, hy = b[:, 3] / 2, b[:, 4] / 2
    lx = np.stack([hx, -hx, -hx, hx], 1)
    ly = np.stack([hy, hy, -hy, -hy], 1)
    x = b[:, 0:1] + c[:, None] * lx - s[:, None] * ly
    y = b[:, 1:2] + s[:, None] * lx + c[:, None] * ly
    return np.stack([x, y], -1)


def shapely_iou_bev(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    pa, pb = shapely.polygons(bev_corners(a)), shapely.polygons(bev_corners(b))
    inter = shapely.area(shapely.intersection(pa[:, None], pb[None, :]))
    union = (a[:, 3] * a[:, 4])[:, None] + (b[:, 3] * b[:, 4])[None, :] - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1), 0.0)


def shapely_iou_3d(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    pa, pb = shapely.polygons(bev_corners(a)), shapely.polygons(bev_corners(b))
    inter = shapely.area(shapely.intersection(pa[:, None], pb[None, :]))
    lo = np.maximum((a[:, 2] - a[:, 5] / 2)[:, None], (b[:, 2] - b[:, 5] / 2)[None])
    hi = np.minimum((a[:, 2] + a[:, 5] / 2)[:, None], (b[:, 2] + b[:, 5] / 2)[None])
    i3 = inter * np.clip(hi - lo, 0, None)
    union = np.prod(a[:, 3:6], 1)[:, None] + np.prod(b[:, 3:6], 1)[None] - i3
    return np.where(union > 0, i3 / np.where(union > 0, union, 1), 0.0)


def random_boxes(rng: np.random.Generator, n: int, centre: float = 70.0, spread: float = 6.0) -> np.ndarray:
    b = np.empty((n, 7))
    b[:, 0] = centre + rng.uniform(-spread, spread, n)
    b[:, 1] = -centre / 2 + rng.uniform(-spread, spread, n)
    b[:, 2] = rng.uniform(-1.5, 0.5, n)
    b[:, 3] = rng.uniform(0.5, 6.0, n)
    b[:, 4] = rng.uniform(0.5, 3.0, n)
    b[:, 5] = rng.uniform(0.5, 2.5, n)
    b[:, 6] = rng.uniform(-np.pi, np.pi, n)
    return b


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("seed", range(4))
def test_bev_matches_shapely(dtype: type, seed: int) -> None:
    rng = np.random.default_rng(seed)
    a = random_boxes(rng, 150).astype(dtype)
    b = random_boxes(rng, 120).astype(dtype)
    ours = wlst.iou_bev(a, b)
    assert ours.dtype == np.float32 and ours.shape == (150, 120)
    ref = shapely_iou_bev(a, b)
    assert (ref > 0).sum() > 500  # the suite really exercises overlaps
    assert np.abs(ours - ref).max() <= 1e-5


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_3d_matches_shapely(dtype: type) -> None:
    rng = np.random.default_rng(11)
    a = random_boxes(rng, 150).astype(dtype)
    b = random_boxes(rng, 150).astype(dtype)
    ours = wlst.iou_3d(a, b)
    ref = shapely_iou_3d(a, b)
    assert (ref > 0).sum() > 300
    assert np.abs(ours - ref).max() <= 1e-5


def test_3d_monte_carlo() -> None:
    rng = np.random.default_rng(5)
    a = np.array([[1.0, 2.0, 0.3, 4.0, 2.0, 1.5, 0.4]])
    b = np.array([[2.0, 2.5, 0.8, 3.5, 1.8, 1.2, -0.3]])
    n = 400_000
    lo = np.minimum(a[0, :3] - 3, b[0, :3] - 3)
    hi = np.maximum(a[0, :3] + 3, b[0, :3] + 3)
    p = rng.uniform(lo, hi, (n, 3))

    def inside(box: np.ndarray) -> np.ndarray:
        d = p - box[:3]
        c, s = np.cos(box[6]), np.sin(box[6])
        lx = d[:, 0] * c + d[:, 1] * s
        ly = -d[:, 0] * s + d[:, 1] * c
        return (np.abs(lx) < box[3] / 2) & (np.abs(ly) < box[4] / 2) & (np.abs(d[:, 2]) < box[5] / 2)

    ia, ib = inside(a[0]), inside(b[0])
    mc = (ia & ib).sum() / (ia | ib).sum()
    ours = float(wlst.iou_3d(a, b)[0, 0])
    assert abs(ours - mc) < 0.01


def test_adversarial_cases() -> None:
    base = np.array([70.0, -35.0, -0.9, 4.2, 1.8, 1.6, 0.3])
    cases = []
    cases.append((base, base, 1.0))  # identical
    rot = base.copy()
    rot[6] += np.pi
    cases.append((base, rot, 1.0))  # heading + pi
    touch = np.array([0.0, 0, 0, 2, 2, 2, 0])
    touch2 = np.array([2.0, 0, 0, 2, 2, 2, 0])
    cases.append((touch, touch2, 0.0))  # touching edges
    inner = np.array([0.0, 0, 0, 1, 1, 2, 0.7])
    outer = np.array([0.0, 0, 0, 4, 4, 2, 0.0])
    cases.append((inner, outer, 1.0 / 16.0))  # containment
    zero = base.copy()
    zero[3] = 0.0
    cases.append((zero, base, 0.0))  # zero size
    near_pi = base.copy()
    near_pi[6] = np.pi - 1e-9
    near_mpi = base.copy()
    near_mpi[6] = -np.pi + 1e-9
    cases.append((near_pi, near_mpi, 1.0))
    far = base.copy()
    far[:2] = (1e4, -1e4)
    cases.append((far, far, 1.0))  # coordinates near 1e4
    for a, b, want in cases:
        got = float(wlst.iou_bev(a[None], b[None])[0, 0])
        assert got == pytest.approx(want, abs=1e-6), (a, b)
    # collinear edges, tiny and huge boxes against shapely
    extra_a = np.array([[0, 0, 0, 2, 2, 1, 0], [0, 0, 0, 1e-3, 1e-3, 1, 0.1], [0, 0, 0, 200, 100, 5, 0.2]], float)
    extra_b = np.array([[1, 0, 0, 2, 4, 1, 0], [5e-4, 0, 0, 1e-3, 1e-3, 1, 0.1], [10, 5, 0, 150, 120, 5, -0.4]], float)
    assert np.abs(wlst.iou_bev(extra_a, extra_b) - shapely_iou_bev(extra_a, extra_b)).max() <= 1e-5


box_st = st.tuples(
    st.floats(-80, 80), st.floats(-80, 80), st.floats(-3, 3),
    st.floats(0.1, 8), st.floats(0.1, 4), st.floats(0.1, 3), st.floats(-np.pi, np.pi),
)


@settings(max_examples=200, deadline=None)
@given(box_st, st.floats(-3, 3), st.floats(-3, 3), st.floats(-1, 1), st.floats(-np.pi, np.pi))
def test_properties(a: tuple, ox: float, oy: float, dz: float, rot: float) -> None:
    a_ = np.array(a)
    b_ = a_.copy()
    b_[:3] += (ox, oy, dz)
    b_[3] *= 0.8
    b_[6] += rot
    A, B = a_[None], b_[None]
    v = float(wlst.iou_bev(A, B)[0, 0])
    assert 0.0 <= v <= 1.0
    assert v == pytest.approx(float(wlst.iou_bev(B, A)[0, 0]), abs=1e-6)  # symmetry
    assert float(wlst.iou_bev(A, A)[0, 0]) == pytest.approx(1.0, abs=1e-6)
    # invariance under a shared rotation about the origin and translation
    th = 0.7
    c, s = np.cos(th), np.sin(th)

    def move(x: np.ndarray) -> np.ndarray:
        y = x.copy()
        y[0] = c * x[0] - s * x[1] + 3.0
        y[1] = s * x[0] + c * x[1] - 2.0
        y[6] = x[6] + th
        return y

    v2 = float(wlst.iou_bev(move(a_)[None], move(b_)[None])[0, 0])
    assert v2 == pytest.approx(v, abs=1e-5)
    v3 = float(wlst.iou_3d(A, B)[0, 0])
    assert 0.0 <= v3 <= v + 1e-6


def test_layouts_and_empty() -> None:
    rng = np.random.default_rng(3)
    a = random_boxes(rng, 20)
    b = random_boxes(rng, 30)
    ref = wlst.iou_bev(a, b)
    assert np.array_equal(wlst.iou_bev(np.asfortranarray(a), b), ref)
    big = np.zeros((20, 14))
    big[:, ::2] = a
    assert np.array_equal(wlst.iou_bev(big[:, ::2], b), ref)  # strided view
    assert wlst.iou_bev(np.zeros((0, 7)), b).shape == (0, 30)
    assert wlst.iou_3d(a, np.zeros((0, 7))).shape == (20, 0)


def test_sparse_matches_dense() -> None:
    rng = np.random.default_rng(8)
    a = random_boxes(rng, 80)
    b = random_boxes(rng, 90)
    for kind, fn in (("bev", wlst.iou_bev), ("3d", wlst.iou_3d)):
        dense = fn(a, b)
        r, c, v = wlst.iou_sparse_pairs(a, b, kind=kind)
        assert np.array_equal(np.flatnonzero(dense.ravel() > 0), r * 90 + c)
        assert np.array_equal(dense[r, c], v)


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.zeros((3, 6)), "shape"),
        (np.zeros(7), "shape"),
        (np.zeros((2, 7), np.int64), "dtype"),
        (np.array([[0, 0, 0, 1, 1, 1, np.nan]]), "NaN"),
        (np.array([[0, 0, 0, 1, 1, 1, np.inf]]), "NaN"),
        (np.array([[0.0, 0, 0, -1, 1, 1, 0]]), "negative"),
    ],
)
def test_bad_input(bad: np.ndarray, match: str) -> None:
    good = np.zeros((1, 7))
    with pytest.raises(InvalidInputError, match=match):
        wlst.iou_bev(bad, good)
    with pytest.raises(ValueError, match="'b'"):
        wlst.iou_3d(good, bad)


def test_thread_knob() -> None:
    old = wlst.get_num_threads()
    try:
        wlst.set_num_threads(1)
        assert wlst.get_num_threads() == 1
        rng = np.random.default_rng(1)
        a = random_boxes(rng, 50)
        r1 = wlst.iou_bev(a, a)
        wlst.set_num_threads(2)
        assert np.array_equal(wlst.iou_bev(a, a), r1)
    finally:
        wlst.set_num_threads(0)  # 0: back to the default (WLST_NUM_THREADS or the cores)
        default = wlst.get_num_threads()
        if old != default:  # an earlier test chose a count: leave it as it was
            wlst.set_num_threads(old)
    assert default >= 1
    assert wlst.get_num_threads() == old
