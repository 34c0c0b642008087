"""The Fig. 3-style pseudo-label figure is a valid PNG showing the three sets."""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
from PIL import Image

from wlst.data.frame import Camera, Frame
from wlst.errors import InvalidInputError
from wlst.fusion import consistency_fusion
from wlst.viz import save_fusion_figure


def test_writes_a_png_with_the_three_sets(scenes: ModuleType, tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):  # a frame where the fusion keeps a few boxes
        x, gt = scenes.random_frame_with_gt(rng, n_cars=12)
        fused = consistency_fusion(x)
        if len(fused) >= 3:
            break
    pts = np.c_[rng.uniform(-10, 60, (5000, 2)), rng.uniform(-1.5, 1.5, 5000), np.zeros(5000)].astype(np.float32)
    frame = Frame(
        frame_id="000001",
        dataset="sim",
        points=pts,
        boxes2d=x.boxes2d,
        box2d_names=np.array(["Car"] * len(x.boxes2d)),
        box2d_camera=x.box2d_camera.astype(np.int32),
        box2d_to_box3d=np.full(len(x.boxes2d), -1, np.int32),
        cameras=(Camera("front", x.lidar_to_image[0], (1242, 375)),),
    )
    # a box straddling the camera must not break the projection
    det = np.concatenate([x.det_boxes, [[0.5, 2.0, 0.8, 4.0, 1.8, 1.6, 0.0]]])
    out = save_fusion_figure(tmp_path / "fig" / "f.png", frame, det, x.aut_boxes, fused.boxes, gt)
    assert out.is_file() and not list(out.parent.glob("*.tmp"))
    with Image.open(out) as im:
        assert im.format == "PNG"
        rgb = np.asarray(im.convert("RGB")).astype(int)
    assert rgb.shape[0] > 500 and rgb.shape[1] > 500
    green = (np.abs(rgb - [44, 160, 44]).sum(-1) < 40).sum()  # tab:green, the fused set
    orange = (np.abs(rgb - [255, 127, 14]).sum(-1) < 40).sum()  # tab:orange, the detector
    assert len(fused) > 0 and green > 100 and orange > 100
    with pytest.raises(InvalidInputError, match="camera_index"):
        save_fusion_figure(tmp_path / "g.png", frame, det, None, None, camera_index=3)
    with pytest.raises(InvalidInputError, match="fused_boxes"):
        save_fusion_figure(tmp_path / "g.png", frame, det, None, np.zeros((2, 5)))
