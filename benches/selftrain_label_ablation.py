"""Where a self-training round loses AP_3D: the pseudo-labels' missing cars or their boxes.

Takes a finished ``wlst demo`` / ``wlst compare`` run directory that has run ST3D, and
re-trains its pre-trained detector (``--init``, default the ROS one) for one ST3D round on the
target training frames with the round's own schedule (:func:`wlst.selftrain.adapt.rounds.
target_train_config`: CDA augmentation, learning-rate peak, seed), under four label sets,
each evaluated on the target validation split:

* ``pseudo``: ST3D's stored round-0 pseudo-labels (positives and ignored boxes) as they are;
  this reproduces the run's own round-0 detector (``eval/st3d/round_1``).
* ``pseudo+ignore``: the same, and every ground-truth car that no positive pseudo box covers
  (BEV IoU >= 0.1) ignored instead of background: what the missing cars cost.
* ``gt-boxes``: the ground-truth box of each covered car instead of its pseudo box, uncovered
  cars ignored: what the pseudo boxes' geometry costs.
* ``gt``: every ground-truth car: what the re-training itself does with perfect labels.

Usage::

    python benches/selftrain_label_ablation.py runs/demo [--init ros] [--modes pseudo,gt] \
        [--set selftrain.object_rotation_p=0 --set selftrain.object_scaling=[1,1]]

``--set`` overrides the run's config for the re-training (e.g. its target augmentation); the
pseudo-labels and the start are the run's own.

One thread, sequential; on the quick profile about 1.5 minutes per label set. Prints one line
per set (AP R40 @0.7, moderate, KITTI-like targets).
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from wlst import iou_bev
from wlst.config import apply_overrides, from_dict
from wlst.models.detector.api import DetectionTarget
from wlst.models.detector.train import train_detector
from wlst.selftrain.adapt.rounds import target_train_config
from wlst.selftrain.context import RunContext
from wlst.selftrain.evaluation import evaluate
from wlst.selftrain.methods import ExperimentConfig
from wlst.selftrain.run_dir import RunDir
from wlst.selftrain.store import PseudoLabelStore
from wlst.selftrain.task_config import st3d_interval

MODES = ("pseudo", "pseudo+ignore", "gt-boxes", "gt")


def label_sets(mode: str, cars: list[np.ndarray], pos: list[np.ndarray], ign: list[np.ndarray]) -> list[DetectionTarget]:
    """Per-frame training targets of ``mode`` from the ground-truth cars and the pseudo-labels."""
    out = []
    for b, p, g in zip(cars, pos, ign):
        if mode == "gt":
            out.append(DetectionTarget(b, b[:0]))
            continue
        covered = (iou_bev(b, p).max(1) >= 0.1) if len(b) and len(p) else np.zeros(len(b), bool)
        if mode == "pseudo":
            out.append(DetectionTarget(p, g))
        elif mode == "pseudo+ignore":
            out.append(DetectionTarget(p, np.concatenate([g.reshape(-1, 7), b[~covered]])))
        else:  # gt-boxes
            out.append(DetectionTarget(b[covered], b[~covered]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", type=Path)
    ap.add_argument("--init", default="ros", help="pre-trained detector: ros, sn or plain (default ros)")
    ap.add_argument("--method", default="st3d", help="whose round-0 pseudo-labels (default st3d)")
    ap.add_argument("--modes", default=",".join(MODES))
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="override a field of the run's config for the re-training (repeatable)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    rd = RunDir(args.run)
    cfg = apply_overrides(from_dict(ExperimentConfig, rd.config()), args.overrides)
    ctx = RunContext(cfg, rd, progress=False)
    start = args.run / "checkpoints" / f"detector_{args.init}" / "last.safetensors"
    s0, _ = evaluate(ctx, ctx.load_detector(start))
    print(f"start ({args.init}): AP_BEV {s0.ap_bev:.2f}  AP_3D {s0.ap_3d:.2f}", flush=True)
    gt = ctx.data.target_train_gt()
    cars = [f.boxes3d[np.asarray(f.names) == "Car"] for f in gt]
    labels = [lab for _, lab in PseudoLabelStore(args.run / "pseudo_labels" / args.method).load(0)]
    pos = [lab.positive_boxes.reshape(-1, 7) for lab in labels]
    ign = [lab.ignored_boxes.reshape(-1, 7) for lab in labels]
    k = st3d_interval(cfg)
    rounds, epochs = cfg.selftrain.rounds_for(k), min(k, cfg.selftrain.epochs)
    for mode in args.modes.split(","):
        if mode not in MODES:
            raise SystemExit(f"--modes: unknown {mode!r}; known: {', '.join(MODES)}")
        targets = label_sets(mode, cars, pos, ign)
        model = ctx.load_detector(start)
        model.train()
        tcfg = target_train_config(ctx, 0, epochs, 0, rounds)
        out = Path(tempfile.mkdtemp(prefix="wlst_ablation_"))
        t0 = time.perf_counter()
        try:
            train_detector(model, ctx.data.target_train(), targets, tcfg, out_dir=out, resume=False)
            s, _ = evaluate(ctx, ctx.load_detector(out / "last.safetensors"))
        finally:
            shutil.rmtree(out, ignore_errors=True)
        n_pos = sum(len(t.boxes) for t in targets)
        print(f"{mode:14s}: AP_BEV {s.ap_bev:.2f}  AP_3D {s.ap_3d:.2f}  ({n_pos} positive boxes, "
              f"{time.perf_counter() - t0:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
