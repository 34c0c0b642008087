"""KITTI-format annotations of one frame: the typed container, file readers/writers and the
converter from LiDAR boxes.

Frame and units
---------------
Everything here is in KITTI's **rectified camera frame** (x right, y down, z forward, metres)
as written in ``label_2`` files, not in wlst's LiDAR box convention (:mod:`wlst.boxes`):

* ``location`` (K, 3) is the **bottom** centre of the box;
* ``dimensions_hwl`` (K, 3) is ``(height, width, length)`` in metres, the order of the label
  file (the devkit re-orders to ``(l, h, w)`` internally; we never do);
* ``rotation_y`` (K,) is the yaw about camera +y, radians; ``alpha`` (K,) the observation
  angle ``rotation_y - atan2(x, z)``;
* ``bbox`` (K, 4) is the 2D box ``(x1, y1, x2, y2)`` in pixels.

A label line is ``type truncated occluded alpha x1 y1 x2 y2 h w l x y z rotation_y [score]``:
15 fields for ground truth, 16 (with the score) for a KITTI result file.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Protocol

import numpy as np
import numpy.typing as npt

from wlst.errors import DataFormatError, InvalidInputError

__all__ = [
    "KittiAnnotations",
    "KittiLabelLike",
    "read_kitti_label_file",
    "read_kitti_label_dir",
    "read_kitti_result_dir",
    "read_image_set",
    "write_kitti_result_file",
    "lidar_boxes_to_kitti",
]

F64 = npt.NDArray[np.float64]


class KittiLabelLike(Protocol):
    """Anything with the per-object arrays of :class:`KittiAnnotations` (e.g. the dataset
    readers' label objects) can be passed to :func:`wlst.eval.kitti_eval`."""

    @property
    def names(self) -> npt.NDArray[np.str_]: ...
    @property
    def truncated(self) -> npt.NDArray[np.floating]: ...
    @property
    def occluded(self) -> npt.NDArray[np.integer]: ...
    @property
    def alpha(self) -> npt.NDArray[np.floating]: ...
    @property
    def bbox(self) -> npt.NDArray[np.floating]: ...
    @property
    def dimensions_hwl(self) -> npt.NDArray[np.floating]: ...
    @property
    def location(self) -> npt.NDArray[np.floating]: ...
    @property
    def rotation_y(self) -> npt.NDArray[np.floating]: ...
    @property
    def score(self) -> npt.NDArray[np.floating] | None: ...


@dataclass(frozen=True, eq=False)
class KittiAnnotations:
    """The objects of one frame in KITTI label format (rectified camera frame, see the module
    docstring), one row per object in file order.

    Attributes:
        names: (K,) object type as written (``"Car"``, ``"Van"``, ``"DontCare"``, ...).
        truncated: (K,) float64, 0..1 (-1 unknown, e.g. predictions).
        occluded: (K,) int64, 0 fully visible .. 3 unknown (-1 unknown).
        alpha: (K,) float64 observation angle, radians (-10 = not given).
        bbox: (K, 4) float64 ``(x1, y1, x2, y2)`` pixels.
        dimensions_hwl: (K, 3) float64 ``(h, w, l)`` metres.
        location: (K, 3) float64 bottom centre, metres.
        rotation_y: (K,) float64 radians about camera +y.
        score: (K,) float64 detection scores; None for ground truth.
        frame_id: the frame (file stem), used in messages.
    """

    names: npt.NDArray[np.str_]
    truncated: F64
    occluded: npt.NDArray[np.int64]
    alpha: F64
    bbox: F64
    dimensions_hwl: F64
    location: F64
    rotation_y: F64
    score: F64 | None = None
    frame_id: str = ""

    def __post_init__(self) -> None:
        k = len(self.names)
        where = f"KittiAnnotations {self.frame_id!r}" if self.frame_id else "KittiAnnotations"
        shapes = {
            "truncated": ((k,), self.truncated), "occluded": ((k,), self.occluded),
            "alpha": ((k,), self.alpha), "bbox": ((k, 4), self.bbox),
            "dimensions_hwl": ((k, 3), self.dimensions_hwl), "location": ((k, 3), self.location),
            "rotation_y": ((k,), self.rotation_y),
        }
        if self.score is not None:
            shapes["score"] = ((k,), self.score)
        for name, (shape, arr) in shapes.items():
            a = np.asarray(arr)
            if a.shape != shape:
                raise InvalidInputError(f"{where}: '{name}' must have shape {shape}, got {a.shape}")
            if a.dtype.kind not in "fiu":
                raise InvalidInputError(f"{where}: '{name}' must be numeric, got {a.dtype}")
            if not np.isfinite(a).all():
                raise InvalidInputError(f"{where}: '{name}' contains NaN or inf")

    def __len__(self) -> int:
        return len(self.names)

    @classmethod
    def empty(cls, frame_id: str = "", with_score: bool = False) -> "KittiAnnotations":
        """A frame without objects (``score`` is an empty array when ``with_score``)."""
        z = np.zeros((0,))
        return cls(
            names=np.zeros((0,), dtype="<U16"), truncated=z, occluded=np.zeros((0,), np.int64),
            alpha=z, bbox=np.zeros((0, 4)), dimensions_hwl=np.zeros((0, 3)),
            location=np.zeros((0, 3)), rotation_y=z, score=z.copy() if with_score else None,
            frame_id=frame_id,
        )

    @classmethod
    def from_objects(cls, objs: KittiLabelLike, frame_id: str = "") -> "KittiAnnotations":
        """Copy any :class:`KittiLabelLike` into a checked :class:`KittiAnnotations`
        (a :class:`KittiAnnotations` is returned as it is, with ``frame_id`` filled in)."""
        if isinstance(objs, KittiAnnotations):
            return objs if (objs.frame_id or not frame_id) else replace(objs, frame_id=frame_id)
        score = getattr(objs, "score", None)
        return cls(
            names=np.asarray(objs.names).astype(str),
            truncated=np.asarray(objs.truncated, np.float64),
            occluded=np.asarray(objs.occluded).astype(np.int64),
            alpha=np.asarray(objs.alpha, np.float64),
            bbox=np.asarray(objs.bbox, np.float64).reshape(-1, 4),
            dimensions_hwl=np.asarray(objs.dimensions_hwl, np.float64).reshape(-1, 3),
            location=np.asarray(objs.location, np.float64).reshape(-1, 3),
            rotation_y=np.asarray(objs.rotation_y, np.float64),
            score=None if score is None else np.asarray(score, np.float64),
            frame_id=frame_id or str(getattr(objs, "frame_id", "")),
        )

    def select(self, mask: npt.ArrayLike) -> "KittiAnnotations":
        """The objects where ``mask`` (K,) is True (or the given indices), order kept."""
        m = np.asarray(mask)
        return KittiAnnotations(
            names=self.names[m], truncated=self.truncated[m], occluded=self.occluded[m],
            alpha=self.alpha[m], bbox=self.bbox[m], dimensions_hwl=self.dimensions_hwl[m],
            location=self.location[m], rotation_y=self.rotation_y[m],
            score=None if self.score is None else self.score[m], frame_id=self.frame_id,
        )


def _parse_float(tok: str, path: Path, line: int, field: str) -> float:
    try:
        v = float(tok)
    except ValueError:
        raise DataFormatError(path, f"field '{field}': not a number: {tok!r}", line) from None
    if not np.isfinite(v):
        raise DataFormatError(path, f"field '{field}': not finite: {tok!r}", line)
    return v


_FIELDS = ("truncated", "occluded", "alpha", "x1", "y1", "x2", "y2", "h", "w", "l", "x", "y", "z",
           "rotation_y", "score")


def read_kitti_label_file(path: str | os.PathLike[str], require_score: bool = False) -> KittiAnnotations:
    """Read one KITTI ``label_2`` or result file (see the module docstring for the line).

    Blank lines are skipped. With ``require_score`` (result files) every line must have 16
    fields; otherwise 15 or 16 are accepted and ``score`` is None when no line has one.

    Raises:
        DataFormatError: naming the file and the 1-based line on a wrong field count, a
            non-numeric or non-finite value, a non-integer occlusion level or a negative
            dimension on a non-``DontCare`` object.
    """
    p = Path(path)
    try:
        text = p.read_text()
    except UnicodeDecodeError:
        raise DataFormatError(p, "not a text file") from None
    except OSError as e:
        raise DataFormatError(p, f"cannot read: {e.strerror or e}") from None
    fast = _parse_fast(text, require_score, p.stem)
    if fast is not None:
        return fast
    rows: list[list[float]] = []
    names: list[str] = []
    with_score: list[bool] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        tok = raw.split()
        if not tok:
            continue
        n = len(tok)
        if require_score and n != 16:
            raise DataFormatError(p, f"expected 16 fields (a result line with a score), got {n}", lineno)
        if n not in (15, 16):
            raise DataFormatError(p, f"expected 15 or 16 fields, got {n}", lineno)
        vals = [_parse_float(t, p, lineno, f) for t, f in zip(tok[1:], _FIELDS)]
        occ = vals[1]
        if occ != int(occ):
            raise DataFormatError(p, f"field 'occluded': not an integer: {tok[2]!r}", lineno)
        if tok[0] != "DontCare" and min(vals[7:10]) < 0:
            raise DataFormatError(p, f"negative dimension in h w l = {tok[8:11]}", lineno)
        names.append(tok[0])
        rows.append(vals + [0.0] * (15 - len(vals)))
        with_score.append(n == 16)
    if any(with_score) and not all(with_score):
        raise DataFormatError(p, "mixes lines with and without a score")
    has_score = require_score or (bool(rows) and all(with_score))
    a = np.asarray(rows, np.float64).reshape(-1, 15)
    return _from_table(np.asarray(names, dtype=str).reshape(-1), a, has_score, p.stem)


def _from_table(names: npt.NDArray[np.str_], a: F64, has_score: bool, frame_id: str) -> KittiAnnotations:
    return KittiAnnotations(
        names=names, truncated=a[:, 0].copy(), occluded=a[:, 1].astype(np.int64), alpha=a[:, 2].copy(),
        bbox=a[:, 3:7].copy(), dimensions_hwl=a[:, 7:10].copy(), location=a[:, 10:13].copy(),
        rotation_y=a[:, 13].copy(), score=a[:, 14].copy() if has_score else None, frame_id=frame_id,
    )


def _parse_fast(text: str, require_score: bool, frame_id: str) -> KittiAnnotations | None:
    """Vectorised parse of a well-formed file; None when anything is off (the line-by-line
    parser then finds the line and says what is wrong)."""
    toks = [t for t in (ln.split() for ln in text.splitlines()) if t]
    if not toks:
        return None
    n = len(toks[0])
    if n not in (15, 16) or (require_score and n != 16) or any(len(t) != n for t in toks):
        return None
    try:
        a = np.array([list(map(float, t[1:])) for t in toks], np.float64)
    except ValueError:
        return None
    names = np.array([t[0] for t in toks], dtype=str)
    if not np.isfinite(a).all() or (a[:, 1] != np.round(a[:, 1])).any():
        return None
    if ((a[:, 7:10] < 0).any(1) & (names != "DontCare")).any():
        return None
    if n == 15:
        a = np.concatenate([a, np.zeros((len(a), 1))], 1)
    return _from_table(names, a, n == 16, frame_id)


def read_image_set(path: str | os.PathLike[str]) -> list[str]:
    """Frame ids of a KITTI ``ImageSets/<split>.txt`` (one id per line, blank lines skipped).

    Raises:
        DataFormatError: if the file cannot be read, an id contains whitespace or repeats.
    """
    p = Path(path)
    try:
        lines = p.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise DataFormatError(p, f"cannot read split file: {e}") from None
    ids: list[str] = []
    seen: set[str] = set()
    for lineno, raw in enumerate(lines, start=1):
        s = raw.strip()
        if not s:
            continue
        if len(s.split()) != 1:
            raise DataFormatError(p, f"expected one frame id per line, got {raw!r}", lineno)
        if s in seen:
            raise DataFormatError(p, f"frame id {s!r} repeats", lineno)
        seen.add(s)
        ids.append(s)
    return ids


def read_kitti_label_dir(directory: str | os.PathLike[str], frame_ids: Iterable[str] | None = None) -> dict[str, KittiAnnotations]:
    """Ground truth of a ``label_2`` directory: ``{frame_id: annotations}`` in id order.

    Without ``frame_ids`` every ``*.txt`` file is read; with them each must exist.

    Raises:
        DataFormatError: on a missing directory or file, or a malformed line.
    """
    d = Path(directory)
    if not d.is_dir():
        raise DataFormatError(d, "label directory not found")
    ids = sorted(q.stem for q in d.glob("*.txt")) if frame_ids is None else list(frame_ids)
    out: dict[str, KittiAnnotations] = {}
    for fid in ids:
        f = d / f"{fid}.txt"
        if not f.is_file():
            raise DataFormatError(f, "label file missing")
        out[fid] = read_kitti_label_file(f)
    return out


def read_kitti_result_dir(directory: str | os.PathLike[str], frame_ids: Iterable[str]) -> dict[str, KittiAnnotations]:
    """Detections of a KITTI result directory (16-field lines) for ``frame_ids``.

    A frame without a result file has no detections (an empty annotation with scores).

    Raises:
        DataFormatError: on a missing directory or a malformed line.
    """
    d = Path(directory)
    if not d.is_dir():
        raise DataFormatError(d, "prediction directory not found")
    out: dict[str, KittiAnnotations] = {}
    for fid in frame_ids:
        f = d / f"{fid}.txt"
        out[fid] = read_kitti_result_file_or_empty(f, fid)
    return out


def read_kitti_result_file_or_empty(path: Path, frame_id: str) -> KittiAnnotations:
    """One result file, or an empty detection set when the file does not exist."""
    if not path.exists():
        return KittiAnnotations.empty(frame_id, with_score=True)
    return read_kitti_label_file(path, require_score=True)


def write_kitti_result_file(path: str | os.PathLike[str], annos: KittiLabelLike) -> None:
    """Write detections as a 16-field KITTI result file, atomically (temp file + rename).

    Truncation and occlusion are written as given (``-1`` for predictions); numbers with 4
    decimals, as OpenPCDet writes them.
    """
    a = KittiAnnotations.from_objects(annos)
    if a.score is None:
        raise InvalidInputError("write_kitti_result_file: annotations have no 'score'")
    lines = []
    for i in range(len(a)):
        nums = [a.alpha[i], *a.bbox[i], *a.dimensions_hwl[i], *a.location[i], a.rotation_y[i], a.score[i]]
        lines.append(f"{a.names[i]} {a.truncated[i]:.2f} {int(a.occluded[i])} " + " ".join(f"{v:.4f}" for v in nums))
    p = Path(path)
    fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=f".{p.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write("\n".join(lines) + ("\n" if lines else ""))
        os.replace(tmp, p)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def lidar_boxes_to_kitti(
    boxes: npt.ArrayLike,
    camera: object,
    names: str | Sequence[str] = "Car",
    scores: npt.ArrayLike | None = None,
    truncated: npt.ArrayLike | None = None,
    occluded: npt.ArrayLike | None = None,
    bbox: npt.ArrayLike | None = None,
    frame_id: str = "",
) -> KittiAnnotations:
    """LiDAR-frame boxes -> camera-frame KITTI annotations of one frame.

    Args:
        boxes: (N, 7) boxes in wlst's convention (:mod:`wlst.boxes`), in the **unified**
            LiDAR frame of a :class:`wlst.data.Camera` (its matrices fold the ground shift in).
        camera: a :class:`wlst.data.Camera` with ``lidar_to_camera`` (4, 4) and
            ``lidar_to_image`` (3, 4).
        names: one class name for all boxes, or (N,) names.
        scores: (N,) detection scores (predictions) or None (ground truth).
        truncated, occluded: (N,) values to store; default -1 (unknown, as for predictions).
        bbox: (N, 4) 2D boxes to store; default: the bounding rectangle of the 8 projected
            corners clipped to ``[0, W-1] x [0, H-1]``, as OpenPCDet makes the 2D boxes of
            predictions (corners behind the camera are projected as they come, like
            OpenPCDet; keep predictions in the field of view, :func:`wlst.eval.fov_mask`).

    The conversion is the one of :func:`wlst.boxes.lidar_to_kitti_camera`: the centre is
    mapped by ``lidar_to_camera``, ``location`` is the centre moved down by ``h / 2``,
    ``dimensions_hwl = (dz, dy, dx)``, ``rotation_y = -heading - pi/2`` (wrapped to
    ``[-pi, pi)``), and ``alpha = rotation_y - atan2(x, z)`` of the camera-frame location.
    """
    from wlst.boxes import as_boxes, box_corners, wrap_angle

    b = as_boxes(boxes)
    n = len(b)
    m = getattr(camera, "lidar_to_camera", None)
    if m is None:
        raise InvalidInputError("lidar_boxes_to_kitti: camera has no 'lidar_to_camera' matrix")
    m = np.asarray(m, np.float64)
    if m.shape != (4, 4):
        raise InvalidInputError(f"lidar_boxes_to_kitti: lidar_to_camera must be (4, 4), got {m.shape}")
    centre = b[:, :3] @ m[:3, :3].T + m[:3, 3]
    loc = centre.copy()
    loc[:, 1] += b[:, 5] / 2
    ry = wrap_angle(-b[:, 6] - np.pi / 2)
    alpha = wrap_angle(ry - np.arctan2(loc[:, 0], loc[:, 2]))
    if bbox is None:
        p = np.asarray(getattr(camera, "lidar_to_image"), np.float64)
        w, h = getattr(camera, "image_size")
        corners = box_corners(b).reshape(-1, 3)
        hom = corners @ p[:, :3].T + p[:, 3]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = (hom[:, :2] / hom[:, 2:3]).reshape(n, 8, 2)
        box2d = np.concatenate([uv.min(1), uv.max(1)], 1) if n else np.zeros((0, 4))
        box2d[:, [0, 2]] = np.clip(box2d[:, [0, 2]], 0, w - 1)
        box2d[:, [1, 3]] = np.clip(box2d[:, [1, 3]], 0, h - 1)
        box2d = np.nan_to_num(box2d, nan=0.0)
    else:
        box2d = np.asarray(bbox, np.float64).reshape(-1, 4)
    name_arr = np.full(n, names, dtype="<U32") if isinstance(names, str) else np.asarray(names, dtype=str)
    if name_arr.shape != (n,):
        raise InvalidInputError(f"lidar_boxes_to_kitti: names must be one name or ({n},), got {name_arr.shape}")

    def _opt(v: npt.ArrayLike | None, default: float, name: str) -> F64:
        if v is None:
            return np.full(n, default)
        a = np.asarray(v, np.float64).reshape(-1)
        if a.shape != (n,):
            raise InvalidInputError(f"lidar_boxes_to_kitti: '{name}' must be ({n},), got {a.shape}")
        return a

    return KittiAnnotations(
        names=name_arr, truncated=_opt(truncated, -1.0, "truncated"),
        occluded=_opt(occluded, -1.0, "occluded").astype(np.int64), alpha=np.asarray(alpha, np.float64),
        bbox=box2d, dimensions_hwl=np.stack([b[:, 5], b[:, 4], b[:, 3]], 1), location=loc,
        rotation_y=np.asarray(ry, np.float64),
        score=None if scores is None else _opt(scores, 0.0, "scores"), frame_id=frame_id,
    )


def align_frames(
    gt: Sequence[KittiLabelLike] | Mapping[str, KittiLabelLike],
    predictions: Sequence[KittiLabelLike] | Mapping[str, KittiLabelLike],
) -> tuple[list[KittiAnnotations], list[KittiAnnotations]]:
    """Pair ground truth and predictions frame by frame.

    Sequences pair by position (equal lengths required); mappings pair by frame id, a frame
    of ``gt`` missing from ``predictions`` has no detections, a prediction for a frame not in
    ``gt`` is an error.
    """
    if isinstance(gt, Mapping) != isinstance(predictions, Mapping):
        raise InvalidInputError("kitti_eval: 'gt' and 'predictions' must both be sequences or both mappings")
    if isinstance(gt, Mapping) and isinstance(predictions, Mapping):
        extra = sorted(set(predictions) - set(gt))
        if extra:
            raise InvalidInputError(f"kitti_eval: predictions for frames not in 'gt': {extra[:5]}")
        keys = list(gt)
        g = [KittiAnnotations.from_objects(gt[k], str(k)) for k in keys]
        p = [KittiAnnotations.from_objects(predictions[k], str(k)) if k in predictions
             else KittiAnnotations.empty(str(k), with_score=True) for k in keys]
        return g, p
    gs: list[KittiLabelLike] = list(gt)  # type: ignore[arg-type]
    ps: list[KittiLabelLike] = list(predictions)  # type: ignore[arg-type]
    if len(gs) != len(ps):
        raise InvalidInputError(f"kitti_eval: {len(gs)} ground-truth frames but {len(ps)} prediction frames")
    return [KittiAnnotations.from_objects(x) for x in gs], [KittiAnnotations.from_objects(x) for x in ps]
