#!/usr/bin/env python3
"""wlst's geometry kernels against the peers, on the very same data, in one run.

The workloads and the peers come from ``../shared/bench/peers.py`` (``make_w1``,
``make_w3``, ``make_scene``; shapely 2 brute force and STRtree, spconv's CPU box ops when
``pip install spconv`` worked, numpy, scipy). Every row is timed with ``peers.timeit``
(one warm-up, then the median of repeated calls). Peers run on one core (BLAS pinned, as
``peers.py`` does); wlst uses its own pool (``WLST_NUM_THREADS`` / all cores, printed).

Columns: median ms, ``ratio`` = fastest peer's median / ours (> 1: wlst is faster), and the
agreement with the float64 reference (max |wlst - shapely| for IoU matrices; for NMS,
points and frustums the differences in kept indices / labels / points).

    python benches/bench_geometry.py [--quick] [--only W1,W3] [--json out.json]

W4 (``frustum_points``) and W5 (``hull_box_iou``) rows appear when the extension has them.
W7 (``affine_points``, the map every reader and world augmentation applies to a scan) is
measured against numpy's float64 column expression (what ``wlst.data.points`` computed
before; bit-for-bit the same values) and the BLAS matmul most KITTI loaders use.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any, Callable

_REPO = Path(__file__).resolve().parents[1]
_SHARED = Path(os.environ.get("WLST_SHARED", _REPO.parent / "shared"))
sys.path.insert(0, str(_SHARED / "bench"))

import peers  # noqa: E402  (pins BLAS threads before numpy is imported)
import numpy as np  # noqa: E402

import wlst  # noqa: E402

# The issue's fastest-peer medians on this 2-core machine and the speed-up targets.
ISSUE = {
    "W1 sparse-1000": (82.0, 40.0, "spconv"),
    "W2 sparse-1000": (54.0, 27.0, "spconv"),
    "W3 5000@0.7": (920.0, 180.0, "shapely STRtree"),
    "W4 120k/30": (2.8, 7.0, "numpy fused f32"),
    "W5 100x30": (7.1, 50.0, "shapely"),
    "W6 120k/50": (27.0, 18.0, "numpy"),
}


class Table:
    def __init__(self, budget: float) -> None:
        self.rows: list[dict[str, Any]] = []
        self.budget = budget

    def time(self, fn: Callable[..., Any], *args: Any, min_runs: int = 5) -> tuple[Any, float]:
        res, times = peers.timeit(fn, *args, budget=self.budget, min_runs=min_runs)
        return res, float(np.median(times)) * 1e3

    def add(self, work: str, case: str, impl: str, ms: float, agree: str = "", ours: bool = False) -> None:
        self.rows.append({"workload": work, "case": case, "impl": impl, "median_ms": ms, "agree": agree, "ours": ours})
        print(f"  {work} {case:12s} {impl:40s} {ms:10.3f} ms  {agree}", flush=True)

    def summary(self) -> list[dict[str, Any]]:
        out = []
        for key in dict.fromkeys((r["workload"], r["case"]) for r in self.rows):
            rows = [r for r in self.rows if (r["workload"], r["case"]) == key]
            ours = [r for r in rows if r["ours"]]
            them = [r for r in rows if not r["ours"]]
            if not ours or not them:
                continue
            best = min(them, key=lambda r: r["median_ms"])
            for o in ours:
                out.append({"workload": key[0], "case": key[1], "ours": o["impl"], "ours_ms": o["median_ms"],
                            "peer": best["impl"], "peer_ms": best["median_ms"],
                            "ratio": best["median_ms"] / o["median_ms"], "agree": o["agree"]})
        return out


def max_abs(x: np.ndarray, ref: np.ndarray) -> str:
    return f"max|d|={np.abs(np.asarray(x, np.float64) - ref).max():.1e}"


def bench_w1_w2(t: Table, quick: bool, only: set[str] | None) -> None:
    cases = [("sparse-200", "sparse", 200), ("dense-500", "dense", 500)]
    if not quick:
        cases.insert(1, ("sparse-1000", "sparse", 1000))
    for case, kind, n in cases:
        a, b = peers.make_w1(kind, n)
        for work, ours_fn, kind3, brute, strtree, spc in (
            ("W1", wlst.iou_bev, "bev", peers.w1_shapely_brute, peers.w1_shapely_strtree, peers.w1_spconv),
            ("W2", wlst.iou_3d, "3d", peers.w2_shapely_brute, peers.w2_shapely_strtree, peers.w2_spconv),
        ):
            if only and work not in only:
                continue
            ref, ms = t.time(brute, a, b, min_runs=3)
            t.add(work, case, "shapely brute f64 (reference)", ms)
            r, ms = t.time(strtree, a, b)
            t.add(work, case, "shapely STRtree", ms, max_abs(r, ref))
            if peers.have_spconv():
                r, ms = t.time(spc, a, b)
                t.add(work, case, "spconv BoxOps f64 (+standup)", ms, max_abs(r, ref))
            r, ms = t.time(ours_fn, a, b)
            t.add(work, case, f"wlst {ours_fn.__name__} (dense f32)", ms, max_abs(r, ref), ours=True)
            (ri, ci, v), ms = t.time(wlst.iou_sparse_pairs, a, b, kind3)
            dense = np.zeros(ref.shape)
            dense[ri, ci] = v
            t.add(work, case, f"wlst iou_sparse_pairs({kind3!r})", ms, max_abs(dense, ref), ours=True)


def keep_diff(x: np.ndarray, ref: np.ndarray) -> str:
    c = peers.cmp_keep(x, ref)
    return f"kept {c['n_keep']}/{c['n_keep_ref']}, +{c['only_here']} -{c['only_ref']}, same order: {c['same_order']}"


def bench_w3(t: Table, quick: bool) -> None:
    n = 1000 if quick else 5000
    boxes, scores = peers.make_w3()
    boxes, scores = boxes[:n], scores[:n]
    case = f"{n}@0.7"
    ref, ms = t.time(peers.w3_shapely_greedy, boxes, scores, min_runs=3)
    t.add("W3", case, "shapely greedy f64 (reference)", ms)
    r, ms = t.time(peers.w3_shapely_strtree, boxes, scores)
    t.add("W3", case, "shapely STRtree greedy", ms, keep_diff(r, ref))
    if peers.have_spconv():
        r, ms = t.time(peers.w3_spconv, boxes, scores, min_runs=3)
        t.add("W3", case, "spconv rotate_nms f64 (IoU >= thr)", ms, keep_diff(r, ref))
    r, ms = t.time(wlst.nms_bev, boxes, scores, 0.7)
    t.add("W3", case, "wlst nms_bev", ms, keep_diff(r, ref), ours=True)


def bench_w4(t: Table, scene: dict[str, np.ndarray]) -> None:
    if not hasattr(wlst._core, "frustum_points"):
        print("  W4 skipped: wlst._core has no frustum_points yet")
        return
    pts, b2 = scene["points"], scene["boxes2d"]
    m = peers.velo_to_image_matrix()
    ref, ms = t.time(peers.w4_numpy_chain, pts, b2)
    t.add("W4", "120k/30", "numpy chain f64 (reference)", ms)
    for name, fn in (("numpy fused 3x4 f32", peers.w4_numpy_fused32), ("numpy f64 + FOV prefilter", peers.w4_numpy_fov_prefilter)):
        r, ms = t.time(fn, pts, b2)
        c = peers.cmp_index_lists(r, ref)
        t.add("W4", "120k/30", name, ms, f"sym diff {c['sym_diff_points']}/{c['ref_points']} points")
    (off, idx), ms = t.time(getattr(wlst._core, "frustum_points"), pts, m, b2)
    lists = [idx[off[k] : off[k + 1]] for k in range(len(b2))]
    c = peers.cmp_index_lists(lists, ref)
    t.add("W4", "120k/30", "wlst frustum_points", ms, f"sym diff {c['sym_diff_points']}/{c['ref_points']} points", ours=True)


def bench_w5(t: Table, scene: dict[str, np.ndarray]) -> None:
    if not hasattr(wlst._core, "hull_box_iou"):
        print("  W5 skipped: wlst._core has no hull_box_iou yet")
        return
    b3, b2 = scene["boxes3d_w5"], scene["boxes2d"]
    m = peers.velo_to_image_matrix()
    ref, ms = t.time(peers.w5_scipy_shapely, b3, b2)
    t.add("W5", "100x30", "scipy ConvexHull + shapely (reference)", ms)
    r, ms = t.time(peers.w5_shapely_hull, b3, b2)
    t.add("W5", "100x30", "shapely convex_hull (vectorised)", ms, max_abs(r, ref))
    hull = getattr(wlst._core, "hull_box_iou")
    # The peers do not clip the hull to the image: agreement is measured without the clip.
    unclipped = hull(b3, b2, m, None)
    r, ms = t.time(hull, b3, b2, m, (float(peers.IMG_W), float(peers.IMG_H)))
    t.add("W5", "100x30", "wlst hull_box_iou (image-clipped)", ms, max_abs(unclipped, ref) + " (unclipped)", ours=True)


def bench_w6(t: Table, scene: dict[str, np.ndarray]) -> None:
    pts, cars = scene["points"], scene["cars"]
    ref, ms = t.time(peers.w6_numpy_loop, pts, cars)
    t.add("W6", "120k/50", "numpy per-box loop f64 (reference)", ms)
    for name, fn in (("numpy broadcast f32", peers.w6_numpy_broadcast), ("scipy cKDTree + exact test", peers.w6_scipy_kdtree)):
        r, ms = t.time(fn, pts, cars)
        t.add("W6", "120k/50", name, ms, f"{peers.cmp_labels(r, ref)['n_diff']} labels differ")
    r, ms = t.time(wlst.points_in_boxes, pts, cars)
    t.add("W6", "120k/50", "wlst points_in_boxes", ms, f"{peers.cmp_labels(r, ref)['n_diff']} labels differ", ours=True)
    counts_ref = np.bincount(ref[ref >= 0], minlength=len(cars))
    r, ms = t.time(wlst.points_in_boxes_count, pts, cars)
    t.add("W6", "120k/50", "wlst points_in_boxes_count", ms, f"{int(np.abs(r - counts_ref).sum())} counts differ", ours=True)


def _numpy_columns(pts: np.ndarray, m: np.ndarray) -> np.ndarray:
    x, y, z = (pts[:, k].astype(np.float64) for k in range(3))
    out = np.empty((len(pts), 3), np.float32)
    for i in range(3):
        out[:, i] = m[i, 0] * x + m[i, 1] * y + m[i, 2] * z + m[i, 3]
    return out


def _numpy_matmul(pts: np.ndarray, m: np.ndarray) -> np.ndarray:
    return (pts[:, :3] @ m[:3, :3].T.astype(np.float32) + m[:3, 3].astype(np.float32)).astype(np.float32)


def bench_w7(t: Table, scene: dict[str, np.ndarray]) -> None:
    pts = scene["points"]
    m = np.asarray(peers.velo_to_rect_matrix(), np.float64)
    ref, ms = t.time(_numpy_columns, pts, m)
    t.add("W7", "120k", "numpy float64 columns (reference)", ms)
    r, ms = t.time(_numpy_matmul, pts, m)
    t.add("W7", "120k", "numpy float32 matmul", ms, f"max |diff| {float(np.abs(r - ref).max()):.1e} m")
    r, ms = t.time(lambda p, mm: wlst._core.affine_points(p, mm), pts, m)
    t.add("W7", "120k", "wlst affine_points", ms, f"{int((r != ref).sum())} values differ", ours=True)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="smaller sizes (smoke test)")
    ap.add_argument("--only", help="comma list of workloads, e.g. W1,W3")
    ap.add_argument("--max-seconds", type=float, default=10.0, help="time budget per measurement")
    ap.add_argument("--json", help="write the rows and the summary here")
    args = ap.parse_args(argv)
    only = set(args.only.split(",")) if args.only else None
    v = peers.versions()
    print(f"wlst {wlst.__version__} ({wlst._core.build_profile}), {wlst.get_num_threads()} threads; "
          f"cpu_count {v['cpu_count']}, load {os.getloadavg()[0]:.1f}; shapely {v['shapely']}, spconv {v['spconv']}")
    t = Table(args.max_seconds)
    if only is None or only & {"W1", "W2"}:
        bench_w1_w2(t, args.quick, only)
    if only is None or "W3" in only:
        bench_w3(t, args.quick)
    if only is None or only & {"W4", "W5", "W6", "W7"}:
        scene = peers.make_scene()
        if only is None or "W4" in only:
            bench_w4(t, scene)
        if only is None or "W5" in only:
            bench_w5(t, scene)
        if only is None or "W6" in only:
            bench_w6(t, scene)
        if only is None or "W7" in only:
            bench_w7(t, scene)
    summary = t.summary()
    print("\n| workload | wlst | median ms | fastest peer | median ms | ratio | issue target | agreement |")
    print("|---|---|---:|---|---:|---:|---:|---|")
    for s in summary:
        tgt = ISSUE.get(f"{s['workload']} {s['case']}")
        target = f">= {tgt[1]:.0f}x (vs {tgt[0]:g} ms)" if tgt else ""
        print(f"| {s['workload']} {s['case']} | {s['ours']} | {s['ours_ms']:.3f} | {s['peer']} | {s['peer_ms']:.2f} | "
              f"{s['ratio']:.1f}x | {target} | {s['agree']} |")
    print(f"\nload average after the run: {os.getloadavg()[0]:.1f} (medians on a shared machine are noisy)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"versions": v, "threads": wlst.get_num_threads(), "rows": t.rows, "summary": summary}, f, indent=1)


if __name__ == "__main__":
    main()
