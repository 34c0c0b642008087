"""Frustum extraction, sampling and the frustum coordinate transform.

For each 2D box (pixels, in camera ``frame.box2d_camera[k]``) the LiDAR points projecting into
it (depth > ``min_depth``) are found with :func:`wlst._core.frustum_points`, then sampled to
``num_points`` rows laid out as ``[distinct points in random order..., duplicates...]``: all
of them when there are fewer (the rest drawn with replacement), ``num_points`` distinct ones
otherwise. ``n_unique`` records how many rows are distinct (the networks use it to compute
mask centroids over distinct points and to drop duplicate work at inference).

**Frustum frame.** The 2D box centre ``(u, v)`` is back-projected at depth ``ray_depth``
(100 m) to a unified-LiDAR point ``X``; the frustum frame is the LiDAR frame rotated about z
by ``-rot`` with ``rot = atan2(X_y, X_x)``, so the frustum's centre ray points along +x
(for a forward camera this is the paper's "rotate the ray onto the camera axis"; for side
cameras it also removes the camera's yaw, so every camera looks the same). Boxes map with
``centre_xy -> R(-rot) centre_xy``, ``heading -> heading - rot``; :func:`to_lidar` undoes
it. With ``frustum_transform=False``, ``rot = 0`` (the frustum frame is the LiDAR frame).

Nothing here caches frustums across calls; callers extract per epoch (with fresh
augmentation) and drop them after use.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from wlst import _core
from wlst.data.frame import Frame
from wlst.errors import InvalidInputError
from wlst.models.autolabeler.config import AutolabelerConfig

__all__ = [
    "FrustumSet",
    "FrustumTargets",
    "extract_frustums",
    "frame_rng",
    "points_in_box",
    "class_box_indices",
    "ray_angles",
    "scale_object",
    "to_lidar",
]


@dataclass(frozen=True)
class FrustumSet:
    """Sampled frustums (F of them) of one or more frames, ready for the networks.

    Attributes:
        points: (F, N, C) float32, frustum-frame xyz (metres), then rgb in [0, 1] if used.
        n_unique: (F,) int64, rows ``[:n_unique]`` of each frustum are distinct points.
        keys: (F, N) float32 random keys in [0, 1) that order the foreground gather.
        rot: (F,) float64 frustum rotation (radians; frustum = R_z(-rot) LiDAR).
        frame_index: (F,) int64 index of the frame in the caller's sequence.
        box2d_index: (F,) int64 index into that frame's ``boxes2d``.
        labels: (F, N) int64 per-point segmentation labels (1 = inside the object's box, 0 =
            outside, -1 = ignored: in the band ``ignore_margin`` around the box, see
            :func:`extract_frustums`) or None (inference).
        boxes: (F, 7) float64 target boxes in the frustum frame, or None.
        seg_ok: (F,) bool: the labels may supervise segmentation (finetune: confident
            pseudo box), or None.
    """

    points: npt.NDArray[np.float32]
    n_unique: npt.NDArray[np.int64]
    keys: npt.NDArray[np.float32]
    rot: npt.NDArray[np.float64]
    frame_index: npt.NDArray[np.int64]
    box2d_index: npt.NDArray[np.int64]
    labels: npt.NDArray[np.int64] | None = None
    boxes: npt.NDArray[np.float64] | None = None
    seg_ok: npt.NDArray[np.bool_] | None = None

    def __len__(self) -> int:
        return len(self.points)

    def take(self, idx: npt.ArrayLike) -> FrustumSet:
        """The frustums at ``idx`` (indices or bool mask)."""
        i = np.asarray(idx)
        opt = lambda a: None if a is None else a[i]  # noqa: E731
        return FrustumSet(
            self.points[i], self.n_unique[i], self.keys[i], self.rot[i], self.frame_index[i],
            self.box2d_index[i], opt(self.labels), opt(self.boxes), opt(self.seg_ok),
        )

    @staticmethod
    def concat(sets: Sequence[FrustumSet]) -> FrustumSet:
        """Concatenate (all with or all without targets)."""
        if not sets:
            raise InvalidInputError("FrustumSet.concat: nothing to concatenate")

        def cat(name: str) -> np.ndarray | None:
            vals = [getattr(s, name) for s in sets]
            if any(v is None for v in vals):
                return None
            return np.concatenate(vals)

        return FrustumSet(
            np.concatenate([s.points for s in sets]), np.concatenate([s.n_unique for s in sets]),
            np.concatenate([s.keys for s in sets]), np.concatenate([s.rot for s in sets]),
            np.concatenate([s.frame_index for s in sets]), np.concatenate([s.box2d_index for s in sets]),
            cat("labels"), cat("boxes"), cat("seg_ok"),
        )


@dataclass(frozen=True)
class FrustumTargets:
    """Training targets for some 2D boxes of a frame.

    Attributes:
        box2d_index: (T,) int64 2D boxes to extract.
        boxes: (T, 7) float64 unified-LiDAR target box of each.
        seg_ok: (T,) bool: whether its points may supervise segmentation.
    """

    box2d_index: npt.NDArray[np.int64]
    boxes: npt.NDArray[np.float64]
    seg_ok: npt.NDArray[np.bool_]


def frame_rng(seed: int, frame: Frame, *salt: int) -> np.random.Generator:
    """A generator determined by ``seed``, the frame's dataset and id, and ``salt``: the same
    frame gets the same sample wherever it sits in a batch or a dataset."""
    h = zlib.crc32(f"{frame.dataset}/{frame.frame_id}".encode())
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, h, *[int(s) & 0xFFFFFFFF for s in salt]])


def ray_angles(lidar_to_image: npt.ArrayLike, uv: npt.ArrayLike, depth: float) -> npt.NDArray[np.float64]:
    """Azimuth (radians, CCW from LiDAR +x) of the unified-LiDAR points that project to pixels
    ``uv`` (K, 2) at camera depth ``depth``."""
    m = np.asarray(lidar_to_image, np.float64)
    uv = np.asarray(uv, np.float64).reshape(-1, 2)
    h = np.concatenate([uv * depth, np.full((len(uv), 1), depth)], axis=1) - m[:, 3]
    x = np.linalg.solve(m[:, :3], h.T).T
    return np.arctan2(x[:, 1], x[:, 0])


def to_lidar(boxes: npt.ArrayLike, rot: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Frustum-frame boxes (F, 7) -> unified LiDAR frame (heading wrapped to [-pi, pi))."""
    b = np.asarray(boxes, np.float64).reshape(-1, 7).copy()
    r = np.asarray(rot, np.float64).reshape(-1)
    c, s = np.cos(r), np.sin(r)
    x, y = b[:, 0].copy(), b[:, 1].copy()
    b[:, 0] = c * x - s * y
    b[:, 1] = s * x + c * y
    b[:, 6] = (b[:, 6] + r + np.pi) % (2 * np.pi) - np.pi
    return b


def _to_frustum_boxes(boxes: np.ndarray, rot: np.ndarray) -> np.ndarray:
    return to_lidar(boxes, -rot)


def points_in_box(xyz: npt.NDArray[np.floating], box: npt.ArrayLike) -> npt.NDArray[np.bool_]:
    """(P,) mask of points ``xyz`` (P, >=3) strictly inside one box (7,)
    (:func:`wlst._core.points_in_boxes`' rule)."""
    return _core.points_in_boxes(np.ascontiguousarray(xyz, np.float64)[:, :3], np.asarray(box, np.float64).reshape(1, 7)) >= 0


def scale_object(
    xyz: npt.NDArray[np.float64], inside: npt.NDArray[np.bool_], box: npt.NDArray[np.float64], s: float | npt.ArrayLike
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.bool_], npt.NDArray[np.float64]]:
    """Random object scaling: scale the object about its bottom centre by ``s``.

    ``s`` is one factor (isotropic: the box frame need not be entered) or three, for the box's
    length, width and height axes (the points scale along the box's own axes). The points
    ``inside`` the box and the box itself are scaled; background points that the scaled box now
    covers are removed. Returns ``(xyz', inside', box')`` (rows may be fewer).
    """
    bc = box[:3] - np.array([0.0, 0.0, box[5] / 2])
    out = xyz.copy()
    f = np.asarray(s, np.float64)
    nb = box.copy()
    if f.ndim == 0:
        out[inside] = bc + float(f) * (xyz[inside] - bc)
    else:
        f = f.reshape(3)
        c, sn = math.cos(box[6]), math.sin(box[6])
        rot = np.array([[c, -sn, 0.0], [sn, c, 0.0], [0.0, 0.0, 1.0]])  # box frame -> LiDAR frame
        out[inside] = bc + ((xyz[inside] - bc) @ rot) * f @ rot.T
    nb[3:6] *= f
    nb[2] = bc[2] + nb[5] / 2
    keep = inside | ~points_in_box(out, nb)
    return out[keep], inside[keep], nb


def _sample(n: int, num: int, rng: np.random.Generator) -> np.ndarray:
    """Indices ``[distinct..., duplicates...]`` of length ``num`` from ``n >= 1`` points."""
    if n >= num:
        return rng.choice(n, num, replace=False)
    return np.concatenate([rng.permutation(n), rng.integers(0, n, num - n)])


def _load_rgb(path: str | None) -> np.ndarray | None:
    if path is None:
        return None
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"))


def _sample_rgb(img: np.ndarray | None, xyz: np.ndarray, lidar_to_image: np.ndarray) -> np.ndarray:
    if img is None:
        return np.zeros((len(xyz), 3), np.float32)
    m = np.asarray(lidar_to_image, np.float64)
    h = xyz @ m[:, :3].T + m[:, 3]
    d = np.maximum(h[:, 2], 1e-6)
    u = np.clip(np.floor(h[:, 0] / d), 0, img.shape[1] - 1).astype(np.int64)
    v = np.clip(np.floor(h[:, 1] / d), 0, img.shape[0] - 1).astype(np.int64)
    return img[v, u].astype(np.float32) / 255.0


def _jitter_boxes(b2: np.ndarray, frac: float, rng: np.random.Generator) -> np.ndarray:
    w = (b2[:, 2] - b2[:, 0])[:, None]
    h = (b2[:, 3] - b2[:, 1])[:, None]
    d = rng.uniform(-frac, frac, size=b2.shape) * np.concatenate([w, h, w, h], axis=1)
    out = b2 + d
    # keep the box non-degenerate: at least half its original size around the jittered centre
    cx, cy = (out[:, 0] + out[:, 2]) / 2, (out[:, 1] + out[:, 3]) / 2
    hw = np.maximum((out[:, 2] - out[:, 0]) / 2, w[:, 0] / 4)
    hh = np.maximum((out[:, 3] - out[:, 1]) / 2, h[:, 0] / 4)
    return np.stack([cx - hw, cy - hh, cx + hw, cy + hh], axis=1)


def class_box_indices(frame: Frame, classes: Sequence[str]) -> npt.NDArray[np.int64]:
    """Indices of the frame's 2D boxes whose class is in ``classes``."""
    if len(frame.boxes2d) == 0:
        return np.zeros(0, np.int64)
    return np.nonzero(np.isin(np.asarray(frame.box2d_names), list(classes)))[0].astype(np.int64)


def extract_frustums(
    frame: Frame,
    config: AutolabelerConfig,
    rng: np.random.Generator,
    *,
    frame_index: int = 0,
    box2d_index: npt.ArrayLike | None = None,
    targets: FrustumTargets | None = None,
    jitter: float = 0.0,
    scale_range: tuple[float, float] | None = None,
    scale_per_axis: bool = False,
    min_object_points: int = 0,
    ignore_margin: float = 0.0,
) -> tuple[FrustumSet | None, npt.NDArray[np.int64]]:
    """Extract and sample the frustums of some 2D boxes of ``frame``.

    Args:
        frame: the frame (unified LiDAR frame; see :class:`~wlst.data.Frame`).
        config: model config (points per frustum, transform switch, rgb, depths).
        rng: sampling / augmentation generator.
        frame_index: stored in the result's ``frame_index``.
        box2d_index: 2D boxes to use (default: those of ``config.classes``); ignored when
            ``targets`` is given.
        targets: training targets (box per 2D box); None for inference.
        jitter: 2D box edge jitter (fraction of the box size), training only.
        scale_range: random object scaling range, or None; needs ``targets``.
        scale_per_axis: draw the scaling factor for length, width and height apart (three
            draws from ``scale_range``) instead of one for all three.
        min_object_points: with ``targets``, frustums whose target box holds fewer points are
            dropped (not counted as empty).
        ignore_margin: with ``targets``, points outside the target box but inside it grown by
            this much (metres) on every side get label -1 (neither object nor background), as
            PointRCNN's segmentation targets do around ground-truth boxes; meant for uncertain
            target boxes (pseudo-labels), whose edges may cut through the object.

    Returns:
        ``(frustums or None, empty)``: ``empty`` lists the 2D boxes (indices into
        ``frame.boxes2d``) whose frustum holds no point; they get no frustum.
    """
    if targets is not None:
        sel = np.asarray(targets.box2d_index, np.int64)
    elif box2d_index is not None:
        sel = np.asarray(box2d_index, np.int64).reshape(-1)
    else:
        sel = class_box_indices(frame, config.classes)
    if len(sel) and (sel.min() < 0 or sel.max() >= len(frame.boxes2d)):
        raise InvalidInputError(f"frame {frame.frame_id}: box2d_index out of range")
    if not (math.isfinite(ignore_margin) and ignore_margin >= 0):
        raise InvalidInputError(f"argument 'ignore_margin': must be a finite number >= 0, got {ignore_margin!r}")
    if len(sel) == 0:
        return None, np.zeros(0, np.int64)
    b2 = np.asarray(frame.boxes2d, np.float64)[sel]
    if jitter > 0:
        b2 = _jitter_boxes(b2, jitter, rng)
    cams = np.asarray(frame.box2d_camera)[sel]
    pts_all = frame.points  # (N, C): the core reads x, y, z of C-contiguous rows without a copy
    num = config.num_points
    out_pts, out_nu, out_rot, out_b2i, out_lab, out_box, out_seg = [], [], [], [], [], [], []
    empty: list[int] = []
    for cam_id in np.unique(cams):
        rows = np.nonzero(cams == cam_id)[0]
        cam = frame.cameras[int(cam_id)]
        m = np.asarray(cam.lidar_to_image, np.float64)
        offsets, indices = _core.frustum_points(pts_all, m, b2[rows], min_depth=config.min_depth)
        if config.frustum_transform:
            centres = np.stack([(b2[rows, 0] + b2[rows, 2]) / 2, (b2[rows, 1] + b2[rows, 3]) / 2], 1)
            rots = ray_angles(m, centres, config.ray_depth)
        else:
            rots = np.zeros(len(rows))
        img = None
        if config.use_rgb:
            paths = frame.image_paths
            img = _load_rgb(paths[int(cam_id)] if int(cam_id) < len(paths) else None)
        for j, r in enumerate(rows):
            idx = indices[offsets[j] : offsets[j + 1]]
            if len(idx) == 0:
                empty.append(int(sel[r]))
                continue
            xyz = pts_all[idx, :3].astype(np.float64)
            box = None
            inside = None
            if targets is not None:
                box = np.asarray(targets.boxes[r], np.float64)
                inside = points_in_box(xyz, box)
                if inside.sum() < min_object_points:
                    continue
                if scale_range is not None and scale_range != (1.0, 1.0):
                    f = rng.uniform(*scale_range, 3) if scale_per_axis else float(rng.uniform(*scale_range))
                    xyz, inside, box = scale_object(xyz, inside, box, f)
            pick = _sample(len(xyz), num, rng)
            p = xyz[pick]
            feats = [p]
            if config.use_rgb:
                feats.append(_sample_rgb(img, p, m))
            rot = float(rots[j])
            c, s = np.cos(-rot), np.sin(-rot)
            pc = np.concatenate(feats, axis=1).astype(np.float64)
            x, y = pc[:, 0].copy(), pc[:, 1].copy()
            pc[:, 0] = c * x - s * y
            pc[:, 1] = s * x + c * y
            out_pts.append(pc.astype(np.float32))
            out_nu.append(min(len(xyz), num))
            out_rot.append(rot)
            out_b2i.append(int(sel[r]))
            if targets is not None:
                assert inside is not None and box is not None
                lab = inside.astype(np.int64)
                if ignore_margin > 0:
                    grown = box.copy()
                    grown[3:6] += 2 * ignore_margin
                    lab[points_in_box(xyz, grown) & ~inside] = -1
                out_lab.append(lab[pick])
                out_box.append(_to_frustum_boxes(box[None], np.array([rot]))[0])
                out_seg.append(bool(targets.seg_ok[r]))
    empty_arr = np.array(sorted(empty), np.int64)
    if not out_pts:
        return None, empty_arr
    f = len(out_pts)
    fs = FrustumSet(
        points=np.stack(out_pts),
        n_unique=np.array(out_nu, np.int64),
        keys=rng.random((f, num), dtype=np.float32),
        rot=np.array(out_rot, np.float64),
        frame_index=np.full(f, frame_index, np.int64),
        box2d_index=np.array(out_b2i, np.int64),
        labels=np.stack(out_lab) if targets is not None else None,
        boxes=np.stack(out_box) if targets is not None else None,
        seg_ok=np.array(out_seg, bool) if targets is not None else None,
    )
    return fs, empty_arr
