"""``wlst demo``: the paper's comparison on a simulated task, as typed, copyable profiles.

A :class:`DemoProfile` says how many frames to simulate for the task's two domains and how
to train (an :class:`~wlst.selftrain.methods.ExperimentConfig` whose data roots are filled in
by :meth:`DemoProfile.config_for`). Profiles:

* :data:`DEFAULT` — ``wlst demo``'s profile when none is named: :data:`BENCH_LONG`;
* :data:`FULL` — ``--profile full``: the calibrated scenes at full size (250 source frames,
  about 3 cars per frame, the paper's 70 m range): over half an hour on a 2-core CPU;
* :data:`QUICK` — ``wlst demo --quick``: a few minutes, a first look;
* :data:`BENCH` — ``--profile bench``, ``wlst benchmark``'s default: the quick profile with
  detectors trained twice as long;
* :data:`BENCH_LONG` — ``wlst demo`` (``--profile bench-long``): the bench profile with longer
  pre-training and self-training, about 10 minutes on a 2-core CPU;
* :data:`TINY` — ``wlst demo --tiny``: a smoke test of every stage (CI); its numbers mean
  nothing.

Copy and edit one with ``dataclasses.replace`` (e.g. ``replace(QUICK, source_frames=80)``) or
with ``--set`` on the command line (keys of the experiment config, e.g.
``--set selftrain.epochs=10``).

:func:`run_demo` simulates the data into ``DIR/data/{source,target}`` (once; a simulation
killed half-way is completed by ``--resume``), runs every method with
:class:`~wlst.selftrain.framework.Experiment` (pre-trained models are shared between the
methods that start from them) and returns ``results.json``'s content. ``--set task=NAME``
picks another simulated task (a :data:`wlst.sim.config.TASKS` name).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from wlst.config import FieldError
from wlst.errors import ConfigError
from wlst.models.autolabeler.config import AutolabelerConfig, AutolabelerTrainConfig, FinetuneConfig
from wlst.models.detector.config import BackboneConfig, PillarConfig, PointPillarsConfig, RefineConfig
from wlst.selftrain.methods import (
    ALL_METHODS,
    DataConfig,
    DetectorChoice,
    DetectorSchedule,
    ExperimentConfig,
    SelfTrainSchedule,
    ring_view_detector,
)

__all__ = ["BENCH", "BENCH_LONG", "DEFAULT", "FULL", "DemoProfile", "PAPER_TASKS", "PROFILES", "QUICK", "QUICK_RANGE",
           "QUICK_THRESHOLDS", "TINY", "SceneChange", "demo_data_config", "run_demo", "simulate_task"]

_PLACEHOLDER = DataConfig("<DIR>/data/source", "<DIR>/data/target")


@dataclass(frozen=True)
class SceneChange:
    """What a profile changes in both simulated domains of its task (``None``: the preset's
    value), to make short profiles learnable: busier streets give more cars per frame, a
    shorter label range drops the far cars with few points.

    Attributes:
        parking_probability / parked_occupancy: :class:`~wlst.sim.config.SceneConfig` fields.
        max_label_range: :class:`~wlst.sim.config.LabelConfig` field (BEV metres; farther
            objects are ``DontCare`` in camera labels and absent from 3D labels).
    """

    parking_probability: float | None = None
    parked_occupancy: float | None = None
    max_label_range: float | None = None

    def __post_init__(self) -> None:
        from wlst.config import check_number

        for name in ("parking_probability", "parked_occupancy"):
            if getattr(self, name) is not None:
                check_number(self, name, 0, 1)
        if self.max_label_range is not None:
            check_number(self, "max_label_range", 0, lo_open=True)

    def apply(self, preset: Any) -> Any:
        """``preset`` (a :class:`~wlst.sim.config.DomainPreset`) with these changes."""
        scene = {k: v for k, v in (("parking_probability", self.parking_probability),
                                   ("parked_occupancy", self.parked_occupancy)) if v is not None}
        labels = preset.labels if self.max_label_range is None else replace(preset.labels,
                                                                             max_label_range=self.max_label_range)
        return replace(preset, scene=replace(preset.scene, **scene), labels=labels)


@dataclass(frozen=True)
class DemoProfile:
    """One ``wlst demo`` setting.

    Attributes:
        name: ``"full"``, ``"quick"``, ``"bench"``, ``"bench-long"``, ``"tiny"`` (or your own).
        task: a :data:`wlst.sim.config.TASKS` name (source -> target).
        source_frames: simulated source frames (all used for training).
        target_frames: simulated target frames, split into training (weakly labelled) and
            validation (``target_val_fraction``).
        target_val_fraction: share of target frames used for evaluation only.
        sim_seed: seed of the simulation (the target uses ``sim_seed + 1``).
        experiment: the training settings; its ``data`` is a placeholder that
            :meth:`config_for` replaces.
        scenes: changes to both domains' presets (:class:`SceneChange`; none by default).
        overrides: ``--set``-style ``key=value`` settings of this profile that the task
            settings would otherwise replace (e.g. ST3D's thresholds): applied after the task
            settings and before the user's ``--set`` (:meth:`resolved`).
        ring_range: the detector's ``point_range`` (metres, LiDAR frame) when the target is
            scored ring-view (:func:`~wlst.selftrain.methods.ring_view_detector`); None: the
            paper's [-75.2, 75.2] m square.
    """

    name: str
    source_frames: int
    target_frames: int
    target_val_fraction: float
    experiment: ExperimentConfig
    task: str = "waymo_like->kitti_like"
    sim_seed: int = 0
    scenes: SceneChange = SceneChange()
    overrides: tuple[str, ...] = ()
    ring_range: tuple[float, float, float, float, float, float] | None = None

    def __post_init__(self) -> None:
        from wlst.config import check_int, check_number, check_numbers
        from wlst.sim.presets import task_by_name

        check_int(self, "source_frames", 1)
        check_int(self, "target_frames", 2)
        check_number(self, "target_val_fraction", 0, 1, lo_open=True, hi_open=True)
        check_int(self, "sim_seed", 0, 2**32 - 2)
        check_numbers(self, "ring_range", size=6, optional=True)
        try:
            task_by_name(self.task)
        except ConfigError as e:
            raise FieldError(type(self).__name__, "task", str(e)) from None
        if self.overrides:  # a bad key fails here, not when a run starts
            try:
                self.resolved(".")
            except ConfigError as e:
                raise FieldError(type(self).__name__, "overrides", str(e)) from None

    def sim_task(self) -> Any:
        """The simulated task (a :class:`~wlst.sim.config.TaskConfig`) with :attr:`scenes`
        applied to its two domains."""
        from wlst.sim.presets import task_by_name

        t = task_by_name(self.task)
        if self.scenes == SceneChange():
            return t
        return replace(t, source=self.scenes.apply(t.source), target=self.scenes.apply(t.target))

    def config_for(self, out: str | Path) -> ExperimentConfig:
        """The experiment config with the data roots under ``out/data`` (a ring-view target
        gets a 360-degree detector, :func:`~wlst.selftrain.methods.ring_view_detector`) and the
        paper task of the simulated one (:data:`PAPER_TASKS`) as its ``task_settings`` (not yet
        applied: :func:`~wlst.selftrain.task_config.resolve_config` does)."""
        return ring_view_detector(replace(self.experiment, data=demo_data_config(self.task, out), task=self.task,
                                          task_settings=PAPER_TASKS.get(self.task, self.experiment.task_settings),
                                          task_table=None), self.ring_range)

    def resolved(self, out: str | Path, overrides: Sequence[str] = ()) -> ExperimentConfig:
        """The run config of this profile with data under ``out/data``: :meth:`config_for`,
        the task's settings, this profile's :attr:`overrides`, then ``overrides`` (the
        user's ``--set``)."""
        from wlst.selftrain.task_config import resolve_config

        return resolve_config(self.config_for(out), [*self.overrides, *overrides])


#: The paper task each simulated task stands for (its ``ExperimentConfig.task_settings``).
PAPER_TASKS: dict[str, str] = {"waymo_like->kitti_like": "waymo-kitti", "waymo_like->nuscenes_like": "waymo-nuscenes",
                               "nuscenes_like->kitti_like": "nuscenes-kitti"}


def demo_data_config(task: str, out: str | Path) -> DataConfig:
    """Where :func:`simulate_task` puts a task's domains under ``out`` and how to read them."""
    from wlst.sim.presets import task_by_name

    t = task_by_name(task)
    root = Path(out).resolve() / "data"

    def fmt(layout: str) -> str:
        return "kitti" if layout == "kitti" else "waymo"

    return DataConfig(
        source_root=str(root / "source"), target_root=str(root / "target"),
        source_format=fmt(t.source.layout), target_format=fmt(t.target.layout),  # type: ignore[arg-type]
        target_protocol="kitti" if t.target.layout == "kitti" else "ring",
    )


def _detector(pillar: float, out_channels: int, layers: tuple[int, int], filters: tuple[int, int],
              up: int) -> DetectorChoice:
    return DetectorChoice(pointpillars=PointPillarsConfig(
        pillars=PillarConfig(pillar_size=(pillar, pillar), out_channels=out_channels),
        backbone=BackboneConfig(layer_nums=layers, layer_strides=(2, 2), num_filters=filters,
                                upsample_strides=(1, 2), num_upsample_filters=(up, up)),
        # a narrow second stage, so that the smoke test runs the two-stage path too
        refine=RefineConfig(num_points=32, point_mlp=(16, 32), head_mlp=(32,), train_rois=8, train_pre_nms=64)))


def _autolabeler(points: int, seg: int, box: int, batch: int) -> AutolabelerConfig:
    return AutolabelerConfig(num_points=points, num_mask_points=points // 2,
                             train=AutolabelerTrainConfig(seg_epochs=seg, box_epochs=box, batch_size=batch),
                             finetune=FinetuneConfig(batch_size=batch))


#: ``wlst demo --tiny``: every stage on a handful of frames (CI smoke test; AP is noise).
TINY = DemoProfile(
    name="tiny", source_frames=6, target_frames=9, target_val_fraction=1 / 3,
    experiment=ExperimentConfig(
        data=_PLACEHOLDER,
        detector=_detector(0.64, 16, (1, 1), (16, 32), 16),
        pretrain=DetectorSchedule(epochs=1, batch_size=3, bf16=False),
        autolabeler=_autolabeler(128, 1, 1, 32),
        selftrain=SelfTrainSchedule(epochs=2, update_every=1, batch_size=3, cda_epochs=(1,),
                                    autolabeler_seg_epochs=1, autolabeler_box_epochs=1),
        methods=ALL_METHODS,
    ),
)

#: The quick profile's detector range: the front 40.96 m x +-20.48 m (a 128 x 128 grid of
#: 0.32 m pillars, 0.64 of the ``small`` preset's cells).
QUICK_RANGE = (0.0, -20.48, -2.0, 40.96, 20.48, 4.0)

#: The quick profile's detector range on a ring-view target (Waymo -> nuScenes): the
#: 64 m x 64 m square around the car (a 200 x 200 grid of 0.32 m pillars, 2.44 x the front
#: grid of :data:`QUICK_RANGE`, instead of the paper's 150.4 m square, 13.5 x). Its corners
#: reach 45.3 m, the profile's 46 m label range, as the front view's corners do (45.8 m), so
#: the ring view scores the cars the profile labels; the 51.2 m square before it (until
#: ``500c231``) left out every car beyond 25.6 m along the axes, the sparse ones (on one seed
#: of the bench profile: Oracle 55.17 -> 50.42, Source Only 26.94 -> 25.32 AP_3D).
QUICK_RING_RANGE = (-32.0, -32.0, -2.0, 32.0, 32.0, 4.0)

#: The quick profile's pseudo-label score thresholds: its detector, trained for 240 steps,
#: scores its best boxes 0.5-0.65 (the full profile's 1,000-step detector: up to 0.78), so
#: the paper's 0.6 keeps almost nothing (measured: 6 of the ROS detector's boxes on 60 target
#: frames) and the re-trained detector collapses to no detection. Every positive threshold of
#: the self-training methods is 0.4 and every negative 0.15 here (WLST's ``t_score``, ST3D's
#: and ST3D++'s triplet thresholds); the other profiles keep the paper's and the releases'.
QUICK_THRESHOLDS: tuple[str, ...] = (
    "consistency.t_score=0.4",
    "st3d.pos_thresh=0.4", "st3d.neg_thresh=0.15",
    "task_table.st3dpp_ros.criterion.pos_thresh=0.4", "task_table.st3dpp_ros.criterion.neg_thresh=0.15",
    "task_table.st3dpp_sn.criterion.pos_thresh=0.4", "task_table.st3dpp_sn.criterion.neg_thresh=0.15",
)

#: ``wlst demo --quick``: the comparison in a few minutes of two idle cores. It trades realism,
#: range and the paper's thresholds for learnable models in that time: busier streets in both
#: domains (parking on both sides, 70 % occupied: about 8 cars per frame in range instead of
#: 3), labels and detector out to about 41-46 m (the ``small`` detector over the front
#: 40.96 m x +-20.48 m; on a ring-view target the 64 m square around the car), 60 source
#: frames, 180 target frames (60 weakly labelled + 120 for evaluation), 8 pre-training epochs
#: (240 steps), the autolabeler at 128 points (3 + 16 epochs in batches of 16: at 256 points
#: and 3 + 8 epochs, the same time, its box nets stayed undertrained and their recall at 3D
#: IoU 0.7 ranged 3-16 % over initialisations), two self-training epochs (WLST: two rounds of
#: one, its autolabeler re-trained 1 + 1 epochs per round instead of the full profile's
#: 2 + 5: on seed 0, 35 s less for WLST 16.24 instead of 16.49 AP_3D), and the thresholds of
#: :data:`QUICK_THRESHOLDS`.
QUICK = DemoProfile(
    name="quick", source_frames=60, target_frames=180, target_val_fraction=2 / 3,
    scenes=SceneChange(parking_probability=1.0, parked_occupancy=0.7, max_label_range=46.0),
    overrides=QUICK_THRESHOLDS, ring_range=QUICK_RING_RANGE,
    experiment=ExperimentConfig(
        data=_PLACEHOLDER,
        detector=DetectorChoice(pointpillars=replace(PointPillarsConfig.small(),
                                                     pillars=PillarConfig(point_range=QUICK_RANGE))),
        pretrain=DetectorSchedule(epochs=8, batch_size=2),
        autolabeler=_autolabeler(128, 3, 16, 16),
        selftrain=SelfTrainSchedule(epochs=2, update_every=1, batch_size=2, cda_epochs=(1,),
                                    autolabeler_seg_epochs=1, autolabeler_box_epochs=1),
        methods=ALL_METHODS,
    ),
)

#: ``wlst benchmark``'s default profile (``--profile bench``): the quick profile with 16
#: pre-training epochs (480 steps of two frames; source pre-training and the oracle) instead
#: of 8. At 8 the detectors are far from trained: on the quick waymo-kitti task the oracle
#: reached 15.45 +- 6.51 AP_3D over three seeds, at 16 epochs 53.23 +- 1.09, at 24
#: 70.12 +- 4.02; twice the steps in batches of one instead of two (the same frames seen)
#: gave 5.83, and a higher peak learning rate (6e-3) 8.45, so it is the passes over the data
#: that count (``docs/demo-results.md``). Everything else is the quick profile's, its score
#: thresholds included (the 480-step ROS detector scores 65 boxes >= 0.6 on the 60 target
#: frames, 14 % of their cars; the full profile's 1,000-step one 43 %). About 6.5 minutes
#: per task and seed on two idle cores of a 2.45 GHz-class EPYC (700 CPU s), against the
#: quick profile's 4.
BENCH = replace(QUICK, name="bench", experiment=replace(QUICK.experiment,
                                                         pretrain=replace(QUICK.experiment.pretrain, epochs=16)))

#: ``wlst demo --profile full`` (``wlst demo``'s default until ``a5440cc``): the calibrated
#: domains at full size, in about 21 minutes of two idle cores of a 2.45 GHz-class EPYC (about
#: 35 on the 2.0 GHz kind, estimated from the CPU time): the detector's ``small`` preset
#: (two-stage, bf16 where the CPU has it), 8 pre-training epochs (1,000 steps on 250 source
#: frames), the autolabeler at 256 points (4 segmentation + 12 box epochs; re-trained
#: 2 + 5 epochs per WLST round), three self-training rounds of two epochs per method on 200
#: target frames, 100 target frames for evaluation. Its detectors are undertrained: on seed 0
#: the Oracle (47.05 AP_3D) is below SN (60.54) and ST3D (w/ SN) (63.29); README.
FULL = DemoProfile(
    name="full", source_frames=250, target_frames=300, target_val_fraction=1 / 3,
    experiment=ExperimentConfig(
        data=_PLACEHOLDER,
        detector=DetectorChoice(),
        pretrain=DetectorSchedule(epochs=8, batch_size=2),
        autolabeler=_autolabeler(256, 4, 12, 64),
        selftrain=SelfTrainSchedule(epochs=6, update_every=2, batch_size=2, cda_epochs=(2, 4),
                                    autolabeler_seg_epochs=2, autolabeler_box_epochs=5),
        methods=ALL_METHODS,
    ),
)

#: ``wlst demo`` (``--profile bench-long``, :data:`DEFAULT`): the bench profile with 24
#: pre-training epochs (720 steps) and ten self-training epochs in five rounds of two (WLST:
#: five rounds, its autolabeler re-trained 1 + 1 epochs in each) instead of 16 and two;
#: everything else is the bench profile's. On waymo-kitti over three seeds at ``e6b1396``
#: (README; a 2-core Zen 5 EPYC, bfloat16) AP_3D: Source Only 15.50 +- 3.72, SN 55.50, ST3D
#: 55.46, ST3D (w/ SN) 61.08, WLST 60.41, Oracle 70.94 +- 5.92; no adaptation method ahead of
#: another with 95 % confidence. The whole ``wlst demo`` took 549 s (977 CPU s) on two idle
#: cores of that CPU; about 1,140 CPU s on the AVX2 EPYC of the faster kind, against the
#: bench profile's 700.
BENCH_LONG = replace(BENCH, name="bench-long", experiment=replace(
    BENCH.experiment, pretrain=replace(BENCH.experiment.pretrain, epochs=24),
    selftrain=replace(BENCH.experiment.selftrain, epochs=10, update_every=2)))

#: ``wlst demo``'s profile when none is named (``--profile`` / ``--quick`` / ``--tiny``): the
#: bench-long profile, whose detectors are trained (its Oracle the top row on the KITTI-like
#: tasks) in about 10 minutes of two idle cores (README, "Results of wlst demo").
DEFAULT = BENCH_LONG

PROFILES: dict[str, DemoProfile] = {p.name: p for p in (FULL, QUICK, BENCH, BENCH_LONG, TINY)}


def simulate_task(profile: DemoProfile, out: str | Path, progress: bool = True,
                  log: Callable[[str], None] = print, replace_other: bool = False) -> tuple[Path, Path]:
    """Simulate the profile's source and target domains into ``out/data`` unless already
    there. Returns the two dataset folders.

    A dataset is complete once its ``wlst_sim.json`` exists (the simulator writes it last);
    one killed half-way is completed (its finished frames kept, see
    :func:`wlst.sim.writer.write_dataset`). A complete dataset simulated with other settings
    (another task, frame count or seed) is an error unless ``replace_other``, which
    simulates it again.
    """
    from wlst.sim.writer import META_NAME, dataset_matches, write_dataset

    t = profile.sim_task()
    data = demo_data_config(profile.task, out)
    roots = []
    for preset, n, val, seed, root in (
        (t.source, profile.source_frames, 0.0, profile.sim_seed, Path(data.source_root)),
        (t.target, profile.target_frames, profile.target_val_fraction, profile.sim_seed + 1, Path(data.target_root)),
    ):
        complete = (root / META_NAME).exists()
        if complete and not dataset_matches(root, preset, n, seed, val):
            if not replace_other:
                raise ConfigError(f"{root} holds another simulation than the {profile.name} profile's {n} {preset.name} "
                                  f"frames (seed {seed}); choose another --out")
            complete = False
        if not complete:
            log(f"[simulate] {n} {preset.name} frames -> {root}")
            t0 = time.perf_counter()
            write_dataset(root, preset, n, seed=seed, val_fraction=val, progress=progress, overwrite=True,
                          resume=True)
            log(f"[simulate] {preset.name}: {time.perf_counter() - t0:.1f} s")
        roots.append(root)
    return roots[0], roots[1]


def run_demo(profile: DemoProfile, out: str | Path, resume: bool = False, overrides: Sequence[str] = (),
             methods: Sequence[str] | None = None, progress: bool = True,
             log: Callable[[str], None] | None = None, jobs: int = 1, threads: int | None = None) -> dict[str, Any]:
    """Simulate, pre-train, run every method, write ``out/results.json`` and the plots.

    Args:
        profile: the demo setting.
        out: the run directory.
        resume: continue a run in ``out`` (killed or finished).
        overrides: ``key=value`` overrides of the experiment config.
        methods: the methods to run (default: the profile's).
        progress: tqdm progress bars.
        log: also send the one-line progress messages here (they always go to the
            ``wlst`` loggers).
        jobs / threads: worker processes for independent stages and threads of each
            (:meth:`~wlst.selftrain.framework.Experiment.run_all`; ``wlst demo`` uses 2 x 1
            on a 2-core CPU).

    Returns:
        The content of ``results.json``.
    """
    import contextlib

    from wlst.selftrain.framework import Experiment
    from wlst.selftrain.run_dir import RunDir
    from wlst.train import distributed as D

    cfg = profile.resolved(out, overrides)
    if cfg.task != profile.task:  # --set task=NAME: another simulated task
        try:
            profile = replace(profile, task=cfg.task)
        except FieldError as e:
            raise e.at("") from None
        cfg = profile.resolved(out, overrides)
    if methods is not None:
        cfg = replace(cfg, methods=tuple(methods))
    run = RunDir(out)
    main = D.init_distributed().is_main
    with run.lock() if main else contextlib.nullcontext():
        exp = Experiment(cfg, out, resume=resume, progress=progress, log=log)
        if exp.main:
            simulate_task(profile, out, progress=progress, log=log or logging.getLogger(__name__).info,
                          replace_other=not exp.run.started())
            exp.run.mark_done("simulate", source_frames=profile.source_frames, target_frames=profile.target_frames)
        else:
            while not exp.run.is_done("simulate"):
                time.sleep(0.5)
        D.barrier(exp.dist)
        return exp.run_all(jobs=jobs, threads=threads)
