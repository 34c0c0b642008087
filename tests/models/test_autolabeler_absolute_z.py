"""The autolabeler's ``absolute_z`` option: the box nets see the object points' height in the
unified frame (x, y still centred), the stages' frames keep z = 0, the loss still falls, and a
checkpoint written before the option existed still resumes."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from wlst.config import FieldError
from wlst.models.autolabeler import Autolabeler, AutolabelerConfig, AutolabelerTrainConfig
from wlst.models.autolabeler.model import CHECKPOINT_NAME
from wlst.models.autolabeler.nets import AutolabelerNet
from wlst.models.autolabeler.synthetic import synthetic_frames
from wlst.train.checkpoint import load_checkpoint, save_checkpoint

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _inputs(net: AutolabelerNet, pts: torch.Tensor) -> tuple[list[torch.Tensor], object]:
    seen: list[torch.Tensor] = []
    hooks = [m.register_forward_pre_hook(lambda m, a: seen.append(a[0].clone())) for m in (net.box1, net.box2) if m is not None]
    with torch.no_grad():
        out = net.forward_boxes(pts, torch.ones(pts.shape[:2], dtype=torch.bool), torch.rand(pts.shape[:2]), count=pts.shape[1])
    for h in hooks:
        h.remove()
    return seen, out


@pytest.mark.parametrize("absolute", [False, True])
def test_box_nets_see_absolute_heights(absolute: bool) -> None:
    torch.manual_seed(0)
    net = AutolabelerNet(AutolabelerConfig(num_points=32, num_mask_points=32, absolute_z=absolute))
    net.eval()
    pts = torch.randn(2, 32, 3) + torch.tensor([15.0, 2.0, 0.8])
    (x1, x2), out = _inputs(net, pts)
    centroid = pts.mean(dim=1)
    # stage 1: x and y relative to the centroid; z relative to it only without the option
    d = (x1[..., None, :] - (pts - centroid[:, None] * torch.tensor([1.0, 1.0, 0.0 if absolute else 1.0]))[:, None]).norm(dim=-1)
    assert d.min(dim=2).values.max() < 1e-5  # the same points, gather order aside
    b1 = out.stages[0].box
    s1, s2 = out.stages
    # stage 2: in stage 1's box frame, z relative to stage 1's centre only without the option
    for k in range(2):
        local = pts[k] - torch.cat([b1[k, :2], b1[k, 2:3] * (0.0 if absolute else 1.0)])
        c, s = math.cos(-float(b1[k, 6])), math.sin(-float(b1[k, 6]))
        ref = torch.stack([c * local[:, 0] - s * local[:, 1], s * local[:, 0] + c * local[:, 1], local[:, 2]], 1)
        assert (x2[k][:, None] - ref[None]).norm(dim=2).min(1).values.max() < 1e-4
    if absolute:
        assert torch.equal(s1.frame_centre[:, 2], torch.zeros(2)) and torch.equal(s2.frame_centre[:, 2], torch.zeros(2))
    # the final box still lies in the frustum frame: stage 2's z residual added to its frame's z
    res = net.coder.decode(s2.head)
    torch.testing.assert_close(out.final.box[:, 2], s2.frame_centre[:, 2] + res[:, 2])


def test_height_shift_moves_the_boxes_only_without_the_option() -> None:
    """Lifting every point by 0.5 m lifts the default boxes by exactly 0.5 m (translation
    invariance in z); with absolute heights the nets see a different object."""
    torch.manual_seed(1)
    pts = torch.randn(3, 32, 3) * torch.tensor([1.5, 0.8, 0.4]) + torch.tensor([12.0, -1.0, 0.7])
    lift = torch.tensor([0.0, 0.0, 0.5])
    for absolute in (False, True):
        net = AutolabelerNet(AutolabelerConfig(num_points=32, num_mask_points=32, absolute_z=absolute))
        net.eval()
        keys = torch.rand(3, 32)
        mask = torch.ones(3, 32, dtype=torch.bool)
        with torch.no_grad():
            a = net.forward_boxes(pts, mask, keys, count=32).final.box
            b = net.forward_boxes(pts + lift, mask, keys, count=32).final.box
        same = torch.allclose(b - a, torch.cat([lift, torch.zeros(4)]).expand(3, 7), atol=1e-4)
        assert same != absolute


def test_loss_falls_with_absolute_heights_and_labels_are_in_the_lidar_frame() -> None:
    frames = synthetic_frames(6, seed=11, density=1500.0)
    train = AutolabelerTrainConfig(seg_epochs=2, box_epochs=6, batch_size=8, progress=False, frames_per_chunk=3,
                                   object_scale_range=(0.9, 1.1), min_box2d_height=0.0, lr_decay_every=100)
    cfg = AutolabelerConfig(num_points=128, num_mask_points=64, inference_batch_size=16, train=train, absolute_z=True)
    torch.manual_seed(0)
    al = Autolabeler(cfg)
    logs = [l for l in al.fit(frames) if l.phase == "box"]
    assert logs[-1].loss < 0.8 * logs[0].loss
    assert logs[-1].metric > logs[0].metric  # mean 3D IoU of the training boxes rises
    res = al.label_frames([f.without_3d_labels() for f in frames])
    gt = np.concatenate([f.boxes3d for f in frames])
    z = np.concatenate([r.boxes[:, 2] for r in res])
    # box centres sit at car height above the synthetic ground (z = 0), like the labels
    assert abs(float(np.median(z)) - float(np.median(gt[:, 2]))) < 0.5


def test_checkpoint_without_the_field_resumes(tmp_path) -> None:  # type: ignore[no-untyped-def]
    frames = synthetic_frames(3, seed=2, density=800.0)
    train = AutolabelerTrainConfig(seg_epochs=1, box_epochs=2, batch_size=8, progress=False, min_box2d_height=0.0)
    cfg = AutolabelerConfig(num_points=64, num_mask_points=32, train=train)
    al = Autolabeler(cfg)
    al.fit(frames, replace(train, box_epochs=1), checkpoint_dir=tmp_path)
    path = tmp_path / CHECKPOINT_NAME
    ck = load_checkpoint(path)
    meta = dict(ck.meta)
    meta["config"] = {k: v for k, v in meta["config"].items() if k != "absolute_z"}  # as written before the option
    save_checkpoint(path, ck.model_state, ck.optimizer_state, meta=meta)
    logs = Autolabeler(cfg).fit(frames, checkpoint_dir=tmp_path, resume=True)
    assert [l.phase for l in logs] == ["seg", "box", "box"]
    with pytest.raises(FieldError, match="absolute_z"):
        AutolabelerConfig(absolute_z="yes")  # type: ignore[arg-type]
