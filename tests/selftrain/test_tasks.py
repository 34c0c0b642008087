"""The paper's three tasks end to end through ``wlst compare --config configs/<task>/cpu.yaml``:
on the real samples (KITTI frames, the nuScenes sample, the Waymo KITTI-format frames) and on
the simulated analogue of each task, with tiny training settings (the numbers mean nothing;
the test is that frames are read, pseudo-labels made and stored, and every method is
evaluated with the protocol's full table)."""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from wlst.cli import main
from wlst.selftrain.config_files import TASKS, config_dir
from wlst.selftrain.store import PseudoLabelStore

# The two real Waymo frames are 800-point crops with no point inside their car boxes: the
# autolabeler's source epochs have no frustum to train on, and torch warns that the scheduler
# stepped without an optimizer step.
pytestmark = pytest.mark.filterwarnings("ignore:Detected call of `lr_scheduler.step\\(\\)` before:UserWarning")

#: Tiny training on top of cpu.yaml (and score thresholds at 0, so that pseudo-labels exist).
TINY_SET = ["pretrain.epochs=1", "pretrain.batch_size=2", "autolabeler.num_points=64",
            "autolabeler.num_mask_points=32", "autolabeler.train.seg_epochs=1", "autolabeler.train.box_epochs=1",
            "autolabeler.train.batch_size=16", "selftrain.epochs=1", "selftrain.update_every=1",
            "selftrain.batch_size=2", "selftrain.cda_epochs=[1]", "bev_figures=false",
            "detector.pointpillars.post.score_thresh=0.0", "consistency.t_score=0.0", "st3d.neg_thresh=0.0",
            "st3d.pos_thresh=0.02", "detector.pointpillars.pillars.pillar_size=[0.8,0.8]"]

KITTI_TRAIN = ("000000", "000001", "000002", "000003", "000004", "000005", "000008")
KITTI_VAL = ("000003", "000004", "000008")


def _image_sets(root: Path, train: tuple[str, ...], val: tuple[str, ...]) -> Path:
    (root / "ImageSets").mkdir(parents=True, exist_ok=True)
    (root / "ImageSets" / "train.txt").write_text("\n".join(train) + "\n")
    (root / "ImageSets" / "val.txt").write_text("\n".join(val) + "\n")
    return root


@pytest.fixture(scope="module")
def real_roots(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The real samples laid out as datasets with train / val splits: ``kitti`` (7 frames,
    val 3), ``waymo`` (the 2 KITTI-format frames, both splits), ``nuscenes`` (the one sample
    as ``train.json`` and ``val.json`` info files, samples linked)."""
    fixtures = Path(__file__).resolve().parents[1] / "fixtures"
    root = tmp_path_factory.mktemp("real_tasks")
    kitti = root / "kitti"
    (kitti / "training").mkdir(parents=True)
    for sub in ("velodyne", "calib", "label_2", "image_2"):
        (kitti / "training" / sub).symlink_to(fixtures / "kitti" / "training" / sub)
    _image_sets(kitti, KITTI_TRAIN, KITTI_VAL)
    waymo = root / "waymo"
    (waymo / "training").mkdir(parents=True)
    for sub in ("velodyne", "calib", "label_0", "image_0", "pose"):
        (waymo / "training" / sub).symlink_to(fixtures / "waymo_kitti_format" / "training" / sub)
    _image_sets(waymo, ("0000000", "1000000"), ("0000000", "1000000"))
    nus = root / "nuscenes"
    nus.mkdir()
    (nus / "samples").symlink_to(fixtures / "nuscenes" / "samples")
    info = next((fixtures / "nuscenes" / "infos").glob("*.json"))
    for split in ("train", "val"):
        shutil.copy(info, nus / f"{split}.json")
    return {"kitti": kitti, "waymo": waymo, "nuscenes": nus}


def compare(task: str, source: Path, target: Path, out: Path, methods: str, *extra: str) -> dict[str, Any]:
    """``wlst compare --config configs/<task>/cpu.yaml`` with the tiny settings; results.json."""
    argv = ["compare", "--config", str(config_dir() / task / "cpu.yaml"), "--source", str(source),
            "--target", str(target), "--out", str(out), "--methods", methods, "--jobs", "1", "--threads", "1",
            "--quiet", *extra]
    for s in TINY_SET:
        argv += ["--set", s]
    assert main(argv) == 0
    return json.loads((out / "results.json").read_text())  # type: ignore[no-any-return]


def check_run(out: Path, res: dict[str, Any], methods: tuple[str, ...], ring: bool, n_train: int) -> None:
    """Every method evaluated with the whole table; pseudo-labels stored for every target frame."""
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["data"]["target_protocol"] == ("ring" if ring else "kitti")
    x_min = cfg["detector"]["pointpillars"]["pillars"]["point_range"][0]
    assert (x_min < 0) if ring else (x_min == 0.0)  # 360-degree detector for a ring target
    cols = ["all", "0-30", "30-50", "50-inf"] if ring else ["easy", "moderate", "hard"]
    assert res["protocol"]["name"] == ("ring" if ring else "kitti") and res["protocol"]["columns"] == cols
    if ring:
        assert "[-75.2, 75.2]" in res["protocol"]["text"]
    assert set(res["methods"]) == set(methods)
    for m in methods:
        r = res["methods"][m]
        for k in ("ap_bev", "ap_3d", "ap_bev_05", "ap_3d_05"):
            assert math.isfinite(r[k]) and 0 <= r[k] <= 100, (m, k, r[k])
        for iou in ("iou_0.7", "iou_0.5"):
            for metric in ("bev", "3d"):
                assert list(r["ap"][iou][metric]) == cols
                assert all(0 <= v <= 100 for v in r["ap"][iou][metric].values())
        # the headline numbers are the detail's moderate / overall column
        head = "all" if ring else "moderate"
        assert r["ap_bev"] == r["ap"]["iou_0.7"]["bev"][head] and r["ap_3d_05"] == r["ap"]["iou_0.5"]["3d"][head]
        if m != "source_only" and m != "oracle" and m not in ("sn",):
            store = PseudoLabelStore(out / "pseudo_labels" / m)
            assert store.rounds(), m
            assert len(store.load(store.rounds()[0])) == n_train
        if not ring:
            assert len(list((out / "eval" / m / "round_000" / "data").glob("*.txt"))) == len(KITTI_VAL)
        else:
            check_ring_file(out, m, r)


def check_ring_file(out: Path, method: str, r: dict[str, Any]) -> None:
    """The ring-view evaluation's stored inputs re-score to the table's AP."""
    from wlst.eval import ring_eval
    from wlst.selftrain.evaluation import read_ring_results

    last = sorted((out / "eval" / method).glob("round_*/ring_eval.npz"))[-1]
    ids, gts, dets, scores = read_ring_results(last)
    assert len(ids) == len(gts) == len(dets) == len(scores) > 0
    again = ring_eval(gts, dets, scores, iou=0.7)
    assert again.get(0.7, "bev", "all") == pytest.approx(r["ap_bev"], abs=1e-9)
    assert again.get(0.7, "3d", "all") == pytest.approx(r["ap_3d"], abs=1e-9)


REAL = [
    ("waymo-kitti", "waymo", "kitti", ("source_only", "wlst"), False, len(KITTI_TRAIN)),
    ("nuscenes-kitti", "nuscenes", "kitti", ("st3d", "wlst"), False, len(KITTI_TRAIN)),
    ("waymo-nuscenes", "waymo", "nuscenes", ("source_only", "wlst"), True, 1),
]


@pytest.mark.parametrize("task, src, tgt, methods, ring, n_train", REAL, ids=[r[0] for r in REAL])
def test_real_task(task: str, src: str, tgt: str, methods: tuple[str, ...], ring: bool, n_train: int,
                   real_roots: dict[str, Path], tmp_path: Path) -> None:
    assert TASKS[task] == (src, tgt)
    out = tmp_path / "run"
    res = compare(task, real_roots[src], real_roots[tgt], out, ",".join(methods))
    check_run(out, res, methods, ring, n_train)
    log = (out / "log.txt").read_text()
    assert "pseudo-labels on" in log


def test_real_waymo_as_a_ring_target(real_roots: dict[str, Path], tmp_path: Path) -> None:
    """Waymo in KITTI format as a ring-view target (nuScenes source): ``--target-format waymo``."""
    out = tmp_path / "run"
    res = compare("waymo-nuscenes", real_roots["nuscenes"], real_roots["waymo"], out, "source_only,st3d",
                  "--source-format", "nuscenes", "--target-format", "waymo")
    check_run(out, res, ("source_only", "st3d"), True, 2)
    cfg = json.loads((out / "config.json").read_text())
    assert (cfg["data"]["source_format"], cfg["data"]["target_format"]) == ("nuscenes", "waymo")


def test_real_task_all_methods(real_roots: dict[str, Path], tmp_path: Path) -> None:
    """All six methods of the main table on real nuScenes -> KITTI, with closed gaps."""
    methods = ("source_only", "sn", "st3d", "st3d_sn", "wlst", "oracle")
    out = tmp_path / "run"
    res = compare("nuscenes-kitti", real_roots["nuscenes"], real_roots["kitti"], out, ",".join(methods))
    check_run(out, res, methods, False, len(KITTI_TRAIN))
    for m in methods:
        gaps = res["methods"][m]["closed_gap"]
        assert gaps is not None and set(gaps) == {"iou_0.7", "iou_0.5"}


SIM = [
    ("waymo-kitti", "waymo_like->kitti_like", False),
    ("nuscenes-kitti", "nuscenes_like->kitti_like", False),
    ("waymo-nuscenes", "waymo_like->nuscenes_like", True),
]


@pytest.mark.parametrize("task, sim_task, ring", SIM, ids=[s[0] for s in SIM])
def test_simulated_task(task: str, sim_task: str, ring: bool, tmp_path: Path) -> None:
    """The simulated analogue through the same command (the simulator's folders are read in
    their own layout whatever the config's formats)."""
    from wlst.selftrain.demo import TINY, simulate_task

    prof = replace(TINY, task=sim_task, source_frames=4, target_frames=6, target_val_fraction=0.5)
    src, tgt = simulate_task(prof, tmp_path, progress=False, log=lambda s: None)
    out = tmp_path / "run"
    res = compare(task, src, tgt, out, "source_only,wlst")
    n_train = len((tgt / "ImageSets" / "train.txt").read_text().split())
    check_run_sim(out, res, ring, n_train)


def check_run_sim(out: Path, res: dict[str, Any], ring: bool, n_train: int) -> None:
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["data"]["target_format"] in ("kitti", "waymo")
    cols = ["all", "0-30", "30-50", "50-inf"] if ring else ["easy", "moderate", "hard"]
    assert res["protocol"]["columns"] == cols
    for m in ("source_only", "wlst"):
        assert list(res["methods"][m]["ap"]["iou_0.5"]["3d"]) == cols
        if ring:
            check_ring_file(out, m, res["methods"][m])
    if ring:  # the benchmark's evaluation noise of a ring-view target comes from those files
        from wlst.selftrain.benchmark import BenchmarkSpec, _bootstrap_run

        spec = BenchmarkSpec(tasks=("waymo-nuscenes",), methods=("source_only", "wlst"), seeds=(0,), bootstrap=20)
        boot = _bootstrap_run(out, spec.methods, spec)
        for m in spec.methods:
            assert boot[m]["ap_3d"]["ap"] == pytest.approx(res["methods"][m]["ap_3d"], abs=1e-9), m
            assert boot[m]["frames"] > 0 and boot[m]["ap_bev"]["std"] >= 0
        assert json.loads((out / "bootstrap.json").read_text())["wlst"]["key"]["dir"].endswith("ring_eval.npz")
    store = PseudoLabelStore(out / "pseudo_labels" / "wlst")
    assert len(store.load(store.rounds()[0])) == n_train
