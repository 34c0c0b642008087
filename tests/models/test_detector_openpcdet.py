"""OpenPCDet layout converters and the adapter, on CPU with a stand-in model that follows
OpenPCDet's calling convention (no OpenPCDet install needed)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from detector_synth import synth_frames
from torch import nn

from wlst.boxes import kitti_camera_to_lidar, lidar_to_kitti_camera
from wlst.errors import InvalidInputError
from wlst.models.detector import DetectionTarget, Detector, DetectorTrainConfig, make_batch, predict_frames, train_detector
from wlst.models.detector.openpcdet import (
    OpenPCDetDetector,
    from_openpcdet_boxes,
    from_openpcdet_predictions,
    from_openpcdet_targets,
    to_openpcdet_batch,
    to_openpcdet_boxes,
)


def _pcdet_kitti_label_to_lidar(loc, hwl, ry, r0, tr):
    """OpenPCDet's ``boxes3d_kitti_camera_to_lidar``, written out from its documented steps:
    camera bottom centre -> LiDAR, lift by h/2, (l, w, h), heading = -(ry + pi/2)."""
    t = np.eye(4)
    t[:3, :4] = tr
    r = np.eye(4)
    r[:3, :3] = r0
    inv = np.linalg.inv(r @ t)
    xyz = loc @ inv[:3, :3].T + inv[:3, 3]
    h, w, l = hwl[:, 0], hwl[:, 1], hwl[:, 2]
    xyz[:, 2] += h / 2
    return np.c_[xyz, l, w, h, -(ry + np.pi / 2)]


def test_box_layout_matches_openpcdet_convention():
    rng = np.random.default_rng(0)
    r0 = np.eye(3)
    tr = np.array([[0, -1, 0, 0.1], [0, 0, -1, -0.08], [1, 0, 0, -0.27]], float)  # KITTI-like axes
    loc = rng.uniform([-10, 1, 5], [10, 2, 40], (20, 3))
    hwl = rng.uniform([1.4, 1.5, 3.5], [1.7, 1.9, 4.5], (20, 3))
    ry = rng.uniform(-np.pi, np.pi, 20)
    ours = kitti_camera_to_lidar(loc, hwl, ry, r0, tr)
    theirs = _pcdet_kitti_label_to_lidar(loc, hwl, ry, r0, tr)
    np.testing.assert_allclose(ours, theirs, atol=1e-9)
    # z offset and heading wrap are the only differences
    p = to_openpcdet_boxes(ours, z_offset=-1.6)
    np.testing.assert_allclose(p[:, 2], ours[:, 2] - 1.6, atol=1e-5)
    p[:, 6] += 2 * np.pi  # OpenPCDet may return unwrapped headings
    back = from_openpcdet_boxes(p, z_offset=-1.6)
    np.testing.assert_allclose(back[:, [0, 1, 2, 3, 4, 5]], ours[:, :6], atol=1e-5)
    np.testing.assert_allclose(np.cos(back[:, 6]), np.cos(ours[:, 6]), atol=1e-5)
    assert np.all((back[:, 6] >= -np.pi) & (back[:, 6] < np.pi))
    loc2, hwl2, ry2 = lidar_to_kitti_camera(back, r0, tr)
    np.testing.assert_allclose(hwl2, hwl, atol=1e-5)


def test_batch_dict_layout_round_trip():
    frames = synth_frames(3)
    tg = [DetectionTarget(frames[0].boxes3d), DetectionTarget(frames[1].boxes3d[:1], frames[1].boxes3d[1:]),
          DetectionTarget()]
    batch = make_batch(frames, tg)
    d = to_openpcdet_batch(batch, num_point_features=4, z_offset=-1.6)
    assert d["batch_size"] == 3 and list(d["frame_id"]) == ["0", "1", "2"]
    pts = d["points"]
    assert pts.shape == (sum(len(f.points) for f in frames), 5)
    for b, f in enumerate(frames):
        rows = pts[pts[:, 0] == b]
        np.testing.assert_allclose(rows[:, 1:3].numpy(), f.points[:, :2])
        np.testing.assert_allclose(rows[:, 3].numpy(), f.points[:, 2] - 1.6, atol=1e-5)
        assert torch.all(rows[:, 4] == 0)  # intensity padded
    gt = d["gt_boxes"]
    assert gt.shape == (3, 3, 8)
    assert gt[0, :, 7].tolist() == [1, 1, 1] and gt[1, :, 7].tolist() == [1, -1, -1] and torch.all(gt[2] == 0)
    back = from_openpcdet_targets(gt, z_offset=-1.6)
    for t0, t1 in zip(tg, back):
        np.testing.assert_allclose(t1.boxes, t0.boxes, atol=1e-5)
        np.testing.assert_allclose(t1.ignore_boxes, t0.ignore_boxes, atol=1e-5)
    dropped = to_openpcdet_batch(batch, ignore_as_negative_class=False)["gt_boxes"]
    assert dropped.shape == (3, 3, 8) and dropped[1, 1:].abs().sum() == 0
    with pytest.raises(InvalidInputError, match="gt_boxes"):
        from_openpcdet_targets(np.zeros((2, 8)))


def test_predictions_conversion():
    boxes = torch.tensor([[1, 2, -0.8, 4, 1.7, 1.5, 7.0], [5, 5, -0.8, 4, 1.7, 1.5, 0.0], [9, 9, -1, 1, 1, 1.8, 0]])
    pd = [{"pred_boxes": boxes, "pred_scores": torch.tensor([0.3, 0.9, 0.8]), "pred_labels": torch.tensor([1, 1, 2]),
           "pred_iou_scores": torch.tensor([0.5, 0.7, 0.1])}]
    (d,) = from_openpcdet_predictions(pd, z_offset=-1.6)
    assert len(d) == 2  # class 2 dropped
    np.testing.assert_allclose(d.scores, [0.9, 0.3])
    np.testing.assert_allclose(d.iou_scores, [0.7, 0.5])
    np.testing.assert_allclose(d.cls_scores, d.scores)
    np.testing.assert_allclose(d.boxes[:, 2], [0.8, 0.8], atol=1e-6)
    assert abs(d.boxes[1, 6] - (7.0 - 2 * math.pi)) < 1e-6
    with pytest.raises(InvalidInputError, match="pred_boxes"):
        from_openpcdet_predictions([{"pred_scores": torch.zeros(0)}])


class FakePCDet(nn.Module):
    """Stands in for an OpenPCDet network: mode-dependent return values, batch-dict input.

    It regresses one box per frame at the centroid of the frame's points above 0.5 m; its
    loss is the squared distance of that box (plus a learned offset) to the first gt box.
    """

    def __init__(self) -> None:
        super().__init__()
        self.offset = nn.Parameter(torch.zeros(3))
        self.calls: list[str] = []

    def _boxes(self, d):
        out = []
        for b in range(d["batch_size"]):
            p = d["points"][d["points"][:, 0] == b][:, 1:4]
            p = p[p[:, 2] > 0.5 - 1.6]
            c = p.mean(0) + self.offset
            out.append(torch.cat([c, torch.tensor([4.0, 1.7, 1.5, 2 * math.pi + 0.1])]))
        return torch.stack(out)

    def forward(self, d):
        assert d["points"].shape[1] == 5 and d["gt_boxes"].shape[2] == 8
        boxes = self._boxes(d)
        if self.training:
            self.calls.append("train")
            loss = ((boxes[:, :3] - d["gt_boxes"][:, 0, :3]) ** 2).sum(1).mean()
            return {"loss": loss}, {"loss_rpn": float(loss.detach())}, {}
        self.calls.append("eval")
        return [{"pred_boxes": b[None], "pred_scores": torch.tensor([0.6]), "pred_labels": torch.tensor([1])}
                for b in boxes.detach()], {}


def test_adapter_implements_protocol_and_trains():
    torch.manual_seed(0)
    frames = synth_frames(4, n_cars=1)
    det = OpenPCDetDetector(FakePCDet(), num_point_features=4, z_offset=-1.6)
    assert isinstance(det, Detector)
    batch = make_batch(frames, [DetectionTarget(f.boxes3d) for f in frames])
    loss = det.loss(batch)
    assert set(loss) == {"loss", "loss_rpn"} and loss["loss"].requires_grad
    det.eval()
    assert det.loss(batch)["loss"].requires_grad and not det.model.training  # mode restored
    dets = det.predict(batch)
    assert len(dets) == 4 and all(len(d) == 1 for d in dets)
    assert abs(dets[0].boxes[0, 6] - 0.1) < 1e-6  # heading wrapped back
    before = float(det.loss(batch)["loss"].detach())
    det.train()
    train_detector(det, frames, config=DetectorTrainConfig(epochs=20, batch_size=4, lr=0.05, progress=False,
                                                           augment=None))
    assert float(det.loss(batch)["loss"].detach()) < before
    out = predict_frames(det, frames)
    assert len(out) == 4 and det.model.calls[-1] == "eval" and det.training

