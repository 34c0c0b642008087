"""A slow, straightforward reference of the KITTI Python devkit's evaluation, for tests.

Written from the devkit's algorithm (``clean_data``, ``compute_statistics_jit``,
``get_thresholds``, ``eval_class``, ``get_mAP`` / ``get_mAP_R40``), frame by frame and
threshold by threshold in plain Python, with shapely for the rotated overlaps in the camera
``x-z`` plane (the devkit's corner convention, not wlst's). It shares no code with
``wlst.eval`` beyond reading the annotation arrays.
"""

from __future__ import annotations

import math

import numpy as np
import shapely

CLASSES = ["car", "pedestrian", "cyclist", "van", "person_sitting", "truck"]
MIN_HEIGHT = [40, 25, 25]
MAX_OCCLUSION = [0, 1, 2]
MAX_TRUNCATION = [0.15, 0.3, 0.5]
# [setting][metric][class], the devkit's overlap_0_7 and overlap_0_5
OVERLAPS = np.array([
    [[0.7, 0.5, 0.5, 0.7, 0.5, 0.7]] * 3,
    [[0.7, 0.5, 0.5, 0.7, 0.5, 0.5], [0.5, 0.25, 0.25, 0.5, 0.25, 0.5], [0.5, 0.25, 0.25, 0.5, 0.25, 0.5]],
])


def to_devkit(a) -> dict:
    """wlst annotations -> the devkit's dict (dimensions re-ordered to (l, h, w))."""
    hwl = np.asarray(a.dimensions_hwl, float).reshape(-1, 3)
    return {
        "name": [str(x) for x in a.names],
        "truncated": np.asarray(a.truncated, float),
        "occluded": np.asarray(a.occluded, int),
        "alpha": np.asarray(a.alpha, float),
        "bbox": np.asarray(a.bbox, float).reshape(-1, 4),
        "dimensions": hwl[:, [2, 0, 1]],
        "location": np.asarray(a.location, float).reshape(-1, 3),
        "rotation_y": np.asarray(a.rotation_y, float),
        "score": np.zeros(len(a.names)) if a.score is None else np.asarray(a.score, float),
    }


def box2d_overlap(a, b, criterion=-1):
    iw = min(a[2], b[2]) - max(a[0], b[0])
    if iw <= 0:
        return 0.0
    ih = min(a[3], b[3]) - max(a[1], b[1])
    if ih <= 0:
        return 0.0
    area_a = (a[2] - a[0]) * (a[3] - a[1])
    if criterion == -1:
        ua = area_a + (b[2] - b[0]) * (b[3] - b[1]) - iw * ih
    else:
        ua = area_a
    return iw * ih / ua


def _bev_polygon(x, z, l, w, ry):
    c, s = math.cos(ry), math.sin(ry)
    pts = []
    for lx, ly in ((-l / 2, -w / 2), (-l / 2, w / 2), (l / 2, w / 2), (l / 2, -w / 2)):
        pts.append((c * lx + s * ly + x, -s * lx + c * ly + z))
    return shapely.Polygon(pts)


def rotated_overlaps(dt, gt, metric):
    """(num_dt, num_gt) BEV (metric 1) or 3D (metric 2) IoU in the camera frame."""
    out = np.zeros((len(dt["name"]), len(gt["name"])))
    for j in range(len(dt["name"])):
        l1, h1, w1 = dt["dimensions"][j]
        x1, y1, z1 = dt["location"][j]
        if min(l1, h1, w1) <= 0:
            continue
        p1 = _bev_polygon(x1, z1, l1, w1, dt["rotation_y"][j])
        for i in range(len(gt["name"])):
            l2, h2, w2 = gt["dimensions"][i]
            x2, y2, z2 = gt["location"][i]
            if min(l2, h2, w2) <= 0:
                continue
            p2 = _bev_polygon(x2, z2, l2, w2, gt["rotation_y"][i])
            inter = p1.intersection(p2).area
            if inter <= 0:
                continue
            if metric == 1:
                out[j, i] = inter / (l1 * w1 + l2 * w2 - inter)
            else:
                iw = min(y1, y2) - max(y1 - h1, y2 - h2)
                if iw > 0:
                    inc = iw * inter
                    out[j, i] = inc / (l1 * h1 * w1 + l2 * h2 * w2 - inc)
    return out


def clean(gt, dt, cls, diff):
    name = CLASSES[cls]
    ig_gt, ig_dt, dc = [], [], []
    n_valid = 0
    for i, gname in enumerate(gt["name"]):
        g = gname.lower()
        if g == name:
            vc = 1
        elif name == "pedestrian" and g == "person_sitting":
            vc = 0
        elif name == "car" and g == "van":
            vc = 0
        else:
            vc = -1
        h = gt["bbox"][i][3] - gt["bbox"][i][1]
        hard = (gt["occluded"][i] > MAX_OCCLUSION[diff] or gt["truncated"][i] > MAX_TRUNCATION[diff]
                or h <= MIN_HEIGHT[diff])
        if vc == 1 and not hard:
            ig_gt.append(0)
            n_valid += 1
        elif vc == 0 or (vc == 1 and hard):
            ig_gt.append(1)
        else:
            ig_gt.append(-1)
        if gname == "DontCare":
            dc.append(gt["bbox"][i])
    for j, dname in enumerate(dt["name"]):
        h = abs(dt["bbox"][j][3] - dt["bbox"][j][1])
        if h < MIN_HEIGHT[diff]:
            ig_dt.append(1)
        elif dname.lower() == name:
            ig_dt.append(0)
        else:
            ig_dt.append(-1)
    return n_valid, ig_gt, ig_dt, dc


def statistics(ov, gt, dt, ig_gt, ig_dt, dc, metric, min_ov, thresh, compute_fp, compute_aos):
    nd, ng = len(dt["name"]), len(gt["name"])
    scores = dt["score"]
    assigned = [False] * nd
    below = [compute_fp and scores[j] < thresh for j in range(nd)]
    NONE = -10000000
    tp = fp = fn = 0
    tp_scores, deltas = [], []
    for i in range(ng):
        if ig_gt[i] == -1:
            continue
        best, val, max_ov, took_ignored = -1, NONE, 0.0, False
        for j in range(nd):
            if ig_dt[j] == -1 or assigned[j] or below[j]:
                continue
            o = ov[j, i]
            if not compute_fp:
                if o > min_ov and scores[j] > val:
                    best, val = j, scores[j]
            elif o > min_ov and (o > max_ov or took_ignored) and ig_dt[j] == 0:
                best, val, max_ov, took_ignored = j, 1, o, False
            elif o > min_ov and val == NONE and ig_dt[j] == 1:
                best, val, took_ignored = j, 1, True
        if val == NONE:
            if ig_gt[i] == 0:
                fn += 1
        elif ig_gt[i] == 1 or ig_dt[best] == 1:
            assigned[best] = True
        else:
            tp += 1
            tp_scores.append(scores[best])
            deltas.append(gt["alpha"][i] - dt["alpha"][best])
            assigned[best] = True
    sim = 0.0
    if compute_fp:
        for j in range(nd):
            if not (assigned[j] or ig_dt[j] != 0 or below[j]):
                fp += 1
        if metric == 0:
            stuff = 0
            for box in dc:
                for j in range(nd):
                    if assigned[j] or ig_dt[j] != 0 or below[j]:
                        continue
                    if box2d_overlap(dt["bbox"][j], box, 0) > min_ov:
                        assigned[j] = True
                        stuff += 1
            fp -= stuff
        if compute_aos:
            sim = sum((1.0 + math.cos(d)) / 2.0 for d in deltas) if (tp > 0 or fp > 0) else -1
    return tp, fp, fn, sim, tp_scores


def get_thresholds(scores, num_gt, n=41):
    scores = sorted(scores, reverse=True)
    current = 0
    out = []
    for i, s in enumerate(scores):
        l_rec = (i + 1) / num_gt
        r_rec = (i + 2) / num_gt if i < len(scores) - 1 else l_rec
        if (r_rec - current) < (current - l_rec) and i < len(scores) - 1:
            continue
        out.append(s)
        current += 1 / (n - 1.0)
    return out


def evaluate(gt_annos, dt_annos, classes):
    """AP array (n_class, 2 settings, 4 metrics, 3 difficulties, 2 (R40, R11)); aos NaN
    when not computed, and the compute_aos flag."""
    gts = [to_devkit(a) for a in gt_annos]
    dts = [to_devkit(a) for a in dt_annos]
    compute_aos = False
    for d in dts:
        if len(d["alpha"]):
            compute_aos = bool(d["alpha"][0] != -10)
            break
    ovs = {0: [], 1: [], 2: []}
    for g, d in zip(gts, dts):
        ovs[0].append(np.array([[box2d_overlap(d["bbox"][j], g["bbox"][i]) for i in range(len(g["name"]))]
                                for j in range(len(d["name"]))]).reshape(len(d["name"]), len(g["name"])))
        ovs[1].append(rotated_overlaps(d, g, 1))
        ovs[2].append(rotated_overlaps(d, g, 2))
    cls_idx = [CLASSES.index(c.lower()) for c in classes]
    ap = np.full((len(classes), 2, 4, 3, 2), np.nan)
    for ci, c in enumerate(cls_idx):
        for diff in range(3):
            cleaned = [clean(g, d, c, diff) for g, d in zip(gts, dts)]
            n_valid = sum(x[0] for x in cleaned)
            for metric in range(3):
                for s in range(2):
                    min_ov = OVERLAPS[s, metric, c]
                    aos_here = compute_aos and metric == 0
                    all_scores = []
                    for f, (g, d) in enumerate(zip(gts, dts)):
                        _, ig_g, ig_d, dc = cleaned[f]
                        all_scores += statistics(ovs[metric][f], g, d, ig_g, ig_d, dc, metric, min_ov, 0.0, False, False)[4]
                    thr = get_thresholds(all_scores, n_valid) if n_valid else []
                    prec = np.zeros(41)
                    aos = np.zeros(41)
                    pr = np.zeros((len(thr), 4))
                    for t, th in enumerate(thr):
                        for f, (g, d) in enumerate(zip(gts, dts)):
                            _, ig_g, ig_d, dc = cleaned[f]
                            tp, fp, fn, sim, _ = statistics(ovs[metric][f], g, d, ig_g, ig_d, dc, metric, min_ov, th,
                                                            True, aos_here)
                            pr[t] += (tp, fp, fn, 0)
                            if aos_here and sim != -1:
                                pr[t, 3] += sim
                    with np.errstate(divide="ignore", invalid="ignore"):
                        for t in range(len(thr)):
                            prec[t] = pr[t, 0] / (pr[t, 0] + pr[t, 1])
                            aos[t] = pr[t, 3] / (pr[t, 0] + pr[t, 1])
                    for t in range(len(thr)):
                        prec[t] = np.max(prec[t:])
                        aos[t] = np.max(aos[t:])
                    ap[ci, s, metric, diff] = (sum(prec[1:]) / 40 * 100, sum(prec[0::4]) / 11 * 100)
                    if aos_here:
                        ap[ci, s, 3, diff] = (sum(aos[1:]) / 40 * 100, sum(aos[0::4]) / 11 * 100)
    return ap, compute_aos
