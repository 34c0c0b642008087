"""``wlst pretrain | selftrain | pseudo-label | compare | demo``: the framework's commands.

Every command works on a run directory (``--out``): it is created with the resolved config
(``config.json``) and continued with ``--resume`` (which also takes the config from it, so
``wlst selftrain --out runs/x --resume --method st3d`` runs another method on the same
pre-trained models). A run killed at any moment (``kill -9``) continues from its last
checkpoint with ``--resume``.

The experiment config comes from ``--config FILE`` (YAML or JSON: a ``configs/<task>/<profile>.yaml``
or another run's ``config.json``; ``--source`` / ``--target`` fill in its dataset folders), from
the run directory (``--resume``), or, with ``--source`` / ``--target`` alone, from the task's
config file ``configs/<task>/<profile>.yaml`` (``--profile paper`` by default, or ``cpu``; the
task from ``--task`` or from the formats) or a demo profile (``--profile tiny|quick|bench|bench-long|default``).
A ring-view target gets a 360-degree detector when the config's sees only the front
(:func:`~wlst.selftrain.methods.ring_view_detector`). ``--set key=value`` overrides any field
(``--set selftrain.epochs=10 --set detector.arch=centerpillars``); the effective config is
the run's ``config.json``.

Independent stages (pre-trainings, the oracle, methods whose pre-training is done) run side by
side in ``--jobs`` worker processes (default 2 x 1 thread on a CPU with >= 2 cores;
:mod:`wlst.selftrain.parallel`); results do not depend on ``--jobs`` at a fixed thread count.

Under ``torchrun --nproc-per-node N -m wlst selftrain ...`` detector training runs DDP and
pseudo-labelling is sharded over the ranks; rank 0 prints and writes (``--jobs`` is 1 there).

One command at a time per run directory: a command holds the run's lock
(:meth:`~wlst.selftrain.run_dir.RunDir.lock`) while it works; a second one started meanwhile
stops at once with an error naming the first one's PID.

Rounds are counted from 0 everywhere: round 0 is the first self-training round (its
pseudo-labels come from the pre-trained models), the log prints ``round 0 (last 2)``, the
files are ``round_000``, metrics records carry ``"round": 0`` and ``--round 0`` picks it.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

__all__ = ["register"]

logger = logging.getLogger(__name__)

_EXAMPLES = """examples:
  wlst demo --quick                                   # simulate, train, compare (minutes)
  wlst pretrain --source data/waymo --target data/kitti --out runs/w2k
  wlst selftrain --out runs/w2k --resume --method wlst --fusion nms
  torchrun --nproc-per-node 2 -m wlst selftrain --out runs/w2k --resume --method st3d
  wlst pseudo-label --out runs/w2k --resume --method wlst --round 2 --export-kitti runs/w2k/kitti
  wlst compare --out runs/w2k --resume --methods source_only,sn,st3d_sn,wlst,oracle
"""


def _common(p: argparse.ArgumentParser, out_default: str | None = None, data: bool = True) -> None:
    g = p.add_argument_group("run directory and config")
    g.add_argument("--out", default=out_default, required=out_default is None, metavar="DIR",
                   help="run directory" + (f" (default {out_default})" if out_default else ""))
    g.add_argument("--resume", action="store_true",
                   help="continue the run in --out (killed or finished) with its stored config.json")
    g.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides",
                   help="override a config field, e.g. --set selftrain.epochs=10 (repeatable)")
    if data:
        g.add_argument("--config", metavar="FILE",
                       help="experiment config, YAML or JSON (e.g. configs/waymo-kitti/cpu.yaml, a run's config.json)")
        g.add_argument("--profile", default=None, choices=("paper", "cpu", *DEMO_PROFILES),
                       help="settings when no --config: the task's configs/<task>/<profile>.yaml (paper, the "
                            f"default; cpu) or a demo profile ({', '.join(DEMO_PROFILES)})")
        g.add_argument("--task", default=None, metavar="TASK",
                       help="paper task of --profile paper|cpu: waymo-kitti, nuscenes-kitti, waymo-nuscenes "
                            "(default: from the formats)")
        g.add_argument("--source", metavar="DIR", help="source dataset folder (3D labels)")
        g.add_argument("--target", metavar="DIR", help="target dataset folder (2D labels used; 3D only to evaluate)")
        g.add_argument("--source-format", default=None, choices=("waymo", "kitti", "nuscenes"),
                       help="source layout: multi-camera Waymo-converter (default), KITTI, or nuScenes (info "
                            "JSON <root>/<split>.json or devkit tables)")
        g.add_argument("--target-format", default=None, choices=("waymo", "kitti", "nuscenes"),
                       help="target layout (default kitti)")
        g.add_argument("--protocol", default=None, choices=("kitti", "ring"),
                       help="target evaluation: KITTI (front-camera FoV, easy/moderate/hard) or ring view "
                            "(default: kitti for a KITTI target, else ring)")
    r = p.add_argument_group("execution")
    r.add_argument("--threads", type=int, default=None, metavar="N",
                   help="torch / wlst threads per process (with --jobs > 1: per worker; default the cores shared out)")
    r.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="worker processes running independent stages side by side (default: 2 on a CPU with >= 2 "
                        "cores, 1 with a GPU or under torchrun; 1 runs every stage in this process)")
    r.add_argument("--device", default=None, metavar="NAME",
                   help="auto (default: the first CUDA device when there is one, else the CPU), cpu, cuda or "
                        "cuda:N; sets WLST_DEVICE for the worker processes (torchrun ranks use cuda:LOCAL_RANK)")
    r.add_argument("--quiet", action="store_true", help="no progress bars")


def _jobs(args: argparse.Namespace) -> int:
    from wlst.selftrain.parallel import jobs_for

    return jobs_for(getattr(args, "jobs", None))


def _threads(args: argparse.Namespace) -> None:
    if args.threads is None:
        return
    if args.threads < 1:
        raise ValueError(f"--threads must be >= 1, got {args.threads}")
    import torch

    import wlst

    torch.set_num_threads(args.threads)
    setter = getattr(wlst, "set_num_threads", None)
    if setter is not None:
        setter(args.threads)


def _check_data(cfg: Any, where: str) -> None:
    """The config's dataset folders exist (``where`` names where they came from)."""
    from wlst.errors import ConfigError

    for key in ("source_root", "target_root"):
        d = getattr(cfg.data, key)
        if not Path(d).is_dir():
            raise ConfigError(f"{where}: data.{key} {d}: no such dataset folder")


def _with_data(d: dict[str, Any], args: argparse.Namespace, where: str) -> dict[str, Any]:
    """Config mapping ``d`` with the command line's datasets, formats and protocol filled in
    (the command line wins; the protocol follows the target format unless given)."""
    from wlst.errors import ConfigError

    d = dict(d)
    data = d.get("data", {})
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: data: expected a mapping, got {data!r}")
    data = dict(data)
    for flag, key, v in (("--source", "source_root", args.source), ("--target", "target_root", args.target)):
        if v:
            if not Path(v).is_dir():
                raise ConfigError(f"{flag} {v}: no such dataset folder")
            data[key] = str(Path(v).resolve())
        elif key not in data:
            raise ConfigError(f"{where}: missing config key(s): data.{key} (or give {flag} DIR)")
    from wlst.selftrain.config_files import simulated_format

    for flag, key, fmt in (("source", "source_root", args.source_format), ("target", "target_root", args.target_format)):
        sim = None if fmt else simulated_format(data[key])
        if fmt or sim:
            data[f"{flag}_format"] = fmt or sim
    if args.protocol:
        data["target_protocol"] = args.protocol
    elif args.target_format:
        data["target_protocol"] = "kitti" if args.target_format == "kitti" else "ring"
    elif "target_protocol" not in data and data.get("target_format") not in (None, "kitti"):
        data["target_protocol"] = "ring"
    d["data"] = data
    return d


def _profile_config(args: argparse.Namespace) -> tuple[dict[str, Any], str, tuple[str, ...]]:
    """The config mapping of ``--source/--target`` without ``--config``, where it came from and
    the demo profile's own overrides (applied after the task settings, before ``--set``)."""
    from wlst.config import to_dict
    from wlst.selftrain.config_files import TASKS, read_config_file, task_config, task_for_formats
    from wlst.selftrain.demo import PROFILES

    profile = args.profile or "paper"
    if profile in PROFILES:
        d = to_dict(PROFILES[profile].experiment)
        d["data"] = {k: v for k, v in d["data"].items() if k not in ("source_root", "target_root")}
        d["data"].update(source_format=args.source_format or "waymo", target_format=args.target_format or "kitti")
        return d, f"--profile {profile}", PROFILES[profile].overrides
    task = args.task
    if task is None:
        task = task_for_formats(args.source_format or "waymo", args.target_format or "kitti")
    path = task_config(task, profile)
    d = read_config_file(path)
    fmts = TASKS[task]
    d.setdefault("data", {})
    if isinstance(d["data"], dict):
        d["data"] = {"source_format": fmts[0], "target_format": fmts[1], **d["data"]}
    return d, f"--config {path}", ()


def _config(args: argparse.Namespace) -> Any:
    """The experiment config of a command (see the module docstring)."""
    from wlst.config import apply_overrides, from_dict
    from wlst.errors import ConfigError
    from wlst.selftrain.config_files import read_config_file
    from wlst.selftrain.methods import ExperimentConfig, ring_view_detector
    from wlst.selftrain.run_dir import RunDir
    from wlst.selftrain.task_config import resolve_config

    stored = Path(args.out) / "config.json"
    if args.task is not None and args.config:
        raise ConfigError("--task picks a configs/<task>/ file; give it or --config FILE, not both")
    profile = False  # the --source/--target path: a demo profile or the task's configs/ file
    profile_overrides: tuple[str, ...] = ()
    if args.config:
        where = f"--config {args.config}"
        d = _with_data(read_config_file(args.config), args, where)
    elif args.resume and stored.exists():
        where = str(stored)
        try:
            cfg = from_dict(ExperimentConfig, RunDir(args.out).config())
        except ConfigError as e:
            raise ConfigError(f"{where}: {e}") from None
        cfg = apply_overrides(cfg, args.overrides)
        _check_data(cfg, where)
        return cfg
    elif args.source and args.target:
        d, where, profile_overrides = _profile_config(args)
        d = _with_data(d, args, where)
        profile = True
    elif args.resume:
        raise ConfigError(f"--resume: {args.out} holds no run (config.json missing)")
    else:
        raise ConfigError("give the datasets (--source DIR --target DIR), a --config FILE, "
                          "or --resume an existing --out")
    try:
        cfg = from_dict(ExperimentConfig, d)
    except ConfigError as e:
        raise ConfigError(f"{where}: {e}") from None
    cfg = ring_view_detector(cfg)
    # the profile path gets its paper task's settings first (wlst.selftrain.task_config), then
    # --set on top; a --config FILE is taken as it is (its task_settings still names the task)
    resolve = profile and cfg.task_table is None
    cfg = resolve_config(cfg, [*profile_overrides, *args.overrides]) if resolve else apply_overrides(cfg, args.overrides)
    _check_data(cfg, where)
    return cfg


def _services(out: str | Path) -> None:
    """Progress lines to the console and to ``out/log.txt`` (rank 0; the others stay quiet)."""
    from wlst.selftrain.services import setup_run_logging
    from wlst.train import distributed as D

    if D.init_distributed().is_main:
        setup_run_logging(out)
    else:
        setup_run_logging(None, console=False)


@contextlib.contextmanager
def _run_lock(out: str) -> Iterator[None]:
    """Hold the lock of run directory ``out`` (rank 0 of a torchrun job holds it for all)."""
    from wlst.selftrain.run_dir import RunDir

    if int(os.environ.get("RANK", "0")) != 0:
        yield
        return
    with RunDir(out).lock():
        yield


def _command_config(args: argparse.Namespace, methods: tuple[str, ...] | None = None) -> Any:
    """:func:`_config` with the command's methods (checked before the run is touched)."""
    from dataclasses import replace

    cfg = _config(args)
    return cfg if methods is None else replace(cfg, methods=methods)


def _experiment(args: argparse.Namespace, cfg: Any) -> Any:
    """The command's :class:`Experiment`; call with the run's lock held (:func:`_run_lock`)."""
    from wlst.selftrain.framework import Experiment

    exp = Experiment(cfg, args.out, resume=args.resume, progress=not args.quiet)
    _services(args.out)
    return exp


def _device(args: argparse.Namespace) -> None:
    name = getattr(args, "device", None)
    if name is None:
        return
    from wlst.train import distributed as D

    try:
        D.default_device(name)
    except ValueError as e:
        raise ValueError(f"--{e}") from None
    os.environ[D.DEVICE_ENV] = name


def _prepare(args: argparse.Namespace) -> int:
    """Check the execution arguments before any work: device (checked, then set for this
    process and its workers), threads (set) and jobs (resolved)."""
    _device(args)
    _threads(args)
    return _jobs(args)


def _print_tables(exp: Any, results: dict[str, Any]) -> None:
    from wlst.selftrain.report import format_detail_table, format_pseudo_label_table, format_results_table

    if not exp.main:
        return
    logger.info("")
    logger.info(format_results_table(results, "R40 @0.7, moderate" if exp.cfg.data.target_protocol == "kitti"
                                     else "R40 @0.7, ring view"))
    detail = format_detail_table(results)
    if detail:
        logger.info("")
        logger.info(detail)
    pl = format_pseudo_label_table(results, exp.cfg.quality_iou)
    if pl:
        logger.info("")
        logger.info(pl)
    logger.info(f"\nrun directory: {exp.run.root}  (results.json, metrics.jsonl, log.txt, eval/, plots/)")


def _split(text: str) -> tuple[str, ...]:
    return tuple(t.strip() for t in text.split(",") if t.strip())


# ---------------------------------------------------------------------------------------
def _cmd_pretrain(args: argparse.Namespace) -> int:
    from wlst.errors import ConfigError

    what = _split(args.what)
    bad = [w for w in what if w not in ("plain", "ros", "sn", "autolabeler")]
    if bad or not what:
        raise ConfigError(f"--what: expected a comma list of plain, ros, sn, autolabeler; got {args.what!r}")
    _prepare(args)
    cfg = _command_config(args, methods=())
    with _run_lock(args.out):
        exp = _experiment(args, cfg)
        for w in what:
            path = exp.pretrained_autolabeler() if w == "autolabeler" else exp.pretrained_detector(w)
            if exp.main:
                logger.info(f"pre-trained {w}: {path}")
    return 0


def _cmd_selftrain(args: argparse.Namespace) -> int:
    from wlst.selftrain.methods import method_for

    name = method_for(args.method, args.fusion)
    jobs = _prepare(args)
    cfg = _command_config(args, methods=(name,))
    with _run_lock(args.out):
        exp = _experiment(args, cfg)
        results = exp.run_all(jobs=jobs, threads=args.threads)
    _print_tables(exp, results)
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    from wlst.selftrain.methods import method_for

    methods = tuple(method_for(m) for m in _split(args.methods))
    if not methods:
        raise ValueError("--methods: give at least one method")
    jobs = _prepare(args)
    cfg = _command_config(args, methods=methods)
    with _run_lock(args.out):
        exp = _experiment(args, cfg)
        results = exp.run_all(jobs=jobs, threads=args.threads)
    _print_tables(exp, results)
    return 0


def _cmd_pseudo_label(args: argparse.Namespace) -> int:
    from wlst.errors import ConfigError
    from wlst.selftrain.methods import method_for
    from wlst.selftrain.store import PseudoLabelStore

    name = method_for(args.method, args.fusion)
    if args.round is not None and args.round < 0:
        raise ConfigError(f"--round: rounds are counted from 0, got {args.round}")
    if args.export_kitti and Path(args.export_kitti).exists() and not Path(args.export_kitti).is_dir():
        raise ConfigError(f"--export-kitti {args.export_kitti}: exists and is not a folder")
    _prepare(args)
    cfg = _command_config(args, methods=())
    with _run_lock(args.out):
        exp = _experiment(args, cfg)
        if args.round is None:
            store = exp.pseudo_label_pretrained(name)
            shown, rnd = f"pretrained_{name}", 0
        else:
            store = PseudoLabelStore(exp.run.pseudo_labels / name)
            if args.round not in store.rounds():
                raise ConfigError(f"{store.root}: no round {args.round} (rounds on disk, counted from 0: "
                                  f"{store.rounds() or 'none'}); run `wlst selftrain --out {args.out} --resume "
                                  f"--method {args.method}` first")
            shown, rnd = name, args.round
        if not exp.main:
            return 0
        _report_pseudo_labels(exp, args, store, shown, rnd)
    return 0


def _report_pseudo_labels(exp: Any, args: argparse.Namespace, store: Any, shown: str, rnd: int) -> None:
    """Print one stored pseudo-label round (positives and ignore boxes counted apart), its
    quality table, and export it with ``--export-kitti``."""
    from wlst.selftrain.report import format_pseudo_label_table
    from wlst.selftrain.results import pseudo_label_row
    from wlst.selftrain.store import export_kitti

    plset = store.load(rnd)
    n_ign = sum(int(lab.ignore.sum()) for _, lab in plset)
    ign = f" (+ {n_ign} ignore boxes)" if n_ign else ""
    logger.info(f"pseudo-labels {shown} round {rnd}: {plset.num_boxes - n_ign} boxes{ign} on {len(plset)} frames "
          f"-> {store.path(rnd)}")
    pl = {r["source"]: pseudo_label_row(r) for r in exp.run.metrics()
          if r.get("kind") == "pseudo_labels" and r.get("method") == shown and int(r["round"]) == rnd}
    table = format_pseudo_label_table({"pseudo_labels": pl}, exp.cfg.quality_iou)
    if table:
        logger.info(table)
    if args.export_kitti:
        out = export_kitti(plset, exp.data.target_train(), args.export_kitti)
        logger.info(f"KITTI label files: {out}")


def _cmd_demo(args: argparse.Namespace) -> int:
    import time

    from wlst.selftrain.demo import PROFILES, run_demo
    from wlst.selftrain.methods import method_for
    from wlst.selftrain.report import format_detail_table, format_pseudo_label_table, format_results_table
    from wlst.train import distributed as D

    name = "tiny" if args.tiny else "quick" if args.quick else args.profile
    profile = PROFILES[name]
    if args.task is not None:
        from dataclasses import replace

        profile = replace(profile, task=_DEMO_TASKS[args.task])
    methods = tuple(method_for(m) for m in _split(args.methods)) if args.methods else None
    if methods is not None and not methods:
        raise ValueError("--methods: give at least one method")
    jobs = _prepare(args)
    main = D.init_distributed().is_main
    _services(args.out)
    t0 = time.perf_counter()
    results = run_demo(profile, args.out, resume=args.resume, overrides=args.overrides, methods=methods,
                       progress=not args.quiet, jobs=jobs, threads=args.threads)
    if main:
        logger.info("")
        logger.info(format_results_table(results))
        detail = format_detail_table(results)
        if detail:
            logger.info("")
            logger.info(detail)
        pl = format_pseudo_label_table(results)
        if pl:
            logger.info("")
            logger.info(pl)
        logger.info(f"\n{profile.name} demo: {time.perf_counter() - t0:.0f} s; results in {Path(args.out) / 'results.json'}, "
              f"plots in {Path(args.out) / 'plots'}")
    return 0


def _cmd_benchmark(args: argparse.Namespace) -> int:
    from wlst.selftrain.benchmark import BenchmarkSpec, parse_seeds, run_benchmark
    from wlst.selftrain.benchmark_report import format_markdown
    from wlst.selftrain.names import FUSIONS

    fusions = _split(args.fusions) if args.fusions is not None else (FUSIONS[1:4] if args.fusion_task else ())
    spec = BenchmarkSpec(tasks=_split(args.tasks), methods=_split(args.methods), seeds=parse_seeds(args.seeds),
                         profile=args.profile, vary=args.vary, fusion_task=args.fusion_task or "",
                         fusions=tuple(fusions), overrides=tuple(args.overrides),
                         val_frames=args.val_frames if args.val_frames is not None else _BENCH_VAL_FRAMES.get(args.profile, 0),
                         bootstrap=args.bootstrap)
    jobs = _prepare(args)
    _services(args.out)
    res = run_benchmark(spec, args.out, resume=args.resume, jobs=jobs, threads=args.threads, progress=not args.quiet)
    logger.info("")
    logger.info(format_markdown(res))
    logger.info(f"benchmark directory: {args.out}  (benchmark_results.json, benchmark.md, runs/<task>/seed<k>/)")
    return 0


#: ``wlst benchmark --val-frames`` default per profile: measured AP_3D bootstrap std 6.5-6.8 on 20
#: kitti_like evaluation frames (quick profile, AP_3D 18-25), so ~20 x 6.8^2 = 925 frames for 1 point.
_BENCH_VAL_FRAMES = {"full": 900}


#: The names of :data:`wlst.selftrain.demo.PROFILES` (spelt out here so that building the parser
#: does not import torch; ``tests/selftrain/test_demo_profile.py`` checks they agree).
DEMO_PROFILES = ("tiny", "quick", "bench", "bench-long", "full")

#: ``wlst demo``'s profile when none is named (:data:`wlst.selftrain.demo.DEFAULT`'s name).
DEMO_DEFAULT_PROFILE = "bench-long"

#: ``wlst demo --task``: the simulated analogues of the paper's tasks (``wlst.sim.config.TASKS``).
_DEMO_TASKS = {"waymo-kitti": "waymo_like->kitti_like", "waymo-nuscenes": "waymo_like->nuscenes_like",
               "nuscenes-kitti": "nuscenes_like->kitti_like"}


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``pretrain``, ``selftrain``, ``pseudo-label``, ``compare``, ``demo`` and ``benchmark``."""
    from wlst.selftrain.names import ALL_METHODS, FUSIONS, METHOD_NAMES, SELFTRAIN_METHODS

    fmt = argparse.RawDescriptionHelpFormatter
    p = sub.add_parser("pretrain", help="pre-train the detector (ROS / SN) and the autolabeler on the source",
                       description="Pre-train on the labelled source: the detector with random object scaling "
                                   "(ros) and/or statistical normalisation (sn), and the autolabeler.",
                       epilog=_EXAMPLES, formatter_class=fmt)
    p.add_argument("--what", default="plain,ros,sn,autolabeler",
                   help="comma list of plain (Source Only's), ros, sn, autolabeler (default all)")
    _common(p)
    p.set_defaults(func=_cmd_pretrain)

    p = sub.add_parser("selftrain", help="run one method (WLST, ST3D, ...) on the target",
                       description="Adapt to the weakly-labelled target with one method (its pre-training is run "
                                   "first if missing), evaluate it and print its row of the table.",
                       epilog=_EXAMPLES, formatter_class=fmt)
    p.add_argument("--method", default="wlst", choices=list(METHOD_NAMES), help="method (default wlst)")
    p.add_argument("--fusion", default=None, choices=list(FUSIONS),
                   help="WLST's fusion for the ablation (default consistency)")
    _common(p)
    p.set_defaults(func=_cmd_selftrain)

    p = sub.add_parser("pseudo-label", help="generate, score and export pseudo-labels",
                       description="Without --round: pseudo-label the target with the pre-trained models (detector, "
                                   "autolabeler and fused sets, the paper's pseudo-label analysis). With --round N: "
                                   "the N-th round of a self-training run. Prints recall / precision @0.7 and "
                                   "optionally writes KITTI label files.",
                       epilog=_EXAMPLES, formatter_class=fmt)
    p.add_argument("--method", default="wlst", choices=list(SELFTRAIN_METHODS),
                   help="whose pseudo-labels (default wlst)")
    p.add_argument("--fusion", default=None, choices=list(FUSIONS), help="WLST's fusion (default consistency)")
    p.add_argument("--round", type=int, default=None, metavar="N",
                   help="a stored self-training round, counted from 0 as in the log and the round_XXX files "
                        "(0: the first round, pseudo-labelled by the pre-trained models)")
    p.add_argument("--export-kitti", default=None, metavar="DIR", help="write <frame>.txt KITTI labels to DIR")
    _common(p)
    p.set_defaults(func=_cmd_pseudo_label)

    p = sub.add_parser("compare", help="run several methods on one task and print the paper-style table",
                       description="Run methods on one task (shared pre-training) and print AP_BEV / AP_3D "
                                   "@0.7 (R40, moderate) with the closed gap, and the pseudo-label quality table.",
                       epilog=_EXAMPLES, formatter_class=fmt)
    p.add_argument("--methods", default=",".join(ALL_METHODS),
                   help=f"comma list (default {','.join(ALL_METHODS)}); also: "
                        f"{', '.join(m for m in METHOD_NAMES if m not in ALL_METHODS)}")
    _common(p)
    p.set_defaults(func=_cmd_compare)

    p = sub.add_parser("demo", help="simulate waymo_like -> kitti_like and run the whole comparison",
                       description="Simulate the waymo_like -> kitti_like task, pre-train (shared), run Source Only, "
                                   "SN, ST3D, ST3D (w/ SN), WLST and Oracle, print the results table with the closed "
                                   "gap and the pseudo-label quality table, write DIR/results.json and plots. "
                                   "Default (--profile bench-long): about 10 minutes on a 2-core CPU; --quick: a few "
                                   "minutes; --profile full: the calibrated scenes at full size, over half an hour.",
                       formatter_class=fmt)
    size = p.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_true", help="the quick profile (a few minutes)")
    size.add_argument("--tiny", action="store_true", help="the CI smoke profile (about a minute; numbers are noise)")
    size.add_argument("--profile", default=DEMO_DEFAULT_PROFILE, choices=DEMO_PROFILES,
                      help="profile by name (default bench-long: the quick profile's scenes with 24 pre-training "
                           "and 10 self-training epochs; bench: 16 and 2; full: 250 source frames of the "
                           "calibrated scenes at the paper's range)")
    p.add_argument("--methods", default=None, help="comma list of methods (default: all six)")
    p.add_argument("--task", default=None, choices=list(_DEMO_TASKS),
                   help="simulated task (default waymo-kitti; waymo-nuscenes is scored ring-view)")
    _common(p, out_default="runs/demo", data=False)
    p.set_defaults(func=_cmd_demo)

    p = sub.add_parser("benchmark", help="tasks x methods x seeds in one resumable run directory",
                       description="Run every method on every simulated task for every seed (one run directory per "
                                   "task and seed under DIR/runs), then write DIR/benchmark_results.json and "
                                   "DIR/benchmark.md: mean ± std over seeds of AP_BEV / AP_3D @0.7, closed gap of "
                                   "the means, WLST - baseline paired by seed with a 95 % t-interval, the bootstrap "
                                   "evaluation noise, the fusion and pseudo-label tables. Killed at any point, it "
                                   "continues with --resume.", formatter_class=fmt)
    p.add_argument("--tasks", default=",".join(_DEMO_TASKS), help=f"comma list of {', '.join(_DEMO_TASKS)} (default all)")
    p.add_argument("--methods", default=",".join(ALL_METHODS), help=f"comma list (default {','.join(ALL_METHODS)})")
    p.add_argument("--seeds", default="0,1,2", help="comma list of seeds (default 0,1,2)")
    p.add_argument("--vary", default="train", choices=("train", "data", "both"),
                   help="what the seeds vary: training (one simulation per task; default), simulation, or both")
    p.add_argument("--fusion-task", default=None, choices=list(_DEMO_TASKS),
                   help="also run WLST's fusion variants on this task (the fusion-strategy table)")
    p.add_argument("--fusions", default=None,
                   help=f"comma list of fusions for --fusion-task (default {','.join(FUSIONS[1:4])})")
    p.add_argument("--val-frames", type=int, default=None, metavar="N",
                   help="evaluation frames per target (default: 900 with --profile full, where the AP_3D "
                        "bootstrap std is about 1 point; the profile's own with quick, bench and bench-long (120) and "
                        "tiny (3))")
    p.add_argument("--bootstrap", type=int, default=200, metavar="N",
                   help="bootstrap resamples of the evaluation frames (default 200; 0: none)")
    p.add_argument("--profile", default="bench", choices=DEMO_PROFILES,
                   help="demo profile of every sub-run (default bench: the quick profile with 16 pre-training "
                        "epochs, whose detectors are trained enough to compare)")
    _common(p, out_default=None, data=False)
    p.set_defaults(func=_cmd_benchmark)
