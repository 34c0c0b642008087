"""Target evaluation adapter: perfect predictions score 100, missing ones 0, both protocols."""

from __future__ import annotations

import numpy as np
import pytest

from wlst.boxes import lidar_to_image_matrix, velo_to_rect
from wlst.data.frame import Camera, Frame
from wlst.errors import InvalidInputError
from wlst.selftrain.evaluate import evaluate_on_target

P2 = np.array([[721.5, 0.0, 609.6, 44.9], [0.0, 721.5, 172.9, 0.2], [0.0, 0.0, 1.0, 0.003]])
R0 = np.eye(3)
TR = np.array([[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [1.0, 0.0, 0.0, 0.0]])


def frame(i: int, boxes: np.ndarray) -> Frame:
    cam = Camera("image_2", lidar_to_image_matrix(P2, R0, TR), (1242, 375), velo_to_rect(R0, TR))
    n = len(boxes)
    return Frame(str(i), "sim", np.zeros((10, 4), np.float32), boxes3d=boxes, names=np.array(["Car"] * n),
                 difficulty=np.zeros(n, np.int32), cameras=(cam,))


def cars(rng: np.random.Generator, n: int) -> np.ndarray:
    b = np.zeros((n, 7))
    b[:, 0] = rng.uniform(8, 35, n)
    b[:, 1] = rng.uniform(-6, 6, n)
    b[:, 2] = -0.9
    b[:, 3:6] = (3.9, 1.6, 1.5)
    b[:, 6] = rng.uniform(-np.pi, np.pi, n)
    return b


@pytest.mark.parametrize("protocol", ["kitti", "ring"])
def test_perfect_and_empty(protocol: str) -> None:
    rng = np.random.default_rng(0)
    frames = []
    for i in range(50):  # >= 41 ground truths so that every R40 recall point is reachable
        b = cars(rng, 3)
        b = b[np.argsort(b[:, 0])][[0]]  # one unoccluded car per frame
        frames.append(frame(i, b))
    perfect = evaluate_on_target(frames, [f.boxes3d for f in frames], [np.array([0.5 + i / 200]) for i in range(50)], protocol)  # type: ignore[arg-type]
    assert perfect.ap_3d == pytest.approx(100.0) and perfect.ap_bev == pytest.approx(100.0)
    none = evaluate_on_target(frames, [np.zeros((0, 7))] * 50, [np.zeros(0)] * 50, protocol)  # type: ignore[arg-type]
    assert none.ap_3d == 0.0
    shifted = [f.boxes3d + np.array([np.cos(f.boxes3d[0, 6]), np.sin(f.boxes3d[0, 6]), 0, 0, 0, 0, 0]) for f in frames]
    # 1 m along the heading: IoU 2.9 / 4.9 = 0.59 fails 0.7 and passes 0.5
    s = evaluate_on_target(frames, shifted, [np.array([0.5 + i / 200]) for i in range(50)], protocol)  # type: ignore[arg-type]
    assert s.ap_3d_05 == pytest.approx(100.0) and s.ap_3d == 0.0


def test_bad_lengths() -> None:
    with pytest.raises(InvalidInputError):
        evaluate_on_target([], [np.zeros((0, 7))], [], "kitti")
