"""The autolabeler's training budget on a simulated task: how good its target boxes are for a
given point count, epoch split, batch, learning rate and seed, and what the fit costs.

Fits one autolabeler per setting on the labelled source frames (``Autolabeler.fit``), labels
every 2D Car box of the target's training split (``label_frames``; the frames reach the model
only through ``Frame.without_3d_labels()``) and prints, per setting, the fit's seconds and
recall / precision at 3D IoU 0.5 and 0.7 (:func:`wlst.eval.pseudo_labels.pseudo_label_quality`,
one-to-one, against every target Car box) of the boxes whose score is at least ``--min-score``
(the quick profile's ``t_score``, 0.4). The initial weights are seeded with ``--seed`` (as a
run seeds them with its ``seed``), as are sampling, augmentation and shuffling.

Usage (the quick profile's data, e.g. a ``wlst demo --quick --out runs/q`` directory)::

    python benches/autolabeler_budget.py --data runs/q/data --points 256,128 --epochs 3+8,3+16 --seeds 0,1,2
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from dataclasses import replace

import torch

from wlst.data import KittiDataset, WaymoKittiDataset
from wlst.eval.pseudo_labels import pseudo_label_bias, pseudo_label_quality
from wlst.models.autolabeler import Autolabeler
from wlst.selftrain.demo import QUICK


def _ints(s: str) -> list[int]:
    return [int(v) for v in s.split(",") if v.strip()]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True, help="folder with source/ (Waymo KITTI format) and target/ (KITTI)")
    ap.add_argument("--points", default="128", help="frustum points, comma-separated (mask points: half)")
    ap.add_argument("--epochs", default="3+16", help="seg+box epochs, comma-separated, e.g. 3+8,3+16")
    ap.add_argument("--batch", default="16", help="batch sizes, comma-separated")
    ap.add_argument("--lr", default="1e-3", help="learning rates, comma-separated")
    ap.add_argument("--seeds", default="0", help="seeds, comma-separated")
    ap.add_argument("--per-axis", default="0", help="object scaling with one factor per box axis: 0, 1 or 0,1")
    ap.add_argument("--min-score", type=float, default=0.4)
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    src = WaymoKittiDataset(f"{a.data}/source")
    tgt = KittiDataset(f"{a.data}/target", split="train")
    source = [src[i] for i in range(len(src))]
    target = [tgt[i] for i in range(len(tgt))]
    gts = [f.boxes3d[f.names == "Car"] for f in target]
    weak = [f.without_3d_labels() for f in target]
    epochs = [tuple(int(v) for v in e.split("+")) for e in a.epochs.split(",")]
    lrs = [float(v) for v in a.lr.split(",")]
    base = QUICK.experiment.autolabeler
    print(f"{len(source)} source frames, {len(target)} target frames, {sum(len(g) for g in gts)} target cars")
    for pts, (seg, box), bs, lr, seed, per_axis in itertools.product(_ints(a.points), epochs, _ints(a.batch), lrs, _ints(a.seeds),
                                                                     _ints(a.per_axis)):
        train = replace(base.train, seg_epochs=seg, box_epochs=box, batch_size=bs, lr=lr, seed=seed, progress=False,
                        object_scale_per_axis=bool(per_axis))
        cfg = replace(base, num_points=pts, num_mask_points=pts // 2, train=train)
        torch.manual_seed(seed)
        t0 = time.perf_counter()
        al = Autolabeler(cfg)
        logs = al.fit(source)
        fit_s = time.perf_counter() - t0
        res = al.label_frames(weak)
        pred = [r.boxes[r.scores >= a.min_score] for r in res]
        row: dict[str, object] = {"points": pts, "epochs": f"{seg}+{box}", "batch": bs, "lr": lr, "seed": seed,
                                  "per_axis": bool(per_axis),
                                  "fit_s": round(fit_s, 1), "train_iou_last": round(logs[-1].metric, 3) if logs else None}
        for iou in (0.5, 0.7):
            q = pseudo_label_quality(pred, gts, iou=iou)
            row[f"R/P@{iou}"] = (round(100 * q.recall, 1), round(100 * q.precision, 1))
        row["boxes"] = sum(len(p) for p in pred)
        b = pseudo_label_bias(pred, gts)
        row["bias dl/dw/dh/dz"] = [round(v, 3) for v in (b.dl, b.dw, b.dh, b.dz)]
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
