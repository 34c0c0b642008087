"""The framework's pieces on the tiny simulated task (no training): fusion swaps, pseudo-label
quality, KITTI export, evaluation of the simulated KITTI-like target, results and tables, CLI
errors."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from selftrain_tiny import tiny_config, write_config
from wlst.boxes import wrap_angle
from wlst.cli import main
from wlst import iou_bev
from wlst.data import KittiDataset
from wlst.data.frame import Frame
from wlst.eval import fov_mask
from wlst.errors import ConfigError
from wlst.models.autolabeler.model import AutolabelResult
from wlst.models.detector.api import Detections
from wlst.fusion.labels import ignore_unlabelled
from wlst.selftrain.adapt.fusions import build_fusion
from wlst.selftrain.adapt.rounds import bev_figure, log_quality
from wlst.selftrain.adapt.wlst import autolabeler_targets, fuse
from wlst.selftrain.framework import Experiment, MethodResult
from wlst.selftrain.methods import METHODS, ExperimentConfig, method_for
from wlst.selftrain.names import METHOD_NAMES
from wlst.selftrain.report import format_pseudo_label_table, format_results_table
from wlst.selftrain.store import FramePseudoLabels, PseudoLabelSet, export_kitti


@pytest.fixture()
def exp(tiny_root: Path, tmp_path: Path) -> Experiment:
    return Experiment(tiny_config(tiny_root, ()), tmp_path / "run", progress=False, log=lambda s: None)


def _fuse(exp: Experiment, name: str, target, dets, auts):  # type: ignore[no-untyped-def]
    m = METHODS[name]
    return fuse(build_fusion(exp.ctx, m), m, exp.cfg.consistency_for(m).t_score, target, dets, auts)


def _phantom(f: Frame) -> np.ndarray:
    """A car-sized box in the camera's view that overlaps no object of the frame."""
    for x in np.arange(12.0, 50.0, 1.5):
        for y in (-14.0, 14.0, -11.0, 11.0, 0.0):
            b = np.array([[x, y, 0.8, 4.0, 1.7, 1.6, 0.3]])
            if fov_mask(b, f.cameras[0])[0] and (len(f.boxes3d) == 0 or iou_bev(b, f.boxes3d).max() == 0):
                return b
    raise AssertionError(f"no free spot in frame {f.frame_id}")


def _inputs(exp: Experiment) -> tuple[list[Detections], list[AutolabelResult]]:
    """Detector output = every ground-truth car plus one phantom car in view where no object
    (and so no 2D box) is; autolabeler output = the ground-truth car of each 2D box."""
    dets, auts = [], []
    for f in exp.data.target_train_gt():
        cars = np.flatnonzero(f.car_mask())
        boxes = np.concatenate([f.boxes3d[cars], _phantom(f)])
        s = np.full(len(boxes), 0.9, np.float32)
        dets.append(Detections(boxes, s, s, s))
        k = np.flatnonzero(np.isin(f.box2d_to_box3d, cars))
        b = f.boxes3d[f.box2d_to_box3d[k]]
        auts.append(AutolabelResult(b, np.full(len(b), 0.8, np.float32), k.astype(np.int64), 0, np.zeros(0, np.int64)))
    return dets, auts


def test_fusion_swaps_behave(exp: Experiment) -> None:
    dets, auts = _inputs(exp)
    target = exp.data.target_train()
    gt = exp.data.quality_gt()
    n_gt = sum(len(g) for g in gt)
    assert n_gt >= 10  # 6 calibrated kitti_like frames hold ~3.8 cars each (docs/calibration.md)
    fused = {}
    for name in ("wlst", "wlst_nms", "wlst_bayesian", "wlst_detector_only", "wlst_autolabeler_only", "wlst_released"):
        labels, sets = _fuse(exp, name, target, dets, auts)
        assert set(sets) == {"detector", "autolabeler", "fused"}
        assert len(labels) == len(target)
        fused[name] = labels
    n_phantoms = len(target)
    n = {k: sum(len(lab.positive_boxes) for lab in v) for k, v in fused.items()}
    n_cars = sum(len(d) for d in dets) - n_phantoms
    # detector-only keeps the phantoms; the consistency fusion drops them (no 2D box: prob 0)
    assert n["wlst_detector_only"] == n_cars + n_phantoms
    assert n["wlst_autolabeler_only"] == sum(len(a) for a in auts)
    for lab, d in zip(fused["wlst"], dets):
        assert not np.any(np.all(np.isclose(lab.boxes, d.boxes[-1]), axis=1))
    assert n["wlst"] <= n_cars
    # the released preset differs from the paper's (pre-filter, both-probs rule, hull bbox)
    assert exp.cfg.consistency_for(METHODS["wlst_released"]) != exp.cfg.consistency


def test_unlabelled_2d_objects_are_ignored_not_background(exp: Experiment) -> None:
    """WLST (default): an object whose 2D box yields an autolabeler box but no kept pseudo-label
    becomes an ignore box; ``wlst_background`` leaves it background."""
    dets, auts = _inputs(exp)
    target = exp.data.target_train()
    # the detector finds nothing and the autolabeler's confidences are below T: the
    # consistency fusion keeps no box at all
    none = [Detections(np.zeros((0, 7)), *(np.zeros(0, np.float32),) * 3) for _ in dets]
    weak = [AutolabelResult(a.boxes, np.full(len(a), 0.3, np.float32), a.box2d_index, 0, np.zeros(0, np.int64))
            for a in auts]
    lab_ig, sets_ig = _fuse(exp, "wlst", target, none, weak)
    lab_bg, sets_bg = _fuse(exp, "wlst_background", target, none, weak)
    assert sum(len(x) for x in lab_bg) == 0
    assert sum(len(x.positive_boxes) for x in lab_ig) == 0
    for x, a in zip(lab_ig, weak):
        np.testing.assert_allclose(x.ignored_boxes, a.boxes)
        assert np.all(x.source == 1)
    assert sum(len(b) for b in sets_ig["fused"]) == 0  # quality counts positives only
    # confident autolabeler boxes: those kept (score x prob >= T) are foreground, the rest
    # ignored; a kept box covers its object, so its autolabeler box is not added again
    lab, _ = _fuse(exp, "wlst", target, none, auts)
    n_pos, n_ig = sum(len(x.positive_boxes) for x in lab), sum(len(x.ignored_boxes) for x in lab)
    assert n_pos > 0 and n_pos + n_ig == sum(len(a) for a in auts)
    for x in lab:
        if len(x.positive_boxes) and len(x.ignored_boxes):
            assert iou_bev(x.ignored_boxes, x.positive_boxes).max() <= 0.1
    # mixed: the autolabeler box of a kept car is not ignored, a free one is
    kept = FramePseudoLabels.from_boxes(np.array([[10.0, 0.0, 0.8, 4.0, 1.7, 1.5, 0.0]]), [0.9])
    al = np.array([[10.3, 0.1, 0.8, 4.2, 1.8, 1.5, 0.1], [20.0, 5.0, 0.8, 4.0, 1.7, 1.5, 0.0]])
    out = ignore_unlabelled(kept, al, np.array([0.5, 0.4], np.float32))
    np.testing.assert_allclose(out.positive_boxes, kept.boxes)
    np.testing.assert_allclose(out.ignored_boxes, al[1:])


def test_quality_and_bev_figure(exp: Experiment) -> None:
    dets, auts = _inputs(exp)
    target = exp.data.target_train()
    labels, sets = _fuse(exp, "wlst", target, dets, auts)
    log_quality(exp.ctx, "wlst", 0, target, sets)
    recs = {r["source"]: r for r in exp.run.metrics() if r["kind"] == "pseudo_labels"}
    # the detector finds every car (those outside the camera view are left out of the
    # KITTI-protocol analysis) plus a phantom per frame; the fusion removes the phantoms
    n_fov = sum(len(g) for g in exp.data.quality_gt())
    assert recs["detector"]["recall"] == pytest.approx(100.0)
    assert recs["detector"]["precision"] == pytest.approx(100.0 * n_fov / (n_fov + len(target)))
    assert recs["autolabeler"]["precision"] == pytest.approx(100.0)
    assert recs["fused"]["precision"] == pytest.approx(100.0)
    assert 50.0 < recs["fused"]["recall"] <= 100.0
    assert exp.pseudo_label_summary("wlst")["fused"]["recall"] == recs["fused"]["recall"]
    # exact boxes: no size bias, every car matched once (the phantoms sit on no car)
    for src in ("detector", "autolabeler"):
        b = recs[src]["size_bias"]
        assert b["n_matched"] == n_fov and b["bev_iou"] == 0.5
        assert [b[k] for k in ("dl", "dw", "dh", "dz", "centre_error")] == pytest.approx([0.0] * 5, abs=1e-9)
    assert exp.pseudo_label_summary("wlst")["fused"]["size_bias"] == recs["fused"]["size_bias"]
    plset = PseudoLabelSet(tuple(f.frame_id for f in target), tuple(labels), 0)
    bev_figure(exp.ctx, "wlst", 0, target, dets, auts, plset)
    png = exp.run.plots / "bev_wlst_round000.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_export_kitti_reads_back(exp: Experiment, tiny_root: Path, tmp_path: Path) -> None:
    frames = exp.data.target_train_gt()
    rng = np.random.default_rng(0)
    labels = []
    for f in frames:
        b = f.boxes3d[f.car_mask()].copy()
        b[:, 6] = wrap_angle(b[:, 6] + rng.uniform(-0.2, 0.2, len(b)))
        labels.append(FramePseudoLabels.from_boxes(b, rng.uniform(0.5, 1.0, len(b)), ignore=np.arange(len(b)) == 0))
    plset = PseudoLabelSet(tuple(f.frame_id for f in frames), tuple(labels), 3)
    # a KITTI dataset whose label_2 is the export: the reader must return the exported boxes
    src = Path(exp.cfg.data.target_root)
    root = tmp_path / "exported"
    (root / "training").mkdir(parents=True)
    for d in ("velodyne", "calib", "image_2"):
        (root / "training" / d).symlink_to(src / "training" / d)
    shutil.copytree(src / "ImageSets", root / "ImageSets")
    shutil.copy(src / "wlst_sim.json", root / "wlst_sim.json")
    export_kitti(plset, exp.data.target_train(), root / "training" / "label_2")
    back = KittiDataset(root, split="train")
    assert back.frame_ids == plset.frame_ids
    for (fid, lab), f in zip(plset, back):
        want = lab.boxes[~lab.ignore]
        assert len(f.boxes3d) == len(want), fid
        order = np.lexsort((f.boxes3d[:, 1], f.boxes3d[:, 0]))
        worder = np.lexsort((want[:, 1], want[:, 0]))
        got, want = f.boxes3d[order], want[worder]
        np.testing.assert_allclose(got[:, :6], want[:, :6], atol=2e-3)
        np.testing.assert_allclose(wrap_angle(got[:, 6] - want[:, 6]), 0.0, atol=1e-4)
        assert set(f.names) <= {"Car"}
    lines = (root / "training" / "label_2" / f"{plset.frame_ids[0]}.txt").read_text().splitlines()
    assert all(len(line.split()) == 16 for line in lines)


def test_gt_as_predictions_scores_100(exp: Experiment) -> None:
    """The ground truth as predictions scores 100 through the whole chain (unified frame ->
    FoV filter -> camera-frame KITTI annotations vs the label_2 files); 1 m off along the
    heading it fails IoU 0.7 and passes 0.5. (All 9 target frames: the KITTI devkit caps
    AP_R40 at n/40 below 40 moderate ground truths.)"""
    from wlst.eval import read_kitti_label_dir
    from wlst.selftrain.evaluate import evaluate_on_target

    frames = list(exp.data.target_train_gt()) + list(exp.data.target_val())
    labels = read_kitti_label_dir(Path(exp.cfg.data.target_root) / "training" / "label_2", [f.frame_id for f in frames])
    gt = [labels[f.frame_id] for f in frames]
    boxes = [f.boxes3d[f.car_mask()] for f in frames]
    scores = [np.linspace(0.9, 0.5, len(b)) for b in boxes]
    s = evaluate_on_target(frames, boxes, scores, "kitti", gt)
    # Every moderate car found: 100 with >= 41 moderate cars; with n fewer, the devkit's score
    # thresholds (one per detection, 1/40 recall apart) fill n of the 41 recall points and
    # AP_R40 drops the first: (n - 1) / 40. The calibrated kitti_like streets hold ~3.8 cars
    # per frame (docs/calibration.md), so the 9 frames have fewer than 41.
    from wlst.eval.kitti import MAX_OCCLUSION, MAX_TRUNCATION, MIN_HEIGHT

    n_mod = 0
    for g in gt:
        names = np.char.lower(np.asarray(g.names).astype(str))
        bb = np.asarray(g.bbox).reshape(-1, 4)
        n_mod += int(((names == "car") & (np.asarray(g.occluded) <= MAX_OCCLUSION[1])
                      & (np.asarray(g.truncated) <= MAX_TRUNCATION[1]) & (bb[:, 3] - bb[:, 1] > MIN_HEIGHT[1])).sum())
    assert n_mod >= 10
    cap = 100.0 * min(n_mod - 1, 40) / 40
    assert s.ap_3d == pytest.approx(cap) and s.ap_bev == pytest.approx(cap)
    step = [np.stack([np.cos(b[:, 6]), np.sin(b[:, 6])] + [np.zeros(len(b))] * 5, 1) for b in boxes]
    off = evaluate_on_target(frames, [b + d for b, d in zip(boxes, step)], scores, "kitti", gt)
    assert off.ap_3d == 0.0 and off.ap_3d_05 > 0.95 * cap  # a few shifted boxes collide or leave the view
    empty = evaluate_on_target(frames, [np.zeros((0, 7))] * len(frames), [np.zeros(0)] * len(frames), "kitti", gt)
    assert empty.ap_3d == 0.0


def test_results_json_closed_gap_and_tables(exp: Experiment) -> None:
    res = {"source_only": MethodResult(40.0, 20.0, 60.0, 50.0, 1.0), "sn": MethodResult(30.0, 25.0, 0, 0, 1.0),
           "wlst": MethodResult(70.0, 50.0, 0, 0, 1.0), "oracle": MethodResult(80.0, 60.0, 0, 0, 1.0)}
    out = exp.results_json(res, task="waymo_like->kitti_like")
    assert out["task"] == "waymo_like->kitti_like"
    assert set(out["methods"]["wlst"]) == {"ap_bev", "ap_3d", "closed_gap_bev", "closed_gap_3d", "ap_bev_05", "ap_3d_05",
                                           "closed_gap_bev_05", "closed_gap_3d_05"}  # no detail: none given
    assert out["methods"]["wlst"]["closed_gap_bev"] == pytest.approx(75.0)
    assert out["methods"]["wlst"]["closed_gap_3d"] == pytest.approx(75.0)
    assert out["methods"]["sn"]["closed_gap_bev"] == pytest.approx(-25.0)
    assert out["methods"]["oracle"]["closed_gap_3d"] == pytest.approx(100.0)
    json.dumps(out, allow_nan=False)
    no_oracle = exp.results_json({"wlst": res["wlst"]})
    assert no_oracle["methods"]["wlst"]["closed_gap_3d"] is None
    same = exp.results_json({"source_only": res["source_only"], "oracle": res["source_only"]})
    assert same["methods"]["oracle"]["closed_gap_bev"] is None  # undefined, not a crash
    inverted = exp.results_json({"source_only": res["oracle"], "wlst": res["wlst"], "oracle": res["source_only"]})
    assert inverted["methods"]["wlst"]["closed_gap_3d"] is None  # oracle below source-only: no gap to close
    table = format_results_table(out)
    lines = table.splitlines()
    assert lines[0].startswith("waymo_like->kitti_like")
    assert [ln.split("  ")[0].strip() for ln in lines[3:]] == ["Source Only", "SN", "WLST", "Oracle"]
    assert "+75.00%" in table and "-25.00%" in table
    pl = format_pseudo_label_table({"pseudo_labels": {"detector": {"recall": 50.4, "precision": 69.1},
                                                      "fused": {"recall": 48.0, "precision": None}}})
    assert "69.10" in pl and "L (fused)" in pl and pl.splitlines()[-1].split()[-1] == "-"
    assert "Size bias" not in pl
    pl = format_pseudo_label_table({"pseudo_labels": {
        "detector": {"recall": 50.4, "precision": 69.1, "size_bias": {"dl": -0.291, "dw": 0.018, "dh": None}},
        "fused": {"recall": 48.0, "precision": 60.0}}})
    lines = pl.splitlines()
    assert "Size bias l / w / h (m)" in lines[0]
    assert lines[2].endswith("-0.29 / +0.02 / -") and lines[3].endswith("  -")


def test_methods_and_config_round_trip(tiny_root: Path, tmp_path: Path) -> None:
    from wlst.config import apply_overrides, from_dict, to_dict

    assert tuple(METHODS) == METHOD_NAMES
    assert method_for("wlst", "nms") == "wlst_nms" and method_for("wlst", "consistency") == "wlst"
    with pytest.raises(ConfigError, match="--fusion"):
        method_for("st3d", "nms")
    with pytest.raises(ConfigError, match="unknown method"):
        method_for("pvrcnn")
    cfg = tiny_config(tiny_root, ("wlst",))
    again = from_dict(ExperimentConfig, json.loads(json.dumps(to_dict(cfg))))
    assert again == cfg
    c2 = apply_overrides(cfg, ["detector.arch=centerpillars", "selftrain.epochs=3", "consistency.match_rule=both"])
    assert c2.detector.arch == "centerpillars" and c2.selftrain.rounds == 3
    assert type(c2.detector.build()).__name__ == "CenterPillars"
    with pytest.raises(ConfigError, match="unknown config key"):
        apply_overrides(cfg, ["selftrain.epoch=3"])
    # another method list is the same run; another schedule is not
    Experiment(cfg, tmp_path / "r", progress=False).run.mark_done("pretrain/ros")  # started: config fixed
    Experiment(replace(cfg, methods=("st3d",)), tmp_path / "r", resume=True, progress=False)
    with pytest.raises(ConfigError, match="selftrain.epochs"):
        Experiment(c2, tmp_path / "r", resume=True, progress=False)
    with pytest.raises(ConfigError, match="--resume"):
        Experiment(cfg, tmp_path / "r", progress=False)


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code = main(argv)
    err = capsys.readouterr().err.strip()
    return code, err


def test_cli_errors_are_one_line(tiny_root: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = str(tmp_path / "run")
    code, err = _run(["selftrain", "--out", out], capsys)
    assert code == 2 and err.count("\n") == 0 and err.startswith("wlst: error:") and "--source" in err
    code, err = _run(["selftrain", "--out", out, "--resume"], capsys)
    assert code == 2 and "config.json missing" in err
    cfg = write_config(tmp_path / "cfg.json", tiny_config(tiny_root, ()))
    code, err = _run(["selftrain", "--out", out, "--config", str(cfg), "--set", "selftrain.nope=1"], capsys)
    assert code == 2 and "selftrain.nope" in err and err.count("\n") == 0
    code, err = _run(["selftrain", "--out", out, "--config", str(cfg), "--method", "st3d", "--fusion", "nms"], capsys)
    assert code == 2 and "--fusion" in err
    code, err = _run(["pseudo-label", "--out", out, "--config", str(cfg), "--round", "4"], capsys)
    assert code == 2 and "no round 4" in err
    code, err = _run(["pretrain", "--out", out, "--resume", "--what", "ros,pvrcnn"], capsys)
    assert code == 2 and "--what" in err
    with pytest.raises(SystemExit) as e:
        main(["selftrain", "--method", "bogus", "--out", out])
    assert e.value.code == 2
    assert "invalid choice" in capsys.readouterr().err


def test_autolabeler_retraining_targets(exp: Experiment, tmp_path: Path) -> None:
    from wlst.selftrain.store import PseudoLabelStore

    b = np.array([[10.0, 0, 0.8, 4, 1.7, 1.5, 0], [20.0, 3, 0.8, 4, 1.7, 1.5, 0], [30.0, -3, 0.8, 4, 1.7, 1.5, 0]])
    store = PseudoLabelStore(tmp_path / "wlst_released")
    own = FramePseudoLabels.from_boxes(b, [0.5, 0.7, 0.65], source=np.ones(3, np.int8))
    PseudoLabelStore(store.root / "autolabeler").save(PseudoLabelSet(("a",), (own,), 2))
    fused = PseudoLabelSet(("a",), (FramePseudoLabels.from_boxes(b[:1], [0.9], ignore=[False]),), 2)
    boxes, scores = autolabeler_targets(METHODS["wlst_released"], store, 2, fused)
    np.testing.assert_array_equal(boxes[0], b[1:])  # its own boxes with confidence >= 0.6
    np.testing.assert_allclose(scores[0], [0.7, 0.65])
    boxes, scores = autolabeler_targets(METHODS["wlst"], store, 2, fused)
    np.testing.assert_array_equal(boxes[0], b[:1])  # the fused labels (paper)


def test_round_training_freezes_the_batch_norms_by_default(tiny_root: Path, tmp_path: Path) -> None:
    """Every self-training round re-trains the detector with frozen batch norms unless
    ``selftrain.freeze_batchnorm`` is off; the pre-training keeps them training."""
    from wlst.config import apply_overrides
    from wlst.selftrain.adapt.rounds import target_train_config

    for sets, want in (((), True), (("selftrain.freeze_batchnorm=false",), False)):
        cfg = apply_overrides(tiny_config(tiny_root, ("st3d",)), list(sets))
        e = Experiment(cfg, tmp_path / f"run{want}", progress=False, log=lambda s: None)
        assert target_train_config(e.ctx, 0, 1, 0, 2).freeze_batchnorm is want
        assert cfg.pretrain.train_config(None, seed=0, progress=False).freeze_batchnorm is False


@pytest.mark.slow
@pytest.mark.parametrize("method", ["wlst_clocs", "wlst_released", "wlst_bayesian"])
def test_variant_runs_end_to_end(tiny_root: Path, tmp_path: Path, method: str) -> None:
    from wlst.config import apply_overrides

    # the 1-epoch detector scores every box under 0.1: keep them all so that CLOCs3D has pairs
    cfg = apply_overrides(tiny_config(tiny_root, (method,)), ["detector.pointpillars.post.score_thresh=0.0"])
    exp = Experiment(cfg, tmp_path / "run", progress=False, log=lambda s: None)
    res = exp.run_all()
    assert 0.0 <= res["methods"][method]["ap_3d"] <= 100.0
    assert set(res["pseudo_labels"]) == {"detector", "autolabeler", "fused"}
    if method == "wlst_clocs":
        assert (tmp_path / "run" / "checkpoints" / "clocs3d.safetensors").exists()


@pytest.mark.parametrize("method", ["st3d", "wlst"])
def test_round_without_pseudo_labels_keeps_the_detector(tiny_root: Path, tmp_path: Path, method: str) -> None:
    """A round whose pseudo-label set has no positive box does not train on pure background:
    the detector keeps its weights (and the next stages still find the round's checkpoint)."""
    from safetensors.numpy import load_file

    from wlst.config import apply_overrides

    cfg = apply_overrides(tiny_config(tiny_root, (method,)), ["detector.pointpillars.post.score_thresh=1.0"])
    logs: list[str] = []
    exp = Experiment(cfg, tmp_path / "run", progress=False, log=logs.append)
    res = exp.run_all()
    assert res["methods"][method]["ap_3d"] == 0.0  # nothing passes the score threshold
    assert any("no positive pseudo-label on any target frame" in s for s in logs)
    ck = tmp_path / "run" / "checkpoints"
    pre = load_file(str(exp.pretrained_detector("ros")))
    rounds = sorted((ck / method).glob("round_*/last.safetensors"))
    assert rounds
    for p in rounds:
        got = load_file(str(p))
        assert set(got) == set(pre) and all(np.array_equal(got[k], pre[k]) for k in pre)


def test_kitti_target_keeps_only_points_in_the_camera_view(tiny_root: Path, tmp_path: Path) -> None:
    """fov_points_only (default): the KITTI-format target's frames hold the points that project
    into the image only (its labels and 2D boxes cover no other object); off: the whole scan."""
    def inside(f: Frame) -> np.ndarray:  # independent projection: depth > 0 and inside the image
        h = f.points[:, :3].astype(np.float64) @ f.cameras[0].lidar_to_image[:, :3].T + f.cameras[0].lidar_to_image[:, 3]
        w, hh = f.cameras[0].image_size
        with np.errstate(divide="ignore", invalid="ignore"):
            u, v = h[:, 0] / h[:, 2], h[:, 1] / h[:, 2]
        return (h[:, 2] > 0) & (u >= 0) & (u < w) & (v >= 0) & (v < hh)

    on = Experiment(tiny_config(tiny_root, ()), tmp_path / "on", progress=False, log=lambda s: None)
    cfg = tiny_config(tiny_root, ())
    off = Experiment(replace(cfg, data=replace(cfg.data, fov_points_only=False)), tmp_path / "off",
                     progress=False, log=lambda s: None)
    for get in ("target_train", "target_train_gt", "target_val"):
        a, b = getattr(on.data, get)()[0], getattr(off.data, get)()[0]
        assert a.frame_id == b.frame_id
        m = inside(b)
        assert 0 < m.sum() < 0.5 * len(b.points)  # the simulated scan is 360 degrees
        np.testing.assert_array_equal(a.points, b.points[m])
    # the source (Waymo-format, labelled all around) keeps its whole scan
    assert len(on.data.source_train()[0].points) == len(off.data.source_train()[0].points)
