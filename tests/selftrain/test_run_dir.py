"""Run directory: config checks on resume, state, metrics with a torn line."""

from __future__ import annotations

from pathlib import Path

import pytest

from wlst.errors import ConfigError
from wlst.selftrain.run_dir import RunDir


def test_create_and_resume(tmp_path: Path) -> None:
    r = RunDir(tmp_path / "run")
    r.create({"a": 1}, resume=False)
    assert r.checkpoints.is_dir() and r.pseudo_labels.is_dir()
    with pytest.raises(ConfigError, match="--resume"):
        RunDir(tmp_path / "run").create({"a": 1}, resume=False)
    with pytest.raises(ConfigError, match="different config"):
        RunDir(tmp_path / "run").create({"a": 2}, resume=True)
    RunDir(tmp_path / "run").create({"a": 1}, resume=True)


def test_state_and_metrics(tmp_path: Path) -> None:
    r = RunDir(tmp_path)
    r.create({}, resume=False)
    assert not r.is_done("pretrain")
    r.mark_done("pretrain", ap=50.0)
    assert r.is_done("pretrain") and r.result("pretrain") == {"ap": 50.0}
    r.log({"stage": "x", "epoch": 0, "loss": 1.0})
    r.log({"stage": "x", "epoch": 1, "loss": 0.5})
    with open(tmp_path / "metrics.jsonl", "a") as f:
        f.write('{"stage": "x", "ep')  # torn by kill -9
    recs = list(r.metrics())
    assert [m["epoch"] for m in recs] == [0, 1]
