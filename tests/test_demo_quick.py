"""CI smoke test of the README's main command: ``wlst demo`` end to end on the ``--tiny``
profile (about a minute of CPU; ``--quick`` takes longer than CI allows on 2 cores and is
the slow-marked variant), checking ``results.json``'s schema and value ranges."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

METHODS = {"source_only", "sn", "st3d", "st3d_sn", "wlst", "oracle"}
REPO = Path(__file__).resolve().parents[1]


def _demo(out: Path, *flags: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, OMP_NUM_THREADS="2")
    p = subprocess.run([sys.executable, "-m", "wlst", "demo", *flags, "--out", str(out), "--quiet"], env=env,
                       capture_output=True, text=True, timeout=3600, cwd=REPO)
    assert p.returncode == 0, (p.stdout + p.stderr)[-4000:]
    return p


def _check_results(out: Path) -> dict[str, object]:
    res = json.loads((out / "results.json").read_text())
    assert set(res) == {"task", "protocol", "methods", "pseudo_labels"}
    assert res["protocol"]["columns"] == ["easy", "moderate", "hard"]
    assert res["task"] == "waymo_like->kitti_like"
    assert set(res["methods"]) == METHODS
    for name, m in res["methods"].items():
        assert set(m) == {"ap_bev", "ap_3d", "closed_gap_bev", "closed_gap_3d", "ap_bev_05", "ap_3d_05",
                          "closed_gap_bev_05", "closed_gap_3d_05", "ap", "closed_gap"}, name
        assert m["ap_3d"] == m["ap"]["iou_0.7"]["3d"]["moderate"], name
        assert 0.0 <= m["ap_bev"] <= 100.0 and 0.0 <= m["ap_3d"] <= 100.0, name
        for k in ("closed_gap_bev", "closed_gap_3d"):
            assert m[k] is None or math.isfinite(m[k]), (name, k)
    assert set(res["pseudo_labels"]) == {"detector", "autolabeler", "fused"}
    for src, q in res["pseudo_labels"].items():
        assert set(q) == {"recall", "precision", "size_bias"}, src
        for k in ("recall", "precision"):
            assert q[k] is None or 0.0 <= q[k] <= 100.0, src
        b = q["size_bias"]
        assert b["n_matched"] >= 0 and b["bev_iou"] == 0.5, src
        for k in ("dl", "dw", "dh", "dz", "centre_error"):
            assert (b[k] is None) == (b["n_matched"] == 0), (src, k)
            assert b[k] is None or abs(b[k]) < 5.0, (src, k)
    for png in ("ap_over_epochs.png", "pseudo_label_quality.png"):
        assert (out / "plots" / png).read_bytes()[:4] == b"\x89PNG"
    assert list((out / "plots").glob("bev_wlst_round*.png"))
    assert not list(out.rglob("*.tmp"))
    return res


def test_demo_tiny(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    p = _demo(out, "--tiny")
    res = _check_results(out)
    for row in ("Source Only", "SN", "ST3D (w/ SN)", "WLST", "Oracle", "Closed Gap", "L (fused)"):
        assert row in p.stdout
    # the finished run resumes to the same results without redoing anything
    again = _demo(out, "--tiny", "--resume")
    assert json.loads((out / "results.json").read_text()) == res
    assert "[pretrain]" not in again.stdout and "WLST" in again.stdout


@pytest.mark.slow
def test_demo_quick(tmp_path: Path) -> None:
    _demo(tmp_path / "demo", "--quick")
    _check_results(tmp_path / "demo")


def test_demo_tiny_new_methods(tmp_path: Path) -> None:
    """``wlst demo --tiny --methods st3dpp,st3dpp_sn,wlst_fgr``: the added methods run from the
    CLI and get their table rows (the 1-epoch detector gives ST3D++ no positive pseudo-label,
    so its rounds keep the weights: cheap)."""
    out = tmp_path / "demo"
    p = _demo(out, "--tiny", "--methods", "st3dpp,st3dpp_sn,wlst_fgr")
    res = json.loads((out / "results.json").read_text())
    assert set(res["methods"]) == {"st3dpp", "st3dpp_sn", "wlst_fgr"}
    for row in ("ST3D++ ", "ST3D++ (w/ SN)", "WLST (FGR)"):
        assert row in p.stdout
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["task_settings"] == "waymo-kitti" and cfg["task_table"]["name"] == "waymo-kitti"

