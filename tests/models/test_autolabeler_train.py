"""Autolabeler training: the loss falls on tiny synthetic data, checkpoints resume exactly,
fine-tuning uses only pseudo-labels (never target 3D labels) and trains the right nets."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from wlst.errors import CheckpointError, InvalidInputError
from wlst.models.autolabeler import Autolabeler, AutolabelerConfig, AutolabelerTrainConfig, FinetuneConfig
from wlst.models.autolabeler.model import CHECKPOINT_NAME
from wlst.models.autolabeler.synthetic import synthetic_frames

TRAIN = AutolabelerTrainConfig(seg_epochs=2, box_epochs=2, batch_size=8, progress=False, frames_per_chunk=3,
                               box2d_jitter=0.05, object_scale_range=(0.9, 1.1), min_box2d_height=0.0)
CFG = AutolabelerConfig(num_points=128, num_mask_points=64, inference_batch_size=16, train=TRAIN,
                        finetune=FinetuneConfig(seg_epochs=1, box_epochs=1, batch_size=8, progress=False))



@pytest.fixture(autouse=True)
def _one_thread():  # type: ignore[no-untyped-def]
    """One torch thread: these tiny models gain nothing from more, and on a shared CPU extra
    OpenMP threads spin against other processes (5x slower here)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)

@pytest.fixture(scope="module")
def frames() -> list:
    return synthetic_frames(6, seed=11, density=1500.0)


def _state(al: Autolabeler) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in al.net.state_dict().items()}


def test_loss_falls_on_tiny_data(frames: list) -> None:
    torch.manual_seed(0)
    al = Autolabeler(CFG)
    train = replace(TRAIN, seg_epochs=6, box_epochs=6, lr_decay_every=100)
    logs = al.fit(frames, train)
    seg = [l for l in logs if l.phase == "seg"]
    box = [l for l in logs if l.phase == "box"]
    assert len(seg) == 6 and len(box) == 6
    assert all(l.frustums > 0 and np.isfinite(l.loss) for l in logs)
    assert seg[-1].loss < 0.8 * seg[0].loss
    assert box[-1].loss < 0.8 * box[0].loss
    assert seg[-1].metric > seg[0].metric  # point accuracy rises
    res = al.label_frames(frames)
    assert sum(len(r) for r in res) == sum(len(f.boxes2d) for f in frames)


def test_resume_equals_uninterrupted(frames: list, tmp_path, monkeypatch: pytest.MonkeyPatch) -> None:
    torch.manual_seed(0)
    ref = Autolabeler(CFG)
    torch.manual_seed(0)
    init = _state(ref)
    ref_logs = ref.fit(frames, checkpoint_dir=tmp_path / "a")
    # the same run killed after its 3rd epoch (seg 0, seg 1, box 0 done), then resumed
    al = Autolabeler(CFG)
    al.net.load_state_dict(init)
    calls = {"n": 0}
    orig = Autolabeler._run_epoch

    def dying(self, *a, **k):  # type: ignore[no-untyped-def]
        if calls["n"] == 3:
            raise KeyboardInterrupt
        calls["n"] += 1
        return orig(self, *a, **k)

    monkeypatch.setattr(Autolabeler, "_run_epoch", dying)
    with pytest.raises(KeyboardInterrupt):
        al.fit(frames, checkpoint_dir=tmp_path / "b")
    monkeypatch.setattr(Autolabeler, "_run_epoch", orig)
    fresh = Autolabeler(CFG)  # a new process: weights come from the checkpoint
    logs = fresh.fit(frames, checkpoint_dir=tmp_path / "b", resume=True)
    assert [(l.phase, l.epoch) for l in logs] == [(l.phase, l.epoch) for l in ref_logs]
    for k, v in ref.net.state_dict().items():
        torch.testing.assert_close(fresh.net.state_dict()[k], v, rtol=0, atol=0, msg=k)
    assert (tmp_path / "b" / "autolabeler.json").is_file()
    # resuming a finished run does nothing
    again = Autolabeler(CFG).fit(frames, checkpoint_dir=tmp_path / "b", resume=True)
    assert len(again) == len(ref_logs)
    # another model cannot resume from it
    with pytest.raises(CheckpointError, match="cascade"):
        Autolabeler(replace(CFG, cascade=False)).fit(frames, checkpoint_dir=tmp_path / "b", resume=True)
    # the checkpoint loads as a model
    loaded = Autolabeler.load(tmp_path / "b" / CHECKPOINT_NAME)
    a, b = loaded.label(frames[0]), fresh.label(frames[0])
    np.testing.assert_array_equal(a.boxes, b.boxes)


def test_save_load_round_trip(frames: list, tmp_path) -> None:
    al = Autolabeler(replace(CFG, cascade=False, mask_transform=False))
    al.fit(frames[:3], replace(TRAIN, seg_epochs=1, box_epochs=1))
    p = al.save(tmp_path / "m.safetensors")
    assert p.with_suffix(".json").is_file()
    back = Autolabeler.load(p)
    assert back.config == al.config and back.net.box2 is None
    np.testing.assert_array_equal(back.label(frames[0]).boxes, al.label(frames[0]).boxes)
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError):
        Autolabeler.load(bad)


def test_box_phase_keeps_segmentation_frozen(frames: list) -> None:
    al = Autolabeler(CFG)
    before = _state(al)
    al.fit(frames[:3], replace(TRAIN, box_epochs=1), phases=("box",))
    after = _state(al)
    seg_keys = [k for k in before if k.startswith("seg.")]
    assert seg_keys and all(torch.equal(before[k], after[k]) for k in seg_keys)  # running stats too
    assert any(not torch.equal(before[k], after[k]) for k in before if k.startswith("box1."))
    with pytest.raises(InvalidInputError, match="phase"):
        al.fit(frames[:1], phases=("segmentation",))


def test_finetune_uses_pseudo_labels_only(frames: list) -> None:
    torch.manual_seed(0)
    base = Autolabeler(CFG)
    base.fit(frames[:3], replace(TRAIN, seg_epochs=1, box_epochs=1))
    init = _state(base)
    target = frames[3:]
    rng = np.random.default_rng(0)
    pseudo = [f.boxes3d + np.r_[rng.normal(0, 0.1, 3), 0, 0, 0, 0] for f in target]
    scores = [np.where(np.arange(len(b)) % 2 == 0, 0.9, 0.3).astype(np.float32) for b in pseudo]

    def run(frames_in: list) -> tuple[dict[str, torch.Tensor], list]:
        al = Autolabeler(CFG)
        al.net.load_state_dict(init)
        logs = al.finetune(frames_in, pseudo, scores, round_index=1)
        return _state(al), logs

    with_gt, logs = run(target)
    without_gt, _ = run([f.without_3d_labels() for f in target])
    for k in with_gt:
        torch.testing.assert_close(with_gt[k], without_gt[k], rtol=0, atol=0, msg=k)
    assert [l.phase for l in logs] == ["ft_seg", "ft_box"]
    n_conf = sum(int((s >= 0.6).sum()) for s in scores)
    n_all = sum(len(f.boxes2d) for f in target)
    assert logs[0].frustums == n_conf and logs[1].frustums == n_all
    assert logs[0].lr == pytest.approx(1e-4)
    # the refresh changed segmentation, the box phase the box nets
    assert any(not torch.equal(init[k], with_gt[k]) for k in init if k.startswith("seg."))
    assert any(not torch.equal(init[k], with_gt[k]) for k in init if k.startswith("box2."))


def test_finetune_seg_refresh_touches_only_segmentation(frames: list) -> None:
    al = Autolabeler(CFG)
    before = _state(al)
    target = frames[3:]
    al.finetune(target, [f.boxes3d for f in target], config=replace(CFG.finetune, box_epochs=0))
    after = _state(al)
    assert all(torch.equal(before[k], after[k]) for k in before if not k.startswith("seg."))
    assert any(not torch.equal(before[k], after[k]) for k in before if k.startswith("seg."))


def test_finetune_bad_arguments(frames: list) -> None:
    al = Autolabeler(CFG)
    with pytest.raises(InvalidInputError, match="lengths"):
        al.finetune(frames[:2], [np.zeros((0, 7))])
    with pytest.raises(InvalidInputError, match="scores"):
        al.finetune(frames[:1], [frames[0].boxes3d], [np.ones(1)])
    # no pseudo boxes at all: nothing to train, no crash
    logs = al.finetune(frames[:2], [np.zeros((0, 7)), np.zeros((0, 7))])
    assert all(l.frustums == 0 for l in logs)


def test_loss_falls_on_a_tiny_simulated_dataset(tmp_path) -> None:
    """The same on frames from the ray-casting simulator, read back through the KITTI reader."""
    from wlst.data import KittiDataset
    from wlst.sim.config import preset_by_name
    from wlst.sim.writer import write_dataset

    write_dataset(tmp_path / "sim", preset_by_name("kitti_like"), 3, seed=0, val_fraction=0.0, workers=1, progress=False)
    ds = KittiDataset(tmp_path / "sim", classes=("Car",))
    frames = [ds[i] for i in range(len(ds))]
    assert sum(int((f.box2d_to_box3d >= 0).sum()) for f in frames) >= 8
    torch.manual_seed(0)
    al = Autolabeler(CFG)
    logs = al.fit(frames, replace(TRAIN, seg_epochs=6, box_epochs=6, lr_decay_every=100))
    seg = [l.loss for l in logs if l.phase == "seg"]
    box = [l.loss for l in logs if l.phase == "box"]
    # three steps an epoch: compare two-epoch means
    assert np.mean(seg[-2:]) < 0.9 * np.mean(seg[:2])
    assert np.mean(box[-2:]) < 0.8 * np.mean(box[:2])
    res = al.label_frames([f.without_3d_labels() for f in frames])
    assert [len(r) + r.n_empty for r in res] == [len(f.boxes2d) for f in frames]


@pytest.mark.parametrize("frozen", [True, False])
def test_finetune_batchnorm_statistics_frozen_or_updated(frames: list, frozen: bool) -> None:
    """With ``freeze_batchnorm`` fine-tuning trains the weights and the batch
    norms' scales and shifts but leaves their running statistics as the source left them."""
    torch.manual_seed(0)
    al = Autolabeler(CFG)
    al.fit(frames[:3], replace(TRAIN, seg_epochs=1, box_epochs=1))
    before = _state(al)
    target = frames[3:]
    logs = al.finetune(target, [f.boxes3d for f in target], config=replace(CFG.finetune, freeze_batchnorm=frozen))
    assert [l.phase for l in logs] == ["ft_seg", "ft_box"] and all(l.frustums > 0 for l in logs)
    after = _state(al)
    stats = [k for k in before if k.endswith(("running_mean", "running_var"))]
    affine = [k for k in before if k.endswith(".bn.weight") or k.endswith(".bn.bias")]
    assert stats and affine
    unchanged = [torch.equal(before[k], after[k]) for k in stats]
    assert all(unchanged) if frozen else not any(unchanged)
    assert any(not torch.equal(before[k], after[k]) for k in affine)
    assert any(not torch.equal(before[k], after[k]) for k in before if k.startswith("box1.") and k.endswith("weight"))
    assert FinetuneConfig().freeze_batchnorm is False  # the release's training-mode batch norms
