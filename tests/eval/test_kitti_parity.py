"""wlst.eval.kitti_eval agrees with an independent slow reference of the devkit algorithm
(tests/eval/kitti_devkit_reference.py: per frame, per threshold, shapely overlaps) on random
sets that exercise every rule: DontCare, Van / Person_sitting, occlusion, truncation and
height boundaries, small detections, class confusion, exact copies, duplicates, score ties."""

from __future__ import annotations

import numpy as np
import pytest
from kitti_devkit_reference import evaluate as reference_evaluate
from kitti_random import random_set

from wlst.eval import KittiAnnotations, kitti_eval

TOL = 0.01  # AP points; the agreement seen is ~1e-13


def _compare(gt: list, pred: list, classes: tuple[str, ...]) -> None:
    ours = kitti_eval(gt, pred, classes)
    ref, ref_aos = reference_evaluate(gt, pred, classes)
    assert ours.compute_aos == ref_aos
    assert np.array_equal(np.isnan(ours.ap), np.isnan(ref))
    diff = np.nanmax(np.abs(ours.ap - ref))
    assert diff <= TOL, f"max AP difference {diff}"


@pytest.mark.parametrize("seed", range(10))
def test_random_sets_match_reference(seed: int) -> None:
    gt, pred = random_set(seed, n_frames=40)
    _compare(gt, pred, ("Car", "Pedestrian", "Cyclist"))


@pytest.mark.parametrize("seed", [100, 101])
def test_larger_random_sets_match_reference(seed: int) -> None:
    gt, pred = random_set(seed, n_frames=120, max_obj=10)
    ours = kitti_eval(gt, pred, ("Car", "Pedestrian", "Cyclist"))
    assert (ours.num_valid_gt[0] > [5, 50, 100]).all()  # the set is not trivial
    assert ours.get("Car", "standard", "bbox", "moderate") > 10 and ours.get("Car", "standard", "3d", "moderate") > 1
    _compare(gt, pred, ("Car", "Pedestrian", "Cyclist"))


def test_extra_classes_match_reference() -> None:
    gt, pred = random_set(7, n_frames=40)
    _compare(gt, pred, ("Van", "Person_sitting", "Truck"))


def test_without_angles_matches_reference() -> None:
    """alpha == -10 in the first detection: no AOS, the other metrics unchanged."""
    gt, pred = random_set(3, n_frames=30)
    first = next(i for i, p in enumerate(pred) if len(p))
    p0 = pred[first]
    pred[first] = KittiAnnotations(**{**p0.__dict__, "alpha": np.full(len(p0), -10.0)})
    ours = kitti_eval(gt, pred, ("Car",))
    assert not ours.compute_aos and np.isnan(ours.ap[:, :, 3]).all()
    _compare(gt, pred, ("Car",))


def test_frames_without_anything_match_reference() -> None:
    gt, pred = random_set(5, n_frames=20)
    gt += [KittiAnnotations.empty("e1"), KittiAnnotations.empty("e2")]
    pred += [KittiAnnotations.empty("e1", with_score=True), pred[0]]
    gt.append(gt[1])
    pred.append(KittiAnnotations.empty("e3", with_score=True))
    _compare(gt, pred, ("Car", "Pedestrian"))
