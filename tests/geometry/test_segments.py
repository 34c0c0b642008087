"""``_core.segment_argmax`` against a numpy loop."""

from __future__ import annotations

import numpy as np
import pytest

from wlst import _core


def reference(values: np.ndarray, segments: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    rows = np.full((n, values.shape[1]), -1, np.int64)
    ties = np.zeros((n, values.shape[1]), np.int64)
    for s in range(n):
        members = np.flatnonzero(segments == s)
        for c in range(values.shape[1]):
            if len(members) == 0:
                continue
            v = values[members, c]
            nan = np.isnan(v)
            if nan.any():
                rows[s, c], ties[s, c] = members[np.argmax(nan)], 1
            else:
                m = v.max()
                rows[s, c], ties[s, c] = members[np.argmax(v == m)], int((v == m).sum())
    return rows, ties


@pytest.mark.parametrize("seed", range(4))
def test_matches_the_numpy_loop(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n_rows, n_seg, cols = 400, 37, 11
    # few distinct values: many ties; some segments empty
    v = rng.integers(-3, 4, (n_rows, cols)).astype(np.float32)
    v[rng.random(v.shape) < 0.01] = np.nan
    v[rng.random(v.shape) < 0.01] = -np.inf
    seg = rng.integers(0, n_seg - 5, n_rows)
    if seed % 2:  # runs of rows in one segment that come back later, as a LiDAR scan's pillars
        seg = np.repeat(rng.integers(0, n_seg - 5, n_rows // 4), 4)[:n_rows]
    rows, ties = _core.segment_argmax(v, seg, n_seg)
    want_rows, want_ties = reference(v, seg, n_seg)
    np.testing.assert_array_equal(rows, want_rows)
    np.testing.assert_array_equal(ties, want_ties)
    # a non-contiguous view and int32 segments give the same
    wide = np.zeros((n_rows, 2 * cols), np.float32)
    wide[:, ::2] = v
    r2, t2 = _core.segment_argmax(wide[:, ::2], seg.astype(np.int32), n_seg)
    np.testing.assert_array_equal(r2, rows)
    np.testing.assert_array_equal(t2, ties)


def test_gather_equals_amax() -> None:
    torch = pytest.importorskip("torch")
    rng = np.random.default_rng(5)
    v = rng.normal(size=(1000, 8)).astype(np.float32)
    seg = rng.integers(0, 50, 1000)
    rows, _ = _core.segment_argmax(v, seg, 50)
    h = torch.from_numpy(v)
    want = h.new_zeros(50, 8).scatter_reduce(0, torch.from_numpy(seg)[:, None].expand_as(h), h, reduce="amax",
                                             include_self=False)
    assert torch.equal(h.gather(0, torch.from_numpy(rows)), want)


@pytest.mark.parametrize(
    ("values", "segments", "n", "match"),
    [
        (np.zeros((3, 2), np.float64), np.zeros(3, np.int64), 1, "values.*float32"),
        (np.zeros(3, np.float32), np.zeros(3, np.int64), 1, "values"),
        (np.zeros((3, 2), np.float32), np.zeros(2, np.int64), 1, "segments"),
        (np.zeros((3, 2), np.float32), np.array([0, 1, 2]), 2, "segments\\[2\\] = 2"),
        (np.zeros((3, 2), np.float32), np.array([0, -1, 0]), 2, "segments\\[1\\] = -1"),
        (np.zeros((3, 2), np.float32), np.zeros(3), 1, "segments.*integer"),
        (np.zeros((3, 2), np.float32), np.zeros(3, np.int64), -1, "num_segments"),
    ],
)
def test_bad_input_names_the_argument(values: np.ndarray, segments: np.ndarray, n: int, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        _core.segment_argmax(values, segments, n)
