"""Run services: ``DIR/log.txt`` holds the console's lines, TensorBoard event files mirror the
metrics, and the KITTI result files of every evaluation re-score to the run's AP with
``wlst evaluate``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from selftrain_tiny import tiny_config, write_config
from wlst.cli import main
from wlst.eval import read_kitti_label_dir
from wlst.selftrain.evaluate import evaluate_on_target
from wlst.selftrain.evaluation import write_kitti_results
from wlst.selftrain.framework import Experiment


def _evaluate_json(capsys: pytest.CaptureFixture[str], tmp_path: Path, *args: str) -> dict:
    out = tmp_path / f"eval{len(list(tmp_path.glob('eval*.json')))}.json"
    assert main(["evaluate", *args, "--json", str(out)]) == 0
    capsys.readouterr()
    return json.loads(out.read_text())["Car"]


def test_result_files_rescore_to_the_same_ap(tiny_root: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Noisy ground truth as predictions: the AP of evaluate_on_target equals ``wlst evaluate``
    on the written files, for BEV and 3D at IoU 0.7 and 0.5."""
    exp = Experiment(tiny_config(tiny_root, ()), tmp_path / "run", progress=False)
    frames = list(exp.data.target_train_gt()) + list(exp.data.target_val())
    label_dir = Path(exp.cfg.data.target_root) / "training" / "label_2"
    gt = read_kitti_label_dir(label_dir, [f.frame_id for f in frames])
    rng = np.random.default_rng(0)
    boxes, scores = [], []
    for f in frames:
        b = f.boxes3d[f.car_mask()].copy()
        b[:, :2] += rng.normal(0, 0.25, (len(b), 2))
        b[:, 6] += rng.normal(0, 0.05, len(b))
        boxes.append(b)
        scores.append(rng.uniform(0.1, 1.0, len(b)))
    s = evaluate_on_target(frames, boxes, scores, "kitti", [gt[f.frame_id] for f in frames])
    assert 10.0 < s.ap_3d < 99.0  # a non-trivial curve
    pred = write_kitti_results(tmp_path / "data", frames, boxes, scores)
    assert sorted(p.stem for p in pred.glob("*.txt")) == sorted(f.frame_id for f in frames)
    car = _evaluate_json(capsys, tmp_path, "--gt-labels", str(label_dir), "--pred", str(pred))
    assert car["standard"]["3d"]["moderate"]["AP_R40"] == pytest.approx(s.ap_3d, abs=1e-9)
    assert car["standard"]["bev"]["moderate"]["AP_R40"] == pytest.approx(s.ap_bev, abs=1e-9)
    assert car["loose"]["3d"]["moderate"]["AP_R40"] == pytest.approx(s.ap_3d_05, abs=1e-9)
    assert car["loose"]["bev"]["moderate"]["AP_R40"] == pytest.approx(s.ap_bev_05, abs=1e-9)


def test_cli_run_writes_log_tensorboard_and_result_files(tiny_root: Path, tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    cfg = write_config(tmp_path / "cfg.json", tiny_config(tiny_root, ("source_only", "oracle")))
    out = tmp_path / "run"
    assert main(["compare", "--config", str(cfg), "--out", str(out), "--methods", "source_only,oracle",
                 "--jobs", "1", "--threads", "1", "--quiet", "--set", "detector.pointpillars.post.score_thresh=0.0"]) == 0
    console = capsys.readouterr().out.splitlines()
    log = (out / "log.txt").read_text().splitlines()
    assert log == console and any("[oracle] epoch" in line for line in log) and any("Oracle" in line for line in log)
    pytest.importorskip("tensorboard")
    events = list((out / "tensorboard").glob("events.out.tfevents.*"))
    assert events and sum(p.stat().st_size for p in events) > 200
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    tags = set()
    for p in events:
        acc = EventAccumulator(str(p))
        acc.Reload()
        tags |= set(acc.Tags()["scalars"])
    assert "eval/oracle/ap_3d" in tags and "train/oracle/detector/loss" in tags
    res = json.loads((out / "results.json").read_text())
    target = tiny_config(tiny_root, ()).data.target_root
    for method in ("source_only", "oracle"):
        pred = out / "eval" / method / "round_000" / "data"
        car = _evaluate_json(capsys, tmp_path, "--gt", target, "--split", "val", "--pred", str(pred))
        assert car["standard"]["3d"]["moderate"]["AP_R40"] == pytest.approx(res["methods"][method]["ap_3d"], abs=1e-9)
        assert car["standard"]["bev"]["moderate"]["AP_R40"] == pytest.approx(res["methods"][method]["ap_bev"], abs=1e-9)


def test_demo_task_waymo_to_nuscenes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``wlst demo --task waymo-nuscenes``: the simulated ring-view target, scored over the whole
    scan (no KITTI result files: the KITTI protocol does not apply; the evaluation keeps what
    ring_eval scored instead)."""
    out = tmp_path / "demo"
    assert main(["demo", "--tiny", "--task", "waymo-nuscenes", "--methods", "source_only", "--out", str(out),
                 "--jobs", "1", "--threads", "1", "--quiet"]) == 0
    capsys.readouterr()
    res = json.loads((out / "results.json").read_text())
    cfg = json.loads((out / "config.json").read_text())
    assert res["task"] == "waymo_like->nuscenes_like" and cfg["data"]["target_protocol"] == "ring"
    assert 0.0 <= res["methods"]["source_only"]["ap_3d"] <= 100.0
    ev = out / "eval" / "source_only" / "round_000"
    assert (ev / "ring_eval.npz").is_file() and not (ev / "data").exists() and (out / "log.txt").exists()
