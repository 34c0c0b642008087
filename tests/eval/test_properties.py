"""Properties: the result does not depend on the order of frames or of the detections in a
frame (with distinct scores: among exact ties the devkit takes the first in file order), and
mappings pair frames by id."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from kitti_random import random_set

from wlst.eval import kitti_eval


def _no_ties(pred: list, seed: int) -> list:
    """Distinct scores, so that the devkit's first-in-file-order tie rule never decides."""
    rng = np.random.default_rng(seed)
    out = []
    for p in pred:
        s = rng.random(len(p))  # continuous: no two equal
        out.append(type(p)(**{**p.__dict__, "score": s}))
    return out


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 10**6), perm_seed=st.integers(0, 10**6))
def test_shuffling_frames_and_detections_changes_nothing(seed: int, perm_seed: int) -> None:
    gt, pred = random_set(seed, n_frames=25)
    pred = _no_ties(pred, seed)
    base = kitti_eval(gt, pred, ("Car", "Pedestrian", "Cyclist"))
    rng = np.random.default_rng(perm_seed)
    order = rng.permutation(len(gt))
    gt2 = [gt[i] for i in order]
    pred2 = [pred[i].select(rng.permutation(len(pred[i]))) for i in order]
    res = kitti_eval(gt2, pred2, ("Car", "Pedestrian", "Cyclist"))
    np.testing.assert_allclose(res.ap, base.ap, atol=1e-9)


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 10**6))
def test_mapping_input_equals_sequence_input(seed: int) -> None:
    gt, pred = random_set(seed, n_frames=15)
    a = kitti_eval(gt, pred)
    b = kitti_eval({g.frame_id: g for g in gt}, {p.frame_id: p for p in reversed(pred)})
    np.testing.assert_array_equal(a.ap, b.ap)
