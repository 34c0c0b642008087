"""Fuzz-style table of bad ``wlst`` invocations and bad files (issue 15, item 8).

Every case must end before any work starts with exit status 2 and exactly one line on stderr,
``wlst: error: ...``, naming the argument, key or file at fault; never a traceback. The
cases run ``wlst.cli.main`` in-process (a few through ``python -m wlst`` too, for the real
console output).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from wlst.cli import main
from wlst.config import to_dict
from wlst.selftrain.demo import TINY

REPO = Path(__file__).resolve().parents[1]


def _layout(root: Path) -> dict[str, str]:
    """Files and folders the cases refer to (``{name}`` in the table)."""
    src, tgt = root / "src", root / "tgt"
    src.mkdir()
    tgt.mkdir()
    cfg = replace(TINY.experiment, data=replace(TINY.experiment.data, source_root=str(src), target_root=str(tgt)))
    good = to_dict(cfg)
    files: dict[str, str] = {"src": str(src), "tgt": str(tgt), "missing": str(root / "missing"),
                             "out": str(root / "run"), "proc": "/proc/wlst_no_such_dir/run"}

    def write(name: str, text: str | bytes) -> None:
        p = root / name
        p.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(text, bytes):
            p.write_bytes(text)
        else:
            p.write_text(text)
        files[name.replace("/", "_").replace(".", "_")] = str(p)

    write("good.json", json.dumps(good))
    write("notjson.json", "{not json")
    write("empty.json", "{}")
    write("null.json", "null")
    write("list.json", "[1, 2]")
    write("binary.json", b"\xff\xfe\x00\x81garbage")
    write("data5.json", json.dumps({**good, "data": 5}))
    write("dataempty.json", json.dumps({**good, "data": {}}))
    write("unknown.json", json.dumps({**good, "nope": 1}))
    write("seedstr.json", json.dumps({**good, "seed": "x"}))
    write("epochs0.json", json.dumps({**good, "selftrain": {**good["selftrain"], "epochs": 0}}))
    write("nodata.json", json.dumps({**good, "data": {**good["data"], "source_root": str(root / "gone")}}))
    write("nan.json", json.dumps({**good, "quality_iou": float("nan")}))
    write("afile", "I am a file")
    (root / "cfgdir").mkdir()
    files["cfgdir"] = str(root / "cfgdir")
    (root / "full").mkdir()
    (root / "full" / "keep.txt").write_text("not a simulator output")
    files["full"] = str(root / "full")
    # run directories holding damaged files
    write("badcfg/config.json", "{torn")
    write("listcfg/config.json", "[1]")
    write("badstate/config.json", json.dumps(good))
    write("badstate/state.json", "{torn")
    write("statedone/config.json", json.dumps(good))
    write("statedone/state.json", json.dumps({"done": 5}))
    write("moved/config.json", json.dumps({**good, "data": {**good["data"], "source_root": "data/source"}}))
    write("npz/config.json", json.dumps(good))
    write("npz/pseudo_labels/wlst/round_000.npz", b"PK\x03\x04truncated")
    for k in ("badcfg", "listcfg", "badstate", "statedone", "moved", "npz"):
        files[k] = str(root / k)
    return files


G = ["--config", "{good_json}", "--out", "{out}"]
SIM = ["simulate", "--preset", "kitti_like", "--frames", "1", "--out", "{out}", "--quiet"]

#: (argv, a string the error line must contain)
CASES: list[tuple[list[str], str]] = [
    # argument parsing
    ([], "command"),
    (["bogus"], "invalid choice"),
    (["selftrain", "--method", "bogus", "--out", "{out}"], "--method"),
    (["demo", "--profile", "huge"], "--profile"),
    (["compare", "--out", "{out}", "--threads", "x"], "--threads"),
    (["compare", "--out"], "--out"),
    (["pseudo-label", *G, "--round", "one"], "--round"),
    (["evaluate", "--pred", "{missing}"], "--gt"),
    (["simulate", "--preset", "nope", "--out", "{out}"], "--preset"),
    # wlst simulate
    ([*SIM, "--seed", "-1"], "--seed"),
    ([*SIM[:4], "0", *SIM[5:]], "--frames"),
    ([*SIM, "--val-fraction", "1.5"], "--val-fraction"),
    ([*SIM, "--workers", "0"], "--workers"),
    (["simulate", "--preset", "kitti_like", "--frames", "1", "--out", "{full}", "--quiet"], "full"),
    (["simulate", "--preset", "kitti_like", "--frames", "1", "--out", "{afile}", "--quiet"], "afile"),
    (["simulate", "--preset", "kitti_like", "--frames", "1", "--out", "{proc}", "--quiet"], "/proc/wlst_no_such_dir"),
    # where the config comes from
    (["selftrain", "--out", "{out}"], "--source"),
    (["selftrain", "--out", "{out}", "--resume"], "config.json missing"),
    (["compare", "--source", "{missing}", "--target", "{tgt}", "--out", "{out}"], "--source"),
    (["compare", "--source", "{src}", "--target", "{missing}", "--out", "{out}"], "--target"),
    (["compare", "--config", "{missing}", "--out", "{out}"], "missing"),
    (["compare", "--config", "{notjson_json}", "--out", "{out}"], "notjson.json"),
    (["compare", "--config", "{empty_json}", "--out", "{out}"], "missing config key(s): data"),
    (["compare", "--config", "{null_json}", "--out", "{out}"], "null.json"),
    (["compare", "--config", "{list_json}", "--out", "{out}"], "list.json"),
    (["compare", "--config", "{binary_json}", "--out", "{out}"], "binary.json"),
    (["compare", "--config", "{cfgdir}", "--out", "{out}"], "cfgdir"),
    (["compare", "--config", "{data5_json}", "--out", "{out}"], "data"),
    (["compare", "--config", "{dataempty_json}", "--out", "{out}"], "data.source_root"),
    (["compare", "--config", "{unknown_json}", "--out", "{out}"], "nope"),
    (["compare", "--config", "{seedstr_json}", "--out", "{out}"], "seed"),
    (["compare", "--config", "{epochs0_json}", "--out", "{out}"], "selftrain.epochs"),
    (["compare", "--config", "{nodata_json}", "--out", "{out}"], "data.source_root"),
    (["compare", "--config", "{nan_json}", "--out", "{out}"], "quality_iou"),
    # --set values (every one must fail before any work)
    (["compare", *G, "--set", "selftrain.lr=NaN"], "selftrain.lr"),
    (["compare", *G, "--set", "selftrain.lr=Infinity"], "selftrain.lr"),
    (["compare", *G, "--set", "pretrain.lr=-1"], "pretrain.lr"),
    (["compare", *G, "--set", "selftrain.object_scaling=[1.2,0.8]"], "selftrain.object_scaling"),
    (["compare", *G, "--set", "detector.pointpillars.pillars.pillar_size=[0,0]"], "pillars.pillar_size"),
    (["compare", *G, "--set", "detector.pointpillars.pillars.point_range=[0,0,0,0,0,0]"], "pillars.point_range"),
    (["compare", *G, "--set", "consistency.t_exist=5"], "consistency.t_exist"),
    (["compare", *G, "--set", "st3d.match_iou=-0.1"], "st3d.match_iou"),
    (["compare", *G, "--set", "st3d.neg_thresh=0.9"], "st3d.neg_thresh"),
    (["compare", *G, "--set", "seed=1e30"], "seed"),
    (["compare", *G, "--set", "seed=-1"], "seed"),
    (["compare", *G, "--set", "task=two\nlines"], "task"),
    (["compare", *G, "--set", "selftrain.epochs=0"], "selftrain.epochs"),
    (["compare", *G, "--set", "selftrain.batch_size=0"], "selftrain.batch_size"),
    (["compare", *G, "--set", "selftrain.cda_epochs=[-1]"], "selftrain.cda_epochs"),
    (["compare", *G, "--set", "quality_iou=0"], "quality_iou"),
    (["compare", *G, "--set", "detector.arch=pvrcnn"], "detector.arch"),
    (["compare", *G, "--set", "ros_range=[0.9]"], "ros_range"),
    (["compare", *G, "--set", "sn_delta=[1,2]"], "sn_delta"),
    (["compare", *G, "--set", "methods=[\"bogus\"]"], "methods"),
    (["compare", *G, "--set", "nope=1"], "nope"),
    (["compare", *G, "--set", "selftrain.epochs"], "selftrain.epochs"),
    (["compare", *G, "--set", "detector.pointpillars.head.pos_iou=0.2"], "head.neg_iou"),
    (["compare", *G, "--set", "detector.pointpillars.post.score_thresh=2"], "post.score_thresh"),
    (["compare", *G, "--set", "autolabeler.train.batch_size=1"], "autolabeler.train.batch_size"),
    (["compare", *G, "--set", "autolabeler.dropout=1"], "autolabeler.dropout"),
    (["compare", *G, "--set", "data.max_source_frames=-1"], "data.max_source_frames"),
    (["compare", *G, "--set", "data.source_root=/no/such/folder"], "data.source_root"),
    (["compare", *G, "--set", "export_kitti=maybe"], "export_kitti"),
    # execution arguments and method lists
    (["compare", *G, "--jobs", "0"], "--jobs"),
    (["compare", *G, "--threads", "0"], "--threads"),
    (["compare", *G, "--device", "tpu"], "--device"),
    (["compare", *G, "--device", "cuda:99"], "--device=cuda:99"),
    (["demo", "--tiny", "--out", "{out}", "--device", "cuda:x"], "--device"),
    (["compare", *G, "--methods", ","], "--methods"),
    (["compare", *G, "--methods", "source_only,bogus"], "bogus"),
    (["pretrain", *G, "--what", "ros,pvrcnn"], "--what"),
    (["selftrain", *G, "--method", "st3d", "--fusion", "nms"], "--fusion"),
    (["pseudo-label", *G, "--round", "-1"], "--round"),
    (["pseudo-label", *G, "--round", "0", "--export-kitti", "{afile}"], "afile"),
    (["pseudo-label", *G, "--round", "4"], "no round 4"),
    # the run directory
    (["compare", "--config", "{good_json}", "--out", "{proc}"], "/proc/wlst_no_such_dir"),
    (["compare", "--config", "{good_json}", "--out", "{afile}"], "afile"),
    (["compare", "--out", "{badcfg}", "--resume"], "config.json"),
    (["compare", "--out", "{listcfg}", "--resume"], "config.json"),
    (["compare", "--out", "{badstate}", "--resume"], "state.json"),
    (["compare", "--out", "{statedone}", "--resume"], "state.json"),
    (["compare", "--out", "{moved}", "--resume"], "data.source_root"),
    (["pseudo-label", "--out", "{npz}", "--resume", "--round", "0"], "round_000.npz"),
    # wlst demo
    (["demo", "--tiny", "--out", "{out}", "--set", "task=nonsense"], "task"),
    (["demo", "--tiny", "--out", "{out}", "--set", "selftrain.epochs=0"], "selftrain.epochs"),
    (["demo", "--tiny", "--out", "{out}", "--set", "detector.pointpillars.pillars.pillar_size=[0,0]"], "pillar_size"),
    (["demo", "--tiny", "--out", "{out}", "--methods", "bogus"], "bogus"),
    (["demo", "--tiny", "--out", "{out}", "--jobs", "0"], "--jobs"),
    (["demo", "--tiny", "--out", "{proc}"], "/proc/wlst_no_such_dir"),
    (["demo", "--tiny", "--out", "{afile}"], "afile"),
]


def _fill(argv: list[str], files: dict[str, str]) -> list[str]:
    return [a.format(**files) if "{" in a else a for a in argv]


def _check(code: object, err: str, expect: str) -> None:
    assert code == 2, (code, err)
    assert "Traceback" not in err, err
    lines = err.strip("\n").split("\n")
    assert len(lines) == 1, err
    assert lines[0].startswith("wlst: error: "), err
    assert expect in lines[0], (expect, err)


def test_table_is_large_enough() -> None:
    assert len(CASES) >= 50


@pytest.mark.parametrize("argv, expect", CASES, ids=[f"{i:02d}" for i in range(len(CASES))])
def test_bad_invocation_is_one_line(argv: list[str], expect: str, tmp_path: Path,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    files = _layout(tmp_path)
    try:
        code: object = main(_fill(argv, files))
    except SystemExit as e:  # argparse's own errors
        code = e.code
    captured = capsys.readouterr()
    _check(code, captured.err, expect)
    if "no round" not in expect:  # refused before the run directory is touched
        assert not (tmp_path / "run").exists(), sorted(p.name for p in (tmp_path / "run").iterdir())


@pytest.mark.parametrize("argv, expect", [CASES[i] for i in (0, 23, 35, 80)], ids=["parser", "null", "nan", "npz"])
def test_console_output_is_one_line(argv: list[str], expect: str, tmp_path: Path) -> None:
    files = _layout(tmp_path)
    env = dict(os.environ, PYTHONPATH=str(REPO / "python"))
    p = subprocess.run([sys.executable, "-m", "wlst", *_fill(argv, files)], capture_output=True, text=True,
                       env=env, timeout=300)
    _check(p.returncode, p.stderr, expect)
