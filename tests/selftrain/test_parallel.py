"""Independent stages in worker processes (``--jobs``): the stage graph, and a parallel run
killed with ``kill -9`` and resumed that ends with the results of a sequential run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from selftrain_tiny import tiny_config, write_config
from wlst.errors import ConfigError
from wlst.selftrain import keys
from wlst.selftrain.framework import Experiment
from wlst.selftrain.methods import ALL_METHODS
from wlst.selftrain.parallel import jobs_for, threads_per_job
from wlst.selftrain.run_dir import RunDir
from wlst.selftrain.stages import build_graph, frame_counts, priorities

METHODS = ("source_only", "sn", "st3d", "wlst", "oracle")
TIMING = {"seconds", "fps", "frustums_per_s"}


def test_stage_graph(tiny_root: Path, tmp_path: Path) -> None:
    exp = Experiment(tiny_config(tiny_root, ALL_METHODS + ("wlst_clocs",)), tmp_path / "run", progress=False,
                     log=lambda s: None)
    units = {u.key: u for u in build_graph(exp.cfg, frame_counts(exp.ctx))}
    assert set(units) == {"pretrain/plain", "pretrain/ros", "pretrain/sn", "pretrain/autolabeler",
                          *(f"method/{m}" for m in ALL_METHODS + ("wlst_clocs",))}
    assert units["pretrain/ros"].deps == units["pretrain/plain"].deps == units["method/oracle"].deps == ()
    # Source Only is the plain source model (no ROS); the self-training starts from ROS
    assert units["method/source_only"].deps == ("pretrain/plain",)
    assert units["method/st3d"].deps == ("pretrain/ros",)
    assert units["method/sn"].deps == units["method/st3d_sn"].deps == ("pretrain/sn",)
    assert set(units["method/wlst"].deps) == {"pretrain/ros", "pretrain/autolabeler"}
    assert set(units["method/wlst_clocs"].deps) == {"pretrain/ros", "pretrain/autolabeler"}
    prio = priorities(list(units.values()))
    # a pre-training is worth more than anything that waits on it
    for u in units.values():
        for d in u.deps:
            assert prio[d] > prio[u.key]
    # only what the methods need is planned
    exp2 = Experiment(tiny_config(tiny_root, ("sn",)), tmp_path / "run2", progress=False, log=lambda s: None)
    assert [u.key for u in build_graph(exp2.cfg)] == ["pretrain/sn", "method/sn"]
    # what a stage trains is recorded under its scope, derived from its key in one place
    assert units["method/oracle"].train_prefix == "train/oracle/" == keys.train_prefix("oracle")
    assert units["pretrain/autolabeler"].train_prefix == "train/pretrain/autolabeler/"
    assert units["method/oracle"].train_records == exp.cfg.pretrain.epochs


def test_jobs_arguments() -> None:
    assert jobs_for(3) == 3
    assert jobs_for(None) >= 1
    assert threads_per_job(1) >= threads_per_job(2) >= 1
    with pytest.raises(ConfigError, match="--jobs"):
        jobs_for(0)


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.update(OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", WLST_NUM_THREADS="1", PYTHONHASHSEED="0")
    return env


def _cmd(cfg: Path, out: Path, jobs: int, resume: bool) -> list[str]:
    cmd = [sys.executable, "-m", "wlst", "compare", "--config", str(cfg), "--out", str(out),
           "--methods", ",".join(METHODS), "--threads", "1", "--jobs", str(jobs), "--quiet"]
    return cmd + (["--resume"] if resume else [])


def _start(cfg: Path, out: Path, jobs: int, resume: bool) -> subprocess.Popen[bytes]:
    log = out.parent / f"{out.name}.{jobs}.{time.monotonic_ns()}.log"
    with open(log, "wb") as f:
        p = subprocess.Popen(_cmd(cfg, out, jobs, resume), env=_env(), stdout=f, stderr=subprocess.STDOUT,
                             cwd=Path(__file__).resolve().parents[2])
    p.log = log  # type: ignore[attr-defined]
    return p


def _children(pid: int) -> set[int]:
    out: set[int] = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out |= {int(c) for c in (task / "children").read_text().split()}
        except OSError:
            pass
    return out


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _finish(p: subprocess.Popen[bytes]) -> None:
    p.wait(timeout=1800)
    assert p.returncode == 0, p.log.read_text()[-3000:]  # type: ignore[attr-defined]


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs Linux /proc")
def test_parallel_killed_and_resumed_matches_sequential(tiny_root: Path, tmp_path: Path) -> None:
    cfg = write_config(tmp_path / "cfg.json", tiny_config(tiny_root, METHODS))
    ref, run = tmp_path / "ref", tmp_path / "run"
    sequential = _start(cfg, ref, jobs=1, resume=False)
    p = _start(cfg, run, jobs=2, resume=False)
    # kill the parent once the ROS pre-training's first checkpoint exists (the other worker
    # is in the SN pre-training or the autolabeler then)
    mark = run / "checkpoints" / "detector_ros" / "last.safetensors"
    t0 = time.monotonic()
    workers: set[int] = set()
    while not mark.exists():
        assert p.poll() is None, "the parallel run finished before it could be killed"
        assert time.monotonic() - t0 < 900, f"{mark} did not appear"
        workers |= _children(p.pid)
        time.sleep(0.02)
    workers |= _children(p.pid)
    p.send_signal(signal.SIGKILL)
    p.wait()
    # the workers die with their parent (no orphan keeps writing into the run directory)
    assert len(workers) >= 2
    t0 = time.monotonic()
    while any(_alive(w) for w in workers) and time.monotonic() - t0 < 30:
        time.sleep(0.1)
    assert not any(_alive(w) for w in workers), "worker processes outlived their killed parent"
    assert not RunDir(run).is_done("method/wlst")
    _finish(_start(cfg, run, jobs=2, resume=True))
    _finish(sequential)

    res_ref = json.loads((ref / "results.json").read_text())
    res_run = json.loads((run / "results.json").read_text())
    assert res_run == res_ref
    assert set(res_run["methods"]) == set(METHODS)
    rec = {}
    for root in (ref, run):
        rec[root] = {str(r["key"]): {k: v for k, v in r.items() if k not in TIMING} for r in RunDir(root).metrics()}
    assert rec[run].keys() == rec[ref].keys()
    for k in rec[ref]:
        assert rec[run][k] == rec[ref][k], k
    assert any(k.startswith(keys.train(keys.step("wlst", "round1"))) for k in rec[ref])
    assert any(k.startswith(keys.train_prefix("oracle")) for k in rec[ref])


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs Linux /proc")
def test_worker_killed_gives_one_line_error(tiny_root: Path, tmp_path: Path) -> None:
    """A worker killed under the parent (the OOM killer's way) ends the run with one
    ``wlst: error:`` line naming the lost stages and ``--resume``, not a traceback."""
    cfg = write_config(tmp_path / "cfg.json", tiny_config(tiny_root, METHODS))
    run = tmp_path / "run"
    p = _start(cfg, run, jobs=2, resume=False)
    t0 = time.monotonic()
    victim = None
    while victim is None:
        assert p.poll() is None, p.log.read_text()[-3000:]  # type: ignore[attr-defined]
        assert time.monotonic() - t0 < 300, "no worker process appeared"
        for c in _children(p.pid):
            try:
                cmd = Path(f"/proc/{c}/cmdline").read_bytes()
            except OSError:
                continue
            if b"spawn_main" in cmd and b"resource_tracker" not in cmd and (run / "log.txt").exists() \
                    and b"[jobs]" in (run / "log.txt").read_bytes():
                victim = c
                break
        time.sleep(0.05)
    os.kill(victim, signal.SIGKILL)
    p.wait(timeout=120)
    out = p.log.read_text()  # type: ignore[attr-defined]
    assert p.returncode == 2, out[-3000:]
    assert "Traceback" not in out, out[-3000:]
    errors = [line for line in out.splitlines() if line.startswith("wlst: error:")]
    assert len(errors) == 1 and "worker process died" in errors[0] and "--resume" in errors[0], out[-3000:]
    assert "pretrain/" in errors[0] or "method/" in errors[0]
