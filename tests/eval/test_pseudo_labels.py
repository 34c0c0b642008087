"""Pseudo-label recall / precision at 3D IoU 0.7: hand-built cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

import wlst
from wlst.errors import InvalidInputError
from wlst.eval.pseudo_labels import pseudo_label_quality, pseudo_label_report

A = [10.0, 0.0, 0.5, 10.0, 1.0, 1.0, 0.0]  # volume 10
INSIDE_07 = [10.0, 0.0, 0.5, 7.0, 1.0, 1.0, 0.0]  # contained, volume 7: IoU 0.7 exactly
INSIDE_069 = [10.0, 0.0, 0.5, 6.9, 1.0, 1.0, 0.0]  # IoU 0.69
B = [30.0, 5.0, 0.8, 4.0, 1.8, 1.6, 0.5]


def test_exact_match_and_threshold_boundary() -> None:
    q = pseudo_label_quality([[A]], [[A]])
    assert (q.recall, q.precision, q.n_pred, q.n_gt) == (1.0, 1.0, 1, 1)
    assert wlst.iou_3d(np.array([INSIDE_07]), np.array([A]))[0, 0] == np.float32(0.7)
    q = pseudo_label_quality([[INSIDE_07]], [[A]])
    assert (q.recall, q.precision) == (1.0, 1.0)  # >= 0.7 counts
    q = pseudo_label_quality([[INSIDE_069]], [[A]])
    assert (q.recall, q.precision, q.n_tp_gt) == (0.0, 0.0, 0)
    q = pseudo_label_quality([[INSIDE_069]], [[A]], iou=0.5)
    assert q.recall == 1.0 and q.iou == 0.5


def test_duplicates_are_false_positives_one_to_one() -> None:
    q = pseudo_label_quality([[A, INSIDE_07, B]], [[A]])
    assert (q.n_tp_gt, q.n_tp_pred, q.n_pred) == (1, 1, 3)
    assert q.recall == 1.0 and q.precision == pytest.approx(1 / 3)
    loose = pseudo_label_quality([[A, INSIDE_07, B]], [[A]], one_to_one=False)
    assert loose.n_tp_pred == 2 and loose.precision == pytest.approx(2 / 3) and loose.recall == 1.0


def test_counts_over_frames_and_per_frame_matching() -> None:
    preds = [[A], [B, [50.0, 0.0, 0.8, 4.0, 1.8, 1.6, 0.0]], []]
    gts = [[A, B], [B], [A]]
    q = pseudo_label_quality(preds, gts)
    assert (q.n_pred, q.n_gt, q.n_tp_gt) == (3, 4, 2)
    assert q.recall == pytest.approx(0.5) and q.precision == pytest.approx(2 / 3)
    # a prediction never matches ground truth of another frame
    q = pseudo_label_quality([[], [A]], [[A], []])
    assert (q.recall, q.precision) == (0.0, 0.0)


def test_empty_sets() -> None:
    q = pseudo_label_quality([[]], [[]])
    assert math.isnan(q.recall) and math.isnan(q.precision) and q.n_pred == q.n_gt == 0
    q = pseudo_label_quality([np.zeros((0, 7))], [[A]])
    assert q.recall == 0.0 and math.isnan(q.precision)
    q = pseudo_label_quality([], [])
    assert q.n_gt == 0


def test_greedy_takes_the_best_pair_first() -> None:
    g1 = [10.0, 0.0, 0.8, 4.0, 2.0, 1.6, 0.0]
    g2 = [10.6, 0.0, 0.8, 4.0, 2.0, 1.6, 0.0]
    p = [10.05, 0.0, 0.8, 4.0, 2.0, 1.6, 0.0]  # overlaps both ground-truth boxes >= 0.7
    iou = wlst.iou_3d(np.array([p]), np.array([g1, g2]))
    assert (iou >= 0.7).all()
    q = pseudo_label_quality([[p]], [[g1, g2]])
    assert q.n_tp_gt == 1 and q.recall == 0.5 and q.precision == 1.0


def test_report_and_bad_input() -> None:
    r = pseudo_label_report([[A, B]], [[INSIDE_07]], [[A]], [[A]])
    assert r.detector.precision == 0.5 and r.autolabeler.precision == 1.0 and r.fused.recall == 1.0
    table = r.table()
    assert table.count("\n") == 3 and "detector" in table and "50.00" in table
    with pytest.raises(InvalidInputError, match="gt_boxes_per_frame"):
        pseudo_label_quality([[A]], [])
    with pytest.raises(InvalidInputError, match=r"pred_boxes_per_frame\[1\]"):
        pseudo_label_quality([[A], np.zeros((2, 6))], [[A], [A]])
    with pytest.raises(InvalidInputError, match="iou"):
        pseudo_label_quality([[A]], [[A]], iou=0.0)
