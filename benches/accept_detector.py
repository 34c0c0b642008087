"""The detector's acceptance run: train on simulated ``kitti_like``, score its val split with the
KITTI protocol (Car, moderate, AP R40) — the README's detector table.

    python benches/accept_detector.py --data /tmp/kitti_like            # two-stage `small`
    python benches/accept_detector.py --data /tmp/kitti_like --single-stage

``--data`` is a ``wlst simulate --preset kitti_like`` folder; it is simulated first (600
frames, 480 train / 120 val, seed 11) when it does not exist. Prints one JSON line: training
wall / CPU seconds, training and inference frames/s, AP_3D / AP_BEV @0.7 and AP_3D @0.5, the
median |error| of (x, y, z, l, w, h) of the detections matched to a val car (3D IoU >= 0.3),
and for the two-stage detector the same for its first stage alone (``predict_rois``).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from wlst import iou_3d
from wlst.data.frame import Frame
from wlst.data.kitti import KittiDataset
from wlst.eval.annotations import read_kitti_label_dir
from wlst.models.detector import DetectorTrainConfig, PointPillars, PointPillarsConfig, predict_frames, train_detector
from wlst.models.detector.api import Detections
from wlst.selftrain.evaluate import evaluate_on_target


def median_errors(frames: list[Frame], dets: list[Detections]) -> list[float] | None:
    """Median |error| of (x, y, z, l, w, h) over detections matched (3D IoU >= 0.3) to a car."""
    errs = []
    for f, d in zip(frames, dets):
        g = f.boxes3d[f.names == "Car"]
        if len(g) == 0 or len(d) == 0:
            continue
        m = iou_3d(d.boxes, g)
        j = m.argmax(1)
        ok = m[np.arange(len(d)), j] >= 0.3
        errs.append(np.abs(d.boxes[ok, :6] - g[j[ok], :6]))
    e = np.concatenate(errs) if errs else np.zeros((0, 6))
    return [round(float(v), 3) for v in np.median(e, 0)] if len(e) else None


def score(frames: list[Frame], labels: list[object], dets: list[Detections]) -> dict[str, float]:
    s = evaluate_on_target(frames, [d.boxes for d in dets], [d.scores for d in dets], "kitti", kitti_labels=labels)
    return {"ap3d_07": round(s.ap_3d, 2), "apbev_07": round(s.ap_bev, 2), "ap3d_05": round(s.ap_3d_05, 2)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True, help="simulated kitti_like folder (simulated if missing)")
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--batch-size", type=int, default=2)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--single-stage", action="store_true", help="refine=None")
    ap.add_argument("--max-train", type=int, default=0, help="use the first N training frames (0: all)")
    ap.add_argument("--max-val", type=int, default=0, help="score the first N val frames (0: all)")
    ap.add_argument("--no-bf16", action="store_true")
    ap.add_argument("--out", default=None, help="checkpoint folder (default: none)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    root = Path(args.data)
    if not (root / "wlst_sim.json").exists():
        from wlst.sim.config import KITTI_LIKE
        from wlst.sim.writer import write_dataset

        write_dataset(root, KITTI_LIKE, 600, seed=11, val_fraction=0.2, progress=True)
    train_ds = KittiDataset(root, split="train", fov_only=True)
    val_ds = KittiDataset(root, split="val", fov_only=True)
    train = [train_ds[i] for i in range(len(train_ds))][: args.max_train or None]
    val = [val_ds[i] for i in range(len(val_ds))][: args.max_val or None]
    by_id = read_kitti_label_dir(root / "training" / "label_2", [f.frame_id for f in val])
    labels = [by_id[f.frame_id] for f in val]

    torch.manual_seed(0)
    cfg = PointPillarsConfig.small()
    if args.single_stage:
        cfg = replace(cfg, refine=None)
    model = PointPillars(cfg)
    bf16 = not args.no_bf16
    tcfg = DetectorTrainConfig(epochs=args.epochs, batch_size=args.batch_size, bf16=bf16, progress=True)
    c0, t0 = time.process_time(), time.perf_counter()
    res = train_detector(model, train, config=tcfg, out_dir=args.out)
    out: dict[str, object] = {
        "detector": "single-stage" if args.single_stage else "two-stage", "train_frames": len(train),
        "val_frames": len(val), "epochs": args.epochs, "threads": args.threads,
        "train_wall_s": round(time.perf_counter() - t0, 1), "train_cpu_s": round(time.process_time() - c0, 1),
        "train_frames_per_s": round(res.frames_per_second, 2),
    }
    t1 = time.perf_counter()
    dets = predict_frames(model, val, batch_size=4, bf16=bf16)
    out["infer_frames_per_s"] = round(len(val) / (time.perf_counter() - t1), 1)
    out.update(score(val, labels, dets))
    out["median_err_xyzlwh"] = median_errors(val, dets)
    if not args.single_stage:
        model.eval()
        first: list[Detections] = []
        with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            from wlst.models.detector import make_batch

            for s in range(0, len(val), 4):
                first.extend(model.predict_rois(make_batch(val[s:s + 4])))
        out["first_stage"] = {**score(val, labels, first), "median_err_xyzlwh": median_errors(val, first)}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
