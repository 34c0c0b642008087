#!/usr/bin/env python3
"""Consistency fusion: wlst's Rust kernel vs a straightforward Python/shapely implementation
of the same rules (tests/fusion/reference.py, the way the released code does it).

Workload (the issue's): one frame with 100 detector boxes, 30 autolabeler boxes and 30 2D
boxes in one KITTI-like camera; and a batch of such frames through
``consistency_fusion_batch`` (frames in parallel, GIL released).

Usage: python benches/bench_fusion.py [--frames 64] [--repeats 300]
Prints medians; never asserts timings.
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import sys
import time
from pathlib import Path
from types import ModuleType
from typing import Any, Callable

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _load(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(f"_bench_fusion_{name}", ROOT / "tests" / "fusion" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def make_frame(scenes: ModuleType, rng: np.random.Generator, n_det: int = 100, n_aut: int = 30, n_2d: int = 30) -> Any:
    """A front-camera frame with exactly ``n_det`` / ``n_aut`` / ``n_2d`` boxes."""
    from wlst.fusion import FusionInputs

    p, sizes = scenes.front_camera()
    while True:
        gt = scenes.cars(rng, 120, reach=60.0)
        gt = gt[(gt[:, 0] > 6) & (np.abs(gt[:, 1]) < gt[:, 0] * 0.8)]
        boxes2d, cam, src = scenes.label_2d(gt, p, sizes, rng)
        if len(boxes2d) >= n_2d:
            break
    boxes2d, cam, src = boxes2d[:n_2d], cam[:n_2d], src[:n_2d]
    aut = scenes.jitter(rng, gt[src[:n_aut]], 0.2, 0.05, 0.05)
    det = scenes.jitter(rng, gt[np.unique(src)], 0.25, 0.06, 0.08)
    det = np.concatenate([det, scenes.cars(rng, n_det - len(det), reach=60.0)])[:n_det]
    return FusionInputs(
        det, rng.uniform(0.3, 1.0, len(det)), aut, rng.uniform(0.3, 1.0, len(aut)), np.arange(len(aut)), boxes2d, cam, p, sizes
    )


def timeit(fn: Callable[[], object], repeats: int, budget_s: float = 20.0) -> float:
    """Median seconds of ``fn`` after one warm-up call."""
    fn()
    runs: list[float] = []
    t_end = time.perf_counter() + budget_s
    while len(runs) < repeats and (len(runs) < 3 or time.perf_counter() < t_end):
        t0 = time.perf_counter()
        fn()
        runs.append(time.perf_counter() - t0)
    return statistics.median(runs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=64, help="frames in the batch workload")
    ap.add_argument("--repeats", type=int, default=300)
    args = ap.parse_args()

    import wlst
    from wlst import _core
    from wlst.fusion import ConsistencyFusionConfig, consistency_fusion, consistency_fusion_batch

    ref, scenes = _load("reference"), _load("scenes")
    rng = np.random.default_rng(20260601)
    x = make_frame(scenes, rng)
    batch = [make_frame(scenes, rng) for _ in range(args.frames)]
    print(f"wlst {wlst.__version__} ({_core.build_profile}), threads {_core.get_num_threads()}")
    print(f"frame: {len(x.det_boxes)} det, {len(x.aut_boxes)} aut, {len(x.boxes2d)} 2D boxes, 1 camera")
    rows = []
    for name, cfg in (("paper", ConsistencyFusionConfig()), ("released", ConsistencyFusionConfig.released())):
        kw = cfg.kwargs()
        raw = x.as_tuple()
        t_core = timeit(lambda: _core.consistency_fusion(*raw, **kw), args.repeats)
        t_typed = timeit(lambda: consistency_fusion(x, cfg), args.repeats)
        t_ref = timeit(lambda: ref.fuse(*raw, **kw), 5, budget_s=30.0)
        t_batch = timeit(lambda: consistency_fusion_batch(batch, cfg), 20) / len(batch)
        n = len(consistency_fusion(x, cfg))
        assert n == len(ref.fuse(*raw, **kw).scores)  # same outcome (agreement is tested in tests/)
        rows.append((name, t_core, t_typed, t_batch, t_ref))
    print()
    print(f"{'rules':<9} {'wlst _core':>11} {'wlst typed':>11} {'batch/frame':>12} {'py+shapely':>11} {'speed-up':>9}")
    for name, t_core, t_typed, t_batch, t_ref in rows:
        print(
            f"{name:<9} {t_core * 1e3:>9.3f}ms {t_typed * 1e3:>9.3f}ms {t_batch * 1e3:>10.3f}ms "
            f"{t_ref * 1e3:>9.1f}ms {t_ref / t_core:>8.0f}x"
        )
    print("\n(medians; 'batch/frame' = consistency_fusion_batch over", len(batch), "frames / frames)")


if __name__ == "__main__":
    main()
