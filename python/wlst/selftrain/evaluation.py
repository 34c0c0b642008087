"""Evaluation steps: a checkpoint scored on the target validation split, its detections kept
as KITTI result files, its score recorded per method.

* :func:`eval_step` runs (or finds cached) one evaluation of a checkpoint; its step key is
  shared by every method evaluating the same checkpoint (``eval/pretrained_ros`` serves
  Source Only, ST3D and WLST at round 0).
* The detections of every evaluation a method reports are written as KITTI result files,
  ``DIR/eval/<method>/round_<kkk>/data/<frame>.txt`` (OpenPCDet's ``final_result/data``
  layout; round ``k`` = after ``k`` self-training rounds, 0 the starting detector; the
  oracle and Source Only have round 0 only), one file per validation frame (empty when it
  has no detection), in the front camera's rectified frame, inside its field of view — the
  predictions the KITTI protocol scores. ``wlst evaluate --gt <target> --split val --pred
  DIR/eval/<method>/round_<kkk>/data`` re-scores them (equal to the table's AP up to the
  4-decimal rounding of the files, when the run evaluates the whole split).
* A ring-view target's evaluation (scored in the LiDAR frame) keeps instead exactly what
  :func:`wlst.eval.ring_eval` scored, ``DIR/eval/<method>/round_<kkk>/ring_eval.npz``
  (:func:`write_ring_results`, read back by :func:`read_ring_results`): per frame the Car
  ground truth and the detections with their scores, cut to the detector's range.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from wlst.config import to_dict
from wlst.data.frame import Frame
from wlst.selftrain import keys
from wlst.selftrain.context import RunContext
from wlst.selftrain.evaluate import TargetScore, eval_range, evaluate_on_target, ring_eval_inputs

__all__ = ["RING_RESULTS", "eval_range", "eval_step", "evaluate", "log_eval", "read_ring_results", "result_dir",
           "write_kitti_results", "write_ring_results"]

#: The file of a ring-view evaluation, beside the ``data`` folder of :func:`result_dir`.
RING_RESULTS = "ring_eval.npz"

_SCORE_FIELDS = tuple(TargetScore.__dataclass_fields__)


def result_dir(ctx: RunContext, method: str, round_: int) -> Path:
    """``DIR/eval/<method>/round_<kkk>/data``: the KITTI result files of one evaluation."""
    return ctx.run.root / "eval" / method / f"round_{round_:03d}" / "data"


def _replace_dir(out: Path, fill: Callable[[Path], None]) -> Path:
    """Fill a temporary sibling folder with ``fill(tmp)`` and rename it to ``out`` (so ``out``
    is complete or absent, also after a kill)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}."))
    try:
        fill(tmp)
        if out.exists():
            shutil.rmtree(out)
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def write_kitti_results(out: Path, frames: Sequence[Frame], boxes: Sequence[np.ndarray],
                        scores: Sequence[np.ndarray]) -> Path:
    """Per-frame Car detections (unified LiDAR frame) as KITTI result files in ``out`` (one
    ``<frame_id>.txt`` per frame, replaced as a whole). Boxes outside the front camera's view
    are left out, as the protocol does."""
    from wlst.eval import filter_fov, lidar_boxes_to_kitti, write_kitti_result_file

    def fill(tmp: Path) -> None:
        for f, b, s in zip(frames, boxes, scores):
            cam = f.cameras[0]
            kb, ks = filter_fov(np.asarray(b).reshape(-1, 7), np.asarray(s).reshape(-1), cam)
            write_kitti_result_file(tmp / f"{f.frame_id}.txt",
                                    lidar_boxes_to_kitti(kb, cam, "Car", scores=ks, frame_id=f.frame_id))

    return _replace_dir(out, fill)


def write_ring_results(path: Path, frame_ids: Sequence[str], gts: Sequence[np.ndarray], boxes: Sequence[np.ndarray],
                       scores: Sequence[np.ndarray]) -> Path:
    """Store one ring-view evaluation's inputs (:func:`~wlst.selftrain.evaluate.ring_eval_inputs`:
    per frame (M_f, 7) Car ground truth, (N_f, 7) detections and (N_f,) scores, unified LiDAR
    frame) as one ``.npz`` (no pickle), written atomically."""
    import io

    from wlst.atomic import atomic_write_bytes

    def cat(arrs: Sequence[np.ndarray], width: int) -> np.ndarray:
        return np.concatenate([np.asarray(a, np.float64).reshape(-1, width) for a in arrs]) if arrs else np.zeros((0, width))

    buf = io.BytesIO()
    np.savez(buf, frame_ids=np.array([str(f) for f in frame_ids]),
             gt_boxes=cat(gts, 7), gt_count=np.array([len(g) for g in gts], np.int64),
             det_boxes=cat(boxes, 7), det_scores=cat(scores, 1)[:, 0], det_count=np.array([len(b) for b in boxes], np.int64))
    return atomic_write_bytes(path, buf.getvalue())


def read_ring_results(path: Path) -> tuple[list[str], list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """The frame ids and per-frame ground truth, detections and scores of
    :func:`write_ring_results`."""
    import zipfile

    from wlst.errors import DataFormatError

    try:
        with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as z:
            ids = [str(x) for x in z["frame_ids"]]
            gc, dc = z["gt_count"], z["det_count"]
            g, d, s = z["gt_boxes"], z["det_boxes"], z["det_scores"]
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as e:
        raise DataFormatError(path, f"not a ring evaluation file: {e}") from None
    if not (len(ids) == len(gc) == len(dc) and gc.sum() == len(g) and dc.sum() == len(d) == len(s)):
        raise DataFormatError(path, "ring evaluation file: counts do not match the arrays")

    def split(a: np.ndarray, c: np.ndarray) -> list[np.ndarray]:
        return list(np.split(a, np.cumsum(c)[:-1])) if len(c) else []

    return ids, split(g, gc), split(d, dc), split(s, dc)


def evaluate(ctx: RunContext, model: torch.nn.Module) -> tuple[TargetScore, list[Any]]:
    """Score ``model`` on the target validation split (every rank gets the score and the
    gathered detections)."""
    val = ctx.data.target_val()
    dets = ctx.predict(model, val)
    s = evaluate_on_target(val, [d.boxes for d in dets], [d.scores for d in dets], ctx.cfg.data.target_protocol,
                           ctx.data.val_kitti_labels(val), eval_range=eval_range(ctx.cfg))
    return s, dets


def _kitti_files(ctx: RunContext) -> bool:
    return ctx.cfg.data.target_protocol == "kitti"


def eval_step(ctx: RunContext, key: str, ckpt: Path, files: Path | None = None,
              load: Callable[[Path], torch.nn.Module] | None = None) -> TargetScore:
    """The evaluation of checkpoint ``ckpt`` (step ``key``, run unless done), its KITTI result
    files in ``files`` (copied from the first evaluation's folder when the step was cached);
    ``load`` builds the detector of the checkpoint (default :meth:`RunContext.load_detector`)."""
    def fn() -> dict[str, Any]:
        s, dets = evaluate(ctx, (load or ctx.load_detector)(ckpt))
        out: dict[str, Any] = to_dict(s)
        if ctx.main and files is not None and _kitti_files(ctx):
            write_kitti_results(files, ctx.data.target_val(), [d.boxes for d in dets], [d.scores for d in dets])
            out["kitti_results"] = os.path.relpath(files, ctx.run.root)
        elif ctx.main and files is not None:
            val = ctx.data.target_val()
            inputs = ring_eval_inputs(val, [d.boxes for d in dets], [d.scores for d in dets], eval_range(ctx.cfg))
            write_ring_results(files.parent / RING_RESULTS, [f.frame_id for f in val], *inputs)
            out["ring_results"] = os.path.relpath(files.parent / RING_RESULTS, ctx.run.root)
        return out

    res = ctx.collective(key, fn)
    have = res.get("kitti_results")
    if ctx.main and files is not None and have and not files.is_dir():
        _copy_tree(ctx.run.root / have, files)
    ring = res.get("ring_results")
    if ctx.main and files is not None and ring and not (files.parent / RING_RESULTS).exists():
        from wlst.atomic import atomic_write_bytes

        files.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(files.parent / RING_RESULTS, (ctx.run.root / ring).read_bytes())
    return TargetScore(**{k: res[k] for k in _SCORE_FIELDS if k in res})


def _copy_tree(src: Path, dst: Path) -> None:
    def fill(tmp: Path) -> None:
        for p in sorted(src.glob("*.txt")):
            shutil.copyfile(p, tmp / p.name)

    _replace_dir(dst, fill)


def log_eval(ctx: RunContext, method: str, epoch: int, s: TargetScore) -> None:
    """Record (once) method ``method``'s score after ``epoch`` target epochs, and log it."""
    key = keys.eval_record(method, epoch)
    if ctx.recorded(key):
        return
    ctx.metric(key, {"kind": "eval", "method": method, "epoch": epoch, "ap_bev": s.ap_bev, "ap_3d": s.ap_3d,
                     "ap_bev_05": s.ap_bev_05, "ap_3d_05": s.ap_3d_05, **({"detail": s.detail} if s.detail else {})})
    ctx.info(f"[{method}] epoch {epoch}: AP_BEV {s.ap_bev:.2f}  AP_3D {s.ap_3d:.2f} (R40 @0.7, "
             f"{'moderate' if s.protocol == 'kitti' else 'ring'})")
