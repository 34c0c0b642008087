"""tools/pip_install_in_steps.py: the pip calls planned from an installation report."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

_PATH = Path(__file__).resolve().parents[2] / "tools" / "pip_install_in_steps.py"


@pytest.fixture(scope="module")
def tool():
    spec = importlib.util.spec_from_file_location("pip_install_in_steps", _PATH)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _item(name: str, version: str, url: str = "https://files.example/x.whl") -> dict:
    return {"metadata": {"name": name, "version": version}, "download_info": {"url": url}}


def test_small_together_large_alone_project_left_out(tool):
    report = {"install": [_item("numpy", "2.4.6"), _item("torch", "2.16.0"), _item("wlst", "0.1.0", "file:///work/main"),
                          _item("nvidia-cublas", "13.1"), _item("PyYAML", "6.0.5"), _item("cuda-toolkit", "13.2.2"),
                          _item("triton", "3.6.0")]}
    assert tool.plan(report) == [["numpy==2.4.6", "PyYAML==6.0.5"], ["torch==2.16.0"], ["nvidia-cublas==13.1"],
                                 ["cuda-toolkit==13.2.2"], ["triton==3.6.0"]]


def test_nothing_to_install(tool):
    assert tool.plan({"install": []}) == []
    assert tool.plan({"install": [_item("wlst", "0.1.0", "file:///work/main")]}) == []
    assert tool.plan({"install": [_item("torch", "2.16.0")]}) == [["torch==2.16.0"]]


def test_skipped_distributions_left_out(tool):
    report = {"install": [_item("numpy", "2.4.6"), _item("torch", "2.16.0"), _item("Triton", "3.6.0"),
                          _item("nvidia_cublas", "13.1")]}
    assert tool.plan(report, frozenset({"triton", "nvidia-cublas"})) == [["numpy==2.4.6"], ["torch==2.16.0"]]
    assert tool.plan(report, frozenset({"scipy"})) == tool.plan(report)


def test_split_skips(tool):
    assert tool.split_skips(["--skip", "triton", "--skip", "x", "-c", "c.txt", "-e", ".[dev]"]) == (
        frozenset({"triton", "x"}), ["-c", "c.txt", "-e", ".[dev]"])
    assert tool.split_skips(["-e", ".", "--skip", "triton"]) == (frozenset(), ["-e", ".", "--skip", "triton"])
    with pytest.raises(SystemExit, match="--skip needs"):
        tool.split_skips(["--skip"])
