"""The paper's component analysis of the autolabeler (Table "Component Analysis in
Autolabeler") on simulated domains, e.g. ``waymo_like -> kitti_like``.

Trains one segmentation net per frustum-transform setting on the source, then the box nets of
each ablation row with that segmentation frozen, labels every target 2D Car box, and reports
mean 3D IoU (each box against the ground-truth box of its 2D box, evaluation only), recall and
precision at 3D IoU 0.7 (:func:`wlst.eval.pseudo_labels.pseudo_label_quality`, one-to-one,
against every target Car box). Target frames reach the models only through
``Frame.without_3d_labels()``.

Every training step checkpoints into ``--out`` and resumes there, so an interrupted run
continues. Usage::

    wlst simulate --preset waymo_like --frames 300 --out data/waymo_like
    wlst simulate --preset kitti_like --frames 120 --out data/kitti_like
    python benches/ablation_autolabeler.py --source data/waymo_like --target data/kitti_like --out runs/al_ablation
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

import wlst
from wlst.data import KittiDataset, WaymoKittiDataset
from wlst.data.kitti import read_sim_meta
from wlst.eval.pseudo_labels import pseudo_label_quality
from wlst.models.autolabeler import Autolabeler, AutolabelerConfig, AutolabelerTrainConfig

ROWS = (
    ("none", False, False, False),
    ("frustum", True, False, False),
    ("frustum+mask", True, True, False),
    ("full (frustum+mask+cascade)", True, True, True),
)


def open_dataset(root: str, classes: tuple[str, ...] = ("Car",)):  # type: ignore[no-untyped-def]
    meta = read_sim_meta(Path(root))
    if meta.get("layout") == "ring":
        return WaymoKittiDataset(root, classes=classes)
    return KittiDataset(root, classes=classes)


def evaluate(al: Autolabeler, frames: list) -> dict[str, float]:
    t0 = time.perf_counter()
    res = al.label_frames([f.without_3d_labels() for f in frames])
    dt = time.perf_counter() - t0
    preds = [r.boxes for r in res]
    gts = [f.boxes3d[f.car_mask()] for f in frames]
    q = pseudo_label_quality(preds, gts, iou=0.7)
    ious = []
    for f, r in zip(frames, res):
        link = f.box2d_to_box3d[r.box2d_index]
        ok = link >= 0
        if ok.any():
            ious.append(np.diag(wlst.iou_3d(r.boxes[ok], f.boxes3d[link[ok]])))
    iou = np.concatenate(ious) if ious else np.zeros(0)
    n_2d = sum(len(r) + r.n_empty for r in res)
    return {
        "mean_iou": float(iou.mean()) if len(iou) else float("nan"),
        "recall_0.7": 100 * q.recall,
        "precision_0.7": 100 * q.precision,
        "n_boxes": q.n_pred,
        "n_gt": q.n_gt,
        "n_2d": n_2d,
        "n_empty": sum(r.n_empty for r in res),
        "label_seconds": dt,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--source", required=True)
    ap.add_argument("--target", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--source-frames", type=int, default=150)
    ap.add_argument("--target-frames", type=int, default=120)
    ap.add_argument("--points", type=int, default=512, help="points per frustum (paper: 2048)")
    ap.add_argument("--mask-points", type=int, default=256, help="points for the box nets (paper: 1024)")
    ap.add_argument("--seg-epochs", type=int, default=6)
    ap.add_argument("--box-epochs", type=int, default=12)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--lr-decay-every", type=int, default=5)
    ap.add_argument("--scale", type=float, nargs=2, default=(0.7, 0.95), help="object scaling range")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--progress", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    src_ds = open_dataset(args.source)
    tgt_ds = open_dataset(args.target)
    src = [src_ds[i] for i in range(min(args.source_frames, len(src_ds)))]
    tgt = [tgt_ds[i] for i in range(min(args.target_frames, len(tgt_ds)))]
    print(f"source {args.source}: {len(src)} frames, {sum(int((f.box2d_to_box3d >= 0).sum()) for f in src)} linked Car 2D boxes; "
          f"target {args.target}: {len(tgt)} frames, {sum(len(f.boxes2d) for f in tgt)} Car 2D boxes", flush=True)
    train = AutolabelerTrainConfig(seg_epochs=args.seg_epochs, box_epochs=args.box_epochs, batch_size=args.batch,
                                   lr_decay_every=args.lr_decay_every, object_scale_range=tuple(args.scale),
                                   progress=args.progress)
    base = AutolabelerConfig(num_points=args.points, num_mask_points=args.mask_points, train=train)
    segs: dict[bool, Autolabeler] = {}
    results: dict[str, dict[str, float]] = {}
    for name, ft, mt, cas in ROWS:
        cfg = replace(base, frustum_transform=ft, mask_transform=mt, cascade=cas)
        if ft not in segs:
            seg = Autolabeler(cfg)
            t0 = time.perf_counter()
            logs = seg.fit(src, checkpoint_dir=out / f"seg_frustum{int(ft)}", resume=True, phases=("seg",))
            print(f"seg (frustum transform {ft}): {time.perf_counter() - t0:.0f} s, last epoch loss {logs[-1].loss:.3f} "
                  f"acc {logs[-1].metric:.3f}, {np.mean([l.frustums_per_s for l in logs]):.1f} frustums/s", flush=True)
            segs[ft] = seg
        al = Autolabeler(cfg)
        al.net.seg.load_state_dict(segs[ft].net.seg.state_dict())
        t0 = time.perf_counter()
        logs = al.fit(src, checkpoint_dir=out / name.split(" ")[0].replace("+", "_"), resume=True, phases=("box",))
        print(f"box nets [{name}]: {time.perf_counter() - t0:.0f} s, last epoch loss {logs[-1].loss:.3f} train IoU "
              f"{logs[-1].metric:.3f}, {np.mean([l.frustums_per_s for l in logs]):.1f} frustums/s", flush=True)
        results[name] = evaluate(al, tgt)
        print(f"  target: {json.dumps({k: round(v, 4) for k, v in results[name].items()})}", flush=True)
        if cas:
            al.save(out / "full_model.safetensors")
    head = f"{'components':<30} {'mean IoU':>9} {'R@0.7':>7} {'P@0.7':>7}"
    print("\n" + head)
    for name, r in results.items():
        print(f"{name:<30} {r['mean_iou']:>9.3f} {r['recall_0.7']:>7.2f} {r['precision_0.7']:>7.2f}")
    (out / "ablation.json").write_text(json.dumps({"args": vars(args), "results": results}, indent=1))


if __name__ == "__main__":
    main()
