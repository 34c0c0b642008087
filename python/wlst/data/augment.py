"""Data augmentations on frames: world flip / rotation / scaling, object rotation, random
object scaling (ROS), statistical normalisation (SN) and the curriculum wrapper (CDA).

Every augmentation is a frozen dataclass called as ``aug(frame, rng) -> Frame`` with a
seeded :class:`numpy.random.Generator`; it returns a **new** frame (inputs, including
memory-mapped cache arrays, are never written). Points and boxes stay consistent: a point
strictly inside box ``i`` before (:func:`wlst._core.points_in_boxes`, lowest index where boxes
overlap) is strictly inside the transformed box ``i`` after; float32 rounding that would
push such a point across a face is undone by moving it inwards (by ~1e-5 of the box size).

World transforms (flip, rotation, scaling about the origin of the unified frame, where the
ground is near z = 0) also update every camera's ``lidar_to_image`` / ``lidar_to_camera``, so
2D boxes and projections keep matching. Object-level transforms (rotation, ROS, SN) change
3D boxes and their points only; 2D boxes are left as they were.

Ranges follow the released ST3D/WLST configs (see ``REFERENCE.md``); :class:`Curriculum`
widens them at given epochs.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from wlst import _core
from wlst.boxes import wrap_angle
from wlst.config import check_bool, check_int, check_number, check_numbers
from wlst.data.frame import Camera, Frame
from wlst.data.points import affine_points
from wlst.errors import InvalidInputError

__all__ = [
    "Augmentation",
    "Widenable",
    "Compose",
    "RandomFlip",
    "WorldRotation",
    "WorldScaling",
    "ObjectRotation",
    "ObjectScaling",
    "StatisticalNormalization",
    "Curriculum",
]

F64 = npt.NDArray[np.float64]


class Augmentation(Protocol):
    """``aug(frame, rng) -> new frame``."""

    def __call__(self, frame: Frame, rng: np.random.Generator) -> Frame: ...


@runtime_checkable
class Widenable(Protocol):
    """An augmentation whose random ranges :class:`Curriculum` can widen."""

    def widened(self, factor: float) -> Widenable: ...


def _check_range(low: float, high: float, name: str) -> None:
    if not (np.isfinite(low) and np.isfinite(high) and low <= high):
        raise InvalidInputError(f"{name}: need finite low <= high, got ({low}, {high})")


def _check_scale_range(low: float, high: float, name: str) -> None:
    _check_range(low, high, name)
    if low <= 0:
        raise InvalidInputError(f"{name}: low must be > 0, got {low}")


def _widen_range(low: float, high: float, factor: float) -> tuple[float, float]:
    """Grow the half-width of ``[low, high]`` about its centre by ``factor``."""
    c, h = (low + high) / 2, (high - low) / 2 * factor
    return c - h, c + h


# ---------------------------------------------------------------------------------------
# membership bookkeeping


def _membership(points: npt.NDArray[np.floating], boxes: F64) -> npt.NDArray[np.int32]:
    if len(boxes) == 0 or len(points) == 0:
        return np.full(len(points), -1, np.int32)
    return np.asarray(_core.points_in_boxes(points, boxes), dtype=np.int32)


def _restore_membership(points: npt.NDArray[np.float32], before: npt.NDArray[np.int32], boxes: F64) -> None:
    """Pull points that float32 rounding moved out of their box back inside (in place).

    ``before[p]`` is the box point ``p`` belonged to (-1 none); ``boxes`` the new boxes.
    """
    if len(boxes) == 0:
        return
    sel = np.flatnonzero(before >= 0)
    if len(sel) == 0:
        return
    # one pass over all member points; only the (rare) mismatches are looked at per box
    # (a mismatch can also be a point inside an overlapping lower-index box: still fine)
    suspects = sel[_membership(points[sel], boxes) != before[sel]]
    for i in np.unique(before[suspects]):
        own = suspects[before[suspects] == i]
        box = boxes[i]
        for _ in range(4):
            bad = own[_membership(points[own], box[None]) < 0]
            if len(bad) == 0:
                break
            # clamp into the box, then shrink towards the centre (~1e-5 of the size)
            local = _to_box_frame(points[bad, :3].astype(np.float64), box)
            half = box[3:6] / 2
            local = np.clip(local, -half, half) * (1 - 1e-5)
            points[bad, :3] = _from_box_frame(local, box).astype(np.float32)
            own = bad


def _to_box_frame(p: F64, box: npt.NDArray[np.float64]) -> F64:
    d = p - box[:3]
    c, s = np.cos(box[6]), np.sin(box[6])
    return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]], 1)


def _from_box_frame(local: F64, box: npt.NDArray[np.float64]) -> F64:
    c, s = np.cos(box[6]), np.sin(box[6])
    return np.stack([box[0] + c * local[:, 0] - s * local[:, 1],
                     box[1] + s * local[:, 0] + c * local[:, 1],
                     box[2] + local[:, 2]], 1)


def _overlaps_others(candidate: F64, boxes: F64, i: int) -> bool:
    """Whether ``candidate`` (7,) overlaps (BEV IoU > 0) any box of ``boxes`` but ``i``."""
    if len(boxes) <= 1:
        return False
    others = np.delete(boxes, i, axis=0)
    return bool((np.asarray(_core.iou_bev(candidate[None], others)) > 0).any())


def _object_transform(frame: Frame, new_boxes: F64, changed: npt.NDArray[np.bool_],
                      before: npt.NDArray[np.int32]) -> Frame:
    """Move each changed box's points from its old box frame into the new one (per-axis
    scaled by new/old size), drop background points newly inside a changed box."""
    old = np.asarray(frame.boxes3d, dtype=np.float64)
    pts = np.array(frame.points, dtype=np.float32, copy=True)
    members = np.flatnonzero(before >= 0)  # the few object points, grouped per box below
    owner = before[members]
    for i in np.flatnonzero(changed):
        sel = members[owner == i]
        if len(sel) == 0:
            continue
        ratio = np.where(old[i, 3:6] > 0, new_boxes[i, 3:6] / np.where(old[i, 3:6] > 0, old[i, 3:6], 1), 1.0)
        local = _to_box_frame(pts[sel, :3].astype(np.float64), old[i]) * ratio
        pts[sel, :3] = _from_box_frame(local, new_boxes[i]).astype(np.float32)
    drop = None
    if changed.any():
        # membership is per point, so testing every point (no gather) and keeping the
        # background ones' answer is the same as testing the background points alone
        drop = (_membership(pts, new_boxes[changed]) >= 0) & (before < 0)
    _restore_membership(pts, before, new_boxes)
    if drop is not None and drop.any():
        pts = pts[~drop]
    return replace(frame, points=pts, boxes3d=new_boxes)


# ---------------------------------------------------------------------------------------
# world transforms


def _world(frame: Frame, linear: F64, boxes: F64) -> Frame:
    """Apply ``p -> linear @ p`` to points (x, y, z), set ``boxes``, update the cameras."""
    before = _membership(frame.points, np.asarray(frame.boxes3d, np.float64))
    t = np.eye(4)
    t[:3, :3] = linear
    pts = affine_points(frame.points, t)
    _restore_membership(pts, before, boxes)
    inv = np.linalg.inv(t)
    cams = tuple(
        Camera(name=c.name, lidar_to_image=c.lidar_to_image @ inv, image_size=c.image_size,
               lidar_to_camera=None if c.lidar_to_camera is None else c.lidar_to_camera @ inv)
        for c in frame.cameras
    )
    return replace(frame, points=pts, boxes3d=boxes, cameras=cams)


@dataclass(frozen=True)
class RandomFlip:
    """Mirror the scene, each flip with probability ``p``.

    ``along_x``: mirror across the x axis (``y -> -y``, heading -> -heading);
    ``along_y``: across the y axis (``x -> -x``, heading -> pi - heading).
    """

    along_x: bool = True
    along_y: bool = False
    p: float = 0.5

    def __post_init__(self) -> None:
        check_bool(self, "along_x")
        check_bool(self, "along_y")
        check_number(self, "p", 0, 1)

    def __call__(self, frame: Frame, rng: np.random.Generator) -> Frame:
        fx = self.along_x and rng.random() < self.p
        fy = self.along_y and rng.random() < self.p
        if not (fx or fy):
            return frame
        lin = np.diag([-1.0 if fy else 1.0, -1.0 if fx else 1.0, 1.0])
        b = np.array(frame.boxes3d, dtype=np.float64, copy=True)
        b[:, :3] = b[:, :3] @ lin.T
        if fx:
            b[:, 6] = -b[:, 6]
        if fy:
            b[:, 6] = np.pi - b[:, 6]
        b[:, 6] = wrap_angle(b[:, 6])
        return _world(frame, lin, b)


@dataclass(frozen=True)
class WorldRotation:
    """Rotate the scene about the z axis by an angle drawn from ``U(-max_angle, max_angle)`` (rad)."""

    max_angle: float = np.pi / 4

    def __post_init__(self) -> None:
        _check_range(-self.max_angle, self.max_angle, "WorldRotation.max_angle")

    def __call__(self, frame: Frame, rng: np.random.Generator) -> Frame:
        a = float(rng.uniform(-self.max_angle, self.max_angle))
        c, s = np.cos(a), np.sin(a)
        lin = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        b = np.array(frame.boxes3d, dtype=np.float64, copy=True)
        b[:, :3] = b[:, :3] @ lin.T
        b[:, 6] = wrap_angle(b[:, 6] + a)
        return _world(frame, lin, b)

    def widened(self, factor: float) -> WorldRotation:
        return replace(self, max_angle=self.max_angle * factor)


@dataclass(frozen=True)
class WorldScaling:
    """Scale the scene about the origin by a factor drawn from ``U(low, high)``."""

    low: float = 0.95
    high: float = 1.05

    def __post_init__(self) -> None:
        _check_scale_range(self.low, self.high, "WorldScaling")

    def __call__(self, frame: Frame, rng: np.random.Generator) -> Frame:
        k = float(rng.uniform(self.low, self.high))
        b = np.array(frame.boxes3d, dtype=np.float64, copy=True)
        b[:, :6] *= k
        return _world(frame, np.eye(3) * k, b)

    def widened(self, factor: float) -> WorldScaling:
        lo, hi = _widen_range(self.low, self.high, factor)
        return replace(self, low=max(lo, 1e-3), high=hi)


# ---------------------------------------------------------------------------------------
# object transforms


def _per_box_tries(frame: Frame, rng: np.random.Generator, max_tries: int,
                   eligible: npt.NDArray[np.bool_], propose: Callable[[F64, np.random.Generator], F64]) -> Frame:
    """For each eligible box in order, draw up to ``max_tries`` candidates with ``propose``
    and keep the first that overlaps no other (current) box in BEV; then move the points."""
    boxes = np.array(frame.boxes3d, dtype=np.float64, copy=True)
    before = _membership(frame.points, np.asarray(frame.boxes3d, np.float64))
    changed = np.zeros(len(boxes), bool)
    for i in np.flatnonzero(eligible):
        for _ in range(max_tries):
            cand = propose(boxes[i], rng)
            if not _overlaps_others(cand, boxes, int(i)):
                boxes[i] = cand
                changed[i] = True
                break
    return _object_transform(frame, boxes, changed, before)


@dataclass(frozen=True)
class ObjectRotation:
    """Rotate each box (with probability ``p``) and its points about the box's vertical axis
    by ``U(-max_angle, max_angle)``; a rotation that would make the box overlap another in
    BEV is redrawn, up to ``max_tries`` times, else the box is left as it was."""

    max_angle: float = 0.385
    p: float = 0.8
    max_tries: int = 10

    def __post_init__(self) -> None:
        check_number(self, "max_angle", 0)
        check_number(self, "p", 0, 1)
        check_int(self, "max_tries", 1)

    def __call__(self, frame: Frame, rng: np.random.Generator) -> Frame:
        if len(frame.boxes3d) == 0:
            return frame
        eligible = rng.random(len(frame.boxes3d)) < self.p

        def propose(box: F64, r: np.random.Generator) -> F64:
            cand = box.copy()
            cand[6] = wrap_angle(cand[6] + r.uniform(-self.max_angle, self.max_angle))
            return cand

        return _per_box_tries(frame, rng, self.max_tries, eligible, propose)

    def widened(self, factor: float) -> ObjectRotation:
        return replace(self, max_angle=self.max_angle * factor)


@dataclass(frozen=True)
class ObjectScaling:
    """Random object scaling (ROS): scale each box and its points by ``U(low, high)``.

    Per box, up to ``max_tries`` factors are drawn; the first whose scaled box does not
    overlap any other box in BEV is used (none -> unchanged). Points inside scale in the box
    frame; the box is lifted by ``dh / 2`` so its bottom stays on the ground; background
    points that end up inside the new box are removed. Only boxes named in ``classes`` are
    scaled (None: all).
    """

    low: float = 0.95
    high: float = 1.05
    max_tries: int = 50
    classes: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        _check_scale_range(self.low, self.high, "ObjectScaling")
        check_int(self, "max_tries", 1)

    def __call__(self, frame: Frame, rng: np.random.Generator) -> Frame:
        if len(frame.boxes3d) == 0:
            return frame
        names = np.asarray(frame.names)
        eligible = np.ones(len(names), bool) if self.classes is None else np.isin(names, self.classes)

        def propose(box: F64, r: np.random.Generator) -> F64:
            k = float(r.uniform(self.low, self.high))
            cand = box.copy()
            cand[2] += cand[5] * (k - 1) / 2  # lift by dh / 2: the bottom stays put
            cand[3:6] *= k
            return cand

        return _per_box_tries(frame, rng, self.max_tries, eligible, propose)

    def widened(self, factor: float) -> ObjectScaling:
        lo, hi = _widen_range(self.low, self.high, factor)
        return replace(self, low=max(lo, 1e-3), high=hi)


@dataclass(frozen=True)
class StatisticalNormalization:
    """SN: add ``delta = (dl, dw, dh)`` metres to every box named in ``classes`` and scale its
    points in the box frame to match; the box bottom stays put (z += dh / 2). Sizes are
    floored at ``min_size``. Background points that end up inside a box are removed.

    Deltas used in the paper's tasks: Waymo->KITTI (-0.91, -0.49, -0.26), nuScenes->KITTI
    (-0.75, -0.34, -0.20), Waymo->nuScenes (-0.16, -0.15, -0.06).
    """

    delta: tuple[float, float, float] = (0.0, 0.0, 0.0)
    classes: tuple[str, ...] | None = ("Car",)
    min_size: float = 0.1

    def __post_init__(self) -> None:
        check_numbers(self, "delta", size=3)
        check_number(self, "min_size", 0, lo_open=True)

    def __call__(self, frame: Frame, rng: np.random.Generator) -> Frame:
        boxes = np.array(frame.boxes3d, dtype=np.float64, copy=True)
        if len(boxes) == 0:
            return frame
        before = _membership(frame.points, np.asarray(frame.boxes3d, np.float64))
        names = np.asarray(frame.names)
        changed = np.ones(len(boxes), bool) if self.classes is None else np.isin(names, self.classes)
        new = boxes[changed]
        size = np.maximum(new[:, 3:6] + np.asarray(self.delta, np.float64), self.min_size)
        new[:, 2] += (size[:, 2] - new[:, 5]) / 2
        new[:, 3:6] = size
        boxes[changed] = new
        return _object_transform(frame, boxes, changed, before)


# ---------------------------------------------------------------------------------------
# composition and curriculum


@dataclass(frozen=True)
class Compose:
    """Apply ``steps`` in order with the same generator."""

    steps: tuple[Augmentation, ...]

    def __call__(self, frame: Frame, rng: np.random.Generator) -> Frame:
        for s in self.steps:
            frame = s(frame, rng)
        return frame

    def widened(self, factor: float) -> Compose:
        """Every :class:`Widenable` step widened by ``factor``, others unchanged."""
        return Compose(tuple(s.widened(factor) if isinstance(s, Widenable) else s for s in self.steps))  # type: ignore[misc]


@dataclass(frozen=True)
class Curriculum:
    """Curriculum data augmentation (CDA): at each epoch in ``epochs`` the random ranges of
    every widenable step (object scaling and rotation, world rotation and scaling) grow by
    ``factor`` (compounding): at epoch ``e`` the half-widths are ``factor ** k`` times the
    base ones, ``k`` = number of milestones ``<= e``."""

    base: Compose
    epochs: tuple[int, ...] = (10, 20, 30, 40)
    factor: float = 1.2

    def __post_init__(self) -> None:
        # milestones may lie before epoch 0: a schedule seen from a later round (shifted)
        check_numbers(self, "epochs", integer=True)
        check_number(self, "factor", 0, lo_open=True)

    def stage(self, epoch: int) -> int:
        """How many milestones have passed at ``epoch``."""
        return sum(1 for m in self.epochs if epoch >= m)

    def at_epoch(self, epoch: int) -> Compose:
        """The pipeline to use during ``epoch`` (0-based)."""
        k = self.stage(epoch)
        return self.base if k == 0 else self.base.widened(self.factor ** k)

    def shifted(self, offset: int) -> Curriculum:
        """The same schedule seen from epoch ``offset`` on: ``shifted(o).at_epoch(e) ==
        at_epoch(o + e)``. A self-training round that starts at overall epoch ``o`` and trains
        with its own epoch count from 0 (as :func:`~wlst.models.detector.train.train_detector`
        does) passes ``shifted(o)``, so milestones inside the round take effect at their epoch
        (ST3D++ checks ``UPDATE_AUG`` every epoch, and its pseudo-label interval need not divide
        the milestones)."""
        return replace(self, epochs=tuple(m - offset for m in self.epochs))
