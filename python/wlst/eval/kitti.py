"""The official KITTI object evaluation (the Python devkit's protocol), on wlst's kernels.

:func:`kitti_eval` reproduces ``get_official_eval_result`` of the Python devkit that OpenPCDet
and mmdetection3d carry (``kitti_object_eval_python``), to within float rounding:

* metrics ``bbox`` (2D image boxes), ``bev``, ``3d`` and ``aos`` (orientation similarity on
  the 2D matching); ``AP_R11`` (11 positions) and ``AP_R40`` (40 positions, recall 0
  excluded), in percent; difficulties ``easy`` / ``moderate`` / ``hard``;
* two overlap settings (:data:`MIN_OVERLAPS`): ``standard`` (Car 0.7 / 0.7 / 0.7 for
  bbox / bev / 3d, Pedestrian and Cyclist 0.5) and ``loose`` (Car 0.7 / 0.5 / 0.5,
  Pedestrian and Cyclist 0.5 / 0.25 / 0.25);
* difficulty of a ground truth: counted when occlusion ``<= 0 / 1 / 2``, truncation
  ``<= 0.15 / 0.3 / 0.5`` and 2D height ``> 40 / 25 / 25`` px, otherwise ignored (a
  detection matched to it is neither a true nor a false positive);
* neighbour classes are ignored, not wrong: ``Van`` for ``Car``, ``Person_sitting`` for
  ``Pedestrian``; other classes are not considered; names compare case-insensitively;
* detections lower than the minimum height (``< 40 / 25 / 25`` px, whatever their class)
  are ignored (never false positives; a ground truth they match counts neither way);
* for the 2D metric (and so AOS) only — as in the Python devkit — an unmatched detection
  whose box lies in a ``DontCare`` region (intersection / detection area ``> min_overlap``)
  is not a false positive;
* score thresholds are taken from the true-positive scores (41 sample points) and the
  matching at each threshold follows the devkit exactly (:mod:`wlst.eval.matching`);
* AOS is computed only when the detections carry angles: the first frame with detections
  must not have ``alpha == -10`` in its first row (the devkit's test).

Differences from the devkit, both deliberate: the rotated BEV/3D overlaps come from
:func:`wlst.iou_sparse_pairs` (exact float64 clipping, see :mod:`wlst.eval.overlaps`), which
gives 1 for exactly coincident boxes where the devkit's CUDA kernel can give 0 or 1/3; and no
GPU or numba is needed.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from wlst.errors import InvalidInputError
from wlst.eval.annotations import KittiAnnotations, KittiLabelLike, align_frames
from wlst.eval.matching import N_SAMPLE_PTS, MatchInputs, ap_r11, ap_r40, evaluate_curve
from wlst.eval.overlaps import camera_boxes_to_wlst, frame_sparse_iou, image_overlap_pairs

__all__ = [
    "CLASS_NAMES",
    "DIFFICULTIES",
    "METRICS",
    "SETTINGS",
    "RECALLS",
    "MIN_HEIGHT",
    "MAX_OCCLUSION",
    "MAX_TRUNCATION",
    "MIN_OVERLAPS",
    "KittiEvalResult",
    "kitti_eval",
]

#: Classes the devkit evaluates (its ``class_to_name``).
CLASS_NAMES = ("Car", "Pedestrian", "Cyclist", "Van", "Person_sitting", "Truck")
DIFFICULTIES = ("easy", "moderate", "hard")
#: Metrics in result order; ``aos`` is present only when computed.
METRICS = ("bbox", "bev", "3d", "aos")
SETTINGS = ("standard", "loose")
RECALLS = ("AP_R40", "AP_R11")
#: Minimum 2D box height (px) per difficulty: ground truths need ``> MIN_HEIGHT``,
#: detections ``>= MIN_HEIGHT``, else they are ignored.
MIN_HEIGHT = (40.0, 25.0, 25.0)
MAX_OCCLUSION = (0, 1, 2)
MAX_TRUNCATION = (0.15, 0.3, 0.5)
#: Minimum overlap (bbox, bev, 3d) per setting and class — the devkit's two overlap sets.
MIN_OVERLAPS: Mapping[str, Mapping[str, tuple[float, float, float]]] = {
    "standard": {
        "Car": (0.7, 0.7, 0.7), "Pedestrian": (0.5, 0.5, 0.5), "Cyclist": (0.5, 0.5, 0.5),
        "Van": (0.7, 0.7, 0.7), "Person_sitting": (0.5, 0.5, 0.5), "Truck": (0.7, 0.7, 0.7),
    },
    "loose": {
        "Car": (0.7, 0.5, 0.5), "Pedestrian": (0.5, 0.25, 0.25), "Cyclist": (0.5, 0.25, 0.25),
        "Van": (0.7, 0.5, 0.5), "Person_sitting": (0.5, 0.25, 0.25), "Truck": (0.5, 0.5, 0.5),
    },
}
#: The neighbour class that is ignored (not counted, not a false positive) for a class.
_NEIGHBOUR = {"car": "van", "pedestrian": "person_sitting"}

F64 = npt.NDArray[np.float64]


def _canonical_class(name: str) -> str:
    for c in CLASS_NAMES:
        if c.lower() == str(name).lower():
            return c
    raise InvalidInputError(f"kitti_eval: unknown class {name!r}; expected one of {', '.join(CLASS_NAMES)}")


@dataclass(frozen=True, eq=False)
class KittiEvalResult:
    """The result of :func:`kitti_eval`.

    Attributes:
        classes: evaluated classes, canonical spelling.
        ap: (n_class, 2 settings, 4 metrics, 3 difficulties, 2 recalls) AP in percent, in the
            orders of :data:`SETTINGS`, :data:`METRICS`, :data:`DIFFICULTIES`, :data:`RECALLS`;
            the ``aos`` entries are NaN when AOS was not computed.
        precision: (n_class, 2, 4, 3, 41) the interpolated precision (orientation similarity
            for ``aos``) at the 41 score thresholds.
        num_valid_gt: (n_class, 3) counted ground truths per difficulty.
        compute_aos: whether the detections carried angles.
        num_frames: frames evaluated.
    """

    classes: tuple[str, ...]
    ap: F64
    precision: F64
    num_valid_gt: npt.NDArray[np.int64]
    compute_aos: bool
    num_frames: int
    min_overlaps: Mapping[str, Mapping[str, tuple[float, float, float]]] = field(default_factory=lambda: MIN_OVERLAPS)

    def get(self, cls: str = "Car", setting: str = "standard", metric: str = "3d",
            difficulty: str = "moderate", recall: str = "AP_R40") -> float:
        """One AP value in percent, e.g. ``get("Car", "standard", "3d", "moderate", "AP_R40")``."""
        try:
            idx = (self.classes.index(_canonical_class(cls)), SETTINGS.index(setting), METRICS.index(metric),
                   DIFFICULTIES.index(difficulty), RECALLS.index(recall))
        except ValueError:
            raise InvalidInputError(
                f"KittiEvalResult.get: no entry for ({cls!r}, {setting!r}, {metric!r}, {difficulty!r}, {recall!r})"
            ) from None
        if metric == "aos" and not self.compute_aos:
            raise InvalidInputError("KittiEvalResult.get: AOS was not computed (detections have alpha == -10)")
        return float(self.ap[idx])

    def to_dict(self) -> dict[str, Any]:
        """Nested ``result[class][setting][metric][difficulty][recall]`` in percent (JSON-ready);
        ``aos`` is left out when it was not computed."""
        out: dict[str, Any] = {}
        metrics = METRICS if self.compute_aos else METRICS[:3]
        for ci, c in enumerate(self.classes):
            out[c] = {
                s: {
                    m: {
                        d: {r: float(self.ap[ci, si, METRICS.index(m), di, ri]) for ri, r in enumerate(RECALLS)}
                        for di, d in enumerate(DIFFICULTIES)
                    }
                    for m in metrics
                }
                for si, s in enumerate(SETTINGS)
            }
        return out

    def table(self) -> str:
        """The devkit's familiar printout (``Car AP@0.70, 0.70, 0.70:`` then one line per
        metric, easy / moderate / hard; AP first, then AP_R40, per overlap setting)."""
        lines: list[str] = []
        labels = (("bbox", "bbox AP", 4), ("bev", "bev  AP", 4), ("3d", "3d   AP", 4), ("aos", "aos  AP", 2))
        for ci, c in enumerate(self.classes):
            for si, s in enumerate(SETTINGS):
                ov = self.min_overlaps[s][c]
                for ri, head in ((1, "AP"), (0, "AP_R40")):
                    lines.append(f"{c} {head}@{ov[0]:.2f}, {ov[1]:.2f}, {ov[2]:.2f}:")
                    for m, label, nd in labels:
                        if m == "aos" and not self.compute_aos:
                            continue
                        v = self.ap[ci, si, METRICS.index(m), :, ri]
                        lines.append(f"{label}:" + ", ".join(f"{x:.{nd}f}" for x in v))
        return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class _Flat:
    """Frame-concatenated arrays of one side (ground truth or detections)."""

    frame: npt.NDArray[np.int64]
    names: npt.NDArray[np.str_]  # lower case
    raw_names: npt.NDArray[np.str_]
    truncated: F64
    occluded: npt.NDArray[np.int64]
    alpha: F64
    bbox: F64
    dims_hwl: F64
    location: F64
    rotation_y: F64
    score: F64
    frame_ids: list[str]
    local: npt.NDArray[np.int64]  # index of the object inside its frame


def _flatten(annos: Sequence[KittiAnnotations], with_score: bool) -> _Flat:
    counts = np.array([len(a) for a in annos], np.int64)
    frame = np.repeat(np.arange(len(annos)), counts)
    local = np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)

    def cat(attr: str, shape: tuple[int, ...]) -> F64:
        parts = [np.asarray(getattr(a, attr), np.float64).reshape((-1, *shape)) for a in annos]
        return np.concatenate(parts) if parts else np.zeros((0, *shape))

    raw = np.concatenate([np.asarray(a.names).astype(str) for a in annos]) if annos else np.zeros(0, str)
    if with_score:
        missing = [i for i, a in enumerate(annos) if a.score is None and len(a) > 0]
        if missing:
            a = annos[missing[0]]
            raise InvalidInputError(f"kitti_eval: predictions of frame {a.frame_id or missing[0]!r} have no 'score'")
        score = np.concatenate([np.asarray(a.score if a.score is not None else np.zeros(0), np.float64)
                                for a in annos]) if annos else np.zeros(0)
    else:
        score = np.zeros(len(raw))
    return _Flat(
        frame=frame, names=np.char.lower(raw.astype(str)), raw_names=raw, truncated=cat("truncated", ()),
        occluded=np.concatenate([np.asarray(a.occluded).astype(np.int64) for a in annos]) if annos else np.zeros(0, np.int64),
        alpha=cat("alpha", ()), bbox=cat("bbox", (4,)), dims_hwl=cat("dimensions_hwl", (3,)),
        location=cat("location", (3,)), rotation_y=cat("rotation_y", ()), score=score,
        frame_ids=[a.frame_id or str(i) for i, a in enumerate(annos)], local=local,
    )


def _check_sizes(flat: _Flat, mask: npt.NDArray[np.bool_], what: str) -> None:
    bad = np.flatnonzero(mask & (flat.dims_hwl < 0).any(1))
    if len(bad):
        i = bad[0]
        raise InvalidInputError(
            f"kitti_eval: {what} {str(flat.raw_names[i])!r} #{int(flat.local[i])} of frame "
            f"{flat.frame_ids[flat.frame[i]]!r} "
            f"has a negative dimension {flat.dims_hwl[i].tolist()}"
        )


def _ignored_gt(g: _Flat, cls: str, d: int) -> tuple[npt.NDArray[np.int8], int]:
    c = cls.lower()
    valid = np.where(g.names == c, 1, np.where(g.names == _NEIGHBOUR.get(c, "\0"), 0, -1))
    height = g.bbox[:, 3] - g.bbox[:, 1]
    hard = (g.occluded > MAX_OCCLUSION[d]) | (g.truncated > MAX_TRUNCATION[d]) | (height <= MIN_HEIGHT[d])
    ig = np.full(len(valid), -1, np.int8)
    ig[(valid == 0) | ((valid == 1) & hard)] = 1
    ig[(valid == 1) & ~hard] = 0
    return ig, int(((valid == 1) & ~hard).sum())


def _ignored_det(p: _Flat, cls: str, d: int) -> npt.NDArray[np.int8]:
    height = np.abs(p.bbox[:, 3] - p.bbox[:, 1])
    ig = np.where(p.names == cls.lower(), 0, -1).astype(np.int8)
    ig[height < MIN_HEIGHT[d]] = 1
    return ig


def kitti_eval(
    gt: Sequence[KittiLabelLike] | Mapping[str, KittiLabelLike],
    predictions: Sequence[KittiLabelLike] | Mapping[str, KittiLabelLike],
    classes: Sequence[str] | str = ("Car",),
) -> KittiEvalResult:
    """Evaluate detections against KITTI ground truth with the official protocol.

    Args:
        gt: per frame, the ground truth (:class:`~wlst.eval.KittiAnnotations` or anything
            with the same arrays, e.g. read by :func:`~wlst.eval.read_kitti_label_dir`),
            DontCare rows included; a sequence, or a mapping frame id -> annotations.
        predictions: per frame, the detections (with ``score``), in the same camera frame;
            a sequence of the same length, or a mapping (a frame missing from it has no
            detections).
        classes: class names of :data:`CLASS_NAMES` (case-insensitive), or one name.

    Returns:
        :class:`KittiEvalResult` (``.to_dict()``, ``.table()``, ``.get()``).

    Raises:
        InvalidInputError: on unknown classes, misaligned frames, predictions without scores,
            non-finite values or a negative size of a box that takes part in the 3D overlaps.
    """
    cls_list = [_canonical_class(c) for c in ([classes] if isinstance(classes, str) else classes)]
    if not cls_list:
        raise InvalidInputError("kitti_eval: 'classes' is empty")
    if len(set(cls_list)) != len(cls_list):
        raise InvalidInputError(f"kitti_eval: repeated classes in {cls_list}")
    g_annos, p_annos = align_frames(gt, predictions)
    n_frames = len(g_annos)
    g = _flatten(g_annos, with_score=False)
    p = _flatten(p_annos, with_score=True)

    compute_aos = False
    for a in p_annos:
        if len(a):
            compute_aos = bool(a.alpha[0] != -10)
            break

    relevant = set()
    for c in cls_list:
        relevant.add(c.lower())
        if c.lower() in _NEIGHBOUR:
            relevant.add(_NEIGHBOUR[c.lower()])
    g_rel = np.isin(g.names, sorted(relevant))
    _check_sizes(g, g_rel, "ground truth")
    p_dc = p.raw_names == "DontCare"
    _check_sizes(p, ~p_dc, "detection")

    # -- overlaps: sparse (det, gt, value) per metric, only ground truths that can be considered
    rel_idx = np.flatnonzero(g_rel)
    pairs: list[tuple[npt.NDArray[np.int64], npt.NDArray[np.int64], F64]] = []
    di, gi, v = image_overlap_pairs(p.bbox, p.frame, g.bbox[rel_idx], g.frame[rel_idx], n_frames, "iou")
    pairs.append((di, rel_idx[gi], v))
    # DontCare rows among the detections (e.g. ground truth passed as predictions) keep their
    # 2D box but get no 3D extent: their -1 sizes would be meaningless.
    cam_p = camera_boxes_to_wlst(p.location, np.where(p_dc[:, None], 0.0, p.dims_hwl), p.rotation_y)
    cam_g = camera_boxes_to_wlst(g.location[rel_idx], g.dims_hwl[rel_idx], g.rotation_y[rel_idx])
    for kind in ("bev", "3d"):
        di, gi, v = frame_sparse_iou(cam_p, p.frame, cam_g, g.frame[rel_idx], kind)
        pairs.append((di, rel_idx[gi], v))
    dc_idx = np.flatnonzero(g.raw_names == "DontCare")
    ddi, dgi, dv = image_overlap_pairs(p.bbox, p.frame, g.bbox[dc_idx], g.frame[dc_idx], n_frames, "det")
    dc_max = np.zeros(len(p.names))
    np.maximum.at(dc_max, ddi, dv)

    ap = np.full((len(cls_list), len(SETTINGS), len(METRICS), len(DIFFICULTIES), len(RECALLS)), np.nan)
    prec = np.zeros((len(cls_list), len(SETTINGS), len(METRICS), len(DIFFICULTIES), N_SAMPLE_PTS))
    n_valid = np.zeros((len(cls_list), len(DIFFICULTIES)), np.int64)
    for ci, c in enumerate(cls_list):
        for d in range(len(DIFFICULTIES)):
            ig_g, nv = _ignored_gt(g, c, d)
            ig_d = _ignored_det(p, c, d)
            n_valid[ci, d] = nv
            for mi in range(3):
                pd_, pg_, pv_ = pairs[mi]
                considered = (ig_g[pg_] != -1) & (ig_d[pd_] != -1)
                for si, s in enumerate(SETTINGS):
                    min_ov = MIN_OVERLAPS[s][c][mi]
                    keep = considered & (pv_ > min_ov)
                    m = MatchInputs(
                        pair_det=pd_[keep], pair_gt=pg_[keep], pair_overlap=pv_[keep], gt_frame=g.frame,
                        ignored_gt=ig_g, gt_alpha=g.alpha, det_score=p.score, ignored_det=ig_d, det_alpha=p.alpha,
                        det_absorbed=(dc_max > min_ov) if mi == 0 else None, num_valid_gt=nv,
                    )
                    curve, aos = evaluate_curve(m, compute_aos=compute_aos and mi == 0)
                    prec[ci, si, mi, d] = curve
                    ap[ci, si, mi, d] = (ap_r40(curve), ap_r11(curve))
                    if aos is not None:
                        prec[ci, si, 3, d] = aos
                        ap[ci, si, 3, d] = (ap_r40(aos), ap_r11(aos))
    return KittiEvalResult(
        classes=tuple(cls_list), ap=ap, precision=prec, num_valid_gt=n_valid,
        compute_aos=compute_aos, num_frames=n_frames,
    )
