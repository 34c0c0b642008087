"""Worker of the 2-process DDP test: ``torchrun --nproc-per-node 2 ddp_worker.py OUT_DIR``.

Every rank trains the tiny detector on the synthetic frames with the same seed and writes its
final weights to ``OUT_DIR/rank<r>.safetensors``; rank 0 also writes the run checkpoint.
"""

from __future__ import annotations

import sys
from pathlib import Path

import torch
from detector_synth import synth_frames, tiny_pillars_config

from wlst.models.detector import DetectorTrainConfig, PointPillars, train_detector
from wlst.train import distributed as D
from wlst.train.checkpoint import save_checkpoint


def main() -> None:
    out = Path(sys.argv[1])
    torch.set_num_threads(1)
    torch.manual_seed(1234 + int(__import__("os").environ.get("RANK", "0")))  # ranks start differently
    model = PointPillars(tiny_pillars_config())
    cfg = DetectorTrainConfig(epochs=2, batch_size=2, lr=3e-3, progress=False, seed=7)
    res = train_detector(model, synth_frames(8), config=cfg, out_dir=out / "run")
    info = D.current()
    meta = {"world_size": info.world_size, "epochs": len(res.history),
            "gathered": D.all_gather_objects(f"r{info.rank}", info),
            "shard": D.shard(list(range(5)), info),
            "mean": float(D.all_reduce_mean(torch.tensor([float(info.rank)]), info)[0])}
    save_checkpoint(out / f"rank{info.rank}.safetensors", model.state_dict(), meta=meta)
    D.destroy()


if __name__ == "__main__":
    main()
