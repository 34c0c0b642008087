#!/usr/bin/env python3
"""The simulator's speed: LiDAR scans against peers, frames per second written.

A. Scan: a 64-beam x 2048-azimuth scan (131,072 rays, KITTI-like HDL-64E elevations) of a
   street with 30 cars (body, cabin, 4 wheels each), 40 poles and 2 walls on a flat ground,
   timed for

   * ``wlst lidar_scan`` (sensor-centred fan, ground first), one thread and all threads;
   * ``wlst cast_rays`` (the general BVH query) on the same rays, one thread;
   * numpy brute force (every ray against every box, slab test, chunked), one core;
   * Open3D's Embree ``RaycastingScene`` on the boxes triangulated (12 triangles each) and
     the ground as two triangles, ``nthreads=1`` — when ``open3d`` imports;

   and once more for ``wlst lidar_scan`` on the rough, sloped ground the presets use.
   ``agree``: rays whose hit/miss differs from wlst, and the max |t - t_wlst| over common
   hits (float32 Embree vs float64 wlst).

B. Frames: ``simulate_frame`` per preset (scene + LiDAR + every camera), and
   ``write_dataset`` of ``--frames`` kitti_like frames: frames/s and the time for 500.

    python benches/bench_sim.py [--quick] [--frames N] [--json out.json]

Timings are medians of repeated runs (``peers.timeit``) on whatever the machine gives, and
``cpu`` is the mean process CPU time per call (all threads): this machine has 2 cores shared
with other jobs, so wall medians can be several times the CPU time of a quiet run.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

_REPO = Path(__file__).resolve().parents[1]
_SHARED = Path(os.environ.get("WLST_SHARED", _REPO.parent / "shared"))
sys.path.insert(0, str(_SHARED / "bench"))

import peers  # noqa: E402  (pins BLAS threads before numpy is imported)
import numpy as np  # noqa: E402

import wlst  # noqa: E402
from wlst._core import SimScene  # noqa: E402
from wlst.sim import KITTI_LIKE, PRESETS, simulate_frame, write_dataset  # noqa: E402
from wlst.sim.scene import object_parts  # noqa: E402


def street(rng: np.random.Generator, cars: int = 30) -> tuple[np.ndarray, np.ndarray]:
    """``(parts (P, 7), owner (P,))`` of the benchmark street (world frame, ground z = 0)."""
    parts, owner = [], []
    k = 0

    def add(name: str, x: float, y: float, yaw: float, size: tuple[float, float, float]) -> None:
        nonlocal k
        local, _ = object_parts(name, size, rng)
        c, s = np.cos(yaw), np.sin(yaw)
        for p in local:
            parts.append([x + c * p[0] - s * p[1], y + s * p[0] + c * p[1], p[2], p[3], p[4], p[5], yaw])
            owner.append(k)
        k += 1

    xs = np.linspace(-60, 60, cars)
    for i, x in enumerate(xs):
        y = (5.5 if i % 3 == 0 else (-5.5 if i % 3 == 1 else 1.75 * np.sign(x)))
        if abs(x) < 4 and abs(y) < 3:
            x += 6.0
        add("Car", float(x + rng.uniform(-1, 1)), float(y + rng.normal(0, 0.2)), float(rng.normal(0, 0.05) + (np.pi if y > 0 else 0)),
            (float(rng.normal(4.2, 0.3)), float(rng.normal(1.8, 0.1)), float(rng.normal(1.55, 0.1))))
    for x in np.linspace(-70, 70, 20):
        for y in (8.5, -8.5):
            add("Pole", float(x), y, 0.0, (0.22, 0.22, 6.0))
    for y in (12.0, -12.0):
        add("Wall", 0.0, y, 0.0, (160.0, 0.3, 3.0))
    return np.asarray(parts, np.float64), np.asarray(owner, np.int64)


def build(parts: np.ndarray, owner: np.ndarray, rough: bool, rng: np.random.Generator) -> SimScene:
    n = 201
    h = rng.normal(0, 0.012, (n, n)) if rough else np.zeros((n, n))
    slope = (0.01, -0.005) if rough else (0.0, 0.0)
    return SimScene(parts, owner, np.full(len(parts), 0.5), np.full((len(parts), 3), 0.5), h, (-100.0, -100.0), 1.0, slope)


def rays(origin: np.ndarray, el_deg: np.ndarray, steps: int) -> np.ndarray:
    az = 2 * np.pi * np.arange(steps) / steps
    e = np.radians(el_deg)[:, None]
    return np.stack([np.cos(e) * np.cos(az), np.cos(e) * np.sin(az), np.broadcast_to(np.sin(e), (len(el_deg), steps))], -1).reshape(-1, 3)


def numpy_cast(o: np.ndarray, d: np.ndarray, boxes: np.ndarray, max_t: float, chunk: int = 4096) -> np.ndarray:
    """Brute force: nearest of every box (slab test in the box frame) and the plane z = 0."""
    c, s = np.cos(boxes[:, 6]), np.sin(boxes[:, 6])
    h = boxes[:, 3:6] / 2
    lo_xy = np.stack([c * (o[0] - boxes[:, 0]) + s * (o[1] - boxes[:, 1]), -s * (o[0] - boxes[:, 0]) + c * (o[1] - boxes[:, 1]), o[2] - boxes[:, 2]], 1)
    out = np.full(len(d), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        tg = np.where(d[:, 2] < 0, -o[2] / d[:, 2], np.inf)
        for a in range(0, len(d), chunk):
            dd = d[a : a + chunk]
            ld = np.stack([dd[:, None, 0] * c + dd[:, None, 1] * s, -dd[:, None, 0] * s + dd[:, None, 1] * c,
                           np.broadcast_to(dd[:, None, 2], (len(dd), len(boxes)))], -1)
            t1 = (-h - lo_xy) / ld
            t2 = (h - lo_xy) / ld
            tmin = np.nanmax(np.minimum(t1, t2), -1)
            tmax = np.nanmin(np.maximum(t1, t2), -1)
            t = np.where((tmin <= tmax) & (tmin > 0), tmin, np.inf).min(1)
            out[a : a + chunk] = np.minimum(t, tg[a : a + chunk])
    out[out > max_t] = np.inf
    return out


def open3d_scene(boxes: np.ndarray) -> Any:
    import open3d as o3d
    from wlst.boxes import box_corners

    corners = box_corners(boxes).reshape(-1, 3)
    quads = [(0, 1, 2, 3), (4, 7, 6, 5), (0, 4, 5, 1), (1, 5, 6, 2), (2, 6, 7, 3), (3, 7, 4, 0)]
    tri = []
    for b in range(len(boxes)):
        for q in quads:
            a, bb, cc, dd = (b * 8 + i for i in q)
            tri += [(a, bb, cc), (a, cc, dd)]
    verts = np.concatenate([corners, [[-1e3, -1e3, 0], [1e3, -1e3, 0], [1e3, 1e3, 0], [-1e3, 1e3, 0]]])
    g = len(corners)
    tri += [(g, g + 1, g + 2), (g, g + 2, g + 3)]
    sc = o3d.t.geometry.RaycastingScene()
    sc.add_triangles(o3d.core.Tensor(verts.astype(np.float32)), o3d.core.Tensor(np.asarray(tri, np.uint32)))
    return sc


def agree(t: np.ndarray, ref: np.ndarray) -> str:
    a, b = np.isfinite(t), np.isfinite(ref)
    both = a & b
    diff = float(np.abs(t[both] - ref[both]).max()) if both.any() else 0.0
    return f"hit/miss differ {int((a != b).sum())}, max|dt| {diff:.1e} m"


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--frames", type=int, default=100, help="kitti_like frames to write in part B")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    budget = 2.0 if args.quick else 8.0
    rows: list[dict[str, Any]] = []

    cpu_last = [0.0]

    def timed(fn: Any, *a: Any, **kw: Any) -> tuple[Any, list[float]]:
        """``peers.timeit`` plus the mean process CPU time per call (all threads)."""
        c0 = time.process_time()
        res, times = peers.timeit(fn, *a, **kw)
        cpu_last[0] = (time.process_time() - c0) / (len(times) + 1) * 1e3  # + the warm-up call
        return res, times

    def row(part: str, case: str, impl: str, ms: float, note: str = "", cpu: bool = True) -> None:
        c = cpu_last[0] if cpu else float("nan")
        rows.append({"part": part, "case": case, "impl": impl, "median_ms": ms, "cpu_ms": c, "note": note})
        print(f"  {part} {case:22s} {impl:44s} {ms:9.2f} ms  cpu {c:9.2f} ms  {note}", flush=True)

    rng = np.random.default_rng(peers.SEED)
    parts, owner = street(rng)
    lid = KITTI_LIKE.lidar
    el = lid.elevations()
    origin = np.array([0.0, 0.0, lid.mount_height])
    d = rays(origin, el, lid.azimuth_steps)
    o = np.broadcast_to(origin, d.shape).copy()
    flat = build(parts, owner, False, rng)
    rough = build(parts, owner, True, rng)
    print(f"A. scan: {len(d)} rays, {owner.max() + 1} objects ({30} cars), {len(parts)} boxes; wlst threads: {wlst.get_num_threads()}")

    def scan(sc: SimScene) -> Any:
        return sc.lidar_scan(origin, el, lid.azimuth_steps, max_range=lid.max_range, min_range=0.0)

    n_all = wlst.get_num_threads()
    wlst.set_num_threads(1)
    (pts, obj, _), times = timed(scan, flat, budget=budget)
    row("A", "flat ground", "wlst lidar_scan (fan), 1 thread", float(np.median(times)) * 1e3, f"{len(pts)} returns")
    # lidar_scan drops misses: per-ray distances for the agreement checks come from cast_rays.
    (t_ours, _, _), ms_bvh = timed(flat.cast_rays, o, d, lid.max_range, budget=budget)
    row("A", "flat ground", "wlst cast_rays (BVH), 1 thread", float(np.median(ms_bvh)) * 1e3,
        f"returns agree: {int(np.isfinite(t_ours).sum()) == len(pts)}")
    wlst.set_num_threads(n_all)
    _, times = timed(scan, flat, budget=budget)
    row("A", "flat ground", f"wlst lidar_scan (fan), {n_all} threads", float(np.median(times)) * 1e3)
    wlst.set_num_threads(1)
    _, times = timed(scan, rough, budget=budget)
    row("A", "rough sloped ground", "wlst lidar_scan (fan), 1 thread", float(np.median(times)) * 1e3)
    t_np, times = timed(numpy_cast, origin, d, parts, lid.max_range, budget=budget, min_runs=1, max_runs=3)
    row("A", "flat ground", "numpy brute force (slabs), 1 core", float(np.median(times)) * 1e3, agree(t_np, t_ours))
    try:
        import open3d as o3d

        sc = open3d_scene(parts)
        r = o3d.core.Tensor(np.concatenate([o, d], 1).astype(np.float32))

        def o3d_cast() -> np.ndarray:
            t = sc.cast_rays(r, nthreads=1)["t_hit"].numpy().astype(np.float64)
            t[t > lid.max_range] = np.inf
            return t

        t_o3d, times = timed(o3d_cast, budget=budget)
        row("A", "flat ground", f"Open3D {o3d.__version__} Embree, 1 thread", float(np.median(times)) * 1e3, agree(t_o3d, t_ours))
    except ImportError:
        print("  (open3d not installed: `pip install open3d-cpu` adds the Embree row)")
    wlst.set_num_threads(n_all)

    print(f"B. frames (wlst threads: {n_all})")
    for p in PRESETS:
        i = iter(range(10**6))
        _, times = timed(lambda: simulate_frame(p, 0, next(i)), budget=budget, min_runs=3)
        row("B", p.name, "simulate_frame (scene + LiDAR + cameras)", float(np.median(times)) * 1e3)
    with tempfile.TemporaryDirectory() as tmp:
        c0, t0 = time.process_time(), time.perf_counter()
        info = write_dataset(Path(tmp) / "k", KITTI_LIKE, args.frames, seed=1)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    fps = args.frames / wall
    cpu_last[0] = cpu * 1e3 / args.frames
    row("B", f"kitti_like x{args.frames}", "write_dataset (per frame)", wall * 1e3 / args.frames,
        f"{fps:.1f} frames/s, 500 frames ~ {500 / fps:.0f} s wall, {500 * cpu / args.frames:.0f} CPU-s; "
        f"{info.points / args.frames:.0f} points/frame")
    if args.json:
        args.json.write_text(json.dumps({"rows": rows, "threads": n_all}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
