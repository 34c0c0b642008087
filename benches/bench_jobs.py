"""Why ``--jobs``: detector training throughput of one process at N threads vs N concurrent
one-thread processes (the measurement behind ``wlst demo``'s default of 2 workers x 1 thread
on a 2-core CPU).

    python benches/bench_jobs.py                      # 2 cores: 2 threads vs 2 x 1 thread
    python benches/bench_jobs.py --data DIR --steps 30 --cores 2

Trains the demo's detector (``small`` two-stage PointPillars, batch 2) for ``--steps`` steps
on ``DIR`` (a ``kitti_like`` simulation; 60 frames are simulated to a temp folder when not
given) in three settings, in one run: one process with ``--cores`` threads, one process with
1 thread, and ``--cores`` one-thread processes at once (started together after their
imports). Prints one JSON line: training seconds of each (the slowest of the concurrent
ones) and the throughput ratio (work of the concurrent processes / time) over the
multi-threaded process.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD = r"""
import sys, time, torch
import wlst
from wlst.data import KittiDataset
from wlst.models.detector.train import train_detector
from wlst.selftrain.framework import Subset
from wlst.selftrain.methods import DetectorChoice, DetectorSchedule
root, steps, threads, out = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
torch.set_num_threads(threads); wlst.set_num_threads(threads)
frames = Subset(KittiDataset(root, split="train"), 2 * steps)
torch.manual_seed(0)
model = DetectorChoice().build()
cfg = DetectorSchedule(epochs=1, batch_size=2, num_threads=threads).train_config(None, seed=0, progress=False)
print("ready", flush=True)
sys.stdin.readline()  # start together with the other processes
t0 = time.perf_counter()
train_detector(model, frames, None, cfg, out_dir=out, resume=False)
print(time.perf_counter() - t0)
"""


def _run(root: Path, steps: int, threads: int, n: int, tmp: Path) -> float:
    """Training seconds of ``n`` concurrent processes of ``threads`` threads (started
    together once every one has imported and built its model; the slowest one's time)."""
    t = str(threads)
    env = dict(os.environ, OMP_NUM_THREADS=t, MKL_NUM_THREADS=t, WLST_NUM_THREADS=t)
    procs = [subprocess.Popen([sys.executable, "-c", CHILD, str(root), str(steps), str(threads),
                               str(tmp / f"ck_{threads}_{n}_{i}")], env=env, stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True)
             for i in range(n)]
    for p in procs:
        assert p.stdout is not None
        if p.stdout.readline().strip() != "ready":
            raise SystemExit("training process failed before it started")
    for p in procs:
        assert p.stdin is not None
        p.stdin.write("go\n")
        p.stdin.flush()
    times = []
    for p in procs:
        out, _ = p.communicate()
        if p.returncode != 0:
            raise SystemExit(f"training process failed (exit {p.returncode})")
        times.append(float(out.strip().splitlines()[-1]))
    return max(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=None, help="a kitti_like simulation (default: simulate 60 frames)")
    ap.add_argument("--steps", type=int, default=30, help="training steps per process (batch 2)")
    ap.add_argument("--cores", type=int, default=2, help="threads of the multi-threaded process / concurrent processes")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        root = args.data
        if root is None:
            from wlst.sim.config import preset_by_name
            from wlst.sim.writer import write_dataset

            root = tmp / "kitti_like"
            write_dataset(root, preset_by_name("kitti_like"), 2 * args.steps + 10, seed=5, val_fraction=0.1)
        multi = _run(root, args.steps, args.cores, 1, tmp)
        single = _run(root, args.steps, 1, 1, tmp)
        concurrent = _run(root, args.steps, 1, args.cores, tmp)
    print(json.dumps({
        "steps": args.steps, "cores": args.cores,
        f"one_process_{args.cores}_threads_s": round(multi, 2),
        "one_process_1_thread_s": round(single, 2),
        f"{args.cores}_processes_1_thread_s": round(concurrent, 2),
        "speedup_of_threads": round(single / multi, 2),
        "throughput_ratio_processes_over_threads": round(args.cores * multi / concurrent, 2),
    }))


if __name__ == "__main__":
    main()
