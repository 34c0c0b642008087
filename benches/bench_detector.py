"""Detector throughput: training and inference frames/s of the built-in detectors on CPU.

Compares the ``small`` preset (lean backbone, head on the pillar grid) in float32 and bf16
autocast with the classic PointPillars layout (3/5/5 convs at 64/128/256 channels, OpenPCDet's
``pointpillar.yaml`` widths) on the same grid, and the centre-based head. Frames are synthetic
with the point count of a kitti_like front-camera scan (~17k points, 12 cars).

    python benches/bench_detector.py [--steps 6] [--threads 1]

The ``small`` preset also runs in the layout it had before its head became one linear map
over channels-last features (the canvas made contiguous NCHW, four 1x1 convolutions).

Prints one line per variant: train frames/s (forward + backward + AdamW step, batch 2) and
inference frames/s (predict, batch 4), medians over the timed steps.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "models"))
from detector_synth import car_surface_points  # noqa: E402

from wlst.data.frame import Frame  # noqa: E402
from wlst.models.detector import (  # noqa: E402
    BackboneConfig,
    CenterPillars,
    CenterPillarsConfig,
    PointPillars,
    PointPillarsConfig,
    make_batch,
    targets_from_frame,
)


def scan(rng: np.random.Generator, i: int) -> Frame:
    boxes = []
    while len(boxes) < 12:
        x = rng.uniform(5, 50)
        b = np.array([x, rng.uniform(-0.8, 0.8) * x, 0.75, 4.0, 1.65, 1.5, rng.uniform(-np.pi, np.pi)])
        if all(np.hypot(b[0] - o[0], b[1] - o[1]) > 5 for o in boxes):
            boxes.append(b)
    arr = np.array(boxes)
    x = rng.uniform(0, 51.2, 14000)
    ground = np.c_[x, rng.uniform(-0.9, 0.9, 14000) * x, rng.normal(0, 0.03, 14000)]
    pts = np.concatenate([ground] + [car_surface_points(b, rng) for b in arr]).astype(np.float32)
    return Frame(str(i), "sim", pts, arr, np.array(["Car"] * 12), np.zeros(12, np.int32))


class NCHWFourConvs(PointPillars):
    """The layout before the channels-last head: the canvas made contiguous (NCHW) and the
    head's four 1x1 convolutions run one by one (same parameters, same outputs)."""

    def _raw(self, batch):  # type: ignore[no-untyped-def]
        feat = self.backbone(self.encoder(batch.points).contiguous())
        h, b = self.head, feat.shape[0]
        cls = h.conv_cls(feat).permute(0, 2, 3, 1).reshape(b, -1).float()
        box = h.conv_box(feat).permute(0, 2, 3, 1).reshape(b, -1, 7).float()
        d = h.conv_dir(feat).permute(0, 2, 3, 1).reshape(b, -1, h.cfg.num_dir_bins).float()
        iou = h.conv_iou(feat).permute(0, 2, 3, 1).reshape(b, -1).float()
        anchors = torch.from_numpy(self.anchors(feat.shape[2], feat.shape[3])).to(dtype=torch.float32)
        return cls, box, d, iou, anchors


def bench(name: str, model: torch.nn.Module, frames: list[Frame], steps: int, bf16: bool) -> None:
    opt = torch.optim.AdamW(model.parameters(), 1e-3)
    model.train()
    times = []
    for s in range(steps + 2):
        fr = frames[(2 * s) % len(frames):(2 * s) % len(frames) + 2]
        batch = make_batch(fr, [targets_from_frame(f) for f in fr])
        t = time.perf_counter()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            loss = model(batch)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        times.append(time.perf_counter() - t)
    train_fps = 2 / statistics.median(times[2:])
    model.eval()
    times = []
    for s in range(max(steps // 2, 2) + 1):
        batch = make_batch(frames[:4])
        t = time.perf_counter()
        with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            model.predict(batch)
        times.append(time.perf_counter() - t)
    infer_fps = 4 / statistics.median(times[1:])
    print(f"{name:<44} train {train_fps:6.2f} frames/s   infer {infer_fps:6.2f} frames/s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=6)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(0)
    frames = [scan(rng, i) for i in range(8)]
    print(f"torch {torch.__version__}, {args.threads} thread(s), {np.mean([len(f.points) for f in frames]):.0f} points/frame")
    small = PointPillarsConfig.small()
    classic = replace(small, backbone=BackboneConfig(layer_nums=(3, 5, 5), layer_strides=(1, 2, 2), num_filters=(64, 128, 256),
                                                     upsample_strides=(1, 2, 4), num_upsample_filters=(128, 128, 128)),
                      pillars=replace(small.pillars, out_channels=64))
    torch.manual_seed(0)
    bench("wlst PointPillars small, float32", PointPillars(small), frames, args.steps, False)
    torch.manual_seed(0)
    bench("  same, NCHW canvas + four head convs (before)", NCHWFourConvs(small), frames, args.steps, False)
    bench("wlst PointPillars small, bf16", PointPillars(small), frames, args.steps, True)
    bench("wlst CenterPillars small, bf16", CenterPillars(CenterPillarsConfig.small()), frames, args.steps, True)
    bench("peer: classic PointPillars layout, float32", PointPillars(classic), frames, max(args.steps // 3, 2), False)


if __name__ == "__main__":
    main()
