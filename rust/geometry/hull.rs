//! Projected convex hulls of 3D boxes and their IoU with axis-aligned 2D image boxes.
//!
//! Projection: `lidar_to_image` is a row-major 3x4 matrix `M` (KITTI `P2 @ R0_rect @
//! Tr_velo_to_cam`); a LiDAR point `X` maps to `h = M [X, 1]`, pixel `(u, v) = (h0 / h2,
//! h1 / h2)`, depth `h2` (metres, > 0 in front of the camera).
//!
//! Near plane: the box (a convex polyhedron) is clipped by the half-space `depth >= near`
//! before projecting: corners with depth > `near` are kept and every one of the 12 edges
//! that crosses the plane contributes its intersection point (interpolated in homogeneous
//! coordinates, where the projection is linear, so the point lies exactly on the plane).
//! Corners behind the camera therefore never wrap around through the projection's pole.
//! The projection of a convex polyhedron in front of the camera is the convex hull of its
//! projected vertices, so the hull below is exact. Pixel coordinates are bounded by
//! `|h0| / near`, so `near` must be > 0 (a tiny `near` gives huge coordinates and loses
//! precision in the image clip).
//!
//! Convex hull: our own monotone chain (Andrew) on a stack buffer of at most 20 points,
//! instead of `parry2d_f64::transformation::convex_hull`, which allocates `Vec`s for every
//! call and is several times slower on such tiny inputs. Collinear and duplicate points are
//! dropped; the result is counter-clockwise in `(u, v)` coordinates (positive shoelace area).
//!
//! Image clip: the hull is clipped to `[0, width] x [0, height]` (Sutherland-Hodgman, see
//! `polygon.rs`); a non-finite `image_size` component disables clipping on that axis.
//!
//! IoU rules: `HullMode::Hull` is the area IoU of the clipped hull with each 2D box
//! `[x1, y1, x2, y2]`; `HullMode::HullBbox` the IoU of the clipped hull's axis-aligned
//! bounding rectangle with the box (the authors' released code). Boxes entirely behind the
//! near plane or outside the image, and degenerate hulls (zero area), give a row of zeros;
//! zero-area 2D boxes give 0; pairs whose bounding rectangles are disjoint are rejected
//! before any clipping.

use rayon::prelude::*;

use super::boxes::corners_3d;
use super::polygon::{Poly, MAX_VERTS};

/// The 12 edges of a box in the corner order of [`corners_3d`].
pub const BOX_EDGES: [[usize; 2]; 12] = [
    [0, 1], [1, 2], [2, 3], [3, 0],
    [4, 5], [5, 6], [6, 7], [7, 4],
    [0, 4], [1, 5], [2, 6], [3, 7],
];

/// Most points a near-clipped box can project to (8 corners + 12 edge crossings; a plane
/// actually cuts at most 6 edges of a box, so 14 is reached at most).
pub const MAX_CLIP_POINTS: usize = 20;

/// How a projected hull is compared with a 2D box.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HullMode {
    /// IoU of the (image-clipped) convex hull polygon with the 2D box.
    Hull,
    /// IoU of the hull's axis-aligned bounding rectangle with the 2D box (released code).
    HullBbox,
}

/// `M [X, 1]` for a row-major 3x4 matrix.
#[inline]
pub fn project_h(m: &[f64; 12], p: [f64; 3]) -> [f64; 3] {
    [
        m[0] * p[0] + m[1] * p[1] + m[2] * p[2] + m[3],
        m[4] * p[0] + m[5] * p[1] + m[6] * p[2] + m[7],
        m[8] * p[0] + m[9] * p[1] + m[10] * p[2] + m[11],
    ]
}

/// The 8 corners of a box (order of [`corners_3d`]) as `(u, v, depth)`; `u` and `v` are
/// NaN where depth <= `near` (those corners are not projectable).
pub fn project_corners_uvd(box7: &[f64], m: &[f64; 12], near: f64) -> [[f64; 3]; 8] {
    let c = corners_3d(box7);
    let mut out = [[0.0; 3]; 8];
    for (o, p) in out.iter_mut().zip(c.iter()) {
        let h = project_h(m, *p);
        if h[2] > near {
            *o = [h[0] / h[2], h[1] / h[2], h[2]];
        } else {
            *o = [f64::NAN, f64::NAN, h[2]];
        }
    }
    out
}

/// Image points of the box clipped at `depth >= near`: the projections of the corners with
/// depth > `near` and of the edge/plane intersections. Returns the buffer and the count.
pub fn clipped_projection(box7: &[f64], m: &[f64; 12], near: f64) -> ([[f64; 2]; MAX_CLIP_POINTS], usize) {
    let c = corners_3d(box7);
    let mut h = [[0.0; 3]; 8];
    for (hi, p) in h.iter_mut().zip(c.iter()) {
        *hi = project_h(m, *p);
    }
    let mut pts = [[0.0; 2]; MAX_CLIP_POINTS];
    let mut n = 0;
    for hi in &h {
        if hi[2] > near {
            pts[n] = [hi[0] / hi[2], hi[1] / hi[2]];
            n += 1;
        }
    }
    if n == 8 {
        return (pts, n);
    }
    for e in &BOX_EDGES {
        let (a, b) = (h[e[0]], h[e[1]]);
        if (a[2] > near) != (b[2] > near) {
            let t = (near - a[2]) / (b[2] - a[2]);
            let x = a[0] + t * (b[0] - a[0]);
            let y = a[1] + t * (b[1] - a[1]);
            if n < MAX_CLIP_POINTS {
                pts[n] = [x / near, y / near];
                n += 1;
            }
        }
    }
    (pts, n)
}

#[inline]
fn cross(o: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
}

/// Convex hull (Andrew's monotone chain) of at most [`MAX_CLIP_POINTS`] points,
/// counter-clockwise, collinear and duplicate points removed. Sorts `pts` in place.
pub fn convex_hull_small(pts: &mut [[f64; 2]]) -> Poly {
    let n = pts.len().min(MAX_CLIP_POINTS);
    let pts = &mut pts[..n];
    // insertion sort by (x, y): n <= 20
    for i in 1..n {
        let p = pts[i];
        let mut j = i;
        while j > 0 && (pts[j - 1][0] > p[0] || (pts[j - 1][0] == p[0] && pts[j - 1][1] > p[1])) {
            pts[j] = pts[j - 1];
            j -= 1;
        }
        pts[j] = p;
    }
    let mut hull = Poly::empty();
    if n == 0 {
        return hull;
    }
    // lower chain then upper chain; at most 2n vertices, n <= 20 < MAX_VERTS + 8
    let mut buf = [[0.0; 2]; 2 * MAX_CLIP_POINTS + 1];
    let mut k = 0usize;
    for &p in pts.iter() {
        while k >= 2 && cross(buf[k - 2], buf[k - 1], p) <= 0.0 {
            k -= 1;
        }
        buf[k] = p;
        k += 1;
    }
    let lower = k + 1;
    for &p in pts.iter().rev().skip(1) {
        while k >= lower && cross(buf[k - 2], buf[k - 1], p) <= 0.0 {
            k -= 1;
        }
        buf[k] = p;
        k += 1;
    }
    // the last point repeats the first
    let m = if k > 1 { k - 1 } else { k };
    hull = Poly::from_slice(&buf[..m]);
    hull
}

/// Clip a counter-clockwise polygon to `[0, w] x [0, h]`; a non-finite extent leaves that
/// axis unclipped. Axis-aligned half-planes are clipped directly (the crossing point gets
/// the boundary coordinate exactly), which is cheaper than the general clipper.
pub fn clip_to_image(poly: &Poly, image_size: (f64, f64)) -> Poly {
    let (w, h) = image_size;
    let bb = poly_bbox(poly);
    let (x_in, y_in) = (!w.is_finite() || (bb[0] >= 0.0 && bb[2] <= w), !h.is_finite() || (bb[1] >= 0.0 && bb[3] <= h));
    if x_in && y_in {
        return *poly;
    }
    if (w.is_finite() && (bb[2] <= 0.0 || bb[0] >= w)) || (h.is_finite() && (bb[3] <= 0.0 || bb[1] >= h)) {
        return Poly::empty();
    }
    let mut cur = *poly;
    if !x_in {
        cur = clip_axis(&clip_axis(&cur, 0, 0.0, true), 0, w, false);
    }
    if !y_in {
        cur = clip_axis(&clip_axis(&cur, 1, 0.0, true), 1, h, false);
    }
    cur
}

/// Clip by one axis-aligned half-plane: `coord[axis] >= c` (keep_above) or `<= c`.
fn clip_axis(subject: &Poly, axis: usize, c: f64, keep_above: bool) -> Poly {
    let mut out = Poly::empty();
    clip_axis_into(subject, axis, c, keep_above, &mut out);
    out
}

/// [`clip_axis`] into a caller-provided buffer. Points on the line count as inside; the
/// crossing points get the boundary coordinate exactly.
fn clip_axis_into(subject: &Poly, axis: usize, c: f64, keep_above: bool, out: &mut Poly) {
    out.n = 0;
    let n = subject.n;
    if n == 0 {
        return;
    }
    let side = |p: [f64; 2]| if keep_above { p[axis] - c } else { c - p[axis] };
    let mut prev = subject.v[n - 1];
    let mut dprev = side(prev);
    for i in 0..n {
        let cur = subject.v[i];
        let dcur = side(cur);
        let cur_in = dcur >= 0.0;
        if cur_in != (dprev >= 0.0) {
            let t = dprev / (dprev - dcur);
            let mut q = [prev[0] + t * (cur[0] - prev[0]), prev[1] + t * (cur[1] - prev[1])];
            q[axis] = c;
            if out.n < MAX_VERTS {
                out.v[out.n] = q;
                out.n += 1;
            }
        }
        if cur_in && out.n < MAX_VERTS {
            out.v[out.n] = cur;
            out.n += 1;
        }
        prev = cur;
        dprev = dcur;
    }
}

/// Axis-aligned bounding rectangle `[xmin, ymin, xmax, ymax]` of a polygon (all zeros when
/// empty).
pub fn poly_bbox(p: &Poly) -> [f64; 4] {
    if p.n == 0 {
        return [0.0; 4];
    }
    let mut b = [f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY];
    for v in &p.v[..p.n] {
        b[0] = b[0].min(v[0]);
        b[1] = b[1].min(v[1]);
        b[2] = b[2].max(v[0]);
        b[3] = b[3].max(v[1]);
    }
    b
}

/// The near-clipped projected convex hull of one box (row of 7), clipped to the image
/// `(width, height)` (non-finite entries: that axis unclipped). Counter-clockwise in pixel
/// coordinates; empty when the box is behind the near plane or outside the image.
pub fn projected_hull(box7: &[f64], m: &[f64; 12], image_size: (f64, f64), near: f64) -> Poly {
    let (mut pts, n) = clipped_projection(box7, m, near);
    if n < 3 {
        return Poly::empty();
    }
    let hull = convex_hull_small(&mut pts[..n]);
    if hull.n < 3 {
        return Poly::empty();
    }
    clip_to_image(&hull, image_size)
}

#[inline]
fn rect_iou(a: [f64; 4], b: [f64; 4]) -> f64 {
    let iw = a[2].min(b[2]) - a[0].max(b[0]);
    let ih = a[3].min(b[3]) - a[1].max(b[1]);
    if iw <= 0.0 || ih <= 0.0 {
        return 0.0;
    }
    let inter = iw * ih;
    let union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter;
    if union > 0.0 { (inter / union).clamp(0.0, 1.0) } else { 0.0 }
}

/// Area of `hull` (bounding rectangle `bb`, area `area`) inside `rect`. Clips only against
/// the rectangle sides that cut the hull's bounding rectangle, each with the axis-aligned
/// clipper; this is about 3x faster than the general `convex_rect_intersection_area`
/// (four general half-planes) and agrees with it to rounding (tested below).
#[inline]
pub fn hull_rect_area(hull: &Poly, bb: &[f64; 4], area: f64, rect: [f64; 4]) -> f64 {
    let (mut a, mut b) = (Poly::empty(), Poly::empty());
    hull_rect_area_buf(hull, bb, area, rect, &mut a, &mut b)
}

/// [`hull_rect_area`] with caller-owned scratch polygons (no 0.5 kB copies per pair: only
/// the live vertices move, and the buffers swap by reference).
#[inline]
fn hull_rect_area_buf(hull: &Poly, bb: &[f64; 4], area: f64, rect: [f64; 4], p0: &mut Poly, p1: &mut Poly) -> f64 {
    let cut = [bb[0] < rect[0], bb[1] < rect[1], bb[2] > rect[2], bb[3] > rect[3]];
    if !cut.iter().any(|&c| c) {
        return area;
    }
    let n = hull.n.min(MAX_VERTS);
    p0.v[..n].copy_from_slice(&hull.v[..n]);
    p0.n = n;
    let (mut cur, mut tmp) = (p0, p1);
    let sides = [(0usize, rect[0], true), (1, rect[1], true), (0, rect[2], false), (1, rect[3], false)];
    for (c, &(axis, v, above)) in cut.iter().zip(sides.iter()) {
        if *c {
            clip_axis_into(cur, axis, v, above, tmp);
            std::mem::swap(&mut cur, &mut tmp);
            if cur.n < 3 {
                return 0.0;
            }
        }
    }
    cur.signed_area().max(0.0)
}

/// One row of the hull IoU matrix: `hull` against every 2D box (rows of 4).
fn hull_row(hull: &Poly, boxes2d: &[f64], mode: HullMode, out: &mut [f32]) {
    let area = hull.signed_area();
    if hull.n < 3 || area <= 0.0 {
        out.iter_mut().for_each(|o| *o = 0.0);
        return;
    }
    let bb = poly_bbox(hull);
    let (mut p0, mut p1) = (Poly::empty(), Poly::empty());
    for (o, r) in out.iter_mut().zip(boxes2d.chunks_exact(4)) {
        let rect = [r[0], r[1], r[2], r[3]];
        // broad phase: disjoint bounding rectangles never reach the clipper
        if rect[2] <= bb[0] || rect[0] >= bb[2] || rect[3] <= bb[1] || rect[1] >= bb[3] {
            *o = 0.0;
            continue;
        }
        *o = match mode {
            HullMode::HullBbox => rect_iou(bb, rect) as f32,
            HullMode::Hull => {
                let ar = (rect[2] - rect[0]) * (rect[3] - rect[1]);
                let inter = hull_rect_area_buf(hull, &bb, area, rect, &mut p0, &mut p1);
                let union = area + ar - inter;
                if inter > 0.0 && union > 0.0 { (inter / union).clamp(0.0, 1.0) as f32 } else { 0.0 }
            }
        };
    }
}

/// IoU matrix between the projected hulls of `boxes` (N rows of 7, LiDAR frame) and the
/// 2D boxes `boxes2d` (K rows of `[x1, y1, x2, y2]`, pixels) into `out` (N x K, row-major).
///
/// `lidar_to_image` is the row-major 3x4 projection, `image_size` `(width, height)` in
/// pixels (non-finite: no clipping on that axis), `near` the near-plane depth in metres
/// (> 0). Inputs are assumed checked (finite, `x2 >= x1`, `y2 >= y1`); if `out` is shorter
/// than N x K only the complete rows that fit are written. Rows run in parallel on the
/// current rayon pool.
pub fn hull_box_iou_matrix(
    boxes: &[f64],
    boxes2d: &[f64],
    lidar_to_image: &[f64; 12],
    image_size: (f64, f64),
    mode: HullMode,
    near: f64,
    out: &mut [f32],
) {
    let k = boxes2d.len() / 4;
    if k == 0 || boxes.len() < 7 {
        return;
    }
    let boxes2d = &boxes2d[..4 * k];
    out.par_chunks_mut(k)
        .zip(boxes.par_chunks_exact(7))
        .with_min_len(8)
        .for_each(|(row, b)| {
            if row.len() < k {
                return;
            }
            let hull = projected_hull(b, lidar_to_image, image_size, near);
            hull_row(&hull, boxes2d, mode, row);
        });
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Pinhole camera looking along LiDAR +x (KITTI-like axes): u = f * (-y) / x + cx,
    /// v = f * (-z) / x + cy, depth = x.
    fn cam(f: f64, cx: f64, cy: f64) -> [f64; 12] {
        [cx, -f, 0.0, 0.0, cy, 0.0, -f, 0.0, 1.0, 0.0, 0.0, 0.0]
    }

    #[test]
    fn hull_of_square_points() {
        let mut p = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.5, 0.5], [1.0, 0.5]];
        let h = convex_hull_small(&mut p);
        assert_eq!(h.n, 4);
        assert!((h.signed_area() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn hull_of_collinear_points_is_degenerate() {
        let mut p = [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [1.0, 1.0]];
        let h = convex_hull_small(&mut p);
        assert!(h.n < 3);
    }

    #[test]
    fn box_in_front_projects_inside() {
        let m = cam(100.0, 50.0, 50.0);
        // 2 m cube 10 m ahead: front face at depth 9, back at 11
        let b = [10.0, 0.0, 0.0, 2.0, 2.0, 2.0, 0.0];
        let h = projected_hull(&b, &m, (100.0, 100.0), 0.1);
        // silhouette = front face: [-1, 1] / 9 * 100 around the centre
        let s = 200.0 / 9.0;
        assert!((h.signed_area() - s * s).abs() < 1e-9, "{}", h.signed_area());
        let mut out = [0f32; 2];
        let r = 100.0 / 9.0;
        hull_box_iou_matrix(&b, &[50.0 - r, 50.0 - r, 50.0 + r, 50.0 + r, 0.0, 0.0, 1.0, 1.0], &m, (100.0, 100.0), HullMode::Hull, 0.1, &mut out);
        assert!((out[0] - 1.0).abs() < 1e-6);
        assert_eq!(out[1], 0.0);
    }

    #[test]
    fn box_behind_camera_is_empty() {
        let m = cam(100.0, 50.0, 50.0);
        let b = [-10.0, 0.0, 0.0, 2.0, 2.0, 2.0, 0.3];
        assert_eq!(projected_hull(&b, &m, (100.0, 100.0), 0.1).n, 0);
        let mut out = [1f32; 1];
        hull_box_iou_matrix(&b, &[0.0, 0.0, 100.0, 100.0], &m, (100.0, 100.0), HullMode::HullBbox, 0.1, &mut out);
        assert_eq!(out[0], 0.0);
    }

    #[test]
    fn straddling_box_is_clipped_not_wrapped() {
        let m = cam(100.0, 50.0, 50.0);
        // box from x = -1 to x = 3 around the camera axis, offset to the left (+y)
        let b = [1.0, 2.0, 0.0, 4.0, 1.0, 1.0, 0.0];
        let (pts, n) = clipped_projection(&b, &m, 0.5);
        // 4 corners at x = 3 plus the 4 crossings of the x-parallel edges at x = 0.5
        assert_eq!(n, 8);
        for p in &pts[..n] {
            // every point is left of the centre (u < cx) because y > 0: no wrap-around
            assert!(p[0] < 50.0, "{p:?}");
        }
        let h = projected_hull(&b, &m, (f64::INFINITY, f64::INFINITY), 0.5);
        assert!(h.signed_area() > 0.0);
        let clipped = projected_hull(&b, &m, (100.0, 100.0), 0.5);
        let bb = poly_bbox(&clipped);
        assert!(bb[0] >= 0.0 && bb[2] <= 100.0 && bb[1] >= 0.0 && bb[3] <= 100.0);
    }

    #[test]
    fn bbox_mode_uses_bounding_rectangle() {
        let m = cam(100.0, 50.0, 50.0);
        // rotated box: the hull is not a rectangle, its bbox IoU with itself is 1
        let b = [10.0, 0.0, 0.0, 3.0, 1.0, 1.5, 0.7];
        let h = projected_hull(&b, &m, (100.0, 100.0), 0.1);
        let bb = poly_bbox(&h);
        let mut out = [0f32; 2];
        hull_box_iou_matrix(&b, &[bb[0], bb[1], bb[2], bb[3], bb[0], bb[1], bb[2], bb[3]], &m, (100.0, 100.0), HullMode::HullBbox, 0.1, &mut out);
        assert!((out[0] - 1.0).abs() < 1e-6);
        let mut hull_out = [0f32; 1];
        hull_box_iou_matrix(&b, &bb, &m, (100.0, 100.0), HullMode::Hull, 0.1, &mut hull_out);
        let expect = h.signed_area() / ((bb[2] - bb[0]) * (bb[3] - bb[1]));
        assert!((hull_out[0] as f64 - expect).abs() < 1e-6);
    }

    #[test]
    fn fast_rect_area_matches_general_clipper() {
        use crate::geometry::polygon::convex_rect_intersection_area;
        // deterministic pseudo-random hulls and rectangles (LCG)
        let mut s: u64 = 12345;
        let mut rnd = move || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..2000 {
            let mut pts: Vec<[f64; 2]> = (0..10).map(|_| [rnd() * 100.0, rnd() * 60.0]).collect();
            let h = convex_hull_small(&mut pts);
            if h.n < 3 {
                continue;
            }
            let (x, y) = (rnd() * 100.0, rnd() * 60.0);
            let rect = [x, y, x + rnd() * 50.0, y + rnd() * 30.0];
            let a = h.signed_area();
            let fast = hull_rect_area(&h, &poly_bbox(&h), a, rect);
            let slow = convex_rect_intersection_area(&h, rect);
            assert!((fast - slow).abs() <= 1e-9 * a.max(1.0), "{fast} vs {slow}");
        }
    }

    #[test]
    fn empty_inputs_do_nothing() {
        let m = cam(100.0, 50.0, 50.0);
        let mut out: [f32; 0] = [];
        hull_box_iou_matrix(&[], &[0.0, 0.0, 1.0, 1.0], &m, (10.0, 10.0), HullMode::Hull, 0.1, &mut out);
        hull_box_iou_matrix(&[1.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0], &[], &m, (10.0, 10.0), HullMode::Hull, 0.1, &mut out);
    }
}
