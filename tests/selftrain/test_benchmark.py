"""``wlst benchmark``: the statistics against hand computations, the bootstrap on a synthetic
detection set, the aggregation of hand-written sub-run results, the bad-input one-liners,
and a tiny benchmark through the CLI killed with ``kill -9`` and resumed."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from wlst.errors import ConfigError
from wlst.eval import KittiAnnotations, kitti_eval
from wlst.selftrain.benchmark import BenchmarkSpec, aggregate, parse_seeds, run_dir_of, spec_profile
from wlst.selftrain.benchmark_report import format_markdown
from wlst.selftrain.benchmark_stats import T975, CarModerateScorer, bootstrap_kitti_ap, mean_std, paired_difference, t975

REPO = Path(__file__).resolve().parents[2]


# -- statistics -----------------------------------------------------------------------------
def test_mean_std_and_paired_interval_by_hand() -> None:
    s = mean_std([1.0, 2.0, 4.0])
    assert s["mean"] == pytest.approx(7 / 3) and s["std"] == pytest.approx(math.sqrt(7 / 3)) and s["n"] == 3
    assert mean_std([5.0])["std"] is None and mean_std([])["mean"] is None
    d = paired_difference([5.0, 6.0, 9.0], [4.0, 4.0, 4.0])  # differences 1, 2, 5
    assert d["values"] == [1.0, 2.0, 5.0]
    assert d["mean"] == pytest.approx(8 / 3)
    sd = math.sqrt(((1 - 8 / 3) ** 2 + (2 - 8 / 3) ** 2 + (5 - 8 / 3) ** 2) / 2)
    assert d["std"] == pytest.approx(sd)
    half = 4.302652729911275 * sd / math.sqrt(3)  # t_{0.975, 2}
    assert d["ci95"] == pytest.approx([8 / 3 - half, 8 / 3 + half], abs=1e-3)
    assert paired_difference([1.0], [0.5])["ci95"] is None
    with pytest.raises(ValueError, match="pair up"):
        paired_difference([1.0, 2.0], [1.0])


def test_t_quantiles_match_scipy() -> None:
    stats = pytest.importorskip("scipy.stats")
    for df in range(1, 80):
        assert t975(df) == pytest.approx(float(stats.t.ppf(0.975, df)), abs=1e-3), df
    assert len(T975) == 30
    with pytest.raises(ValueError):
        t975(0)


# -- bootstrap ------------------------------------------------------------------------------
def _annos(loc: np.ndarray, ry: np.ndarray, bbox: np.ndarray, scores: np.ndarray | None, fid: str) -> KittiAnnotations:
    n = len(loc)
    return KittiAnnotations(
        names=np.full(n, "Car"), truncated=np.zeros(n), occluded=np.zeros(n, np.int64),
        alpha=ry - np.arctan2(loc[:, 0], loc[:, 2]), bbox=bbox, dimensions_hwl=np.tile([1.5, 1.6, 3.9], (n, 1)),
        location=loc, rotation_y=ry, score=scores, frame_id=fid)


def synthetic_set(n_frames: int, seed: int) -> tuple[list[KittiAnnotations], list[KittiAnnotations]]:
    """Per frame 4 moderate-visible Cars; each detected (exactly) with probability 0.7 and a
    score from N(0.6, 0.2), plus one false positive per frame scored N(0.45, 0.2)."""
    rng = np.random.default_rng(seed)
    gt, pred = [], []
    for f in range(n_frames):
        k = np.arange(4)
        loc = np.stack([-9.0 + 6 * k, np.full(4, 1.6), 15.0 + rng.uniform(0, 10, 4)], 1)
        ry = rng.uniform(-1, 1, 4)
        bbox = np.stack([50.0 + 300 * k, np.full(4, 150.0), 150.0 + 300 * k, np.full(4, 210.0)], 1)
        gt.append(_annos(loc, ry, bbox, None, f"{f:06d}"))
        hit = rng.random(4) < 0.7
        fp_loc = np.array([[0.0, 1.6, 60.0]])
        dl = np.concatenate([loc[hit], fp_loc])
        dr = np.concatenate([ry[hit], [0.0]])
        db = np.concatenate([bbox[hit], [[600.0, 150.0, 700.0, 200.0]]])
        sc = np.concatenate([rng.normal(0.6, 0.2, int(hit.sum())), rng.normal(0.45, 0.2, 1)])
        pred.append(_annos(dl, dr, db, sc, f"{f:06d}"))
    return gt, pred


def _with_extras(gt: list[KittiAnnotations], pred: list[KittiAnnotations]) -> None:
    """Make the synthetic set exercise every rule: a Van (neighbour class), an occluded
    (hard) Car, a DontCare region and a low detection."""
    import dataclasses

    def add(a: KittiAnnotations, name: str, occ: int, box: list[float], score: float | None) -> KittiAnnotations:
        one = _annos(np.array([[2.0, 1.6, 30.0]]), np.array([0.2]), np.array([box]),
                     None if score is None else np.array([score]), a.frame_id)
        one = dataclasses.replace(one, names=np.array([name]), occluded=np.array([occ]))
        return KittiAnnotations(**{k: (np.concatenate([getattr(a, k), getattr(one, k)])
                                       if isinstance(getattr(a, k), np.ndarray) else getattr(a, k))
                                   for k in ("names", "truncated", "occluded", "alpha", "bbox", "dimensions_hwl",
                                             "location", "rotation_y", "score", "frame_id")})
    for f in range(0, len(gt), 3):
        gt[f] = add(gt[f], "Van", 0, [400.0, 300.0, 460.0, 340.0], None)
        pred[f] = add(pred[f], "Car", -1, [400.0, 300.0, 460.0, 340.0], 0.7)
    for f in range(1, len(gt), 3):
        gt[f] = add(gt[f], "Car", 2, [400.0, 300.0, 460.0, 340.0], None)
        pred[f] = add(pred[f], "Car", -1, [400.0, 300.0, 460.0, 330.0], 0.65)


def test_scorer_equals_kitti_eval_on_resamples() -> None:
    gt, pred = synthetic_set(15, 5)
    _with_extras(gt, pred)
    scorer = CarModerateScorer(gt, pred)
    rng = np.random.default_rng(0)
    for idx in [np.arange(15), np.arange(15)[::-1], rng.integers(0, 15, 15), rng.integers(0, 15, 15),
                np.array([0, 0, 0, 3]), np.array([7])]:
        r = kitti_eval([gt[i] for i in idx], [pred[i] for i in idx])
        got = scorer.score(idx)
        for kind in ("bev", "3d"):
            assert got[kind] == r.get("Car", "standard", kind, "moderate", "AP_R40"), (idx, kind)


def test_bootstrap_deterministic_and_shrinks_with_frames() -> None:
    gt, pred = synthetic_set(20, 1)
    a = bootstrap_kitti_ap(gt, pred, resamples=60, seed=3)
    assert a == bootstrap_kitti_ap(gt, pred, resamples=60, seed=3)
    assert a["3d"]["std"] != bootstrap_kitti_ap(gt, pred, resamples=60, seed=4)["3d"]["std"]
    full = kitti_eval(gt, pred).get("Car", "standard", "3d", "moderate", "AP_R40")
    assert a["3d"]["ap"] == pytest.approx(full)
    assert 20 < full < 90 and a["3d"]["std"] > 0.5
    assert abs(a["3d"]["mean"] - full) < 3 * a["3d"]["std"]
    gt4, pred4 = synthetic_set(80, 2)
    b = bootstrap_kitti_ap(gt4, pred4, resamples=60, seed=3)
    # 4 x the frames: std ~ 1/2 (sampling error of a 60-resample std is ~10 %)
    assert b["3d"]["std"] < 0.75 * a["3d"]["std"]
    with pytest.raises(ValueError, match="resamples"):
        bootstrap_kitti_ap(gt, pred, resamples=1)


def _ring_set(n_frames: int, seed: int) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """Per frame 5 cars around the origin; each found (shifted 0-0.4 m) with probability 0.7,
    plus one scored false positive."""
    rng = np.random.default_rng(seed)
    gts, dets, scores = [], [], []
    for _ in range(n_frames):
        ang = rng.uniform(-np.pi, np.pi, 5)
        r = rng.uniform(5, 40, 5)
        g = np.stack([r * np.cos(ang), r * np.sin(ang), np.zeros(5), np.full(5, 4.2), np.full(5, 1.8),
                      np.full(5, 1.6), rng.uniform(-np.pi, np.pi, 5)], 1)
        hit = rng.random(5) < 0.7
        d = g[hit].copy()
        d[:, 0] += rng.uniform(0, 0.4, len(d))
        d = np.concatenate([d, [[0.0, 30.0, 0.0, 4.0, 1.8, 1.6, 0.0]]])
        gts.append(g)
        dets.append(d)
        scores.append(np.concatenate([rng.normal(0.6, 0.2, int(hit.sum())), rng.normal(0.45, 0.2, 1)]))
    return gts, dets, scores


def test_ring_bootstrap_and_its_file(tmp_path: Path) -> None:
    """The ring bootstrap scores the whole set as ring_eval does, resamples deterministically,
    shrinks with more frames; its evaluation file round-trips and a damaged one is refused."""
    from wlst.errors import DataFormatError
    from wlst.eval import ring_eval
    from wlst.selftrain.benchmark_stats import bootstrap_ring_ap
    from wlst.selftrain.evaluation import read_ring_results, write_ring_results

    gts, dets, scores = _ring_set(20, 1)
    a = bootstrap_ring_ap(gts, dets, scores, resamples=60, seed=3)
    assert a == bootstrap_ring_ap(gts, dets, scores, resamples=60, seed=3)
    full = ring_eval(gts, dets, scores, iou=0.7)
    assert a["3d"]["ap"] == pytest.approx(full.get(0.7, "3d", "all"))
    assert a["bev"]["ap"] == pytest.approx(full.get(0.7, "bev", "all"))
    assert 10 < a["3d"]["ap"] < 95 and a["3d"]["std"] > 0.5
    idx = np.random.default_rng(3).integers(0, 20, 20)  # the first resample, by hand
    first = ring_eval([gts[i] for i in idx], [dets[i] for i in idx], [scores[i] for i in idx], iou=0.7)
    assert abs(first.get(0.7, "3d", "all") - a["3d"]["mean"]) < 4 * a["3d"]["std"]
    big = bootstrap_ring_ap(*_ring_set(80, 2), resamples=60, seed=3)
    assert big["3d"]["std"] < 0.75 * a["3d"]["std"]
    with pytest.raises(ValueError, match="resamples"):
        bootstrap_ring_ap(gts, dets, scores, resamples=1)
    dets[4] = np.zeros((0, 7))  # a frame without detections survives the round trip
    scores[4] = np.zeros(0)
    p = write_ring_results(tmp_path / "ring_eval.npz", [f"{i:06d}" for i in range(20)], gts, dets, scores)
    ids, g2, d2, s2 = read_ring_results(p)
    assert ids[3] == "000003" and len(d2[4]) == 0
    for x, y in ((gts, g2), (dets, d2), (scores, s2)):
        assert all(np.array_equal(u, v) for u, v in zip(x, y)) and len(x) == len(y)
    p.write_bytes(p.read_bytes()[:100])
    with pytest.raises(DataFormatError, match="ring_eval.npz"):
        read_ring_results(p)


# -- aggregation of hand-written sub-runs ---------------------------------------------------
def _write_run(root: Path, task: str, seed: int, aps: dict[str, tuple[float, float]], pl: dict[str, float]) -> None:
    run = run_dir_of(root, task, seed)
    run.mkdir(parents=True)
    res = {"task": task, "methods": {m: {"ap_bev": b, "ap_3d": d} for m, (b, d) in aps.items()},
           "pseudo_labels": {"fused": {"recall": pl["r"], "precision": pl["p"]}}}
    (run / "results.json").write_text(json.dumps(res))


def test_aggregate_by_hand(tmp_path: Path) -> None:
    spec = BenchmarkSpec(tasks=("waymo-kitti",), methods=("source_only", "wlst", "oracle"), seeds=(0, 1, 2),
                         profile="tiny", fusion_task="waymo-kitti", fusions=("nms",), bootstrap=0)
    so, wl, orc, nms = [10.0, 12.0, 14.0], [20.0, 21.0, 25.0], [40.0, 42.0, 44.0], [15.0, 16.0, 17.0]
    for s in range(3):
        _write_run(tmp_path, "waymo-kitti", s, {"source_only": (so[s] + 1, so[s]), "wlst": (wl[s] + 1, wl[s]),
                                                "oracle": (orc[s] + 1, orc[s]), "wlst_nms": (nms[s] + 1, nms[s])},
                   {"r": 50.0 + s, "p": 80.0 - s})
    res = aggregate(tmp_path, spec)
    t = res["tasks"]["waymo-kitti"]
    assert t["methods"]["wlst"]["ap_3d"]["mean"] == pytest.approx(22.0)
    assert t["methods"]["wlst"]["ap_3d"]["std"] == pytest.approx(math.sqrt(7.0))  # (4 + 1 + 9) / 2
    assert t["methods"]["source_only"]["ap_bev"]["mean"] == pytest.approx(13.0)
    # closed gap of the means: (22 - 12) / (42 - 12)
    assert t["methods"]["wlst"]["closed_gap_3d"] == pytest.approx(100 * 10 / 30)
    d = t["paired"]["source_only"]["ap_3d"]  # 10, 9, 11
    assert d["mean"] == pytest.approx(10.0) and d["std"] == pytest.approx(1.0)
    assert d["ci95"] == pytest.approx([10 - 4.3027 / math.sqrt(3), 10 + 4.3027 / math.sqrt(3)], abs=1e-3)
    assert t["paired"]["oracle"]["ap_3d"]["mean"] == pytest.approx(-20.0)
    assert t["pseudo_labels"]["fused"] == {"recall": pytest.approx(51.0), "precision": pytest.approx(79.0)}
    assert res["fusion"]["methods"]["wlst_nms"]["ap_3d"] == pytest.approx(16.0)
    assert t["methods"]["wlst"]["eval_noise"] is None
    md = format_markdown(res)
    assert "| WLST | 23.00 ± 2.65 (+33.3 %) | 22.00 ± 2.65 (+33.3 %) |" in md
    assert "WLST (NMS fusion)" in md and "| fused | 51.00 | 79.00 |" in md


# -- bad input ------------------------------------------------------------------------------
@pytest.mark.parametrize("kw, match", [
    ({"tasks": ("waymo-mars",)}, "--tasks: unknown task 'waymo-mars'"),
    ({"methods": ("wlst", "magic")}, "--methods: unknown method 'magic'"),
    ({"seeds": (0, 0)}, "--seeds: repeated"),
    ({"seeds": (-1,)}, "--seeds"),
    ({"seeds": ()}, "--seeds"),
    ({"fusion_task": "nuscenes-kitti"}, "--fusion-task"),
    ({"fusions": ("nms",)}, "--fusions"),
    ({"vary": "everything"}, "--vary"),
])
def test_bad_spec(kw: dict, match: str) -> None:
    base = {"tasks": ("waymo-kitti",), "methods": ("source_only",), "seeds": (0,), "profile": "tiny"}
    with pytest.raises(ConfigError, match=match):
        BenchmarkSpec(**{**base, **kw})


def test_sub_runs_get_their_task_settings_and_ring_detector(tmp_path: Path) -> None:
    """A sub-run is configured as ``wlst demo --task`` configures it: its paper task's settings
    (not Waymo -> KITTI's for every task), a 360-degree detector for the ring target, the
    profile's overrides, and the spec's ``--set`` last."""
    from wlst.selftrain.benchmark import sub_run_config
    from wlst.selftrain.demo import PROFILES, QUICK
    from wlst.selftrain.task_settings import settings_for

    spec = BenchmarkSpec(tasks=("waymo-kitti", "waymo-nuscenes", "nuscenes-kitti"), methods=("st3d", "wlst"),
                         seeds=(0, 2), profile="quick", overrides=("selftrain.lr=0.0005",))
    for task, paper in (("waymo-kitti", "waymo-kitti"), ("waymo-nuscenes", "waymo-nuscenes"),
                        ("nuscenes-kitti", "nuscenes-kitti")):
        cfg = sub_run_config(spec, task, 2, tmp_path / task)
        s = settings_for(paper)
        t = cfg.task_table
        assert cfg.task_settings == paper and t is not None and t.name == s.name, task
        assert (t.st3d_pos, t.st3d_neg, t.autolabeler_object_scaling) == (s.st3d_pos, s.st3d_neg,
                                                                           s.autolabeler_object_scaling), task
        assert tuple(cfg.ros_range) == tuple(s.ros_range), task
        assert cfg.seed == 2 and cfg.methods == ("st3d", "wlst") and cfg.selftrain.lr == 0.0005
        rng = cfg.detector.pointpillars.pillars.point_range
        assert (rng[0] < 0) == (task == "waymo-nuscenes"), (task, rng)  # ring target: 360 degrees
        for o in QUICK.overrides:  # the profile's own settings survive the task settings
            key, val = o.split("=", 1)
            obj = cfg
            for part in key.split("."):
                obj = getattr(obj, part)
            assert obj == type(obj)(val), o
    # the spec's --set wins over the profile's overrides
    if PROFILES["quick"].overrides:
        key = PROFILES["quick"].overrides[0].split("=", 1)[0]
        spec2 = BenchmarkSpec(tasks=("waymo-kitti",), methods=("wlst",), seeds=(0,), profile="quick",
                              overrides=(f"{key}=0.55",))
        obj = sub_run_config(spec2, "waymo-kitti", 0, tmp_path / "w")
        for part in key.split("."):
            obj = getattr(obj, part)
        assert obj == 0.55


def test_parse_seeds_and_profiles() -> None:
    assert parse_seeds("0, 1,2") == (0, 1, 2)
    for bad in ("0,x", "", " , "):
        with pytest.raises(ConfigError, match="--seeds"):
            parse_seeds(bad)
    spec = BenchmarkSpec(tasks=("waymo-kitti",), methods=("wlst",), seeds=(3, 4), profile="quick", vary="data",
                         val_frames=50)
    p = spec_profile(spec, "waymo-kitti", 4)
    assert p.sim_seed == 4 and spec.seeds_of(4) == (4, 0)
    assert round(p.target_frames * p.target_val_fraction) == 50
    assert BenchmarkSpec(tasks=("waymo-kitti",), methods=("wlst",), seeds=(3,), profile="quick").seeds_of(3) == (0, 3)


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "wlst", "benchmark", *args], capture_output=True, text=True,
                          cwd=REPO, env=_env(), timeout=600)


def test_cli_bad_input_one_line(tmp_path: Path) -> None:
    for args, key in ((["--tasks", "waymo-mars"], "--tasks"), (["--methods", "wlst,magic"], "--methods"),
                      (["--seeds", "0,one"], "--seeds"), (["--resume"], "--resume")):
        r = _cli("--out", str(tmp_path / "b"), "--profile", "tiny", *args)
        assert r.returncode == 2, r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("wlst: error: ") and key in lines[0], r.stderr


# -- a tiny benchmark end to end, killed and resumed ----------------------------------------
def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.update(OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", WLST_NUM_THREADS="1", PYTHONHASHSEED="0")
    return env


_ARGS = ("--profile", "tiny", "--tasks", "waymo-kitti", "--methods", "source_only,wlst", "--seeds", "0,1",
         "--jobs", "1", "--threads", "1", "--quiet", "--bootstrap", "20",
         "--set", "detector.pointpillars.post.score_thresh=0.0")


def _results(out: Path) -> dict:
    r = json.loads((out / "benchmark_results.json").read_text())
    return r


@pytest.mark.skipif(not Path("/proc/self").exists(), reason="needs Linux /proc")
def test_tiny_benchmark_killed_and_resumed(tmp_path: Path) -> None:
    ref, run = tmp_path / "ref", tmp_path / "run"
    log = open(tmp_path / "run.log", "wb")
    p = subprocess.Popen([sys.executable, "-m", "wlst", "benchmark", "--out", str(run), *_ARGS], cwd=REPO,
                         env=_env(), stdout=log, stderr=subprocess.STDOUT)
    # kill -9 in the second sub-run, once its detector pre-training has a checkpoint
    mark = run_dir_of(run, "waymo-kitti", 1) / "checkpoints" / "detector_ros" / "last.safetensors"
    t0 = time.monotonic()
    while not mark.exists() and p.poll() is None:
        assert time.monotonic() - t0 < 600, f"{mark} did not appear"
        time.sleep(0.05)
    killed = p.poll() is None
    if killed:
        os.kill(p.pid, signal.SIGKILL)
    p.wait()
    log.close()
    assert killed and not (run / "benchmark_results.json").exists()
    r = _cli("--out", str(ref), *_ARGS)  # the uninterrupted reference
    assert r.returncode == 0, r.stderr[-3000:]
    r = _cli("--out", str(run), *_ARGS, "--resume")
    assert r.returncode == 0, r.stderr[-3000:]
    a, b = _results(ref), _results(run)
    assert a == b
    t = a["tasks"]["waymo-kitti"]
    assert t["seeds"] == [0, 1] and t["val_frames"] == 3
    for m in ("source_only", "wlst"):
        assert t["methods"][m]["ap_3d"]["n"] == 2
        for s in ("0", "1"):  # the files re-score to results.json's AP
            per = t["methods"][m]["eval_noise_per_seed"][s]
            assert per["ap_3d_files"] == pytest.approx(t["methods"][m]["ap_3d"]["values"][int(s)], abs=1e-6)
    assert "source_only" in t["paired"]
    cache = json.loads((run_dir_of(run, "waymo-kitti", 1) / "bootstrap.json").read_text())
    assert set(cache) == {"source_only", "wlst"} and cache["wlst"]["key"]["resamples"] == 20
    assert (run / "benchmark.md").read_text() == (ref / "benchmark.md").read_text()
    # resuming with another config: one line naming the key
    r = _cli("--out", str(run), *_ARGS[:-2], "--set", "detector.pointpillars.post.score_thresh=0.1", "--resume")
    assert r.returncode == 2 and "differs at overrides" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = _cli("--out", str(run), *[a if a != "0,1" else "0,1,2" for a in _ARGS], "--resume")
    assert r.returncode == 2 and "differs at seeds" in r.stderr, r.stderr
    r = _cli("--out", str(run), *_ARGS)
    assert r.returncode == 2 and "--resume" in r.stderr
