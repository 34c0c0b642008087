"""Overlaps used by the KITTI protocol: 2D image-box IoU (numpy, the devkit's definition) and
rotated BEV / 3D IoU of camera-frame boxes on the Rust kernels of :mod:`wlst._core`.

Camera-frame boxes -> wlst boxes
--------------------------------
The devkit computes BEV overlap in the camera ``x-z`` plane from ``(x, z, l, w, ry)``, with
the box's length axis along ``(cos ry, -sin ry)``, and 3D overlap as that area times the
overlap of the height intervals ``[y - h, y]`` along camera ``y`` (``y`` is the bottom).
:func:`camera_boxes_to_wlst` maps a camera box to the wlst row (see :mod:`wlst.boxes`)::

    (x, y, z, dx, dy, dz, heading) = (x_cam, z_cam, -y_cam + h/2, l, w, h, -ry)

i.e. through the proper rotation ``(x, y, z)_cam -> (x, z, -y)``: the boxes are the same
solids, so :func:`wlst.iou_bev` / :func:`wlst.iou_3d` of the mapped rows are exactly the
devkit's BEV and 3D overlaps — except where the devkit's CUDA rotated-IoU kernel is wrong:
for exactly coincident boxes (a prediction equal to its ground truth) its polygon clipper
can return 0 or 1/3 instead of 1; ours returns 1 (it clips exactly in float64).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from wlst import _core

__all__ = [
    "image_iou",
    "camera_boxes_to_wlst",
    "frame_pairs",
    "image_overlap_pairs",
    "frame_sparse_iou",
]

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]


def _image_overlap(a: F64, b: F64, criterion: str) -> F64:
    """Element-wise overlap of rows ``a[i]`` and ``b[i]`` ((P, 4) each), devkit formula."""
    iw = np.minimum(a[:, 2], b[:, 2]) - np.maximum(a[:, 0], b[:, 0])
    ih = np.minimum(a[:, 3], b[:, 3]) - np.maximum(a[:, 1], b[:, 1])
    ok = (iw > 0) & (ih > 0)
    inter = iw * ih
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    if criterion == "iou":
        area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
        ua = area_a + area_b - inter
    else:  # "a": intersection over the area of a (the devkit's criterion 0)
        ua = area_a
    out = np.zeros(len(a))
    with np.errstate(divide="ignore", invalid="ignore"):
        out[ok] = inter[ok] / ua[ok]
    return out


def image_iou(dets: npt.ArrayLike, gts: npt.ArrayLike, criterion: str = "iou") -> F64:
    """(N, M) overlap of 2D boxes ``(x1, y1, x2, y2)`` (pixels), the devkit's definition.

    No ``+1`` pixel convention: ``inter = max(0, min(x2) - max(x1)) * max(0, min(y2) - max(y1))``.
    ``criterion="iou"``: ``inter / (area_det + area_gt - inter)``; ``criterion="det"``:
    ``inter / area_det`` (how the devkit tests a detection against a DontCare region).
    """
    a = np.asarray(dets, np.float64).reshape(-1, 4)
    b = np.asarray(gts, np.float64).reshape(-1, 4)
    if criterion not in ("iou", "det"):
        raise ValueError(f"image_iou: criterion must be 'iou' or 'det', got {criterion!r}")
    n, m = len(a), len(b)
    ia, ib = np.repeat(np.arange(n), m), np.tile(np.arange(m), n)
    return _image_overlap(a[ia], b[ib], "iou" if criterion == "iou" else "a").reshape(n, m)


def camera_boxes_to_wlst(location: npt.ArrayLike, dimensions_hwl: npt.ArrayLike, rotation_y: npt.ArrayLike) -> F64:
    """KITTI camera boxes -> (N, 7) wlst rows in the camera-aligned frame of the module
    docstring (``x = x_cam``, ``y = z_cam``, ``z = -y_cam`` up; NOT the LiDAR frame)."""
    loc = np.asarray(location, np.float64).reshape(-1, 3)
    hwl = np.asarray(dimensions_hwl, np.float64).reshape(-1, 3)
    ry = np.asarray(rotation_y, np.float64).reshape(-1)
    out = np.empty((len(loc), 7))
    out[:, 0] = loc[:, 0]
    out[:, 1] = loc[:, 2]
    out[:, 2] = -loc[:, 1] + hwl[:, 0] / 2
    out[:, 3] = hwl[:, 2]
    out[:, 4] = hwl[:, 1]
    out[:, 5] = hwl[:, 0]
    out[:, 6] = -ry
    return out


def frame_pairs(det_counts: I64, gt_counts: I64) -> tuple[I64, I64]:
    """Every (det, gt) pair of the same frame, as flat indices into the frame-concatenated
    detection and ground-truth arrays (``det_counts[f]`` / ``gt_counts[f]`` per frame)."""
    nd = np.asarray(det_counts, np.int64)
    ng = np.asarray(gt_counts, np.int64)
    npairs = nd * ng
    total = int(npairs.sum())
    if total == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    f = np.repeat(np.arange(len(nd)), npairs)
    local = np.arange(total) - (np.cumsum(npairs) - npairs)[f]
    d0 = np.cumsum(nd) - nd
    g0 = np.cumsum(ng) - ng
    return d0[f] + local // ng[f], g0[f] + local % ng[f]


def image_overlap_pairs(det_bbox: F64, det_frame: I64, gt_bbox: F64, gt_frame: I64, n_frames: int,
                        criterion: str = "iou") -> tuple[I64, I64, F64]:
    """Sparse same-frame 2D overlaps ``(det_idx, gt_idx, value)`` with value > 0.

    ``det_frame`` / ``gt_frame`` are the frame index of each row, non-decreasing.
    """
    nd = np.bincount(det_frame, minlength=n_frames)
    ng = np.bincount(gt_frame, minlength=n_frames)
    di, gi = frame_pairs(nd, ng)
    v = _image_overlap(det_bbox[di], gt_bbox[gi], "iou" if criterion == "iou" else "a")
    keep = v > 0
    return di[keep], gi[keep], v[keep]


#: Largest coordinate offset (metres) used to pack frames side by side in one kernel call.
_MAX_PACKED_EXTENT = 1.0e6


def frame_sparse_iou(det: F64, det_frame: I64, gt: F64, gt_frame: I64, kind: str) -> tuple[I64, I64, F64]:
    """Same-frame rotated IoU ``(det_idx, gt_idx, iou)`` of every pair with IoU > 0.

    ``det`` (D, 7) and ``gt`` (G, 7) are wlst rows (any frame, any consistent one); ``kind``
    is ``"bev"`` or ``"3d"``. Frames are packed side by side along x (each shifted by a
    multiple of the scene's x extent, so boxes of different frames cannot overlap) and sent
    to :func:`wlst.iou_sparse_pairs` in a few calls; the kernel recentres every pair in
    float64, so the shift costs no precision at the packed extents used (< 1e6 m).
    IoU values are the kernel's float32, returned as float64.
    """
    if len(det) == 0 or len(gt) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    both = np.concatenate([det, gt])
    r = 0.5 * np.hypot(both[:, 3], both[:, 4])
    span = float((both[:, 0] + r).max() - (both[:, 0] - r).min()) + 10.0
    per_call = max(1, int(_MAX_PACKED_EXTENT // span))
    n_frames = int(max(det_frame.max(), gt_frame.max())) + 1
    out_d, out_g, out_v = [], [], []
    for f0 in range(0, n_frames, per_call):
        f1 = f0 + per_call
        d_lo, d_hi = np.searchsorted(det_frame, [f0, f1])
        g_lo, g_hi = np.searchsorted(gt_frame, [f0, f1])
        if d_lo == d_hi or g_lo == g_hi:
            continue
        a = det[d_lo:d_hi].copy()
        b = gt[g_lo:g_hi].copy()
        a[:, 0] += (det_frame[d_lo:d_hi] - f0) * span
        b[:, 0] += (gt_frame[g_lo:g_hi] - f0) * span
        rows, cols, vals = _core.iou_sparse_pairs(a, b, kind, 0.0)
        rows = rows + d_lo
        cols = cols + g_lo
        same = det_frame[rows] == gt_frame[cols]  # always true by construction; kept as a guard
        out_d.append(rows[same])
        out_g.append(cols[same])
        out_v.append(vals[same].astype(np.float64))
    if not out_d:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    return np.concatenate(out_d), np.concatenate(out_g), np.concatenate(out_v)
