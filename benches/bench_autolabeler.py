"""Autolabeler speed: labelling 1,000 frustums of 2048 points, and training throughput.

Prints, for the same (untrained, BN statistics randomised) network:

* ``plain``: the straightforward PyTorch forward (eval-mode batch norm as separate ops, the
  explicit 1088-wide concatenation, all 2048 rows and all 1024 gathered rows fed), i.e. what
  a direct transcription of the appendix costs;
* ``wlst fp32``: :meth:`Autolabeler._infer` (folded batch norm, the 1088 layer split into a
  per-point and a per-frustum part, oneDNN fused linear+ReLU, duplicate rows not fed);
* ``wlst bf16``: the same in bfloat16 (``AutolabelerConfig.inference_precision``);

on two inputs: **dense** frustums (2048 distinct points each, the worst case) and, with
``--sim DIR``, the real frustums of a simulated dataset (their distinct-point counts as they
come). Then the training throughput (frustums/s) of the segmentation and box phases.

Usage: ``python benches/bench_autolabeler.py [--frustums 1000] [--threads 2] [--sim DIR]``.
Wall times depend on the machine's load; the process CPU time printed beside them does much
less (with ``--threads 1`` it is the time one idle core would take).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from wlst.models.autolabeler import Autolabeler, AutolabelerConfig
from wlst.models.autolabeler.model import inference_batches
from wlst.models.autolabeler.frustum import FrustumSet, extract_frustums, frame_rng
from wlst.models.autolabeler.nets import AutolabelerNet, plain_box_net, plain_segment


def _randomise_bn(net: torch.nn.Module) -> None:
    g = torch.Generator().manual_seed(0)
    for m in net.modules():
        if isinstance(m, torch.nn.BatchNorm1d):
            m.running_mean.copy_(torch.randn(m.num_features, generator=g) * 0.1)
            m.running_var.copy_(torch.rand(m.num_features, generator=g) + 0.5)


def plain_forward(net: AutolabelerNet, pts: torch.Tensor, num_mask: int) -> torch.Tensor:
    """Direct transcription: seg net with the explicit concat, 1024-point gather, 2 box nets
    (stage 2 on the same points: the frame change costs nothing next to the MLPs)."""
    logits = plain_segment(net, pts)
    fg = (logits[..., 1] > logits[..., 0]).float()
    idx = torch.argsort(-fg + torch.rand_like(fg) * 0.5, dim=1)[:, :num_mask]
    obj = pts.gather(1, idx[..., None].expand(-1, -1, pts.shape[2]))
    out, _ = plain_box_net(net.box1, obj)
    if net.box2 is not None:
        out, _ = plain_box_net(net.box2, obj)
    return out


def dense_frustums(n: int, num_points: int, seed: int = 0) -> FrustumSet:
    rng = np.random.default_rng(seed)
    pts = rng.normal(0, 1.5, (n, num_points, 3)).astype(np.float32)
    pts[..., 0] += 20
    return FrustumSet(pts, np.full(n, num_points), rng.random((n, num_points), dtype=np.float32),
                      np.zeros(n), np.zeros(n, np.int64), np.arange(n))


def sim_frustums(root: str, n: int, cfg: AutolabelerConfig) -> FrustumSet:
    from wlst.data import KittiDataset, WaymoKittiDataset
    from wlst.data.kitti import read_sim_meta
    from pathlib import Path

    meta = read_sim_meta(Path(root))
    ds = WaymoKittiDataset(root) if meta.get("layout") == "ring" else KittiDataset(root)
    sets, total = [], 0
    for i in range(len(ds)):
        fs, _ = extract_frustums(ds[i], cfg, frame_rng(0, ds[i]), frame_index=i)
        if fs is not None:
            sets.append(fs)
            total += len(fs)
        if total >= n:
            break
    return FrustumSet.concat(sets).take(np.arange(min(n, total)))


def _clock() -> tuple[float, float]:
    return time.perf_counter(), time.process_time()


def _since(t: tuple[float, float]) -> tuple[float, float]:
    return time.perf_counter() - t[0], time.process_time() - t[1]


def time_label(al: Autolabeler, fs: FrustumSet, bf16: bool) -> tuple[float, float]:
    batches = inference_batches(fs.n_unique, al.config.inference_batch_size * al.config.num_points)
    with al.net.frozen(torch.bfloat16 if bf16 else torch.float32), torch.inference_mode():
        al._infer(fs.take(np.arange(4)))  # warm-up
        t = _clock()
        for idx in batches:
            al._infer(fs.take(idx))
        return _since(t)


def time_plain(net: AutolabelerNet, fs: FrustumSet, bs: int) -> tuple[float, float]:
    net.eval()
    with torch.inference_mode():
        plain_forward(net, torch.from_numpy(fs.points[:4]), 1024)
        t = _clock()
        for s in range(0, len(fs), bs):
            plain_forward(net, torch.from_numpy(fs.points[s : s + bs]), 1024)
        return _since(t)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frustums", type=int, default=1000)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--sim", default=None, help="simulated dataset folder for realistic frustums")
    ap.add_argument("--no-plain", action="store_true", help="skip the (slow) plain transcription")
    ap.add_argument("--train-frames", type=int, default=0, help="also time training on this many sim frames")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    al = Autolabeler(AutolabelerConfig(inference_batch_size=args.batch))
    _randomise_bn(al.net)
    inputs = [("dense (2048 distinct pts)", dense_frustums(args.frustums, 2048))]
    if args.sim:
        fs = sim_frustums(args.sim, args.frustums, al.config)
        inputs.append((f"sim ({len(fs)} frustums, median {int(np.median(fs.n_unique))} distinct pts)", fs))
    print(f"torch {torch.__version__}, {args.threads} threads, batch {args.batch}")
    for name, fs in inputs:
        scale = 1000.0 / len(fs)
        row = {}
        if not args.no_plain:
            row["plain fp32"] = time_plain(al.net, fs, args.batch)
        row["wlst fp32"] = time_label(al, fs, False)
        row["wlst bf16"] = time_label(al, fs, True)
        print(f"{name}: per 1000 frustums, wall s (process CPU s): "
              + ", ".join(f"{k} {w * scale:.2f} ({c * scale:.2f})" for k, (w, c) in row.items()), flush=True)
    if args.train_frames and args.sim:
        from dataclasses import replace

        from wlst.data import WaymoKittiDataset

        ds = WaymoKittiDataset(args.sim)
        frames = [ds[i] for i in range(min(args.train_frames, len(ds)))]
        tr = replace(al.config.train, seg_epochs=1, box_epochs=1, progress=False, batch_size=32)
        logs = Autolabeler(AutolabelerConfig(train=tr)).fit(frames)
        for log in logs:
            print(f"train {log.phase}: {log.frustums} frustums in {log.seconds:.1f} s = {log.frustums_per_s:.1f} frustums/s")


if __name__ == "__main__":
    main()
