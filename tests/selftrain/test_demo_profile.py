"""Demo profiles: :class:`SceneChange` (a profile's easier scenes) reaches the simulated data."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from wlst.config import FieldError
from wlst.errors import ConfigError
from wlst.selftrain.demo import QUICK, TINY, SceneChange, simulate_task
from wlst.sim.presets import KITTI_LIKE, WAYMO_TO_KITTI
from wlst.sim.simulate import simulate_frame


def test_scene_change_apply_and_validate() -> None:
    assert SceneChange().apply(KITTI_LIKE) == KITTI_LIKE
    ch = SceneChange(parking_probability=1.0, parked_occupancy=0.7, max_label_range=45.0)
    p = ch.apply(KITTI_LIKE)
    assert (p.scene.parking_probability, p.scene.parked_occupancy, p.labels.max_label_range) == (1.0, 0.7, 45.0)
    # everything else stays the preset's
    assert replace(p, scene=KITTI_LIKE.scene, labels=KITTI_LIKE.labels) == KITTI_LIKE
    assert p.scene.car_size == KITTI_LIKE.scene.car_size and p.lidar == KITTI_LIKE.lidar
    for bad in ({"parking_probability": 1.5}, {"parked_occupancy": -0.1}, {"max_label_range": 0.0}):
        with pytest.raises(FieldError, match=next(iter(bad))):
            SceneChange(**bad)  # type: ignore[arg-type]


def test_busier_streets_hold_more_cars() -> None:
    """The change is real: the same seeds give more labelled cars per frame."""
    busy = SceneChange(parking_probability=1.0, parked_occupancy=0.7).apply(KITTI_LIKE)

    def cars(preset: object) -> int:
        return sum(int(np.sum(simulate_frame(preset, 3, i, render=False).names == "Car")) for i in range(6))  # type: ignore[arg-type]

    assert cars(busy) > 1.5 * cars(KITTI_LIKE)


def test_profile_scenes_reach_the_simulation(tmp_path: Path) -> None:
    ch = SceneChange(parking_probability=1.0, parked_occupancy=0.7, max_label_range=30.0)
    prof = replace(TINY, source_frames=2, target_frames=3, scenes=ch)
    t = prof.sim_task()
    assert t.source == ch.apply(WAYMO_TO_KITTI.source) and t.target == ch.apply(WAYMO_TO_KITTI.target)
    assert replace(prof, scenes=SceneChange()).sim_task() == WAYMO_TO_KITTI
    src, tgt = simulate_task(prof, tmp_path, progress=False, log=lambda s: None)
    # no 3D label beyond the shortened label range
    for f in sorted((tgt / "training" / "label_2").glob("*.txt")) + sorted((src / "training" / "label_all").glob("*.txt")):
        for line in f.read_text().splitlines():
            v = line.split()
            if v[0] != "DontCare":
                x, z = float(v[11]), float(v[13])  # camera frame: BEV range from x and z
                assert np.hypot(x, z) < 32.0, (f, line)
    # the data on disk is the changed scenes': the unchanged profile does not take it for its own
    with pytest.raises(ConfigError, match="another simulation"):
        simulate_task(replace(prof, scenes=SceneChange()), tmp_path, progress=False, log=lambda s: None)
    assert QUICK.scenes != SceneChange()


def test_profile_overrides_come_after_the_task_settings(tmp_path: Path) -> None:
    """A profile's ``overrides`` survive the task settings (which would reset ST3D's
    thresholds) and the user's ``--set`` wins over them."""
    prof = replace(TINY, overrides=("st3d.pos_thresh=0.45", "consistency.t_score=0.35"))
    cfg = prof.resolved(tmp_path)
    assert (cfg.st3d.pos_thresh, cfg.consistency.t_score) == (0.45, 0.35)
    assert TINY.resolved(tmp_path).st3d.pos_thresh == cfg.task_table.st3d_pos  # type: ignore[union-attr]
    assert prof.resolved(tmp_path, ["st3d.pos_thresh=0.5"]).st3d.pos_thresh == 0.5
    with pytest.raises(FieldError, match="overrides"):
        replace(TINY, overrides=("st3d.no_such_key=1",))


def test_ring_range_sets_the_ring_target_detector(tmp_path: Path) -> None:
    """A ring-view target gets the profile's ``ring_range`` (quick: the 64 m square, a
    200 x 200 grid, whose corners stay inside the profile's label range as the front grid's
    do), the paper's square without one; a front target keeps the front range."""
    from wlst.models.detector.config import PAPER_RANGE
    from wlst.selftrain.demo import FULL, QUICK_RANGE, QUICK_RING_RANGE

    ring = replace(QUICK, task="waymo_like->nuscenes_like").resolved(tmp_path)
    assert ring.data.target_protocol == "ring"
    assert ring.detector.pointpillars.pillars.point_range == QUICK_RING_RANGE
    assert ring.detector.pointpillars.pillars.grid_size == (200, 200)
    corner = float(np.hypot(QUICK_RING_RANGE[3], QUICK_RING_RANGE[4]))
    front_corner = float(np.hypot(QUICK_RANGE[3], QUICK_RANGE[4]))
    assert QUICK.scenes.max_label_range is not None
    assert front_corner < QUICK.scenes.max_label_range and corner < QUICK.scenes.max_label_range
    assert QUICK.resolved(tmp_path).detector.pointpillars.pillars.point_range == QUICK_RANGE
    paper = replace(FULL, task="waymo_like->nuscenes_like").resolved(tmp_path)
    assert paper.detector.pointpillars.pillars.point_range == PAPER_RANGE
    with pytest.raises(FieldError, match="ring_range"):
        replace(QUICK, ring_range=(0.0, 1.0))  # type: ignore[arg-type]


def test_bench_profile_is_quick_with_longer_pretraining(tmp_path: Path) -> None:
    """``--profile bench`` resolves to the quick profile's run config but for the detector's
    pre-training epochs (16 instead of 8), on every task; it is the benchmark's default."""
    from wlst.config import to_dict
    from wlst.selftrain.benchmark import BenchmarkSpec
    from wlst.selftrain.cli import DEMO_PROFILES
    from wlst.selftrain.demo import BENCH, PROFILES

    assert PROFILES["bench"] is BENCH
    assert sorted(DEMO_PROFILES) == sorted(PROFILES)  # the CLI's --profile choices
    assert BENCH.experiment.pretrain.epochs == 16 and QUICK.experiment.pretrain.epochs == 8
    for task in ("waymo_like->kitti_like", "waymo_like->nuscenes_like", "nuscenes_like->kitti_like"):
        b = to_dict(replace(BENCH, task=task).resolved(tmp_path))
        q = to_dict(replace(QUICK, task=task).resolved(tmp_path))
        assert b["pretrain"].pop("epochs") == 16 and q["pretrain"].pop("epochs") == 8
        assert b == q
    assert BenchmarkSpec(tasks=("waymo-kitti",), methods=("oracle",), seeds=(0,)).profile == "bench"


def test_bench_long_profile_is_bench_with_longer_schedules(tmp_path: Path) -> None:
    """``--profile bench-long`` is ``--profile bench --set pretrain.epochs=24 --set
    selftrain.epochs=10 --set selftrain.update_every=2`` (the command its measurement in
    docs/demo-results.md ran), on every task, and nothing else."""
    from wlst.config import to_dict
    from wlst.selftrain.cli import DEMO_PROFILES
    from wlst.selftrain.demo import BENCH, BENCH_LONG, PROFILES

    assert PROFILES["bench-long"] is BENCH_LONG and "bench-long" in DEMO_PROFILES
    sets = ["pretrain.epochs=24", "selftrain.epochs=10", "selftrain.update_every=2"]
    for task in ("waymo_like->kitti_like", "waymo_like->nuscenes_like", "nuscenes_like->kitti_like"):
        long = replace(BENCH_LONG, task=task).resolved(tmp_path)
        assert long == replace(BENCH, task=task).resolved(tmp_path, sets)
        assert long.selftrain.rounds_for() == 5 and long.pretrain.epochs == 24
        b, q = to_dict(long), to_dict(replace(BENCH, task=task).resolved(tmp_path))
        assert b["pretrain"].pop("epochs") == 24 and q["pretrain"].pop("epochs") == 16
        assert (b["selftrain"].pop("epochs"), b["selftrain"].pop("update_every")) == (10, 2)
        assert (q["selftrain"].pop("epochs"), q["selftrain"].pop("update_every")) == (2, 1)
        assert b == q
    assert (BENCH_LONG.source_frames, BENCH_LONG.target_frames, BENCH_LONG.overrides) == \
        (BENCH.source_frames, BENCH.target_frames, BENCH.overrides)


def test_wlst_demo_runs_the_bench_long_profile_by_default() -> None:
    """``wlst demo`` without a profile flag runs :data:`DEFAULT`, the bench-long profile;
    ``--profile full`` the calibrated full-size scenes it replaced."""
    from wlst.cli import build_parser
    from wlst.selftrain.cli import DEMO_DEFAULT_PROFILE
    from wlst.selftrain.demo import BENCH_LONG, DEFAULT, FULL, PROFILES

    assert DEFAULT is BENCH_LONG and PROFILES[DEMO_DEFAULT_PROFILE] is DEFAULT
    parser = build_parser()
    assert parser.parse_args(["demo"]).profile == "bench-long"
    assert parser.parse_args(["demo", "--profile", "full"]).profile == "full"
    assert PROFILES["full"] is FULL and (FULL.source_frames, FULL.target_frames) == (250, 300)
    assert FULL.scenes == SceneChange()  # the calibrated presets, unchanged
    with pytest.raises(SystemExit):
        parser.parse_args(["demo", "--profile", "default"])
