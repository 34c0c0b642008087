"""pseudo_label_bias: mean size / height / centre errors of the boxes that found their car,
against hand-built offsets and a shapely + exhaustive-matching reference."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from shapely.geometry import Polygon

from wlst.errors import InvalidInputError
from wlst.eval.pseudo_labels import pseudo_label_bias

CAR = np.array([20.0, 3.0, 0.8, 4.0, 1.7, 1.5, 0.3])


def _shifted(box: np.ndarray, **d: float) -> np.ndarray:
    out = box.copy()
    for k, v in d.items():
        out["x y z l w h".split().index(k)] += v
    return out


def test_known_offsets_are_recovered() -> None:
    gt = [np.stack([CAR, _shifted(CAR, x=10.0)]), CAR[None]]
    pred = [np.stack([_shifted(CAR, l=-0.3, h=-0.2, z=-0.1), _shifted(CAR, x=10.0, y=0.2, l=-0.1, w=0.1)]),
            _shifted(CAR, x=0.3, y=0.4, l=-0.2, h=0.2)[None]]
    b = pseudo_label_bias(pred, gt)
    assert b.n_matched == 3
    assert b.dl == pytest.approx((-0.3 - 0.1 - 0.2) / 3)
    assert b.dw == pytest.approx(0.1 / 3)
    assert b.dh == pytest.approx(0.0)
    assert b.dz == pytest.approx(-0.1 / 3)
    assert b.centre_error == pytest.approx((0.0 + 0.2 + 0.5) / 3)


def test_far_boxes_and_duplicates_are_not_matched() -> None:
    # a box 3 m away does not overlap; of two boxes on one car only the better one counts
    pred = [np.stack([_shifted(CAR, x=3.0 + 1.0), _shifted(CAR, l=-0.5), CAR])]
    b = pseudo_label_bias(pred, [CAR[None]])
    assert b.n_matched == 1 and b.dl == 0.0 and b.centre_error == 0.0
    none = pseudo_label_bias([_shifted(CAR, x=6.0)[None]], [CAR[None]])
    assert none.n_matched == 0 and math.isnan(none.dl) and math.isnan(none.centre_error)
    empty = pseudo_label_bias([np.zeros((0, 7)), np.zeros((0, 7))], [CAR[None], np.zeros((0, 7))])
    assert empty.n_matched == 0


def _poly(b: np.ndarray) -> Polygon:
    c, s = math.cos(b[6]), math.sin(b[6])
    corners = [(b[0] + c * u - s * v, b[1] + s * u + c * v) for u, v in
               ((b[3] / 2, b[4] / 2), (-b[3] / 2, b[4] / 2), (-b[3] / 2, -b[4] / 2), (b[3] / 2, -b[4] / 2))]
    return Polygon(corners)


def _reference(pred: np.ndarray, gt: np.ndarray, thr: float) -> list[tuple[int, int]]:
    """The greedy one-to-one matching by descending shapely BEV IoU, done exhaustively."""
    iou = np.array([[(_poly(p).intersection(_poly(g)).area / _poly(p).union(_poly(g)).area) for g in gt] for p in pred])
    pairs, used_p, used_g = [], set(), set()
    cand = sorted(((iou[i, j], i, j) for i, j in itertools.product(range(len(pred)), range(len(gt))) if iou[i, j] >= thr),
                  key=lambda t: (-t[0], t[1], t[2]))
    for _, i, j in cand:
        if i not in used_p and j not in used_g:
            used_p.add(i)
            used_g.add(j)
            pairs.append((i, j))
    return pairs


@pytest.mark.parametrize("seed", range(5))
def test_matches_shapely_reference_on_random_scenes(seed: int) -> None:
    rng = np.random.default_rng(seed)
    gts, preds, want = [], [], []
    for _ in range(4):
        g = np.column_stack([rng.uniform(0, 30, 6), rng.uniform(-10, 10, 6), rng.uniform(0.5, 1.0, 6),
                             rng.uniform(3.5, 5.0, 6), rng.uniform(1.5, 2.0, 6), rng.uniform(1.4, 1.8, 6),
                             rng.uniform(-math.pi, math.pi, 6)])
        p = g[rng.permutation(6)[:5]] + rng.normal(0, [0.4, 0.4, 0.1, 0.3, 0.1, 0.1, 0.1], (5, 7))
        p = np.concatenate([p, g[:1] + [0.8, 0, 0, 0, 0, 0, 0]])  # a second, worse box on car 0
        gts.append(g)
        preds.append(p)
        for i, j in _reference(p, g, 0.5):
            d = p[i, :6] - g[j, :6]
            want.append([math.hypot(d[0], d[1]), *d[2:6]])
    b = pseudo_label_bias(preds, gts, bev_iou=0.5)
    w = np.array(want)
    assert b.n_matched == len(w) > 0
    np.testing.assert_allclose([b.centre_error, b.dz, b.dl, b.dw, b.dh], w.mean(0), atol=1e-9)


def test_bad_input_names_the_argument() -> None:
    with pytest.raises(InvalidInputError, match="gt_boxes_per_frame"):
        pseudo_label_bias([CAR[None]], [])
    with pytest.raises(InvalidInputError, match="bev_iou"):
        pseudo_label_bias([CAR[None]], [CAR[None]], bev_iou=0.0)
    with pytest.raises((InvalidInputError, ValueError), match=r"pred_boxes_per_frame\[0\]"):
        pseudo_label_bias([np.zeros((2, 6))], [CAR[None]])
    with pytest.raises((InvalidInputError, ValueError), match=r"pred_boxes_per_frame\[0\]"):
        pseudo_label_bias([np.full((1, 7), np.nan)], [CAR[None]])
