//! Rotated BEV and 3D IoU of `(N, 7)` boxes, dense and sparse.
//!
//! Precision: each pair is computed in f64 after recentring both boxes on the first box's
//! centre, so boxes 70 m (or 10 km) from the origin lose nothing to cancellation even when
//! the inputs were float32. No containment margins are added.
//!
//! Rules: touching boxes -> 0, zero-size boxes -> 0 (never NaN), identical boxes and a
//! heading offset of pi -> 1 (up to rounding).
//!
//! Broad phase: a sort-and-sweep over the x-extent of the second set's axis-aligned
//! bounding rectangles (rejecting by y and z after), so the cost follows the number of
//! overlapping pairs, not N x M; in street scenes 97-99 % of pairs never reach the clipper.

use rayon::prelude::*;

use super::boxes::{Bev, BOX_DIM};
use super::polygon::convex_intersection_area;

/// Which overlap measure to compute.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IouKind {
    /// Rotated bird's-eye-view IoU (area).
    Bev,
    /// Rotated 3D IoU: BEV overlap area x z-overlap / union volume.
    Iou3d,
}

/// Rotated BEV intersection area of two boxes (rows of 7), computed recentred on `a`.
#[inline]
pub fn bev_intersection(a: &[f64], b: &[f64]) -> f64 {
    let ba = Bev::from_row(a);
    let bb = Bev::from_row(b);
    if ba.hx <= 0.0 || ba.hy <= 0.0 || bb.hx <= 0.0 || bb.hy <= 0.0 {
        return 0.0;
    }
    let ca = ba.corners_rel(ba.cx, ba.cy);
    let cb = bb.corners_rel(ba.cx, ba.cy);
    convex_intersection_area(&ca, &cb)
}

/// Overlap of the z-intervals of two boxes (>= 0).
#[inline]
pub fn z_overlap(a: &[f64], b: &[f64]) -> f64 {
    let lo = (a[2] - 0.5 * a[5]).max(b[2] - 0.5 * b[5]);
    let hi = (a[2] + 0.5 * a[5]).min(b[2] + 0.5 * b[5]);
    (hi - lo).max(0.0)
}

/// IoU of one pair (rows of 7).
#[inline]
pub fn iou_pair(a: &[f64], b: &[f64], kind: IouKind) -> f64 {
    match kind {
        IouKind::Bev => {
            let inter = bev_intersection(a, b);
            if inter <= 0.0 {
                return 0.0;
            }
            let union = a[3] * a[4] + b[3] * b[4] - inter;
            if union > 0.0 { (inter / union).clamp(0.0, 1.0) } else { 0.0 }
        }
        IouKind::Iou3d => {
            let zo = z_overlap(a, b);
            if zo <= 0.0 {
                return 0.0;
            }
            let inter = bev_intersection(a, b) * zo;
            if inter <= 0.0 {
                return 0.0;
            }
            let union = a[3] * a[4] * a[5] + b[3] * b[4] * b[5] - inter;
            if union > 0.0 { (inter / union).clamp(0.0, 1.0) } else { 0.0 }
        }
    }
}

/// Sort-and-sweep index over the axis-aligned bounding rectangles of a box set.
pub struct BoxIndex {
    /// Box indices sorted by AABB xmin.
    order: Vec<u32>,
    /// xmin of each box in `order` order.
    xmin_sorted: Vec<f64>,
    /// AABB `[xmin, ymin, xmax, ymax]` per original box.
    aabb: Vec<[f64; 4]>,
    /// z-interval per original box.
    zint: Vec<[f64; 2]>,
    /// Widest AABB in x.
    max_w: f64,
}

impl BoxIndex {
    /// Build the index over `boxes` (flat `(N, 7)` row-major).
    pub fn new(boxes: &[f64]) -> Self {
        let n = boxes.len() / BOX_DIM;
        let mut aabb = Vec::with_capacity(n);
        let mut zint = Vec::with_capacity(n);
        let mut max_w: f64 = 0.0;
        for b in boxes.chunks_exact(BOX_DIM) {
            let r = Bev::from_row(b).aabb();
            max_w = max_w.max(r[2] - r[0]);
            aabb.push(r);
            zint.push([b[2] - 0.5 * b[5], b[2] + 0.5 * b[5]]);
        }
        let mut order: Vec<u32> = (0..n as u32).collect();
        order.sort_by(|&i, &j| aabb[i as usize][0].total_cmp(&aabb[j as usize][0]));
        let xmin_sorted = order.iter().map(|&i| aabb[i as usize][0]).collect();
        BoxIndex { order, xmin_sorted, aabb, zint, max_w }
    }

    /// Number of indexed boxes.
    pub fn len(&self) -> usize {
        self.aabb.len()
    }

    /// Whether the index is empty.
    pub fn is_empty(&self) -> bool {
        self.aabb.is_empty()
    }

    /// AABB of indexed box `i`.
    pub fn aabb(&self, i: usize) -> [f64; 4] {
        self.aabb[i]
    }

    /// Call `f(j)` for every indexed box whose AABB strictly overlaps `r` (and whose
    /// z-interval strictly overlaps `z`, when given). Order of `j` is unspecified.
    #[inline]
    pub fn for_each_candidate(&self, r: [f64; 4], z: Option<[f64; 2]>, mut f: impl FnMut(usize)) {
        // candidates have xmin in (r.xmin - max_w, r.xmax)
        let lo = r[0] - self.max_w;
        let start = self.xmin_sorted.partition_point(|&x| x <= lo);
        let end = self.xmin_sorted.partition_point(|&x| x < r[2]);
        for k in start..end {
            let j = self.order[k] as usize;
            let o = &self.aabb[j];
            if o[2] <= r[0] || o[1] >= r[3] || o[3] <= r[1] {
                continue;
            }
            if let Some(z) = z {
                let zi = &self.zint[j];
                if zi[1] <= z[0] || zi[0] >= z[1] {
                    continue;
                }
            }
            f(j);
        }
    }
}

fn z_of(b: &[f64]) -> [f64; 2] {
    [b[2] - 0.5 * b[5], b[2] + 0.5 * b[5]]
}

/// Dense IoU matrix: `out` is `(N, M)` row-major, fully overwritten. Rows run in parallel
/// on the current rayon pool.
pub fn iou_matrix(a: &[f64], b: &[f64], kind: IouKind, out: &mut [f32]) {
    let m = b.len() / BOX_DIM;
    out.fill(0.0);
    if m == 0 {
        return;
    }
    let index = BoxIndex::new(b);
    out.par_chunks_mut(m).zip(a.par_chunks_exact(BOX_DIM)).for_each(|(row, ra)| {
        let r = Bev::from_row(ra).aabb();
        let z = if kind == IouKind::Iou3d { Some(z_of(ra)) } else { None };
        index.for_each_candidate(r, z, |j| {
            row[j] = iou_pair(ra, &b[j * BOX_DIM..(j + 1) * BOX_DIM], kind) as f32;
        });
    });
}

/// Sparse IoU: every pair with IoU > `min_iou`, as `(rows, cols, values)` sorted by row
/// then column.
pub fn iou_sparse(a: &[f64], b: &[f64], kind: IouKind, min_iou: f64) -> (Vec<u32>, Vec<u32>, Vec<f32>) {
    if b.is_empty() || a.is_empty() {
        return (vec![], vec![], vec![]);
    }
    let index = BoxIndex::new(b);
    let per_row: Vec<Vec<(u32, f32)>> = a
        .par_chunks_exact(BOX_DIM)
        .map(|ra| {
            let r = Bev::from_row(ra).aabb();
            let z = if kind == IouKind::Iou3d { Some(z_of(ra)) } else { None };
            let mut hits = Vec::new();
            index.for_each_candidate(r, z, |j| {
                let v = iou_pair(ra, &b[j * BOX_DIM..(j + 1) * BOX_DIM], kind);
                if v > min_iou {
                    hits.push((j as u32, v as f32));
                }
            });
            hits.sort_unstable_by_key(|h| h.0);
            hits
        })
        .collect();
    let total: usize = per_row.iter().map(|r| r.len()).sum();
    let (mut rows, mut cols, mut vals) =
        (Vec::with_capacity(total), Vec::with_capacity(total), Vec::with_capacity(total));
    for (i, hits) in per_row.into_iter().enumerate() {
        for (j, v) in hits {
            rows.push(i as u32);
            cols.push(j);
            vals.push(v);
        }
    }
    (rows, cols, vals)
}

#[cfg(test)]
mod tests {
    use super::*;

    const A: [f64; 7] = [70.0, -20.0, -0.9, 4.2, 1.8, 1.6, 0.3];

    #[test]
    fn identical_is_one() {
        assert!((iou_pair(&A, &A, IouKind::Bev) - 1.0).abs() < 1e-12);
        assert!((iou_pair(&A, &A, IouKind::Iou3d) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn heading_plus_pi_is_one() {
        let mut b = A;
        b[6] += std::f64::consts::PI;
        assert!((iou_pair(&A, &b, IouKind::Bev) - 1.0).abs() < 1e-9);
    }

    #[test]
    fn zero_size_is_zero() {
        let mut b = A;
        b[3] = 0.0;
        assert_eq!(iou_pair(&A, &b, IouKind::Bev), 0.0);
        assert_eq!(iou_pair(&b, &b, IouKind::Iou3d), 0.0);
    }

    #[test]
    fn touching_is_zero() {
        let a = [0.0, 0.0, 0.0, 2.0, 2.0, 2.0, 0.0];
        let b = [2.0, 0.0, 0.0, 2.0, 2.0, 2.0, 0.0];
        assert_eq!(iou_pair(&a, &b, IouKind::Bev), 0.0);
    }

    #[test]
    fn half_shift_3d() {
        let a = [0.0, 0.0, 0.0, 2.0, 2.0, 2.0, 0.0];
        let b = [0.0, 0.0, 1.0, 2.0, 2.0, 2.0, 0.0];
        // inter = 4 * 1 = 4, union = 8 + 8 - 4 = 12
        assert!((iou_pair(&a, &b, IouKind::Iou3d) - 1.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn dense_matches_pairwise() {
        let a: Vec<f64> = [A, [71.0, -20.5, -0.9, 4.0, 1.7, 1.5, -0.2], [0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0]].concat();
        let b: Vec<f64> = [[70.5, -20.2, -0.8, 4.1, 1.8, 1.6, 0.25], [100.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0]].concat();
        let mut out = vec![0f32; 6];
        iou_matrix(&a, &b, IouKind::Bev, &mut out);
        for i in 0..3 {
            for j in 0..2 {
                let r = iou_pair(&a[i * 7..i * 7 + 7], &b[j * 7..j * 7 + 7], IouKind::Bev) as f32;
                assert_eq!(out[i * 2 + j], r);
            }
        }
        let (r, c, v) = iou_sparse(&a, &b, IouKind::Bev, 0.0);
        assert_eq!(r.len(), c.len());
        for k in 0..r.len() {
            assert_eq!(out[r[k] as usize * 2 + c[k] as usize], v[k]);
        }
    }
}
