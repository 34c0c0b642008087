"""Rotated BEV NMS against a pure-Python greedy reference over shapely IoU."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

import wlst
from wlst.boxes import bev_corners
from wlst.errors import InvalidInputError


def shapely_iou_row(polys: np.ndarray, areas: np.ndarray, i: int, js: np.ndarray) -> np.ndarray:
    inter = shapely.area(shapely.intersection(polys[i], polys[js]))
    union = areas[i] + areas[js] - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def reference_nms(
    boxes: np.ndarray, scores: np.ndarray, thr: float, pre_max: int | None = None, post_max: int | None = None
) -> np.ndarray:
    """Textbook greedy NMS in float64: stable score order, suppress when IoU > thr."""
    boxes = np.asarray(boxes, np.float64)
    order = np.argsort(-np.asarray(scores, np.float64), kind="stable")
    if pre_max is not None:
        order = order[:pre_max]
    polys = shapely.polygons(bev_corners(boxes))
    areas = boxes[:, 3] * boxes[:, 4]
    removed = np.zeros(len(boxes), bool)
    keep: list[int] = []
    for p, i in enumerate(order):
        if post_max is not None and len(keep) >= post_max:
            break
        if removed[i]:
            continue
        keep.append(int(i))
        rest = order[p + 1 :]
        rest = rest[~removed[rest]]
        if rest.size:
            removed[rest[shapely_iou_row(polys, areas, int(i), rest) > thr]] = True
    return np.array(keep, np.int64)


def clustered(rng: np.random.Generator, n: int, n_obj: int = 12, centre: float = 70.0) -> tuple[np.ndarray, np.ndarray]:
    """Detector-like output: proposals jittered around objects (some flipped by pi)."""
    objs = np.empty((n_obj, 7))
    objs[:, 0] = centre + rng.uniform(-15, 15, n_obj)
    objs[:, 1] = -centre / 2 + rng.uniform(-15, 15, n_obj)
    objs[:, 2] = -0.9
    objs[:, 3:6] = (4.2, 1.8, 1.6)
    objs[:, 6] = rng.uniform(-np.pi, np.pi, n_obj)
    owner = rng.integers(0, n_obj, n)
    b = objs[owner].copy()
    b[:, :2] += rng.normal(0, 0.4, (n, 2))
    b[:, 3:6] *= 1 + rng.normal(0, 0.05, (n, 3))
    b[:, 6] += rng.normal(0, 0.1, n) + np.where(rng.random(n) < 0.1, np.pi, 0.0)
    scores = rng.random(n)
    return b, scores


@pytest.mark.parametrize("seed", range(12))
@pytest.mark.parametrize("thr", [0.1, 0.5, 0.7])
def test_matches_reference(seed: int, thr: float) -> None:
    rng = np.random.default_rng(seed)
    boxes, scores = clustered(rng, 150)
    ours = wlst.nms_bev(boxes, scores, thr)
    assert ours.dtype == np.int64
    ref = reference_nms(boxes, scores, thr)
    assert 1 < len(ref) < len(boxes)  # the case really suppresses
    np.testing.assert_array_equal(ours, ref)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_float32_input(dtype: Any) -> None:
    rng = np.random.default_rng(21)
    boxes, scores = clustered(rng, 200)
    b = boxes.astype(dtype)
    s = scores.astype(dtype)
    np.testing.assert_array_equal(wlst.nms_bev(b, s, 0.5), reference_nms(b.astype(np.float64), s.astype(np.float64), 0.5))


def exact_pair(length: float, shift: float, x0: float = 64.0, y0: float = -32.0) -> np.ndarray:
    """Two axis-aligned length x 1 boxes shifted along x: IoU = (L - d) / (L + d), exact in
    binary floating point for the integer cases used here."""
    return np.array([[x0, y0, 0.0, length, 1.0, 1.0, 0.0], [x0 + shift, y0, 0.0, length, 1.0, 1.0, 0.0]])


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("length, shift, thr", [(3.0, 1.0, 0.5), (4.0, 1.0, 0.6), (17.0, 3.0, 0.7), (2.0, 1.0, 1.0 / 3.0)])
def test_exactly_at_threshold(dtype: Any, length: float, shift: float, thr: float) -> None:
    """IoU == threshold survives (suppression is IoU > threshold); a hair closer is suppressed."""
    at = exact_pair(length, shift).astype(dtype)
    assert float(wlst.iou_bev(at[:1], at[1:])[0, 0]) == pytest.approx(thr, abs=1e-7)
    scores = np.array([0.9, 0.8], dtype)
    np.testing.assert_array_equal(wlst.nms_bev(at, scores, thr), [0, 1])
    np.testing.assert_array_equal(reference_nms(at, scores, thr), [0, 1])
    closer = exact_pair(length, shift * (1 - 1e-6)).astype(np.float64)
    np.testing.assert_array_equal(wlst.nms_bev(closer, scores, thr), [0])
    np.testing.assert_array_equal(reference_nms(closer, scores, thr), [0])
    further = exact_pair(length, shift * (1 + 1e-6)).astype(np.float64)
    np.testing.assert_array_equal(wlst.nms_bev(further, scores, thr), [0, 1])


def test_threshold_grid_of_pairs() -> None:
    """Many pairs placed on both sides of the threshold, in one call."""
    rows, scores = [], []
    for k, d in enumerate([1.0 - 1e-9, 1.0, 1.0 + 1e-9] * 5):
        pair = exact_pair(3.0, d, x0=64.0 + 10.0 * k)
        rows.append(pair)
        scores += [1.0 - 0.01 * k, 0.5 - 0.01 * k]
    boxes = np.concatenate(rows)
    s = np.array(scores)
    ours = wlst.nms_bev(boxes, s, 0.5)
    np.testing.assert_array_equal(ours, reference_nms(boxes, s, 0.5))
    # IoU(1 - 1e-9) > 0.5 suppresses; shift 1 (IoU exactly 0.5) and 1 + 1e-9 keep both.
    assert len(ours) == 5 * 1 + 5 * 2 + 5 * 2


def test_ties_are_stable() -> None:
    b = np.array([[70.0, -20.0, -0.9, 4.0, 1.8, 1.6, 0.2]] * 4)
    b[:, 0] += [0.0, 0.05, 0.1, 0.15]
    for scores in (np.full(4, 0.5), np.array([0.3, 0.7, 0.7, 0.7]), np.array([0.0, -0.0, 0.0, -0.0])):
        ours = wlst.nms_bev(b, scores, 0.5)
        np.testing.assert_array_equal(ours, reference_nms(b, scores, 0.5))
    np.testing.assert_array_equal(wlst.nms_bev(b, np.full(4, 0.5), 0.5), [0])
    np.testing.assert_array_equal(wlst.nms_bev(b, np.array([0.3, 0.7, 0.7, 0.7]), 0.5), [1])
    # many ties in a clustered scene
    rng = np.random.default_rng(4)
    boxes, scores = clustered(rng, 200)
    scores = np.round(scores * 4) / 4
    np.testing.assert_array_equal(wlst.nms_bev(boxes, scores, 0.3), reference_nms(boxes, scores, 0.3))


@pytest.mark.parametrize("pre_max, post_max", [(None, 5), (40, None), (40, 7), (0, None), (None, 0), (1000, 1000)])
def test_pre_and_post_max(pre_max: int | None, post_max: int | None) -> None:
    rng = np.random.default_rng(9)
    boxes, scores = clustered(rng, 150)
    ours = wlst.nms_bev(boxes, scores, 0.4, pre_max=pre_max, post_max=post_max)
    np.testing.assert_array_equal(ours, reference_nms(boxes, scores, 0.4, pre_max, post_max))
    if post_max is not None:
        assert len(ours) <= post_max


def test_zero_size_and_empty() -> None:
    b = np.array([[0.0, 0, 0, 2, 2, 1, 0], [0.0, 0, 0, 0, 2, 1, 0], [0.0, 0, 0, 2, 2, 1, 0]])
    np.testing.assert_array_equal(wlst.nms_bev(b, np.array([0.5, 0.9, 0.1]), 0.0), [1, 0])
    out = wlst.nms_bev(np.zeros((0, 7)), np.zeros(0), 0.5)
    assert out.shape == (0,) and out.dtype == np.int64
    assert wlst.nms_bev_batched(np.zeros((0, 7)), np.zeros(0), np.zeros(0, np.int64), 0.5).shape == (0,)


def reference_batched(
    boxes: np.ndarray, scores: np.ndarray, labels: np.ndarray, thr: float, pre_max: int | None, post_max: int | None
) -> np.ndarray:
    keep: list[int] = []
    for lab in np.unique(labels):
        idx = np.flatnonzero(labels == lab)
        keep += idx[reference_nms(boxes[idx], scores[idx], thr, pre_max, post_max)].tolist()
    k = np.array(keep, np.int64)
    # merged by descending score, ties by index (lexsort: last key is primary)
    return k[np.lexsort((k, -scores[k]))]


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("pre_max, post_max", [(None, None), (30, 6)])
def test_batched_matches_per_class_reference(seed: int, pre_max: int | None, post_max: int | None) -> None:
    rng = np.random.default_rng(100 + seed)
    boxes, scores = clustered(rng, 180)
    labels = rng.integers(-1, 3, len(boxes)).astype(np.int32)
    ours = wlst.nms_bev_batched(boxes, scores, labels, 0.4, pre_max=pre_max, post_max=post_max)
    np.testing.assert_array_equal(ours, reference_batched(boxes, scores, labels, 0.4, pre_max, post_max))
    # one class: the batched variant is plain NMS
    np.testing.assert_array_equal(
        wlst.nms_bev_batched(boxes, scores, np.zeros(len(boxes), np.uint8), 0.4), wlst.nms_bev(boxes, scores, 0.4)
    )


def test_batched_classes_do_not_suppress_each_other() -> None:
    b = np.array([[70.0, -20.0, -0.9, 4.0, 1.8, 1.6, 0.2]] * 4)
    s = np.array([0.9, 0.8, 0.7, 0.6])
    np.testing.assert_array_equal(wlst.nms_bev_batched(b, s, np.array([3, 1, 3, 1]), 0.5), [0, 1])
    np.testing.assert_array_equal(wlst.nms_bev(b, s, 0.5), [0])


box_st = st.tuples(
    st.floats(60, 80), st.floats(-30, -10), st.floats(-1, 0),
    st.floats(0.5, 5), st.floats(0.5, 3), st.floats(0.5, 2), st.floats(-np.pi, np.pi),
)


@settings(max_examples=60, deadline=None)
@given(st.lists(box_st, min_size=1, max_size=25), st.floats(0.05, 0.95))
def test_nms_properties(rows: list, thr: float) -> None:
    """Kept boxes pairwise <= thr; every dropped box overlaps a higher-ranked kept box > thr."""
    boxes = np.array(rows)
    rng = np.random.default_rng(len(rows))
    scores = rng.random(len(rows))
    keep = wlst.nms_bev(boxes, scores, thr)
    order = np.argsort(-scores, kind="stable")
    rank = np.empty(len(rows), int)
    rank[order] = np.arange(len(rows))
    assert np.all(np.diff(rank[keep]) > 0)
    polys = shapely.polygons(bev_corners(boxes))
    areas = boxes[:, 3] * boxes[:, 4]
    iou = np.stack([shapely_iou_row(polys, areas, i, np.arange(len(rows))) for i in range(len(rows))])
    near = np.abs(iou - thr) < 1e-9
    if near.any():
        return  # a decision within rounding of the threshold: either is correct
    kept = np.zeros(len(rows), bool)
    kept[keep] = True
    for i in keep:
        for j in keep:
            if i != j:
                assert iou[i, j] <= thr
    for j in np.flatnonzero(~kept):
        assert any(iou[i, j] > thr and rank[i] < rank[j] for i in keep)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"boxes": np.zeros((3, 6))}, "'boxes'"),
        ({"scores": np.zeros(2)}, "'scores'"),
        ({"scores": np.array([0.1, np.nan, 0.2])}, "'scores'"),
        ({"scores": np.zeros((3, 1))}, "'scores'"),
        ({"iou_threshold": 1.5}, "'iou_threshold'"),
        ({"iou_threshold": -0.1}, "'iou_threshold'"),
        ({"iou_threshold": float("nan")}, "'iou_threshold'"),
        ({"pre_max": -1}, "'pre_max'"),
        ({"post_max": -3}, "'post_max'"),
        ({"boxes": np.array([[0, 0, 0, -1, 1, 1, 0]] * 3, float)}, "negative"),
        ({"boxes": np.zeros((3, 7), np.int32)}, "dtype"),
    ],
)
def test_bad_input(kwargs: dict, match: str) -> None:
    args: dict[str, Any] = {"boxes": np.zeros((3, 7)), "scores": np.zeros(3), "iou_threshold": 0.5}
    args.update(kwargs)
    with pytest.raises(InvalidInputError, match=match):
        wlst.nms_bev(**args)


def test_batched_bad_labels() -> None:
    b, s = np.zeros((3, 7)), np.zeros(3)
    with pytest.raises(ValueError, match="'labels'"):
        wlst.nms_bev_batched(b, s, np.zeros(2, np.int64), 0.5)
    with pytest.raises(ValueError, match="'labels'"):
        wlst.nms_bev_batched(b, s, np.zeros(3), 0.5)  # float labels


def test_layouts_and_threads() -> None:
    rng = np.random.default_rng(5)
    boxes, scores = clustered(rng, 300)
    ref = wlst.nms_bev(boxes, scores, 0.5)
    np.testing.assert_array_equal(wlst.nms_bev(np.asfortranarray(boxes), scores, 0.5), ref)
    wide = np.zeros((300, 14))
    wide[:, ::2] = boxes
    np.testing.assert_array_equal(wlst.nms_bev(wide[:, ::2], scores[::-1][::-1], 0.5), ref)
    np.testing.assert_array_equal(wlst.nms_bev(boxes.tolist(), scores.tolist(), 0.5), ref)
    old = wlst.get_num_threads()
    try:
        wlst.set_num_threads(1)
        np.testing.assert_array_equal(wlst.nms_bev(boxes, scores, 0.5), ref)
        labels = np.arange(300) % 3
        batched = wlst.nms_bev_batched(boxes, scores, labels, 0.5)
        wlst.set_num_threads(2)
        np.testing.assert_array_equal(wlst.nms_bev_batched(boxes, scores, labels, 0.5), batched)
    finally:
        wlst.set_num_threads(0)
    assert wlst.get_num_threads() == old
