"""Training loops: the built-in detectors learn planted cars, a resumed run equals an
uninterrupted one, and 2-process DDP (gloo, torchrun) ends with identical weights."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from detector_synth import synth_frames, tiny_pillars_config

import wlst
from wlst.errors import ConfigError, InvalidInputError
from wlst.models.detector import (
    CenterPillars,
    CenterPillarsConfig,
    DetectionTarget,
    DetectorTrainConfig,
    PointPillars,
    PostProcessConfig,
    predict_frames,
    targets_from_frame,
    train_detector,
)
from wlst.data.augment import Compose, ObjectScaling, RandomFlip, WorldRotation, WorldScaling
from wlst.models.detector.train import IGNORE_NAME, _sample, augmented_sample
from wlst.train.checkpoint import load_checkpoint

HERE = Path(__file__).resolve().parent


@pytest.fixture(autouse=True)
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _recall(frames, dets, thr):
    hit = []
    for f, d in zip(frames, dets):
        iou = wlst.iou_3d(f.boxes3d, d.boxes) if len(d) else np.zeros((len(f.boxes3d), 1))
        hit += list(iou.max(1) >= thr)
    return float(np.mean(hit))


def test_pointpillars_learns_planted_cars():
    torch.manual_seed(0)
    frames = synth_frames(16)
    model = PointPillars(tiny_pillars_config())
    res = train_detector(model, frames, config=DetectorTrainConfig(epochs=30, batch_size=4, lr=5e-3, progress=False))
    assert len(res.history) == 30 and res.frames_per_second > 0
    first, last = res.history[0]["loss"], np.mean([h["loss"] for h in res.history[-3:]])
    assert last < 0.7 * first
    assert model.training  # left in train mode
    dets = predict_frames(model, frames[:8] + synth_frames(4, seed=99))
    assert model.training  # predict_frames restores the mode
    assert _recall(frames[:8], dets[:8], 0.5) >= 0.7
    assert _recall(synth_frames(4, seed=99), dets[8:], 0.5) >= 0.5  # unseen frames
    d = dets[0]
    assert np.all(np.diff(d.scores) <= 0) and d.boxes.dtype == np.float64
    assert np.all((d.iou_scores >= 0) & (d.iou_scores <= 1)) and np.all(d.boxes[:, 6] < np.pi)
    # scores are the IoU-weighted confidence of the two branches
    np.testing.assert_allclose(d.scores, np.sqrt(d.cls_scores * d.iou_scores), rtol=1e-4)


def test_centerpillars_learns_planted_cars():
    torch.manual_seed(0)
    cp = tiny_pillars_config()
    model = CenterPillars(CenterPillarsConfig(pillars=cp.pillars, backbone=cp.backbone,
                                              post=PostProcessConfig(score_thresh=0.05, nms_iou=0.1)))
    frames = synth_frames(16)
    # also covers the bfloat16 autocast path (losses and decoding stay float32); 50 epochs:
    # at 30 the recall was 0.33-0.63 depending on the float rounding of the thread count and
    # torch version (0.71 at 50, one thread, torch 2.16)
    res = train_detector(model, frames, config=DetectorTrainConfig(epochs=50, batch_size=4, lr=5e-3, progress=False,
                                                                   bf16=True))
    assert np.mean([h["loss"] for h in res.history[-3:]]) < 0.7 * res.history[0]["loss"]
    dets = predict_frames(model, frames[:8], bf16=True)
    assert dets[0].boxes.dtype == np.float64
    assert _recall(frames[:8], dets, 0.5) >= 0.4


def test_ignore_boxes_are_neither_foreground_nor_background():
    torch.manual_seed(0)
    model = PointPillars(tiny_pillars_config())
    f = synth_frames(1)[0]
    t_all = DetectionTarget(f.boxes3d)
    t_ign = DetectionTarget(f.boxes3d[1:], f.boxes3d[:1])
    from wlst.models.detector import make_batch

    la = model.loss(make_batch([f], [t_all]))
    li = model.loss(make_batch([f], [t_ign]))
    assert float(li["num_pos"]) < float(la["num_pos"])
    assert torch.isfinite(li["loss"]) and torch.isfinite(la["loss"])


def test_augmented_sample_keeps_targets_and_ignores_with_their_points():
    f = synth_frames(1)[0]
    t = DetectionTarget(f.boxes3d[:2], f.boxes3d[2:])
    aug = Compose((ObjectScaling(0.8, 0.9, classes=("Car",)), RandomFlip(p=1.0), WorldRotation(0.5), WorldScaling(0.9, 1.1)))
    counts = wlst.points_in_boxes_count(f.points, f.boxes3d)
    for k in range(4):
        fr, t2 = augmented_sample(f, t, aug, np.random.default_rng(k))
        assert t2.boxes.shape == (2, 7) and t2.ignore_boxes.shape == (1, 7)
        assert set(fr.names) == {"Car", IGNORE_NAME}
        # the ignore box moved with the world but was not rescaled (ROS is for Car only)
        np.testing.assert_allclose(t2.ignore_boxes[0, 3:6] / t.ignore_boxes[0, 3:6],
                                   t2.ignore_boxes[0, 3] / t.ignore_boxes[0, 3], rtol=1e-9)
        assert (t2.boxes[:, 3] / t.boxes[:, 3] < t2.ignore_boxes[0, 3] / t.ignore_boxes[0, 3]).all()
        assert not np.allclose(t2.boxes[:, :2], t.boxes[:, :2])
        after = wlst.points_in_boxes_count(fr.points, np.concatenate([t2.boxes, t2.ignore_boxes]))
        np.testing.assert_array_equal(after, counts)  # every box keeps exactly its points
    # without explicit targets the frame's labels are used (Van -> ignored)
    g = f.__class__("v", "sim", f.points, f.boxes3d, np.array(["Car", "Van", "Car"]), np.zeros(3, np.int32))
    _, t3 = augmented_sample(g, None, None, np.random.default_rng(0))
    np.testing.assert_array_equal(t3.boxes, f.boxes3d[[0, 2]])
    np.testing.assert_array_equal(t3.ignore_boxes, f.boxes3d[[1]])


def test_empty_samples_are_redrawn_from_frames_with_boxes():
    """skip_empty (OpenPCDet's re-draw): an empty target is replaced by a frame with boxes;
    without it, or when no frame has a box, the empty sample is used as it is."""
    frames = synth_frames(4)
    full = targets_from_frame(frames[2])
    assert len(full.boxes) > 0
    targets = [DetectionTarget(), DetectionTarget(), full, DetectionTarget(ignore_boxes=frames[3].boxes3d[:1])]
    cand = np.flatnonzero([len(t.boxes) + len(t.ignore_boxes) > 0 for t in targets])
    on = DetectorTrainConfig(augment=None, progress=False)
    off = DetectorTrainConfig(augment=None, progress=False, skip_empty=False)
    for epoch in range(3):
        for i in (0, 1):
            f, t = _sample(frames, targets, i, epoch, on, cand)
            assert len(t.boxes) + len(t.ignore_boxes) > 0
            assert f.frame_id in (frames[2].frame_id, frames[3].frame_id)
            f2, t2 = _sample(frames, targets, i, epoch, on, cand)  # seeded: the same draw
            assert f2.frame_id == f.frame_id
            f, t = _sample(frames, targets, i, epoch, off, cand)
            assert f.frame_id == frames[i].frame_id and len(t.boxes) == len(t.ignore_boxes) == 0
    # a frame with only ignored boxes is kept (ST3D's ignored pseudo-labels), as OpenPCDet does
    f, _ = _sample(frames, targets, 3, 0, on, cand)
    assert f.frame_id == frames[3].frame_id
    # nothing to draw from: the sample stays empty (no endless loop)
    empty = [DetectionTarget()] * 4
    f, t = _sample(frames, empty, 1, 0, on, np.zeros(0, np.int64))
    assert f.frame_id == frames[1].frame_id and len(t.boxes) == 0
    # targets from the frames' own labels: an unlabelled frame is re-drawn among all frames
    bare = [dataclasses.replace(frames[0], boxes3d=np.zeros((0, 7)), names=np.zeros(0, "<U16"),
                                difficulty=np.zeros(0, np.int32), box2d_to_box3d=np.full(len(frames[0].boxes2d), -1, np.int32)),
            *frames[1:]]
    f, t = _sample(bare, None, 0, 0, on, None)
    assert f.frame_id != frames[0].frame_id and len(t.boxes) > 0


def test_default_augmentation_steps():
    from wlst.data.augment import StatisticalNormalization
    from wlst.models.detector import default_augmentation

    assert [type(s).__name__ for s in default_augmentation().steps] == ["RandomFlip", "WorldRotation", "WorldScaling"]
    a = default_augmentation(ros=(0.7, 0.95), sn_delta=(-0.9, -0.5, -0.3))
    assert [type(s).__name__ for s in a.steps][:2] == ["StatisticalNormalization", "ObjectScaling"]
    assert a.steps[0] == StatisticalNormalization((-0.9, -0.5, -0.3), classes=("Car",))
    assert (a.steps[1].low, a.steps[1].high, a.steps[1].classes) == (0.7, 0.95, ("Car",))
    f = synth_frames(1)[0]
    fr, t = augmented_sample(f, None, Compose(a.steps[:1]), np.random.default_rng(0))
    np.testing.assert_allclose(t.boxes[:, 3:6], f.boxes3d[:, 3:6] + [-0.9, -0.5, -0.3])


def test_resume_equals_uninterrupted(tmp_path):
    frames = synth_frames(6)
    cfg = DetectorTrainConfig(epochs=3, batch_size=2, lr=3e-3, progress=False, seed=3)

    torch.manual_seed(0)
    a = PointPillars(tiny_pillars_config())
    ra = train_detector(a, frames, config=cfg, out_dir=tmp_path / "a")

    class Stop(Exception):
        pass

    def stop_after_first(epoch, stats):
        if epoch == 1:
            raise Stop

    torch.manual_seed(0)
    b = PointPillars(tiny_pillars_config())
    with pytest.raises(Stop):
        train_detector(b, frames, config=cfg, out_dir=tmp_path / "b", on_epoch_end=stop_after_first)
    assert load_checkpoint(tmp_path / "b" / "last.safetensors").meta["epoch"] == 1
    torch.manual_seed(123)  # a fresh process would start from other weights; resume restores them
    c = PointPillars(tiny_pillars_config())
    rc = train_detector(c, frames, config=cfg, out_dir=tmp_path / "b", resume=True)
    assert [h["epoch"] for h in rc.history] == [1.0, 2.0, 3.0]
    for (k, va), vc in zip(a.state_dict().items(), c.state_dict().values()):
        assert torch.equal(va, vc), k
    assert [h["loss"] for h in ra.history] == [h["loss"] for h in rc.history]
    ck = load_checkpoint(tmp_path / "a" / "last.safetensors")
    assert ck.meta["epoch"] == 3 and ck.meta["resolved"]["model_class"] == "PointPillars"
    assert (tmp_path / "a" / "detector_config.json").exists()

    # a finished run resumes to a no-op; another config is refused
    rd = train_detector(c, frames, config=cfg, out_dir=tmp_path / "b", resume=True)
    assert len(rd.history) == 3
    with pytest.raises(ConfigError, match="another train/model config"):
        train_detector(c, frames, config=DetectorTrainConfig(epochs=4, batch_size=2, progress=False),
                       out_dir=tmp_path / "b", resume=True)


def test_freeze_batchnorm_keeps_the_running_statistics():
    """``freeze_batchnorm``: the batch norms' running statistics (and batch counters) are the
    ones the model came with, every batch norm is in eval mode during the steps, while the
    weights (batch-norm scales and shifts included) train and the loss falls; without it the
    statistics move."""
    frames = synth_frames(8)
    torch.manual_seed(0)
    base = PointPillars(tiny_pillars_config())
    train_detector(base, frames, config=DetectorTrainConfig(epochs=4, batch_size=4, lr=5e-3, progress=False))
    bn_keys = [k for k in base.state_dict() if k.endswith(("running_mean", "running_var", "num_batches_tracked"))]
    assert bn_keys
    start = {k: v.clone() for k, v in base.state_dict().items()}

    seen_modes: list[bool] = []

    def record(module, args):
        seen_modes.append(module.training)

    def fine_tune(freeze: bool) -> tuple[PointPillars, list[float]]:
        m = PointPillars(tiny_pillars_config())
        m.load_state_dict(start)
        hooks = [b.register_forward_pre_hook(record) for b in m.modules()
                 if isinstance(b, torch.nn.modules.batchnorm._BatchNorm)]
        res = train_detector(m, synth_frames(8, seed=5), config=DetectorTrainConfig(
            epochs=6, batch_size=4, lr=2e-3, progress=False, freeze_batchnorm=freeze))
        for h in hooks:
            h.remove()
        return m, [h["loss"] for h in res.history]

    frozen, losses = fine_tune(True)
    assert seen_modes and not any(seen_modes)  # every batch-norm call in eval mode
    sd = frozen.state_dict()
    for k in bn_keys:
        assert torch.equal(sd[k], start[k]), k
    scales = [k for k in sd if k.endswith(".weight") and k.replace(".weight", ".running_mean") in sd]
    assert scales and any(not torch.equal(sd[k], start[k]) for k in scales)  # scales still train
    assert losses[-1] < losses[0]
    seen_modes.clear()
    moving, _ = fine_tune(False)
    assert seen_modes and all(seen_modes)
    assert any(not torch.equal(moving.state_dict()[k], start[k]) for k in bn_keys if "running" in k)


def test_train_rejects_bad_input():
    model = PointPillars(tiny_pillars_config())
    with pytest.raises(InvalidInputError, match="no frames"):
        train_detector(model, [], config=DetectorTrainConfig(progress=False))
    with pytest.raises(InvalidInputError, match="targets"):
        train_detector(model, synth_frames(2), targets=[DetectionTarget()], config=DetectorTrainConfig(progress=False))
    with pytest.raises(ConfigError):
        DetectorTrainConfig(batch_size=0)


def test_ddp_two_cpu_processes_end_identical(tmp_path):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]),
               OMP_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc-per-node", "2", "--master-port", "0",
           "--rdzv-backend", "c10d", "--rdzv-endpoint", "localhost:0", str(HERE / "ddp_worker.py"), str(tmp_path)]
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    w0 = load_checkpoint(tmp_path / "rank0.safetensors")
    w1 = load_checkpoint(tmp_path / "rank1.safetensors")
    for r, w in enumerate((w0, w1)):
        assert w.meta == {"world_size": 2, "epochs": 2, "gathered": ["r0", "r1"], "shard": [r, r + 2, r + 4][: 3 - r],
                          "mean": 0.5}
    for k, v in w0.model_state.items():
        assert torch.equal(v, w1.model_state[k]), k
    torch.manual_seed(1234)
    init = PointPillars(tiny_pillars_config()).state_dict()
    assert not torch.equal(init["head.conv_box.weight"], w0.model_state["head.conv_box.weight"])  # it trained
    ck = load_checkpoint(tmp_path / "run" / "last.safetensors")
    for k, v in w0.model_state.items():
        assert torch.equal(v, ck.model_state[k]), k
