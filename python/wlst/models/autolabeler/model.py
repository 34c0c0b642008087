"""The autolabeler: training on the source, labelling, and the self-training hooks.

Typical use::

    al = Autolabeler(AutolabelerConfig(train=AutolabelerTrainConfig(seg_epochs=20, box_epochs=40)))
    al.fit(source_frames, checkpoint_dir=run / "autolabeler")    # resumable
    results = al.label_frames(target_frames)                    # one AutolabelResult per frame
    al.finetune(target_frames, [r.boxes for r in fused], [r.scores for r in fused], round_index=1)

Boxes in and out are in the frames' unified LiDAR frame (:mod:`wlst.boxes` convention).
Target frames are only ever read through :meth:`Frame.without_3d_labels`, so no target 3D
ground truth can reach training.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import torch
import torch.nn.functional as F
from tqdm.auto import tqdm

from wlst.atomic import atomic_write_json
from wlst.config import from_dict, to_dict
from wlst.data.frame import Frame
from wlst.errors import CheckpointError, InvalidInputError
from wlst.models.autolabeler.config import AutolabelerConfig, AutolabelerTrainConfig, FinetuneConfig
from wlst.models.autolabeler.frustum import (
    FrustumSet,
    FrustumTargets,
    class_box_indices,
    extract_frustums,
    frame_rng,
    to_lidar,
)
from wlst.models.autolabeler.losses import box_loss
from wlst.models.autolabeler.matching import inference_batches, match_pseudo_boxes
from wlst.models.autolabeler.nets import AutolabelerNet
from wlst.train.batchnorm import freeze_batchnorm
from wlst.train.checkpoint import load_checkpoint, save_checkpoint

__all__ = ["AutolabelResult", "Autolabeler", "EpochLog", "inference_batches", "match_pseudo_boxes"]

CHECKPOINT_NAME = "autolabeler.safetensors"
CONFIG_NAME = "autolabeler.json"
_PHASES = ("seg", "box")
#: Config fields that change the networks or their inputs: a checkpoint resumes only if equal.
_ARCH_KEYS = ("num_points", "num_mask_points", "frustum_transform", "mask_transform", "absolute_z", "cascade", "use_rgb",
              "classes", "min_depth", "ray_depth", "num_heading_bins", "templates")


@dataclass(frozen=True)
class AutolabelResult:
    """The autolabeler's boxes for one frame: one per 2D box whose frustum holds points.

    Attributes:
        boxes: (K, 7) float64, unified LiDAR frame (:mod:`wlst.boxes`).
        scores: (K,) float32 IoU-head confidence in [0, 1] (predicted 3D IoU).
        box2d_index: (K,) int64 index into ``frame.boxes2d`` of the weak label of each box.
        n_empty: number of the frame's considered 2D boxes whose frustum held no point.
        empty_box2d_index: (n_empty,) int64 those 2D boxes.
    """

    boxes: npt.NDArray[np.float64]
    scores: npt.NDArray[np.float32]
    box2d_index: npt.NDArray[np.int64]
    n_empty: int
    empty_box2d_index: npt.NDArray[np.int64]

    def __len__(self) -> int:
        return len(self.boxes)


@dataclass(frozen=True)
class EpochLog:
    """One training epoch.

    Attributes:
        phase: "seg" / "box" (source) or "ft_seg" / "ft_box" (target fine-tuning).
        epoch: 0-based epoch within the phase.
        loss: mean training loss.
        frustums: frustums trained on.
        seconds: wall time.
        lr: learning rate of the epoch.
        metric: seg phases: point accuracy; box phases: mean 3D IoU of the final stage's boxes
            with their targets (on the training batches, augmentation included).
    """

    phase: str
    epoch: int
    loss: float
    frustums: int
    seconds: float
    lr: float
    metric: float

    @property
    def frustums_per_s(self) -> float:
        """Training throughput."""
        return self.frustums / self.seconds if self.seconds > 0 else float("nan")


class _WeakFrames(Sequence[Frame]):
    """A lazy view of target frames with their 3D labels removed."""

    def __init__(self, frames: Sequence[Frame]) -> None:
        self._frames = frames

    def __len__(self) -> int:
        return len(self._frames)

    def __getitem__(self, i: int) -> Frame:  # type: ignore[override]
        return self._frames[i].without_3d_labels()


def _step_decay(tcfg: Any, epoch: int) -> float:
    """The step learning-rate factor of ``tcfg`` at ``epoch``: x ``lr_decay`` every
    ``lr_decay_every`` epochs, floored at ``lr_floor / lr``."""
    return float(max(tcfg.lr_decay ** (epoch // tcfg.lr_decay_every), tcfg.lr_floor / tcfg.lr))


def _epoch_seed(seed: int, phase: str, epoch: int, round_index: int = 0) -> list[int]:
    return [int(seed) & 0xFFFFFFFF, (["seg", "box", "ft_seg", "ft_box"].index(phase)), int(epoch), int(round_index)]


class Autolabeler:
    """The frustum PointNet cascade that lifts 2D boxes to 3D boxes (paper Sec. III-B.1).

    Args:
        config: model, training and fine-tuning configuration.
        device: torch device for training and inference.
    """

    def __init__(self, config: AutolabelerConfig | None = None, device: str | torch.device = "cpu") -> None:
        self.config = config or AutolabelerConfig()
        self.device = torch.device(device)
        self.net = AutolabelerNet(self.config).to(self.device)

    # ------------------------------------------------------------------ persistence

    def save(self, path: str | Path, meta: dict | None = None) -> Path:
        """Write the weights + config to ``path`` (``.safetensors``, atomic) and the config to
        ``path`` with suffix ``.json`` (atomic). Returns ``path``."""
        p = Path(path)
        m = {"kind": "autolabeler", "config": to_dict(self.config), **(meta or {})}
        save_checkpoint(p, self.net.state_dict(), None, meta=m)
        atomic_write_json(p.with_suffix(".json"), to_dict(self.config))
        return p

    @classmethod
    def load(cls, path: str | Path, device: str | torch.device = "cpu") -> Autolabeler:
        """Read a model written by :meth:`save` or by :meth:`fit`'s checkpoints."""
        ck = load_checkpoint(path)
        if ck.meta.get("kind") != "autolabeler" or "config" not in ck.meta:
            raise CheckpointError(f"{path}: not an autolabeler checkpoint")
        al = cls(from_dict(AutolabelerConfig, ck.meta["config"]), device=device)
        try:
            al.net.load_state_dict(ck.model_state)
        except RuntimeError as e:
            raise CheckpointError(f"{path}: weights do not fit the stored config ({e})") from None
        return al

    # ------------------------------------------------------------------ batches

    def _tensors(self, fs: FrustumSet, length: int | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        n = length or fs.points.shape[1]
        pts = torch.from_numpy(np.ascontiguousarray(fs.points[:, :n])).to(self.device)
        keys = torch.from_numpy(np.ascontiguousarray(fs.keys[:, :n])).to(self.device)
        nu = torch.from_numpy(fs.n_unique).to(self.device)
        return pts, keys, nu

    def _batches(
        self,
        frames: Sequence[Frame],
        build: Callable[[int, Frame, np.random.Generator], FrustumSet | None],
        rng: np.random.Generator,
        batch_size: int,
        frames_per_chunk: int,
        bar: tqdm[object],
    ) -> Iterator[FrustumSet]:
        """Shuffled training batches: frames in random order, extracted ``frames_per_chunk`` at
        a time, frustums shuffled within (plus the previous chunk's remainder)."""
        order = rng.permutation(len(frames))
        left: FrustumSet | None = None
        for start in range(0, len(order), frames_per_chunk):
            sets = [] if left is None else [left]
            for i in order[start : start + frames_per_chunk]:
                fs = build(int(i), frames[int(i)], rng)
                if fs is not None:
                    sets.append(fs)
            bar.update(len(order[start : start + frames_per_chunk]))
            if not sets:
                continue
            pool = FrustumSet.concat(sets)
            pool = pool.take(rng.permutation(len(pool)))
            full = len(pool) // batch_size * batch_size
            for b in range(0, full, batch_size):
                yield pool.take(np.arange(b, b + batch_size))
            left = pool.take(np.arange(full, len(pool))) if full < len(pool) else None
        if left is not None and len(left) >= 2:
            yield left

    # ------------------------------------------------------------------ steps

    def _seg_step(self, fs: FrustumSet, opt: torch.optim.Optimizer) -> tuple[float, float, int]:
        if fs.seg_ok is not None and not fs.seg_ok.all():
            fs = fs.take(fs.seg_ok)
        if len(fs) < 2 or fs.labels is None:
            return 0.0, 0.0, 0
        labels = torch.from_numpy(fs.labels).to(self.device)
        counted = labels >= 0
        if not bool(counted.any()):
            return 0.0, 0.0, 0
        pts, _, _ = self._tensors(fs)
        logits = self.net.seg(pts)
        loss = F.cross_entropy(logits.reshape(-1, 2), labels.reshape(-1), ignore_index=-1)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        acc = float((logits.detach().argmax(-1) == labels)[counted].float().mean())
        return float(loss.detach()), acc, len(fs)

    def _box_step(self, fs: FrustumSet, opt: torch.optim.Optimizer) -> tuple[float, float, int]:
        if fs.boxes is None:
            return 0.0, 0.0, 0
        # the frozen (eval-mode) segmentation is per point, so only the distinct rows are fed
        pts, keys, nu = self._tensors(fs, int(fs.n_unique.max()))
        with torch.no_grad():
            mask = self.net.foreground(self.net.segment(pts), nu)
        out = self.net.forward_boxes(pts, mask, keys, count=self.config.num_mask_points)
        gt = torch.from_numpy(fs.boxes).to(self.device, torch.float32)
        loss = box_loss(self.config, self.net.coder, out, gt)
        opt.zero_grad(set_to_none=True)
        loss.total.backward()
        opt.step()
        return float(loss.total.detach()), loss.mean_iou[-1], len(fs)

    def _set_mode(self, phase: str, frozen_bn: bool = False) -> list[torch.nn.Parameter]:
        """Train/eval modes and the trainable parameters of a phase; ``frozen_bn``: every
        batch norm normalises with its running statistics and leaves them unchanged (its
        scale and shift still train)."""
        seg_phase = phase in ("seg", "ft_seg")
        self.net.train()
        if seg_phase:
            for m in (self.net.box1, self.net.box2):
                if m is not None:
                    m.eval()
            params = list(self.net.seg.parameters())
        else:
            self.net.seg.eval()
            params = [p for n, p in self.net.named_parameters() if not n.startswith("seg.")]
        if frozen_bn:
            freeze_batchnorm(self.net)
        ids = {id(p) for p in params}
        for p in self.net.parameters():
            p.requires_grad_(id(p) in ids)
        return params

    def _run_epoch(
        self,
        phase: str,
        epoch: int,
        frames: Sequence[Frame],
        build: Callable[[int, Frame, np.random.Generator], FrustumSet | None],
        opt: torch.optim.Optimizer,
        seed: list[int],
        batch_size: int,
        frames_per_chunk: int,
        progress: bool,
        frozen_bn: bool = False,
    ) -> EpochLog:
        self._set_mode(phase, frozen_bn)
        step = self._seg_step if phase in ("seg", "ft_seg") else self._box_step
        rng = np.random.default_rng(seed)
        t0 = time.perf_counter()
        tot_loss = tot_metric = 0.0
        n_fr = 0
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(rng.integers(0, 2**63 - 1)))
            with tqdm(total=len(frames), desc=f"autolabeler {phase} {epoch}", disable=not progress, leave=False) as bar:
                for fs in self._batches(frames, build, rng, batch_size, frames_per_chunk, bar):
                    loss, metric, n = step(fs, opt)
                    tot_loss += loss * n
                    tot_metric += metric * n
                    n_fr += n
                    if n:
                        bar.set_postfix(loss=f"{loss:.3f}")
        for p in self.net.parameters():
            p.requires_grad_(True)
        dt = time.perf_counter() - t0
        lr = float(opt.param_groups[0]["lr"])
        d = max(n_fr, 1)
        return EpochLog(phase, epoch, tot_loss / d, n_fr, dt, lr, tot_metric / d)

    # ------------------------------------------------------------------ source training

    def _source_build(self, train: AutolabelerTrainConfig) -> Callable[[int, Frame, np.random.Generator], FrustumSet | None]:
        cfg = self.config

        def build(i: int, frame: Frame, rng: np.random.Generator) -> FrustumSet | None:
            cand = class_box_indices(frame, cfg.classes)
            link = np.asarray(frame.box2d_to_box3d)[cand]
            b2 = np.asarray(frame.boxes2d)[cand]
            ok = (link >= 0) & ((b2[:, 3] - b2[:, 1]) >= train.min_box2d_height)
            if not ok.any():
                return None
            tg = FrustumTargets(cand[ok], np.asarray(frame.boxes3d, np.float64)[link[ok]], np.ones(int(ok.sum()), bool))
            scale = tuple(train.object_scale_range) if train.object_scale_range != (1.0, 1.0) else None
            fs, _ = extract_frustums(
                frame, cfg, rng, frame_index=i, targets=tg, jitter=train.box2d_jitter,
                scale_range=scale,  # type: ignore[arg-type]
                scale_per_axis=train.object_scale_per_axis,
                min_object_points=train.min_object_points,
            )
            return fs

        return build

    def fit(
        self,
        source_frames: Sequence[Frame],
        train: AutolabelerTrainConfig | None = None,
        *,
        checkpoint_dir: str | Path | None = None,
        resume: bool = False,
        phases: Sequence[str] = _PHASES,
    ) -> list[EpochLog]:
        """Pre-train on labelled source frames: segmentation, then the box nets (segmentation
        frozen).

        Args:
            source_frames: frames with 3D boxes and 2D boxes linked to them
                (``box2d_to_box3d``); any ``Sequence`` (read lazily, one chunk at a time).
            train: schedule (default ``config.train``).
            checkpoint_dir: if given, ``autolabeler.safetensors`` (weights, optimizer, scheduler,
                phase/epoch, history; atomic) is written there after every epoch, plus
                ``autolabeler.json`` (the config).
            resume: continue from ``checkpoint_dir``'s checkpoint if it exists (the per-epoch
                seeding makes the result equal to an uninterrupted run).
            phases: the phases to run, a subset of ``("seg", "box")`` in that order (e.g. only
                ``("box",)`` after copying a trained segmentation net).

        Returns:
            The per-epoch logs (including those restored from the checkpoint).
        """
        tcfg = train or self.config.train
        for ph in phases:
            if ph not in _PHASES:
                raise InvalidInputError(f"argument 'phases': unknown phase {ph!r}")
        ck_path = Path(checkpoint_dir) / CHECKPOINT_NAME if checkpoint_dir is not None else None
        history: list[EpochLog] = []
        done: dict[str, int] = {}
        state = None
        if ck_path is not None:
            atomic_write_json(ck_path.with_suffix(".json"), to_dict(self.config))
            if resume and ck_path.exists():
                ck = load_checkpoint(ck_path)
                theirs = ck.meta.get("config", {})
                ours = to_dict(self.config)
                default = to_dict(AutolabelerConfig())  # keys newer than the checkpoint: their default
                diff = [k for k in _ARCH_KEYS if theirs.get(k, default[k]) != ours.get(k)]
                if ck.meta.get("kind") != "autolabeler" or diff:
                    raise CheckpointError(f"{ck_path}: cannot resume, the checkpoint's model differs in {diff or 'kind'}")
                self.net.load_state_dict(ck.model_state)
                done = {str(k): int(v) for k, v in ck.meta.get("done", {}).items()}
                history = [EpochLog(**h) for h in ck.meta.get("history", [])]
                state = ck.optimizer_state
        build = self._source_build(tcfg)
        for ph in phases:
            epochs = tcfg.seg_epochs if ph == "seg" else tcfg.box_epochs
            start = done.get(ph, 0)
            if start >= epochs:
                continue
            params = self._set_mode(ph)
            opt = torch.optim.Adam(params, lr=tcfg.lr, weight_decay=tcfg.weight_decay)
            sched = torch.optim.lr_scheduler.LambdaLR(opt, functools.partial(_step_decay, tcfg))
            if state is not None and state.get("phase") == ph and start > 0:
                opt.load_state_dict(state["optimizer"])
                sched.load_state_dict(state["scheduler"])
            for e in range(start, epochs):
                log = self._run_epoch(ph, e, source_frames, build, opt, _epoch_seed(tcfg.seed, ph, e),
                                      tcfg.batch_size, tcfg.frames_per_chunk, tcfg.progress)
                sched.step()
                history.append(log)
                done[ph] = e + 1
                if ck_path is not None:
                    meta = {"kind": "autolabeler", "config": to_dict(self.config), "done": done,
                            "history": [to_dict(h) for h in history]}
                    save_checkpoint(ck_path, self.net.state_dict(),
                                    {"phase": ph, "optimizer": opt.state_dict(), "scheduler": sched.state_dict()},
                                    meta=meta)
        self.net.eval()
        return history

    # ------------------------------------------------------------------ target fine-tuning

    def finetune(
        self,
        target_frames: Sequence[Frame],
        pseudo_boxes: Sequence[npt.ArrayLike],
        pseudo_scores: Sequence[npt.ArrayLike] | None = None,
        *,
        box2d_index: Sequence[npt.ArrayLike] | None = None,
        config: FinetuneConfig | None = None,
        box_lr: float | None = None,
        round_index: int = 0,
    ) -> list[EpochLog]:
        """Re-train on weakly-labelled target frames with pseudo-labels (self-training hook).

        Each target 2D box matched to a pseudo box (:func:`match_pseudo_boxes`: provenance
        first, else projected-rectangle IoU >= ``match_iou2d``) becomes a training frustum with
        that box as its target. First the segmentation refresh (``seg_epochs`` at ``seg_lr``,
        labels = points inside the matched pseudo box, only for confident boxes: score >=
        ``seg_min_score``; points in a band of ``seg_ignore_margin`` around the box are ignored),
        then the box nets (``box_epochs`` at ``box_lr``, segmentation
        frozen). Frames are read only through ``Frame.without_3d_labels()``; frustums are not
        dropped for holding few points of any target ground truth (there is none to look at);
        they are dropped when their *pseudo* box holds no point.

        Args:
            target_frames: target frames (3D labels, if any, are stripped on access).
            pseudo_boxes: per frame, (B_i, 7) pseudo boxes (unified LiDAR frame).
            pseudo_scores: per frame, (B_i,) confidences (default: all confident).
            box2d_index: per frame, (B_i,) provenance 2D-box index or -1 (optional).
            config: schedule (default ``config.finetune``).
            box_lr: overrides ``config.box_lr`` (e.g. a one-cycle value for this round).
            round_index: self-training round; varies the augmentation seed between rounds.

        Returns:
            The per-epoch logs ("ft_seg" then "ft_box").
        """
        fcfg = config or self.config.finetune
        n = len(target_frames)
        if len(pseudo_boxes) != n or (pseudo_scores is not None and len(pseudo_scores) != n) or (
            box2d_index is not None and len(box2d_index) != n
        ):
            raise InvalidInputError("finetune: target_frames, pseudo_boxes, pseudo_scores and box2d_index lengths differ")
        frames = _WeakFrames(target_frames)
        targets: list[FrustumTargets | None] = []
        for i in range(n):
            pb = np.asarray(pseudo_boxes[i], np.float64).reshape(-1, 7)
            sc = np.ones(len(pb), np.float32) if pseudo_scores is None else np.asarray(pseudo_scores[i], np.float32).reshape(-1)
            if len(sc) != len(pb):
                raise InvalidInputError(f"finetune: frame {i}: {len(pb)} boxes but {len(sc)} scores")
            if len(pb) == 0:
                targets.append(None)
                continue
            k2d, kp = match_pseudo_boxes(frames[i], pb, self.config.classes, fcfg.match_iou2d,
                                         None if box2d_index is None else box2d_index[i])
            targets.append(FrustumTargets(k2d, pb[kp], sc[kp] >= fcfg.seg_min_score) if len(k2d) else None)
        cfg = self.config

        def make_build(seg_only: bool) -> Callable[[int, Frame, np.random.Generator], FrustumSet | None]:
            def build(i: int, frame: Frame, rng: np.random.Generator) -> FrustumSet | None:
                tg = targets[i]
                if tg is None:
                    return None
                if seg_only:
                    if not tg.seg_ok.any():
                        return None
                    tg = FrustumTargets(tg.box2d_index[tg.seg_ok], tg.boxes[tg.seg_ok], tg.seg_ok[tg.seg_ok])
                fs, _ = extract_frustums(frame, cfg, rng, frame_index=i, targets=tg, jitter=fcfg.box2d_jitter,
                                         min_object_points=1, ignore_margin=fcfg.seg_ignore_margin)
                return fs

            return build

        logs: list[EpochLog] = []
        for ph, epochs, lr, build in (
            ("ft_seg", fcfg.seg_epochs, fcfg.seg_lr, make_build(True)),
            ("ft_box", fcfg.box_epochs, box_lr if box_lr is not None else fcfg.box_lr, make_build(False)),
        ):
            if epochs == 0:
                continue
            params = self._set_mode(ph, fcfg.freeze_batchnorm)
            opt = torch.optim.Adam(params, lr=lr, weight_decay=fcfg.weight_decay)
            for e in range(epochs):
                logs.append(self._run_epoch(ph, e, frames, build, opt, _epoch_seed(fcfg.seed, ph, e, round_index),
                                            fcfg.batch_size, fcfg.frames_per_chunk, fcfg.progress,
                                            fcfg.freeze_batchnorm))
        self.net.eval()
        return logs

    # ------------------------------------------------------------------ inference

    @property
    def inference_dtype(self) -> torch.dtype:
        """The dtype labelling runs in (``config.inference_precision`` resolved on this device)."""
        p = self.config.inference_precision
        if p == "auto":
            native = self.device.type == "cpu" and (torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported())
            return torch.bfloat16 if native else torch.float32
        return torch.bfloat16 if p == "bfloat16" else torch.float32

    def _infer(self, fs: FrustumSet) -> tuple[np.ndarray, np.ndarray]:
        """Final boxes (F, 7) in the unified LiDAR frame and scores (F,) of a frustum batch.

        Only the distinct rows are fed (``[:max n_unique]``; shorter frustums keep their
        duplicates, which change no max-pool), and the box nets get at most
        ``num_mask_points`` gathered points, without padding duplicates: the same function as
        the full-size input, with less work.
        """
        length = int(fs.n_unique.max())
        pts, keys, nu = self._tensors(fs, length)
        mask = self.net.foreground(self.net.segment(pts), nu)
        out = self.net.forward_boxes(pts, mask, keys, count=None)
        box = out.final.box.float()
        score = torch.sigmoid(out.final.iou_logit.float())
        return to_lidar(box.cpu().double().numpy(), fs.rot), score.cpu().numpy().astype(np.float32)

    def label_frames(self, frames: Sequence[Frame], *, progress: bool = False) -> list[AutolabelResult]:
        """Label every 2D box (of ``config.classes``) of every frame; batched across frames.

        Deterministic: each frame's point sampling is seeded by ``config.seed`` and the frame's
        id, so a frame gets the same boxes in any batch. Frustums without points produce no
        box and are counted in ``n_empty``.

        Returns:
            One :class:`AutolabelResult` per frame, in order.
        """
        cfg = self.config
        bs = cfg.inference_batch_size
        boxes: list[list[np.ndarray]] = [[] for _ in frames]
        scores: list[list[np.ndarray]] = [[] for _ in frames]
        b2i: list[list[np.ndarray]] = [[] for _ in frames]
        empties: list[np.ndarray] = [np.zeros(0, np.int64) for _ in frames]
        pool: list[FrustumSet] = []
        pooled = 0

        def flush() -> None:
            nonlocal pool, pooled
            if not pool:
                return
            allf = FrustumSet.concat(pool)
            for idx in inference_batches(allf.n_unique, bs * cfg.num_points):
                part = allf.take(idx)
                bx, sc = self._infer(part)
                for fi in np.unique(part.frame_index):
                    sel = part.frame_index == fi
                    boxes[fi].append(bx[sel])
                    scores[fi].append(sc[sel])
                    b2i[fi].append(part.box2d_index[sel])
            pool, pooled = [], 0

        with self.net.frozen(self.inference_dtype), torch.inference_mode():
            for i in tqdm(range(len(frames)), desc="autolabeler label", disable=not progress, leave=False):
                frame = frames[i]
                fs, empty = extract_frustums(frame, cfg, frame_rng(cfg.seed, frame), frame_index=i)
                empties[i] = empty
                if fs is not None:
                    pool.append(fs)
                    pooled += len(fs)
                if pooled >= 8 * bs:
                    flush()
            flush()
        out = []
        for i in range(len(frames)):
            if b2i[i]:
                k = np.concatenate(b2i[i])
                o = np.argsort(k)
                res = AutolabelResult(np.concatenate(boxes[i])[o], np.concatenate(scores[i])[o], k[o],
                                      len(empties[i]), empties[i])
            else:
                res = AutolabelResult(np.zeros((0, 7)), np.zeros(0, np.float32), np.zeros(0, np.int64),
                                      len(empties[i]), empties[i])
            out.append(res)
        return out

    def label(self, frame: Frame) -> AutolabelResult:
        """Label one frame (see :meth:`label_frames`)."""
        return self.label_frames([frame])[0]

