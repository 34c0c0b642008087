"""``wlst benchmark``: tasks x methods x seeds in one resumable run directory.

Layout of ``DIR``:

* ``benchmark.json`` — the :class:`BenchmarkSpec` (``--resume`` with another spec is a
  one-line error naming the first differing key);
* ``data/<task>/sim<s>/data/{source,target}`` — one simulation per task and simulation seed
  ``s`` (shared by every training seed that uses it);
* ``runs/<task>/seed<k>/`` — one ordinary run directory per task and seed (``config.json``,
  checkpoints, ``results.json``, ``eval/<method>/round_<kkk>/data`` ...): the stage graph,
  the ``--jobs`` pool and the resume of :class:`~wlst.selftrain.framework.Experiment` work in
  it unchanged; sub-runs run one after the other, a killed benchmark continues in the
  sub-run it was in;
* ``benchmark_results.json`` and ``benchmark.md`` — the aggregation
  (:func:`aggregate`), recomputed from the sub-runs' files after every run, so that a
  resumed benchmark writes the same results as an uninterrupted one.

Which seeds vary (``vary``): ``"train"`` (default) — the simulation seed is the profile's
(one dataset per task), seed ``k`` seeds the training (``ExperimentConfig.seed = k``);
``"data"`` — seed ``k`` seeds the simulation (source ``k``, target ``k + 1``), training seed
the profile's; ``"both"`` — both are ``k``.

Evaluation noise: for KITTI-protocol targets the stored detections of every method's final
evaluation (``eval/<method>/round_<last>/data``) are re-scored on ``bootstrap`` resamples of
the evaluation frames (:func:`~wlst.selftrain.benchmark_stats.bootstrap_kitti_ap`), those of
a ring-view target from its ``eval/<method>/round_<last>/ring_eval.npz``
(:func:`~wlst.selftrain.benchmark_stats.bootstrap_ring_ap`); the bootstrap std is reported
beside each mean.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from wlst.errors import ConfigError

__all__ = ["BENCH_TASKS", "BenchmarkSpec", "aggregate", "parse_seeds", "run_benchmark", "spec_profile", "sub_run_config"]

_LOG = logging.getLogger(__name__)

#: Benchmark / ``wlst demo --task`` names of the simulated analogues of the paper's tasks.
BENCH_TASKS: dict[str, str] = {"waymo-kitti": "waymo_like->kitti_like", "waymo-nuscenes": "waymo_like->nuscenes_like",
                               "nuscenes-kitti": "nuscenes_like->kitti_like"}
_VARY = ("train", "data", "both")


@dataclass(frozen=True)
class BenchmarkSpec:
    """What a benchmark runs (stored as ``DIR/benchmark.json``).

    Attributes:
        tasks: :data:`BENCH_TASKS` names.
        methods: method names (:data:`wlst.selftrain.names.METHOD_NAMES`) run on every task.
        seeds: seeds (>= 0, distinct); see ``vary``.
        profile: demo profile (``tiny`` / ``quick`` / ``bench`` / ``default``) giving frames and training.
        vary: ``"train"``, ``"data"`` or ``"both"`` (module docstring).
        fusion_task: a task of ``tasks`` whose sub-runs also run ``wlst_<fusion>`` for each of
            ``fusions`` (the fusion-strategy table); ``""``: none.
        fusions: WLST fusion strategies of the fusion table (besides ``consistency``).
        val_frames: evaluation frames per target (0: the profile's); the training frames stay
            the profile's.
        overrides: ``key=value`` overrides of every sub-run's experiment config.
        bootstrap: bootstrap resamples of the evaluation frames (0: no bootstrap).
        bootstrap_seed: seed of the resampling.
    """

    tasks: tuple[str, ...]
    methods: tuple[str, ...]
    seeds: tuple[int, ...]
    profile: str = "bench"
    vary: str = "train"
    fusion_task: str = ""
    fusions: tuple[str, ...] = ()
    val_frames: int = 0
    overrides: tuple[str, ...] = ()
    bootstrap: int = 200
    bootstrap_seed: int = 0

    def __post_init__(self) -> None:
        from wlst.selftrain.demo import PROFILES
        from wlst.selftrain.methods import METHODS
        from wlst.selftrain.names import FUSIONS

        def bad(arg: str, what: Any, known: Sequence[Any]) -> ConfigError:
            return ConfigError(f"--{arg}: unknown {arg.rstrip('s')} {what!r}; known: {', '.join(map(str, known))}")

        if not self.tasks:
            raise ConfigError("--tasks: give at least one task")
        for t in self.tasks:
            if t not in BENCH_TASKS:
                raise bad("tasks", t, list(BENCH_TASKS))
        if not self.methods:
            raise ConfigError("--methods: give at least one method")
        for m in self.methods:
            if m not in METHODS:
                raise bad("methods", m, list(METHODS))
        for name, vals in (("tasks", self.tasks), ("methods", self.methods), ("seeds", self.seeds)):
            if len(set(vals)) != len(vals):
                raise ConfigError(f"--{name}: repeated entries in {','.join(map(str, vals))}")
        if not self.seeds or any(not isinstance(s, int) or isinstance(s, bool) or not 0 <= s < 2**31 for s in self.seeds):
            raise ConfigError(f"--seeds: expected distinct integers in [0, 2^31), got {list(self.seeds)}")
        if self.profile not in PROFILES:
            raise bad("profile", self.profile, list(PROFILES))
        if self.vary not in _VARY:
            raise bad("vary", self.vary, _VARY)
        if self.fusion_task and self.fusion_task not in self.tasks:
            raise ConfigError(f"--fusion-task: {self.fusion_task!r} is not one of --tasks {','.join(self.tasks)}")
        for f in self.fusions:
            if f not in FUSIONS[1:]:
                raise bad("fusions", f, FUSIONS[1:])
        if self.fusions and not self.fusion_task:
            raise ConfigError("--fusions: give the task they run on with --fusion-task")
        if self.val_frames < 0 or self.bootstrap < 0 or self.bootstrap == 1:
            raise ConfigError(f"--val-frames / --bootstrap: expected >= 0 (bootstrap 0 or >= 2), got "
                              f"{self.val_frames} / {self.bootstrap}")

    def methods_for(self, task: str) -> tuple[str, ...]:
        """The methods of ``task``'s sub-runs (the fusion variants on :attr:`fusion_task`)."""
        extra = tuple(f"wlst_{f}" for f in self.fusions) if task == self.fusion_task else ()
        return self.methods + tuple(m for m in extra if m not in self.methods)

    def seeds_of(self, seed: int) -> tuple[int, int]:
        """(simulation seed, training seed) of benchmark seed ``seed``."""
        from wlst.selftrain.demo import PROFILES

        p = PROFILES[self.profile]
        sim = seed if self.vary in ("data", "both") else p.sim_seed
        train = seed if self.vary in ("train", "both") else p.experiment.seed
        return sim, train


def parse_seeds(text: str) -> tuple[int, ...]:
    """``"0,1,2"`` -> ``(0, 1, 2)``; a one-line :class:`ConfigError` naming ``--seeds`` else."""
    parts = [t.strip() for t in text.split(",") if t.strip()]
    try:
        seeds = tuple(int(t) for t in parts)
    except ValueError:
        raise ConfigError(f"--seeds: expected a comma list of integers, e.g. 0,1,2; got {text!r}") from None
    if not seeds:
        raise ConfigError(f"--seeds: give at least one seed, got {text!r}")
    return seeds


def spec_profile(spec: BenchmarkSpec, task: str, seed: int) -> Any:
    """The :class:`~wlst.selftrain.demo.DemoProfile` of one sub-run (task, simulation seed,
    evaluation frames)."""
    from wlst.selftrain.demo import PROFILES

    p = PROFILES[spec.profile]
    p = replace(p, task=BENCH_TASKS[task], sim_seed=spec.seeds_of(seed)[0])
    if spec.val_frames:
        train = p.target_frames - int(round(p.target_frames * p.target_val_fraction))
        total = train + spec.val_frames
        p = replace(p, target_frames=total, target_val_fraction=spec.val_frames / total)
    return p


def _data_dir(root: Path, task: str, sim_seed: int) -> Path:
    return root / "data" / task / f"sim{sim_seed}"


def run_dir_of(root: str | Path, task: str, seed: int) -> Path:
    """``DIR/runs/<task>/seed<k>``: the run directory of one sub-run."""
    return Path(root) / "runs" / task / f"seed{seed}"


def _check_spec(root: Path, spec: BenchmarkSpec, resume: bool) -> None:
    from wlst.config import save_json_atomic, to_dict
    from wlst.selftrain.run_dir import _diff

    path = root / "benchmark.json"
    new = json.loads(json.dumps(to_dict(spec)))
    if path.exists():
        if not resume:
            raise ConfigError(f"{root} already holds a benchmark; pass --resume to continue it or choose another --out")
        try:
            old = json.loads(path.read_text())
        except (OSError, ValueError) as e:
            raise ConfigError(f"{path}: cannot read the stored benchmark config ({e})") from None
        diff = _diff(old, new)
        if diff:
            key = diff[0]
            raise ConfigError(f"{path}: --resume with a different benchmark config (differs at {key}: stored "
                              f"{json.dumps(old.get(key))}, given {json.dumps(new.get(key))})")
        return
    if resume:
        raise ConfigError(f"--resume: {root} holds no benchmark (benchmark.json missing)")
    root.mkdir(parents=True, exist_ok=True)
    save_json_atomic(path, new)


def sub_run_config(spec: BenchmarkSpec, task: str, seed: int, data: str | Path) -> Any:
    """The :class:`~wlst.selftrain.methods.ExperimentConfig` of one sub-run reading the
    simulation in ``data``: as ``wlst demo --task`` builds it (the paper task's settings, a
    360-degree detector for a ring target, the profile's overrides), with the spec's methods and
    training seed, then the spec's ``--set`` overrides."""
    from wlst.selftrain.task_config import resolve_config

    profile = spec_profile(spec, task, seed)
    cfg = replace(profile.config_for(data), methods=spec.methods_for(task), seed=spec.seeds_of(seed)[1])
    return resolve_config(cfg, [*profile.overrides, *spec.overrides])


def _run_one(root: Path, spec: BenchmarkSpec, task: str, seed: int, jobs: int, threads: int | None,
             progress: bool) -> dict[str, Any]:
    from wlst.selftrain.demo import simulate_task
    from wlst.selftrain.framework import Experiment
    from wlst.selftrain.run_dir import RunDir

    profile = spec_profile(spec, task, seed)
    data = _data_dir(root, task, profile.sim_seed)
    with RunDir(data).lock():
        simulate_task(profile, data, progress=progress, log=_LOG.info)
    cfg = sub_run_config(spec, task, seed, data)
    out = run_dir_of(root, task, seed)
    _LOG.info(f"[benchmark] {task} seed {seed}: {', '.join(cfg.methods)} -> {out}")
    with RunDir(out).lock():
        return Experiment(cfg, out, resume=True, progress=progress).run_all(jobs=jobs, threads=threads)


def run_benchmark(spec: BenchmarkSpec, out: str | Path, resume: bool = False, jobs: int = 1,
                  threads: int | None = None, progress: bool = True) -> dict[str, Any]:
    """Run (or continue) every sub-run of ``spec`` in ``out`` and write the aggregation.

    Returns:
        The content of ``benchmark_results.json`` (:func:`aggregate`).
    """
    from wlst.config import apply_overrides
    from wlst.selftrain.demo import PROFILES
    from wlst.selftrain.run_dir import RunDir

    apply_overrides(PROFILES[spec.profile].experiment, list(spec.overrides))  # bad --set: before any work
    root = Path(out)
    with RunDir(root).lock():
        _check_spec(root, spec, resume)
        for task in spec.tasks:
            for seed in spec.seeds:
                _run_one(root, spec, task, seed, jobs, threads, progress)
                # the evaluation noise of this sub-run, cached in runs/<task>/seed<k>/bootstrap.json
                _bootstrap_run(run_dir_of(root, task, seed), spec.methods_for(task), spec)
        return write_results(root, spec)


def write_results(root: Path, spec: BenchmarkSpec) -> dict[str, Any]:
    """Aggregate the sub-runs and write ``benchmark_results.json`` and ``benchmark.md``."""
    from wlst.atomic import atomic_write_text
    from wlst.config import save_json_atomic
    from wlst.selftrain.benchmark_report import format_markdown

    res = aggregate(root, spec)
    save_json_atomic(root / "benchmark_results.json", res)
    atomic_write_text(root / "benchmark.md", format_markdown(res))
    return res


# ---------------------------------------------------------------------------------------
def _final_eval_dir(run: Path, method: str) -> Path | None:
    rounds = sorted((run / "eval" / method).glob("round_*/data"))
    return rounds[-1] if rounds else None


def _final_ring_file(run: Path, method: str) -> Path | None:
    from wlst.selftrain.evaluation import RING_RESULTS

    rounds = sorted((run / "eval" / method).glob(f"round_*/{RING_RESULTS}"))
    return rounds[-1] if rounds else None


def _bootstrap_run(run: Path, methods: Sequence[str], spec: BenchmarkSpec) -> dict[str, Any]:
    """Per method, the bootstrap of its final evaluation: the KITTI result files of a
    KITTI-protocol target, the ``ring_eval.npz`` of a ring-view one (None without them)."""
    from wlst.config import save_json_atomic
    from wlst.eval import read_image_set, read_kitti_label_dir, read_kitti_result_dir
    from wlst.selftrain.benchmark_stats import bootstrap_kitti_ap, bootstrap_ring_ap
    from wlst.selftrain.evaluation import read_ring_results
    from wlst.selftrain.run_dir import RunDir

    if spec.bootstrap == 0:
        return {m: None for m in methods}
    cfg = RunDir(run).config()
    ring = cfg["data"]["target_protocol"] == "ring"
    if not ring and cfg["data"]["target_format"] != "kitti":
        return {m: None for m in methods}
    if not ring:
        troot = Path(cfg["data"]["target_root"])
        ids = read_image_set(troot / "ImageSets" / f"{cfg['data'].get('val_split', 'val')}.txt")
        labels = read_kitti_label_dir(troot / "training" / "label_2", ids)
        gt = [labels[i] for i in ids]
    cache_path = run / "bootstrap.json"
    cache: dict[str, Any] = json.loads(cache_path.read_text()) if cache_path.exists() else {}
    out: dict[str, Any] = {}
    for m in methods:
        d = _final_ring_file(run, m) if ring else _final_eval_dir(run, m)
        if d is None:
            out[m] = None
            continue
        key = {"dir": d.relative_to(run).as_posix(), "files": _fingerprint(d), "resamples": spec.bootstrap,
               "seed": spec.bootstrap_seed}
        hit = cache.get(m)
        if hit is not None and hit.get("key") == key:
            out[m] = hit["result"]
            continue
        if ring:
            ids, gts, dets, scores = read_ring_results(d)
            b = bootstrap_ring_ap(gts, dets, scores, spec.bootstrap, spec.bootstrap_seed)
        else:
            pred = read_kitti_result_dir(d, ids)
            b = bootstrap_kitti_ap(gt, [pred[i] for i in ids], spec.bootstrap, spec.bootstrap_seed)
        out[m] = {"frames": len(ids), "ap_bev": b["bev"], "ap_3d": b["3d"]}
        cache[m] = {"key": key, "result": out[m]}
        save_json_atomic(cache_path, cache)
    return out


def _fingerprint(d: Path) -> str:
    """SHA-1 over the names and contents of the result files of folder ``d`` (or of file ``d``)."""
    import hashlib

    h = hashlib.sha1()
    for p in sorted(d.glob("*.txt")) if d.is_dir() else [d]:
        h.update(p.name.encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()


def _gap(m: float | None, so: float | None, orc: float | None) -> float | None:
    from wlst.eval import closed_gap

    if m is None or so is None or orc is None or not orc > so:
        return None
    v = closed_gap(m, so, orc)
    return None if not math.isfinite(v) else float(v)


def aggregate(root: str | Path, spec: BenchmarkSpec) -> dict[str, Any]:
    """The benchmark's statistics from the sub-runs' ``results.json`` and evaluation files.

    Returns ``{"spec", "tasks": {task: {"seeds", "methods": {m: {"ap_bev", "ap_3d"
    (mean/std/n/values), "closed_gap_bev", "closed_gap_3d" (of the means), "eval_noise"
    ({"ap_bev", "ap_3d"}: mean over seeds of the bootstrap std, None without files),
    "eval_noise_per_seed"}}, "paired": {baseline: {"ap_bev", "ap_3d": WLST - baseline per
    seed, mean, std, ci95}}, "pseudo_labels": {source: {"recall", "precision"}: means},
    "val_frames", "val_frames_for_1pt"}}, "fusion": {task, methods: {m: {"ap_bev", "ap_3d"}:
    means}}}``. APs in percent (R40 @0.7; moderate for KITTI-protocol targets).
    ``val_frames_for_1pt``: evaluation frames at which the largest AP_3D bootstrap std of the
    task would be 1 point (std ~ 1 / sqrt(frames)).
    """
    from wlst.selftrain.benchmark_stats import mean_std, paired_difference, seed_table

    root = Path(root)
    out: dict[str, Any] = {"spec": json.loads(json.dumps(_spec_dict(spec))), "tasks": {}}
    for task in spec.tasks:
        methods = spec.methods_for(task)
        per_seed: dict[int, Mapping[str, Any]] = {}
        boots: dict[int, dict[str, Any]] = {}
        for seed in spec.seeds:
            run = run_dir_of(root, task, seed)
            p = run / "results.json"
            if p.exists():
                per_seed[seed] = json.loads(p.read_text())
                boots[seed] = _bootstrap_run(run, methods, spec)
        table = seed_table(per_seed, methods)
        means = {m: {k: table[m][k]["mean"] for k in ("ap_bev", "ap_3d")} for m in methods}
        so, orc = means.get("source_only"), means.get("oracle")
        frames = None
        for m in methods:
            row = table[m]
            for k, g in (("ap_bev", "closed_gap_bev"), ("ap_3d", "closed_gap_3d")):
                row[g] = _gap(means[m][k], so[k] if so else None, orc[k] if orc else None)
            per = {s: b.get(m) for s, b in boots.items()}
            # per seed: the bootstrap std and the AP re-scored from the files (== results.json's
            # up to the files' 4-decimal rounding)
            row["eval_noise_per_seed"] = {str(s): (None if v is None else {
                **{k: v[k]["std"] for k in ("ap_bev", "ap_3d")}, **{f"{k}_files": v[k]["ap"] for k in ("ap_bev", "ap_3d")}})
                for s, v in per.items()}
            have = [v for v in per.values() if v is not None]
            row["eval_noise"] = ({k: float(sum(v[k]["std"] for v in have) / len(have)) for k in ("ap_bev", "ap_3d")}
                                 if have else None)
            frames = frames or (have[0]["frames"] if have else None)
        paired: dict[str, Any] = {}
        if "wlst" in methods:
            for b in methods:
                if b == "wlst":
                    continue
                both = [s for s in sorted(per_seed) if "wlst" in per_seed[s]["methods"] and b in per_seed[s]["methods"]]
                paired[b] = {"seeds": both, **{k: paired_difference(
                    [per_seed[s]["methods"]["wlst"][k] for s in both],
                    [per_seed[s]["methods"][b][k] for s in both]) for k in ("ap_bev", "ap_3d")}}
        pl: dict[str, Any] = {}
        for src in sorted({k for r in per_seed.values() for k in r.get("pseudo_labels", {})}):
            rows = [r["pseudo_labels"][src] for r in per_seed.values() if src in r.get("pseudo_labels", {})]
            pl[src] = {k: mean_std([x[k] for x in rows if x.get(k) is not None])["mean"] for k in ("recall", "precision")}
        noise = [table[m]["eval_noise"]["ap_3d"] for m in methods if table[m]["eval_noise"]]
        out["tasks"][task] = {
            "name": BENCH_TASKS[task], "seeds": sorted(per_seed), "methods": table, "paired": paired,
            "pseudo_labels": pl, "val_frames": frames,
            "val_frames_for_1pt": (math.ceil(frames * max(noise) ** 2) if frames and noise else None),
        }
    if spec.fusion_task:
        t = out["tasks"][spec.fusion_task]["methods"]
        fm = [m for m in ("wlst",) + tuple(f"wlst_{f}" for f in spec.fusions) if m in t]
        out["fusion"] = {"task": spec.fusion_task,
                         "methods": {m: {k: t[m][k]["mean"] for k in ("ap_bev", "ap_3d")} for m in fm}}
    return out


def _spec_dict(spec: BenchmarkSpec) -> dict[str, Any]:
    from wlst.config import to_dict

    return to_dict(spec)
