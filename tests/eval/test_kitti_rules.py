"""Hand-computed cases and the rules of the KITTI protocol, each exercised by a case whose
result changes without the rule."""

from __future__ import annotations

import numpy as np
import pytest

from wlst.errors import InvalidInputError
from wlst.eval import KittiAnnotations, kitti_eval
from wlst.eval.matching import thresholds_from_scores

Row = tuple  # (name, truncated, occluded, bbox, location, ry, hwl)
CAR_HWL = (1.5, 1.6, 3.9)


def row(name: str = "Car", bbox=(100.0, 150.0, 180.0, 210.0), loc=(0.0, 1.6, 20.0), ry: float = 0.3,
        occ: int = 0, trunc: float = 0.0, hwl=CAR_HWL) -> Row:
    return (name, trunc, occ, tuple(bbox), tuple(loc), ry, tuple(hwl))


def annos(rows: list[Row], scores=None, fid: str = "", alpha: float | None = None) -> KittiAnnotations:
    if not rows:
        return KittiAnnotations.empty(fid, with_score=scores is not None)
    loc = np.array([r[4] for r in rows], float)
    ry = np.array([r[5] for r in rows], float)
    return KittiAnnotations(
        names=np.array([r[0] for r in rows]), truncated=np.array([r[1] for r in rows], float),
        occluded=np.array([r[2] for r in rows], np.int64),
        alpha=(ry - np.arctan2(loc[:, 0], loc[:, 2])) if alpha is None else np.full(len(rows), alpha),
        bbox=np.array([r[3] for r in rows], float), dimensions_hwl=np.array([r[6] for r in rows], float),
        location=loc, rotation_y=ry, score=None if scores is None else np.asarray(scores, float), frame_id=fid,
    )


def base_rows(f: int) -> list[Row]:
    """Frame f of the base set: 4 easy Cars, apart in 2D and 3D."""
    return [row(bbox=(50.0 + 300 * k, 150.0, 150.0 + 300 * k, 210.0 + f % 7), loc=(-9.0 + 6 * k, 1.6, 15.0 + f % 10),
                ry=0.1 * k) for k in range(4)]


def base_set(n_frames: int = 50) -> tuple[list[KittiAnnotations], list[KittiAnnotations]]:
    """n_frames x 4 easy Cars, each detected exactly, distinct scores."""
    gt, pred = [], []
    for f in range(n_frames):
        rows = base_rows(f)
        gt.append(annos(rows, fid=f"{f:06d}"))
        pred.append(annos(rows, scores=1.0 - 0.001 * (4 * f + np.arange(4)), fid=f"{f:06d}"))
    return gt, pred


def with_extra(gt: list, pred: list, gt_rows: list[Row], det_rows: list[Row], det_score: float = 2.0,
               copies: int = 1) -> tuple[list, list]:
    """The base set plus ``copies`` frames holding ``gt_rows`` and ``det_rows`` (high score).

    The devkit's AP hardly sees one miss among 200 found objects (the 41 score thresholds
    stay), so rules about counting ground truths are tested with 60 copies (recall <= 0.77
    when they count); one false positive among 200 true ones is visible (precision 200/201).
    """
    g = [annos(gt_rows, fid=f"x{i}") for i in range(copies)]
    p = [annos(det_rows, scores=[det_score] * len(det_rows), fid=f"x{i}") for i in range(copies)]
    return gt + g, pred + p


BELOW = 100.0 - 1e-6


def ap(res, metric: str = "bbox", difficulty: str = "easy", recall: str = "AP_R40", cls: str = "Car",
       setting: str = "standard") -> float:
    return res.get(cls, setting, metric, difficulty, recall)


# -- hand-computed -------------------------------------------------------------------------

def test_one_box_all_recall_points_known() -> None:
    """One ground truth, one exact detection: one threshold, precision 1 at position 0 only,
    so AP_R11 = 1/11 and AP_R40 = 0 (recall 0 is excluded), for every metric."""
    gt = [annos([row()])]
    pred = [annos([row()], scores=[0.9])]
    res = kitti_eval(gt, pred)
    assert res.compute_aos
    for s in ("standard", "loose"):
        for m in ("bbox", "bev", "3d", "aos"):
            for d in ("easy", "moderate", "hard"):
                assert res.get("Car", s, m, d, "AP_R11") == pytest.approx(100 / 11, abs=1e-9)
                assert res.get("Car", s, m, d, "AP_R40") == 0.0
    assert res.precision[0, 0, 0, 0, 0] == 1.0 and not res.precision[0, 0, 0, 0, 1:].any()


def _forty(fp_score: float | None) -> tuple[list, list]:
    gt, pred = [], []
    for i in range(40):  # 40 frames, one easy Car each, exact detection with score 40 - i
        gt.append(annos([row()], fid=str(i)))
        pred.append(annos([row()], scores=[40.0 - i], fid=str(i)))
    if fp_score is not None:  # one false positive in an empty frame
        gt.append(annos([], fid="fp"))
        pred.append(annos([row(bbox=(500.0, 150.0, 580.0, 210.0), loc=(8.0, 1.6, 20.0))], scores=[fp_score], fid="fp"))
    return gt, pred


def test_forty_boxes_perfect() -> None:
    """40 of 40 found: 40 thresholds (recall k/40 at the k-th), precision 1 at positions 0..39,
    0 at 40: AP_R40 = 39/40, AP_R11 = 10/11."""
    res = kitti_eval(*_forty(None))
    for m in ("bbox", "bev", "3d", "aos"):
        assert ap(res, m, recall="AP_R40") == pytest.approx(97.5, abs=1e-9)
        assert ap(res, m, recall="AP_R11") == pytest.approx(1000 / 11, abs=1e-9)


def test_forty_boxes_false_positive_on_top() -> None:
    """A false positive above every true one: precision k/(k+1) at the k-th threshold, made
    monotone from the right: 40/41 at positions 0..39."""
    res = kitti_eval(*_forty(100.0))
    assert ap(res, "3d", recall="AP_R40") == pytest.approx(39 * (40 / 41) / 40 * 100, abs=1e-9)
    assert ap(res, "3d", recall="AP_R11") == pytest.approx(10 * (40 / 41) / 11 * 100, abs=1e-9)


def test_forty_boxes_false_positive_in_the_middle() -> None:
    """FP between the 20th and 21st true positive: precision 1 at positions 0..19, 40/41 at
    20..39 (after the running max), 0 at 40."""
    res = kitti_eval(*_forty(20.5))
    assert ap(res, "bev", recall="AP_R40") == pytest.approx((19 + 20 * 40 / 41) / 40 * 100, abs=1e-9)
    assert ap(res, "bev", recall="AP_R11") == pytest.approx((5 + 5 * 40 / 41) / 11 * 100, abs=1e-9)


def test_thresholds_sub_sample_recall() -> None:
    assert thresholds_from_scores([0.9], 1).tolist() == [0.9]
    s = np.arange(40, 0, -1, dtype=float)
    assert thresholds_from_scores(s, 40).tolist() == s.tolist()
    # 80 ground truths all found: 41 thresholds, the first at recall 1/80, then every second
    s = np.arange(80, 0, -1, dtype=float)
    t = thresholds_from_scores(s, 80)
    assert len(t) == 41 and t[0] == 80 and t[-1] == 1
    # half of 80 found: thresholds stop at recall 1/2
    assert len(thresholds_from_scores(s[:40], 80)) == 21
    assert len(thresholds_from_scores([], 5)) == 0


# -- predictions == ground truth -----------------------------------------------------------

def test_predictions_equal_ground_truth_give_100() -> None:
    """Ground truth (with Vans, Pedestrians, Cyclists, DontCare) passed as predictions: 100
    for every class, metric, difficulty and setting (enough objects for 41 thresholds; the
    coincident 3D boxes have IoU exactly 1, where the devkit's GPU kernel may say 0 or 1/3)."""
    gt = []
    for f in range(60):
        rows = base_rows(f)
        rows[1] = row("Pedestrian", bbox=rows[1][3], loc=rows[1][4], ry=0.2, hwl=(1.75, 0.65, 0.85))
        rows[2] = row("Cyclist", bbox=rows[2][3], loc=rows[2][4], ry=-1.0, hwl=(1.75, 0.6, 1.75))
        rows.append(row("Van", bbox=(1000.0, 120.0, 1100.0, 200.0), loc=(14.0, 1.7, 30.0), hwl=(2.2, 1.9, 5.0)))
        rows.append(row("DontCare", bbox=(1150.0, 150.0, 1200.0, 170.0), loc=(-1000.0,) * 3, ry=-10.0, hwl=(-1.0,) * 3))
        gt.append(annos(rows, fid=str(f)))
    pred = [KittiAnnotations(**{**g.__dict__, "score": np.linspace(1, 0.5, len(g)) - 0.01 * i}) for i, g in enumerate(gt)]
    res = kitti_eval(gt, pred, ("Car", "Pedestrian", "Cyclist"))
    assert res.compute_aos
    assert np.allclose(res.ap, 100.0, atol=1e-9), res.table()


# -- ignore rules: each case changes the result without its rule ---------------------------

@pytest.fixture(scope="module")
def base() -> tuple[list, list]:
    gt, pred = base_set()
    res = kitti_eval(gt, pred)
    assert np.allclose(res.ap, 100.0)
    return gt, pred


def test_van_is_ignored_for_car(base) -> None:
    gt, pred = base
    van = row("Van", bbox=(200.0, 100.0, 300.0, 180.0), loc=(3.0, 1.6, 25.0), hwl=CAR_HWL)
    det = row("Car", bbox=(200.0, 100.0, 300.0, 180.0), loc=(3.0, 1.6, 25.0))
    ok = kitti_eval(*with_extra(gt, pred, [van], [det]))
    assert np.allclose(ok.ap, 100.0)  # the Car detection on the Van is not a false positive
    control = kitti_eval(*with_extra(gt, pred, [van[:0] + ("Truck",) + van[1:]], [det]))
    assert ap(control) < BELOW and ap(control, "3d") < BELOW


def test_person_sitting_is_ignored_for_pedestrian() -> None:
    gt, pred = base_set()
    gt = [annos([r[:0] + ("Pedestrian",) + r[1:] for r in base_rows(f)], fid=g.frame_id) for f, g in enumerate(gt)]
    pred = [KittiAnnotations(**{**p.__dict__, "names": np.full(len(p), "Pedestrian")}) for p in pred]
    assert np.allclose(kitti_eval(gt, pred, "Pedestrian").ap, 100.0)
    sit = row("Person_sitting", bbox=(200.0, 100.0, 260.0, 180.0), loc=(3.0, 1.6, 25.0))
    det = row("Pedestrian", bbox=(200.0, 100.0, 260.0, 180.0), loc=(3.0, 1.6, 25.0))
    assert np.allclose(kitti_eval(*with_extra(gt, pred, [sit], [det]), "Pedestrian").ap, 100.0)
    control = kitti_eval(*with_extra(gt, pred, [sit[:0] + ("Cyclist",) + sit[1:]], [det]), "Pedestrian")
    assert ap(control, cls="Pedestrian") < BELOW


def test_dontcare_absorbs_detections_in_2d_only(base) -> None:
    """A detection inside a DontCare region is no false positive for bbox (and AOS), but is for
    bev / 3d: the Python devkit applies DontCare to the 2D metric only."""
    gt, pred = base
    dc = row("DontCare", bbox=(200.0, 100.0, 300.0, 180.0), loc=(-1000.0,) * 3, ry=-10.0, hwl=(-1.0,) * 3)
    det = row("Car", bbox=(205.0, 105.0, 290.0, 175.0), loc=(3.0, 1.6, 25.0))
    res = kitti_eval(*with_extra(gt, pred, [dc], [det]))
    for m in ("bbox", "aos"):
        assert ap(res, m) == pytest.approx(100.0)
    for m in ("bev", "3d"):
        assert ap(res, m) < BELOW
    control = kitti_eval(*with_extra(gt, pred, [dc[:0] + ("Misc",) + dc[1:]], [det]))
    assert ap(control) < BELOW
    # the criterion is intersection / detection area > min overlap: a detection half inside is FP
    half = row("Car", bbox=(250.0, 105.0, 350.0, 175.0), loc=(3.0, 1.6, 25.0))
    assert ap(kitti_eval(*with_extra(gt, pred, [dc], [half]))) < BELOW


@pytest.mark.parametrize("occ,trunc,height,counted_in", [
    (1, 0.0, 60.0, "moderate"),   # occlusion 1: not easy
    (2, 0.0, 60.0, "hard"),       # occlusion 2: hard only
    (3, 0.0, 60.0, None),         # occlusion 3: never
    (0, 0.2, 60.0, "moderate"),   # truncation 0.2 > 0.15
    (0, 0.15, 60.0, "easy"),      # truncation 0.15 is still easy (<=)
    (0, 0.4, 60.0, "hard"),       # truncation 0.4 > 0.3
    (0, 0.0, 40.0, "moderate"),   # height exactly 40 px: not easy (needs > 40)
    (0, 0.0, 40.5, "easy"),
    (0, 0.0, 25.0, None),         # height 25 px: never (needs > 25)
])
def test_difficulty_rules(base, occ: int, trunc: float, height: float, counted_in: str | None) -> None:
    """A missed ground truth costs AP exactly in the difficulties that count it."""
    gt, pred = base
    g = row("Car", bbox=(200.0, 100.0, 300.0, 100.0 + height), loc=(3.0, 1.6, 25.0), occ=occ, trunc=trunc)
    res = kitti_eval(*with_extra(gt, pred, [g], [], copies=60))
    order = ["easy", "moderate", "hard"]
    for d in order:
        counted = counted_in is not None and order.index(d) >= order.index(counted_in)
        assert (ap(res, "3d", d) < 80.0) == counted, d
        assert counted or ap(res, "3d", d) == pytest.approx(100.0)
    # and an ignored ground truth absorbs the detection matching it (not a false positive)
    det = row("Car", bbox=(200.0, 100.0, 300.0, 100.0 + height), loc=(3.0, 1.6, 25.0))
    res = kitti_eval(*with_extra(gt, pred, [g], [det], copies=60))
    assert all(ap(res, "3d", d) == pytest.approx(100.0) for d in order)


@pytest.mark.parametrize("height,ignored_in", [(30.0, ["easy"]), (40.0, []), (20.0, ["easy", "moderate", "hard"])])
def test_small_detections_are_ignored(base, height: float, ignored_in: list[str]) -> None:
    """A false positive lower than the minimum height (< 40 / 25 / 25 px) is not counted."""
    gt, pred = base
    det = row("Car", bbox=(200.0, 100.0, 300.0, 100.0 + height), loc=(3.0, 1.6, 25.0))
    res = kitti_eval(*with_extra(gt, pred, [], [det]))
    for d in ("easy", "moderate", "hard"):
        assert (ap(res, "3d", d) == pytest.approx(100.0)) == (d in ignored_in), d


def test_small_detection_of_another_class_takes_the_match(base) -> None:
    """The devkit ignores small detections whatever their class, and in its threshold pass a
    ground truth takes the highest-scored overlapping detection, ignored or not: a small
    Pedestrian detection (score 2) on a Car hides the exact Car detection (score 0.5) from
    the thresholds, so the 60 Cars cost recall positions; a tall one (not considered) does not."""
    gt, pred = base
    g = row("Car", bbox=(200.0, 100.0, 300.0, 141.0), loc=(3.0, 1.6, 25.0))
    small = row("Pedestrian", bbox=(200.0, 101.0, 300.0, 140.0), loc=(3.0, 1.6, 25.0))
    tall = row("Pedestrian", bbox=(200.0, 100.0, 300.0, 141.0), loc=(3.0, 1.6, 25.0))

    def extra(other: Row) -> tuple[list, list]:
        ex = [annos([g], fid=f"x{i}") for i in range(60)]
        ep = [annos([other, g], scores=[2.0, 0.5], fid=f"x{i}") for i in range(60)]
        return gt + ex, pred + ep

    assert ap(kitti_eval(*extra(small)), "bbox", "easy") < 80.0
    assert ap(kitti_eval(*extra(tall)), "bbox", "easy") == pytest.approx(100.0)
    # in moderate (min height 25) the small detection is a Pedestrian, not considered
    assert ap(kitti_eval(*extra(small)), "bbox", "moderate") == pytest.approx(100.0)


def test_other_classes_are_not_considered(base) -> None:
    gt, pred = base
    ped = row("Pedestrian", bbox=(200.0, 100.0, 260.0, 180.0), loc=(3.0, 1.6, 25.0))
    res = kitti_eval(*with_extra(gt, pred, [ped], [ped]))  # Pedestrian GT and det: no effect on Car
    assert np.allclose(res.ap, 100.0)


def test_loose_setting_accepts_half_overlap(base) -> None:
    """A 3D box shifted so that its BEV IoU is 0.6: a miss + FP at 0.7, a match at 0.5."""
    gt, pred = base
    g = row("Car", bbox=(200.0, 100.0, 300.0, 180.0), loc=(3.0, 1.6, 25.0), ry=0.0)
    shift = 3.9 * (1 - 0.6) / (1 + 0.6)  # IoU of two l x w boxes shifted along l: (l-s)/(l+s)
    d = row("Car", bbox=(200.0, 100.0, 300.0, 180.0), loc=(3.0 + shift, 1.6, 25.0), ry=0.0)
    res = kitti_eval(*with_extra(gt, pred, [g], [d]))
    assert ap(res, "bev") < BELOW and ap(res, "bev", setting="loose") == pytest.approx(100.0)
    assert ap(res, "bbox") == pytest.approx(100.0)


def test_aos_needs_angles() -> None:
    gt, pred = base_set(10)
    pred = [KittiAnnotations(**{**p.__dict__, "alpha": np.full(len(p), -10.0)}) for p in pred]
    res = kitti_eval(gt, pred)
    assert not res.compute_aos
    assert "aos" not in res.to_dict()["Car"]["standard"] and "aos" not in res.table()
    with pytest.raises(InvalidInputError, match="AOS"):
        res.get("Car", "standard", "aos")


def test_aos_measures_orientation(base) -> None:
    """Detections turned by pi: full AP, AOS (1 + cos pi) / 2 = 0."""
    gt, pred = base
    flipped = [KittiAnnotations(**{**p.__dict__, "alpha": p.alpha + np.pi}) for p in pred]
    res = kitti_eval(gt, flipped)
    assert ap(res, "bbox") == pytest.approx(100.0) and ap(res, "aos") == pytest.approx(0.0, abs=1e-9)


# -- result object and input checks ---------------------------------------------------------

def test_result_dict_and_table_layout(base) -> None:
    res = kitti_eval(*base, classes=("car", "Pedestrian"))
    d = res.to_dict()
    assert list(d) == ["Car", "Pedestrian"]
    assert list(d["Car"]) == ["standard", "loose"]
    assert list(d["Car"]["loose"]) == ["bbox", "bev", "3d", "aos"]
    assert list(d["Car"]["loose"]["3d"]) == ["easy", "moderate", "hard"]
    assert d["Car"]["loose"]["3d"]["hard"] == {"AP_R40": 100.0, "AP_R11": 100.0}
    t = res.table().splitlines()
    assert t[0] == "Car AP@0.70, 0.70, 0.70:" and t[1] == "bbox AP:100.0000, 100.0000, 100.0000"
    assert t[4] == "aos  AP:100.00, 100.00, 100.00" and t[5] == "Car AP_R40@0.70, 0.70, 0.70:"
    assert "Car AP@0.70, 0.50, 0.50:" in t and "Pedestrian AP_R40@0.50, 0.25, 0.25:" in t


def test_bad_inputs_raise() -> None:
    gt, pred = base_set(2)
    with pytest.raises(InvalidInputError, match="unknown class"):
        kitti_eval(gt, pred, ("Bus",))
    with pytest.raises(InvalidInputError, match="2 ground-truth frames but 1"):
        kitti_eval(gt, pred[:1])
    no_score = [KittiAnnotations(**{**p.__dict__, "score": None}) for p in pred]
    with pytest.raises(InvalidInputError, match="no 'score'"):
        kitti_eval(gt, no_score)
    bad = KittiAnnotations(**{**pred[0].__dict__, "dimensions_hwl": -pred[0].dimensions_hwl})
    with pytest.raises(InvalidInputError, match="negative dimension"):
        kitti_eval(gt, [bad, pred[1]])
    with pytest.raises(InvalidInputError, match="NaN"):
        KittiAnnotations(**{**pred[0].__dict__, "score": np.full(4, np.nan)})
    with pytest.raises(InvalidInputError, match="shape"):
        KittiAnnotations(**{**pred[0].__dict__, "bbox": np.zeros((3, 4))})
    with pytest.raises(InvalidInputError, match="not in 'gt'"):
        kitti_eval({"a": gt[0]}, {"b": pred[0]})


def test_mappings_pair_by_frame_id() -> None:
    gt, pred = base_set(6)
    g = {a.frame_id: a for a in gt}
    p = {a.frame_id: a for a in reversed(pred[:5])}  # the last frame has no detections
    res = kitti_eval(g, p)
    seq = kitti_eval(gt, pred[:5] + [KittiAnnotations.empty(with_score=True)])
    assert np.array_equal(res.ap, seq.ap, equal_nan=True)
    assert ap(res, "3d") < 100
