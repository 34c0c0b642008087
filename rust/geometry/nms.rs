//! Rotated bird's-eye-view non-maximum suppression, single-class and class-aware.
//!
//! Rules (the same as the rest of the core):
//! - boxes are visited in descending score order; equal scores keep the lower input index
//!   first (a stable sort), so the result is deterministic;
//! - a box is suppressed when its rotated BEV IoU with an already kept box is
//!   **strictly greater** than `iou_threshold` (IoU exactly at the threshold survives);
//! - IoU is computed exactly as `iou::iou_prepared` (f64, in the kept box's frame; see
//!   `iou::bev_iou_exceeds`, which only skips pairs certainly below the threshold), so
//!   `nms_bev` agrees with greedy NMS over `iou_bev` up to float32 rounding of the matrix;
//! - zero-size boxes have IoU 0 with everything, so they never suppress or get suppressed.
//!
//! Speed: the candidates of a kept box come from the sort-and-sweep [`BoxIndex`] of
//! `iou.rs` (AABB rejection before any clipping, including the bound "AABB overlap area
//! must reach t (A + B) / (1 + t)"), and exact upper bounds (the area ratio, then each
//! box's overlap with the other's bounding rectangle in its frame) skip the clip for pairs
//! that cannot exceed the threshold. The greedy pass
//! itself is sequential (each decision depends on the previous ones); preparation and the
//! per-class runs of [`nms_bev_batched`] are parallel.

use rayon::prelude::*;

use super::boxes::BOX_DIM;
use super::iou::{bev_iou_exceeds, BoxIndex, PairBox};
use crate::error::{check_boxes, check_finite, GeomError, GeomResult};

/// Relative safety margin of the area-ratio bound: a pair is skipped only when its IoU is
/// certainly below the threshold, so the bound never changes a decision.
const BOUND_MARGIN: f64 = 1e-6;

/// NMS limits shared by both entry points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NmsParams {
    /// Suppress when IoU > this (in `[0, 1]`).
    pub iou_threshold: f64,
    /// Keep only the `pre_max` highest-scoring boxes before suppression (`None`: all).
    pub pre_max: Option<usize>,
    /// Stop after `post_max` boxes are kept (`None`: no limit).
    pub post_max: Option<usize>,
}

impl NmsParams {
    fn check(&self) -> GeomResult<()> {
        let t = self.iou_threshold;
        if !(0.0..=1.0).contains(&t) {
            return Err(GeomError::value("iou_threshold", format!("must be in [0, 1], got {t}")));
        }
        Ok(())
    }
}

fn check_inputs(boxes: &[f64], scores: &[f64], params: &NmsParams) -> GeomResult<usize> {
    if boxes.len() % BOX_DIM != 0 {
        return Err(GeomError::shape("boxes", "(N, 7)", format!("{} values", boxes.len())));
    }
    let n = boxes.len() / BOX_DIM;
    if scores.len() != n {
        return Err(GeomError::shape("scores", format!("({n},)"), format!("({},)", scores.len())));
    }
    check_boxes("boxes", boxes)?;
    check_finite("scores", scores)?;
    params.check()?;
    Ok(n)
}

/// Indices `0..n` in descending score order, ties by ascending index.
fn score_order(scores: &[f64]) -> Vec<usize> {
    // (score, index) keys sorted directly: the index tie-break makes the unstable sort
    // deterministic and equal to a stable one. partial_cmp treats -0.0 == 0.0 (finite
    // scores were checked).
    let mut keys: Vec<(f64, u32)> = scores.iter().enumerate().map(|(i, &s)| (s, i as u32)).collect();
    let cmp = |a: &(f64, u32), b: &(f64, u32)| b.0.partial_cmp(&a.0).unwrap_or(std::cmp::Ordering::Equal).then(a.1.cmp(&b.1));
    if keys.len() > 1 << 16 {
        keys.par_sort_unstable_by(cmp);
    } else {
        keys.sort_unstable_by(cmp);
    }
    keys.into_iter().map(|k| k.1 as usize).collect()
}

/// Greedy NMS over `ranked` (prepared boxes already in visiting order). Returns the kept
/// positions into `ranked`, in visiting order.
fn greedy(ranked: Vec<PairBox>, iou_threshold: f64, post_max: Option<usize>) -> Vec<usize> {
    let k = ranked.len();
    let limit = post_max.unwrap_or(usize::MAX);
    let mut keep = Vec::new();
    if k == 0 || limit == 0 {
        return keep;
    }
    let mut index = BoxIndex::from_prepared(ranked);
    let mut suppressed = vec![false; k];
    let mut hits: Vec<usize> = Vec::new();
    let bound = iou_threshold * (1.0 - BOUND_MARGIN);
    for r in 0..k {
        if suppressed[r] {
            continue;
        }
        keep.push(r);
        if keep.len() >= limit {
            break;
        }
        // Visited boxes leave the index, so candidates are the later boxes still in play.
        index.remove(r);
        let a = *index.prepared(r);
        if a.area <= 0.0 {
            continue;
        }
        hits.clear();
        // Only boxes whose AABB overlap could give IoU > t: inter > t (A + B) / (1 + t).
        let frac = iou_threshold / (1.0 + iou_threshold) * (1.0 - BOUND_MARGIN);
        index.for_each_overlap_candidate(a.aabb(), None, a.area, frac, |j| {
            let b = index.prepared(j);
            // IoU <= min(area) / max(area): skip pairs that cannot pass the threshold.
            if a.area.min(b.area) <= bound * a.area.max(b.area) {
                return;
            }
            if bev_iou_exceeds(&a, b, iou_threshold) {
                hits.push(j);
            }
        });
        for &j in &hits {
            suppressed[j] = true;
            index.remove(j);
        }
    }
    keep
}

fn prepare_in_order(boxes: &[f64], order: &[usize]) -> Vec<PairBox> {
    order.par_iter().with_min_len(256).map(|&i| PairBox::from_row(&boxes[i * BOX_DIM..(i + 1) * BOX_DIM])).collect()
}

/// Rotated BEV NMS. `boxes` is flat `(N, 7)`, `scores` `(N,)`.
///
/// Returns the kept input indices in descending score order (ties: lower index first).
/// `pre_max` limits the candidates to the highest-scoring ones before suppression,
/// `post_max` the number of kept boxes.
pub fn nms_bev(boxes: &[f64], scores: &[f64], params: NmsParams) -> GeomResult<Vec<usize>> {
    check_inputs(boxes, scores, &params)?;
    let mut order = score_order(scores);
    if let Some(p) = params.pre_max {
        order.truncate(p);
    }
    let ranked = prepare_in_order(boxes, &order);
    Ok(greedy(ranked, params.iou_threshold, params.post_max).into_iter().map(|r| order[r]).collect())
}

/// Class-aware rotated BEV NMS: boxes with different `labels` never suppress each other.
///
/// `pre_max` and `post_max` apply **per class** (as OpenPCDet's multi-class NMS does).
/// The result merges the classes back into one list of input indices in descending score
/// order (ties: lower index first), so a global cap is a slice of the result.
pub fn nms_bev_batched(boxes: &[f64], scores: &[f64], labels: &[i64], params: NmsParams) -> GeomResult<Vec<usize>> {
    let n = check_inputs(boxes, scores, &params)?;
    if labels.len() != n {
        return Err(GeomError::shape("labels", format!("({n},)"), format!("({},)", labels.len())));
    }
    let order = score_order(scores);
    // Split the global order by label, keeping each class in global rank order.
    let mut by_label: Vec<(i64, Vec<usize>)> = Vec::new();
    {
        let mut sorted_labels: Vec<i64> = labels.to_vec();
        sorted_labels.sort_unstable();
        sorted_labels.dedup();
        by_label.extend(sorted_labels.into_iter().map(|l| (l, Vec::new())));
        for (rank, &i) in order.iter().enumerate() {
            // binary_search cannot miss: every label was inserted above.
            if let Ok(slot) = by_label.binary_search_by_key(&labels[i], |e| e.0) {
                by_label[slot].1.push(rank);
            }
        }
    }
    let mut kept_ranks: Vec<usize> = by_label
        .into_par_iter()
        .flat_map_iter(|(_, mut ranks)| {
            if let Some(p) = params.pre_max {
                ranks.truncate(p);
            }
            let members: Vec<usize> = ranks.iter().map(|&r| order[r]).collect();
            let ranked = prepare_in_order(boxes, &members);
            greedy(ranked, params.iou_threshold, params.post_max).into_iter().map(move |pos| ranks[pos])
        })
        .collect();
    kept_ranks.par_sort_unstable();
    Ok(kept_ranks.into_iter().map(|r| order[r]).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::iou::{iou_pair, IouKind};

    fn params(t: f64) -> NmsParams {
        NmsParams { iou_threshold: t, pre_max: None, post_max: None }
    }

    /// Textbook greedy NMS over the full IoU matrix (the oracle).
    fn reference(boxes: &[f64], scores: &[f64], t: f64) -> Vec<usize> {
        let n = scores.len();
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&i, &j| scores[j].partial_cmp(&scores[i]).unwrap_or(std::cmp::Ordering::Equal));
        let mut removed = vec![false; n];
        let mut keep = vec![];
        for (p, &i) in order.iter().enumerate() {
            if removed[i] {
                continue;
            }
            keep.push(i);
            for &j in &order[p + 1..] {
                if iou_pair(&boxes[i * 7..i * 7 + 7], &boxes[j * 7..j * 7 + 7], IouKind::Bev) > t {
                    removed[j] = true;
                }
            }
        }
        keep
    }

    use crate::geometry::iou::TestRng as Rng;

    fn cluster(rng: &mut Rng, n: usize) -> (Vec<f64>, Vec<f64>) {
        let mut boxes = Vec::with_capacity(n * 7);
        let mut scores = Vec::with_capacity(n);
        for i in 0..n {
            let cx = 70.0 + 8.0 * (i % 5) as f64;
            boxes.extend_from_slice(&[
                cx + rng.next() - 0.5,
                -30.0 + rng.next() - 0.5,
                -0.9,
                4.0 + 0.4 * rng.next(),
                1.8 + 0.2 * rng.next(),
                1.6,
                0.3 * (rng.next() - 0.5) + if rng.next() < 0.2 { std::f64::consts::PI } else { 0.0 },
            ]);
            // coarse scores: many ties
            scores.push((rng.next() * 8.0).floor() / 8.0);
        }
        (boxes, scores)
    }

    #[test]
    fn matches_reference_greedy() {
        let mut rng = Rng(12345);
        for _ in 0..30 {
            let (b, s) = cluster(&mut rng, 120);
            for t in [0.1, 0.3, 0.5, 0.7] {
                assert_eq!(nms_bev(&b, &s, params(t)).unwrap(), reference(&b, &s, t));
            }
        }
    }

    #[test]
    fn iou_exactly_at_threshold_survives() {
        // 2x2 squares shifted by 1: inter 2, union 6, IoU exactly 2/6 in f64.
        let b = [0.0, 0.0, 0.0, 2.0, 2.0, 1.0, 0.0, 1.0, 0.0, 0.0, 2.0, 2.0, 1.0, 0.0];
        let s = [0.9, 0.8];
        assert_eq!(nms_bev(&b, &s, params(2.0 / 6.0)).unwrap(), vec![0, 1]);
        assert_eq!(nms_bev(&b, &s, params(2.0 / 6.0 - 1e-12)).unwrap(), vec![0]);
    }

    #[test]
    fn ties_keep_lower_index_and_limits() {
        let b = [0.0, 0.0, 0.0, 2.0, 2.0, 1.0, 0.0].repeat(3);
        let s = [0.5, 0.5, 0.5];
        assert_eq!(nms_bev(&b, &s, params(0.5)).unwrap(), vec![0]);
        let far: Vec<f64> = (0..5).flat_map(|i| [10.0 * i as f64, 0.0, 0.0, 2.0, 2.0, 1.0, 0.0]).collect();
        let s5 = [0.1, 0.5, 0.3, 0.5, 0.2];
        assert_eq!(nms_bev(&far, &s5, params(0.5)).unwrap(), vec![1, 3, 2, 4, 0]);
        let lim = NmsParams { iou_threshold: 0.5, pre_max: Some(3), post_max: None };
        assert_eq!(nms_bev(&far, &s5, lim).unwrap(), vec![1, 3, 2]);
        let lim = NmsParams { iou_threshold: 0.5, pre_max: None, post_max: Some(2) };
        assert_eq!(nms_bev(&far, &s5, lim).unwrap(), vec![1, 3]);
    }

    #[test]
    fn batched_separates_classes() {
        let b = [0.0, 0.0, 0.0, 2.0, 2.0, 1.0, 0.0].repeat(4);
        let s = [0.9, 0.8, 0.7, 0.6];
        let labels = [1, 2, 1, 2];
        assert_eq!(nms_bev_batched(&b, &s, &labels, params(0.5)).unwrap(), vec![0, 1]);
        let mut rng = Rng(99);
        let (b, s) = cluster(&mut rng, 200);
        let labels: Vec<i64> = (0..200).map(|i| (i % 3) as i64 - 1).collect();
        let mut want = vec![];
        for l in -1..2 {
            let idx: Vec<usize> = (0..200).filter(|&i| labels[i] == l).collect();
            let sb: Vec<f64> = idx.iter().flat_map(|&i| b[i * 7..i * 7 + 7].to_vec()).collect();
            let ss: Vec<f64> = idx.iter().map(|&i| s[i]).collect();
            want.extend(reference(&sb, &ss, 0.4).into_iter().map(|k| idx[k]));
        }
        want.sort_by(|&i, &j| s[j].partial_cmp(&s[i]).unwrap().then(i.cmp(&j)));
        assert_eq!(nms_bev_batched(&b, &s, &labels, params(0.4)).unwrap(), want);
    }

    #[test]
    fn bad_input_is_an_error() {
        let b = [0.0, 0.0, 0.0, 2.0, 2.0, 1.0, 0.0];
        assert!(nms_bev(&b, &[0.5, 0.1], params(0.5)).is_err());
        assert!(nms_bev(&b, &[f64::NAN], params(0.5)).is_err());
        assert!(nms_bev(&b, &[0.5], params(1.5)).is_err());
        assert!(nms_bev(&b, &[0.5], params(f64::NAN)).is_err());
        assert!(nms_bev_batched(&b, &[0.5], &[], params(0.5)).is_err());
        assert_eq!(nms_bev(&[], &[], params(0.5)).unwrap(), Vec::<usize>::new());
    }
}
