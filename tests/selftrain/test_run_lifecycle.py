"""Run directories through the CLI (issue 15): a demo killed while simulating resumes (1), one
command at a time per run (3), a failed start can be corrected (6), a wrong-model checkpoint
is a one-line error (8), a moved run resumes (11), and the smaller points of 13 (--version,
no leaked semaphore after a failed stage, ignore boxes counted apart, rounds from 0, `-`
for undefined percentages in the log)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from wlst.cli import main
from wlst.config import from_dict, to_dict
from wlst.selftrain.demo import TINY, simulate_task
from wlst.selftrain.methods import ExperimentConfig
from wlst.selftrain.run_dir import RunDir

REPO = Path(__file__).resolve().parents[2]


def _env() -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(REPO / "python"), OMP_NUM_THREADS="1", WLST_NUM_THREADS="1")


def _config_file(tmp: Path, data_root: Path, **changes: object) -> Path:
    """The TINY experiment on (empty) dataset folders under ``data_root`` as a --config file."""
    (data_root / "source").mkdir(parents=True, exist_ok=True)
    (data_root / "target").mkdir(parents=True, exist_ok=True)
    cfg = replace(TINY.experiment, data=replace(TINY.experiment.data, source_root=str(data_root / "source"),
                                                target_root=str(data_root / "target")), **changes)
    p = tmp / f"cfg{len(list(tmp.glob('cfg*.json')))}.json"
    p.write_text(json.dumps(to_dict(cfg)))
    return p


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(argv)
    c = capsys.readouterr()
    return code, c.out, c.err.strip()


# 1 -------------------------------------------------------------------------------------
def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.name != "wlst_sim.json"}


def test_demo_killed_while_simulating_resumes(tmp_path: Path) -> None:
    """``kill -9`` during "simulate waymo_like", then ``wlst demo --resume``: the partly written
    dataset is completed (the same bytes as an uninterrupted simulation) and the demo goes on
    to training (it is stopped there)."""
    out = tmp_path / "demo"
    cmd = [sys.executable, "-m", "wlst", "demo", "--tiny", "--out", str(out), "--quiet", "--jobs", "1",
           "--threads", "1"]
    log = tmp_path / "demo.log"
    with open(log, "wb") as f:
        first = subprocess.Popen(cmd, env=_env(), stdout=f, stderr=subprocess.STDOUT)
    marker = out / "data" / "source" / "training" / "sim_objects" / "000002.json"
    t0 = time.monotonic()
    while not marker.exists():
        assert first.poll() is None, log.read_text()
        assert time.monotonic() - t0 < 300, "the simulation did not start"
        time.sleep(0.01)
    first.send_signal(signal.SIGKILL)
    first.wait()
    assert not (out / "data" / "source" / "wlst_sim.json").exists()  # killed half-way
    with open(log, "wb") as f:
        resumed = subprocess.Popen(cmd + ["--resume"], env=_env(), stdout=f, stderr=subprocess.STDOUT)
    done = out / "data" / "target" / "wlst_sim.json"
    t0 = time.monotonic()
    while not done.exists():
        if resumed.poll() is not None:
            pytest.fail(f"--resume exited {resumed.returncode}: {log.read_text()[-2000:]}")
        assert time.monotonic() - t0 < 300, "the resumed simulation did not finish"
        time.sleep(0.05)
    time.sleep(0.5)
    resumed.send_signal(signal.SIGKILL)
    resumed.wait()
    ref = tmp_path / "ref"
    simulate_task(TINY, ref, progress=False, log=lambda s: None)
    for d in ("source", "target"):
        assert _files(out / "data" / d) == _files(ref / "data" / d)
        assert not (out / "data" / d / "wlst_sim.partial.json").exists()


def test_simulation_of_another_profile_is_refused(tmp_path: Path) -> None:
    simulate_task(TINY, tmp_path, progress=False, log=lambda s: None)
    other = replace(TINY, name="tiny7", source_frames=7)
    from wlst.errors import ConfigError

    with pytest.raises(ConfigError, match="another simulation"):
        simulate_task(other, tmp_path, progress=False, log=lambda s: None)
    simulate_task(other, tmp_path, progress=False, log=lambda s: None, replace_other=True)
    assert len(list((tmp_path / "data" / "source" / "training" / "velodyne").iterdir())) == 7


# 3 -------------------------------------------------------------------------------------
_HOLD = textwrap.dedent("""
    import sys, time
    from wlst.selftrain.run_dir import RunDir
    with RunDir(sys.argv[1]).lock():
        print("locked", flush=True)
        time.sleep(600)
""")


def test_second_command_on_a_running_run_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = _config_file(tmp_path, tmp_path / "data")
    out = tmp_path / "run"
    holder = subprocess.Popen([sys.executable, "-c", _HOLD, str(out)], env=_env(), stdout=subprocess.PIPE)
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == b"locked"
        code, _, err = _run(["compare", "--config", str(cfg), "--out", str(out), "--resume", "--jobs", "1"], capsys)
        assert code == 2 and err.count("\n") == 0 and f"in use by process {holder.pid}" in err, err
        assert not (out / "config.json").exists()  # refused before writing anything
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
        if holder.stdout is not None:
            holder.stdout.close()
    # the kernel released the killed holder's lock: the run can be taken again (and in one
    # process the lock is re-entrant, so nested entry points do not lock themselves out)
    run = RunDir(out)
    with run.lock():
        assert run.locked_by_me()
        with run.lock():
            assert (out / ".run.lock").read_text().strip() == str(os.getpid())
    assert not run.locked_by_me()


# 6 -------------------------------------------------------------------------------------
def test_failed_start_can_be_corrected(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A start that fails (here: the dataset folders are empty) leaves a config.json; the
    corrected command (another config, with or without --resume) is accepted, and a run that
    has really started still refuses a changed config."""
    out = tmp_path / "run"
    args = ["compare", "--out", str(out), "--jobs", "1", "--methods", "source_only", "--quiet"]
    code, _, err = _run([*args, "--config", str(_config_file(tmp_path, tmp_path / "d"))], capsys)
    assert code == 2 and "velodyne" in err and (out / "config.json").exists()
    for extra in ([], ["--resume"]):
        cfg = _config_file(tmp_path, tmp_path / "d", seed=len(extra) + 5)
        code, _, err = _run([*args, "--config", str(cfg), *extra], capsys)
        assert code == 2 and "velodyne" in err, err  # failed at the data again, not at the config
        assert json.loads((out / "config.json").read_text())["seed"] == len(extra) + 5
    RunDir(out).mark_done("pretrain/ros")
    code, _, err = _run([*args, "--config", str(_config_file(tmp_path, tmp_path / "d", seed=9))], capsys)
    assert code == 2 and "already holds a run" in err
    code, _, err = _run([*args, "--resume", "--config", str(_config_file(tmp_path, tmp_path / "d", seed=9))], capsys)
    assert code == 2 and "differs at seed" in err


# 8 -------------------------------------------------------------------------------------
def test_checkpoint_of_another_model_is_one_line(tmp_path: Path, tiny_root: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    import torch

    from wlst.selftrain.methods import DetectorChoice
    from wlst.train.checkpoint import save_checkpoint

    out = tmp_path / "run"
    cfg = _config_file(tmp_path, tiny_root / "data")
    RunDir(out).create(json.loads(cfg.read_text()), resume=False)
    torch.manual_seed(0)
    ck = out / "checkpoints" / "detector_ros" / "last.safetensors"
    save_checkpoint(ck, DetectorChoice(arch="centerpillars").build().state_dict())
    RunDir(out).mark_done("pretrain/ros", seconds=1.0)
    code, _, err = _run(["compare", "--out", str(out), "--resume", "--methods", "source_only_ros", "--jobs", "1",
                         "--quiet"], capsys)
    assert code == 2 and err.count("\n") == 0 and err.startswith("wlst: error:")
    assert str(ck) in err and "not a checkpoint of this run's detector" in err


# 11 ------------------------------------------------------------------------------------
def test_moved_run_resumes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Data folders inside the run directory are stored relative to it: after ``mv`` the run
    resumes with its data at the new place (the CLI's --resume and the demo's comparison)."""
    from wlst.selftrain.cli import _config, register

    old, new = tmp_path / "a" / "run", tmp_path / "b" / "moved"
    cfg_file = _config_file(tmp_path, old / "data")
    code, _, err = _run(["pseudo-label", "--config", str(cfg_file), "--out", str(old), "--round", "0"], capsys)
    assert code == 2 and "no round 0" in err
    stored = json.loads((old / "config.json").read_text())
    assert stored["data"]["source_root"] == "data/source" and stored["data"]["target_root"] == "data/target"
    RunDir(old).mark_done("pretrain/ros")  # a started run: its config must match on --resume
    new.parent.mkdir()
    old.rename(new)
    import argparse

    sub = argparse.ArgumentParser().add_subparsers()
    register(sub)
    args = sub.choices["compare"].parse_args(["--out", str(new), "--resume"])
    cfg = _config(args)
    assert cfg.data.source_root == str(new / "data" / "source")
    assert cfg.data.target_root == str(new / "data" / "target")
    code, _, err = _run(["pseudo-label", "--out", str(new), "--resume", "--round", "0"], capsys)
    assert code == 2 and "no round 0" in err and str(new) in err, err  # got past the config checks
    # the demo compares a config computed for the new place
    demo_old, demo_new = tmp_path / "demo_a", tmp_path / "demo_b"
    RunDir(demo_old).create(to_dict(TINY.config_for(demo_old)), resume=False)
    RunDir(demo_old).mark_done("pretrain/ros")
    demo_old.rename(demo_new)
    RunDir(demo_new).create(to_dict(TINY.config_for(demo_new)), resume=True)
    moved = from_dict(ExperimentConfig, RunDir(demo_new).config())
    assert moved.data.source_root == str(demo_new.resolve() / "data" / "source")


# 13 ------------------------------------------------------------------------------------
def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    import wlst

    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out.strip() == f"wlst {wlst.__version__}"


_POOL = textwrap.dedent("""
    import multiprocessing as mp, sys, time
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from wlst.selftrain import parallel

    def fail():
        time.sleep(1.0)
        raise ValueError("stage failed")

    def busy():
        from tqdm import tqdm
        for _ in tqdm(range(3), disable=True):
            pass
        time.sleep(60)

    if __name__ == "__main__":
        pool = ProcessPoolExecutor(2, mp_context=mp.get_context("spawn"), initializer=parallel._worker_init,
                                   initargs=(1, None))
        fs = [pool.submit(busy), pool.submit(fail)]
        done, _ = wait(fs, return_when=FIRST_COMPLETED)
        try:
            [f.result() for f in done]
        except ValueError:
            parallel._terminate(pool)
            sys.exit(2)
""")


def test_failed_stage_leaks_no_semaphore(tmp_path: Path) -> None:
    """A failing stage makes run_units terminate the other workers; nothing they held (tqdm's
    lock was a multiprocessing semaphore) is reported leaked at exit."""
    script = tmp_path / "pool.py"
    script.write_text(_POOL)
    p = subprocess.run([sys.executable, str(script)], env=_env(), capture_output=True, text=True, timeout=300)
    time.sleep(1.0)  # the resource tracker reports after the parent is gone
    assert p.returncode == 2, p.stderr
    assert "leaked" not in p.stderr, p.stderr


def test_pseudo_label_counts_ignore_boxes_apart(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from wlst.selftrain.store import FramePseudoLabels, PseudoLabelSet, PseudoLabelStore

    out = tmp_path / "run"
    RunDir(out).create(json.loads(_config_file(tmp_path, tmp_path / "d").read_text()), resume=False)
    box = np.array([[10.0, 0.0, 0.8, 3.9, 1.6, 1.5, 0.0]])
    labels = FramePseudoLabels.from_boxes(np.repeat(box, 3, 0) + [[0], [5], [10]], [0.9, 0.8, 0.4],
                                          ignore=[False, False, True])
    PseudoLabelStore(out / "pseudo_labels" / "wlst").save(PseudoLabelSet(("000000",), (labels,), 0))
    code, printed, err = _run(["pseudo-label", "--out", str(out), "--resume", "--round", "0"], capsys)
    assert code == 0, err
    assert "round 0: 2 boxes (+ 1 ignore boxes) on 1 frames" in printed


def test_quality_log_line_uses_the_files_round_and_a_dash_for_nan(tiny_root: Path, tmp_path: Path) -> None:
    """The log's round is the round of the metrics record and of ``round_XXX`` / ``--round``
    (counted from 0), and a precision with nothing to score prints ``-`` as in the tables,
    not ``nan``."""
    from selftrain_tiny import tiny_config
    from wlst.selftrain.adapt.rounds import log_quality
    from wlst.selftrain.framework import Experiment

    logs: list[str] = []
    exp = Experiment(tiny_config(tiny_root, ()), tmp_path / "run", progress=False, log=logs.append)
    target = exp.data.target_train()
    log_quality(exp.ctx, "wlst", 0, target, {"fused": [np.zeros((0, 7))] * len(target)})
    rec = [r for r in exp.run.metrics() if r.get("kind") == "pseudo_labels"]
    assert [(r["key"], r["round"], r["precision"]) for r in rec] == [("pseudo_labels/wlst/round0/fused", 0, None)]
    line = [s for s in logs if "pseudo-labels fused" in s]
    assert len(line) == 1 and line[0].startswith("[wlst] round 0 pseudo-labels"), logs
    assert "nan" not in line[0] and "precision     -" in line[0], line[0]
