"""Pseudo-label store: round trip, atomicity, versioning; ST3D partition and memory."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from wlst.errors import CheckpointError, InvalidInputError
from wlst.selftrain import (
    FramePseudoLabels,
    PseudoLabelSet,
    PseudoLabelStore,
    ST3DConfig,
    greedy_match,
    memory_ensemble,
    triplet_partition,
)


def box(x: float, y: float = 0.0) -> list[float]:
    return [x, y, 0.8, 3.9, 1.6, 1.5, 0.1]


def test_round_trip(tmp_path: Path) -> None:
    a = FramePseudoLabels.from_boxes([box(1), box(10)], [0.9, 0.5], source=[0, 2])
    s = PseudoLabelSet(("f0", "f1", "f2"), (a, FramePseudoLabels(), a.select([1])), round=3)
    store = PseudoLabelStore(tmp_path)
    store.save(s)
    assert store.rounds() == [3]
    back = store.latest()
    assert back is not None and back.frame_ids == s.frame_ids and back.round == 3
    for (_, x), (_, y) in zip(back, s):
        for name in ("boxes", "scores", "probs", "source", "ignore", "misses"):
            assert np.array_equal(getattr(x, name), getattr(y, name))
    assert back.get("missing").boxes.shape == (0, 7)
    assert not list(tmp_path.glob("*.tmp"))


def test_corrupt_and_version(tmp_path: Path) -> None:
    p = tmp_path / "round_000.npz"
    p.write_bytes(b"not a zip")
    with pytest.raises(CheckpointError, match="round_000"):
        PseudoLabelSet.load(p)
    s = PseudoLabelSet(("a",), (FramePseudoLabels(),))
    s.save(p)
    z = dict(np.load(p))
    z["format_version"] = np.array(99)
    np.savez(p, **z)
    with pytest.raises(CheckpointError, match="version"):
        PseudoLabelSet.load(p)


def test_bad_lengths() -> None:
    with pytest.raises(InvalidInputError, match="scores"):
        FramePseudoLabels(np.zeros((2, 7)), np.zeros(1, np.float32), np.zeros(2, np.float32),
                          np.zeros(2, np.int8), np.zeros(2, bool), np.zeros(2, np.int16))
    with pytest.raises(InvalidInputError, match="duplicate"):
        PseudoLabelSet(("a", "a"), (FramePseudoLabels(), FramePseudoLabels()))


def test_triplet_partition() -> None:
    lab = FramePseudoLabels.from_boxes([box(0), box(10), box(20)], [0.7, 0.4, 0.1])
    out = triplet_partition(lab, pos=0.6, neg=0.25)
    assert len(out) == 2
    assert out.ignore.tolist() == [False, True]
    assert out.positive_boxes.shape == (1, 7) and out.ignored_boxes.shape == (1, 7)


def test_greedy_match_prefers_highest_iou() -> None:
    iou = np.array([[0.5, 0.6], [0.0, 0.55]])
    r, c = greedy_match(iou, 0.1)
    assert sorted(zip(r.tolist(), c.tolist())) == [(0, 1)]  # row 1 loses its only partner
    r, c = greedy_match(np.array([[0.1]]), 0.1, strict=True)
    assert len(r) == 0
    r, c = greedy_match(np.array([[0.1]]), 0.1)
    assert len(r) == 1


def test_memory_ensemble_voting() -> None:
    cfg = ST3DConfig(match_iou=0.1, ignore_misses=2, remove_misses=3)
    old = FramePseudoLabels.from_boxes([box(0), box(30)], [0.8, 0.9])
    new = FramePseudoLabels.from_boxes([box(0.2), box(60)], [0.95, 0.7])
    m1 = memory_ensemble(old, new, cfg)
    assert len(m1) == 3
    xs = sorted(m1.boxes[:, 0].tolist())
    assert xs == [0.2, 30.0, 60.0]  # matched pair keeps the higher score (new)
    miss = dict(zip(m1.boxes[:, 0].tolist(), m1.misses.tolist()))
    assert miss[30.0] == 1
    empty = FramePseudoLabels()
    m2 = memory_ensemble(m1, empty, cfg)
    by_x = dict(zip(m2.boxes[:, 0].tolist(), zip(m2.misses.tolist(), m2.ignore.tolist())))
    assert by_x[30.0] == (2, True)  # second miss: ignored
    m3 = memory_ensemble(m2, empty, cfg)
    assert 30.0 not in m3.boxes[:, 0].tolist()  # third miss: removed
