"""Parsers for the KITTI object file formats: point clouds (``velodyne/*.bin``) and label files.

Calibration files are parsed by :mod:`wlst.calib`. Every parser raises
:class:`~wlst.errors.DataFormatError` naming the file (and the line) on malformed input.

Label lines (``label_2/*.txt``, Waymo-converter ``label_k/*.txt``) have 15 fields, or 16 when a
detection score follows (predictions, pseudo-labels)::

    type truncated occluded alpha x1 y1 x2 y2 h w l x y z rotation_y [score]

with the 2D box in pixels, ``(h, w, l)`` in metres and ``(x, y, z)`` the bottom centre of
the box in the rectified camera frame (see :mod:`wlst.boxes`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt

from wlst.errors import DataFormatError

__all__ = [
    "KittiObjects",
    "read_points_bin",
    "check_points_bin",
    "read_kitti_labels",
    "kitti_difficulty",
    "DIFFICULTY_MIN_HEIGHT",
    "DIFFICULTY_MAX_OCCLUSION",
    "DIFFICULTY_MAX_TRUNCATION",
]

_FIELD_NAMES = (
    "type", "truncated", "occluded", "alpha", "x1", "y1", "x2", "y2",
    "h", "w", "l", "x", "y", "z", "rotation_y", "score",
)

#: KITTI difficulty thresholds (easy, moderate, hard): minimum 2D box height (px), maximum
#: occlusion level, maximum truncation.
DIFFICULTY_MIN_HEIGHT = (40.0, 25.0, 25.0)
DIFFICULTY_MAX_OCCLUSION = (0, 1, 2)
DIFFICULTY_MAX_TRUNCATION = (0.15, 0.30, 0.50)


@dataclass(frozen=True)
class KittiObjects:
    """The objects of one KITTI label file, one row per line (in file order).

    Attributes:
        names: (K,) object type as written (``"Car"``, ``"DontCare"``, ...).
        truncated: (K,) float64 in [0, 1] (-1 on DontCare / predictions).
        occluded: (K,) int32 0..3 (-1 unknown).
        alpha: (K,) float64 observation angle, radians.
        bbox: (K, 4) float64 ``(x1, y1, x2, y2)`` pixels.
        dimensions_hwl: (K, 3) float64 ``(h, w, l)`` metres.
        location: (K, 3) float64 bottom centre, rectified camera frame, metres.
        rotation_y: (K,) float64 radians about camera +y.
        score: (K,) float64 detection scores, or None for ground-truth files (15 fields).
        lines: (K,) 1-based line number of each object in the file.
    """

    names: npt.NDArray[np.str_]
    truncated: npt.NDArray[np.float64]
    occluded: npt.NDArray[np.int32]
    alpha: npt.NDArray[np.float64]
    bbox: npt.NDArray[np.float64]
    dimensions_hwl: npt.NDArray[np.float64]
    location: npt.NDArray[np.float64]
    rotation_y: npt.NDArray[np.float64]
    score: npt.NDArray[np.float64] | None = None
    lines: npt.NDArray[np.int64] = field(default_factory=lambda: np.zeros((0,), np.int64))

    def __len__(self) -> int:
        return len(self.names)

    def select(self, mask: npt.NDArray[np.bool_]) -> "KittiObjects":
        """The objects where ``mask`` (K,) is True."""
        return KittiObjects(
            names=self.names[mask], truncated=self.truncated[mask], occluded=self.occluded[mask],
            alpha=self.alpha[mask], bbox=self.bbox[mask], dimensions_hwl=self.dimensions_hwl[mask],
            location=self.location[mask], rotation_y=self.rotation_y[mask],
            score=None if self.score is None else self.score[mask], lines=self.lines[mask],
        )


def check_points_bin(path: str | Path, num_features: int) -> int:
    """Number of points in a ``float32 (N, num_features)`` ``.bin`` file, from its size only.

    Raises :class:`~wlst.errors.DataFormatError` if the file is missing or its size is not a
    multiple of the point stride (a truncated file).
    """
    stride = 4 * num_features
    try:
        size = Path(path).stat().st_size
    except OSError as e:
        raise DataFormatError(path, f"cannot read point cloud: {e.strerror or e}") from e
    if size % stride:
        raise DataFormatError(
            path, f"truncated point cloud: {size} bytes is not a multiple of the {stride}-byte "
                  f"point stride ({num_features} float32 values per point)")
    return size // stride


def read_points_bin(path: str | Path, num_features: int) -> npt.NDArray[np.float32]:
    """Read a ``float32 (N, num_features)`` point file (KITTI 4, Waymo-KITTI 6, nuScenes 5).

    Returns a writable (N, num_features) float32 array. Raises
    :class:`~wlst.errors.DataFormatError` on a truncated file or non-finite coordinates.
    """
    n = check_points_bin(path, num_features)
    pts = np.fromfile(path, dtype="<f4").reshape(n, num_features)
    if not np.isfinite(pts[:, :3]).all():
        bad = int(np.flatnonzero(~np.isfinite(pts[:, :3]).all(1))[0])
        raise DataFormatError(path, f"point {bad} has a NaN or infinite coordinate")
    return pts.astype(np.float32, copy=False)


def _parse_number(tok: str, path: str | Path, line: int, col: int) -> float:
    try:
        v = float(tok)
    except ValueError:
        raise DataFormatError(path, f"field {col + 1} ({_FIELD_NAMES[col]}) is not a number: {tok!r}", line) from None
    if not math.isfinite(v):
        raise DataFormatError(path, f"field {col + 1} ({_FIELD_NAMES[col]}) is not finite: {tok!r}", line)
    return v


def read_kitti_labels(path: str | Path, require_score: bool = False) -> KittiObjects:
    """Parse a KITTI label file (15 fields per line, or 16 with a score).

    Empty lines are skipped. All lines must have the same field count. With
    ``require_score`` every line must have 16 fields. Raises
    :class:`~wlst.errors.DataFormatError` naming the file and line on a wrong field count, a
    non-number or a non-finite value, a negative size or an inverted 2D box.
    """
    try:
        text = Path(path).read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise DataFormatError(path, f"cannot read label file: {e}") from e
    names: list[str] = []
    rows: list[list[float]] = []
    lines: list[int] = []
    n_fields: int | None = None
    for lineno, raw in enumerate(text.splitlines(), start=1):
        toks = raw.split()
        if not toks:
            continue
        if len(toks) not in (15, 16) or (require_score and len(toks) != 16):
            want = "16 (with score)" if require_score else "15 (or 16 with a score)"
            raise DataFormatError(path, f"expected {want} fields, got {len(toks)}", lineno)
        if n_fields is None:
            n_fields = len(toks)
        elif len(toks) != n_fields:
            raise DataFormatError(path, f"line has {len(toks)} fields, earlier lines {n_fields}", lineno)
        vals = [_parse_number(t, path, lineno, c) for c, t in enumerate(toks[1:], start=1)]
        occ = vals[1]
        if occ != int(occ):
            raise DataFormatError(path, f"field 3 (occluded) must be an integer, got {toks[2]!r}", lineno)
        if toks[0] != "DontCare":
            if min(vals[7:10]) < 0:
                raise DataFormatError(path, f"negative box size (h, w, l) = {tuple(vals[7:10])}", lineno)
            if vals[5] < vals[3] or vals[6] < vals[4]:
                raise DataFormatError(path, f"2D box has x2 < x1 or y2 < y1: {tuple(vals[3:7])}", lineno)
        names.append(toks[0])
        rows.append(vals)
        lines.append(lineno)
    a = np.asarray(rows, dtype=np.float64).reshape(-1, (n_fields or 15) - 1)
    return KittiObjects(
        names=np.asarray(names, dtype="<U32").reshape(-1),
        truncated=a[:, 0].copy(),
        occluded=a[:, 1].astype(np.int32),
        alpha=a[:, 2].copy(),
        bbox=a[:, 3:7].copy(),
        dimensions_hwl=a[:, 7:10].copy(),
        location=a[:, 10:13].copy(),
        rotation_y=a[:, 13].copy(),
        score=a[:, 14].copy() if n_fields == 16 else None,
        lines=np.asarray(lines, dtype=np.int64),
    )


def kitti_difficulty(
    bbox: npt.ArrayLike, occluded: npt.ArrayLike, truncated: npt.ArrayLike
) -> npt.NDArray[np.int32]:
    """KITTI difficulty per object: 0 easy, 1 moderate, 2 hard, -1 none of them.

    ``bbox`` (K, 4) pixels (the height is ``y2 - y1``), ``occluded`` (K,), ``truncated``
    (K,). An object gets the easiest level whose height, occlusion and truncation limits
    (:data:`DIFFICULTY_MIN_HEIGHT` etc.) it meets.
    """
    b = np.asarray(bbox, dtype=np.float64).reshape(-1, 4)
    occ = np.asarray(occluded).reshape(-1)
    tr = np.asarray(truncated, dtype=np.float64).reshape(-1)
    h = b[:, 3] - b[:, 1]
    out = np.full(len(b), -1, np.int32)
    for level in (2, 1, 0):  # hardest first so easier levels overwrite
        ok = (h >= DIFFICULTY_MIN_HEIGHT[level]) & (occ <= DIFFICULTY_MAX_OCCLUSION[level]) \
            & (occ >= 0) & (tr <= DIFFICULTY_MAX_TRUNCATION[level])
        out[ok] = level
    return out
