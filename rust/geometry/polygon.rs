//! Convex polygon clipping and areas in f64.
//!
//! parry's `polygon_intersection` handles general (possibly non-convex) polygons with
//! tolerances and allocates; for the quad-vs-quad case that dominates IoU matrices a tight
//! Sutherland-Hodgman clip on fixed-size stack buffers is several times faster and exact
//! up to f64 rounding, so the IoU kernels use this one. (The convex hulls of projected
//! boxes use parry's `convex_hull`.)
//!
//! Boundary rule: points exactly on a clipping edge count as inside, so touching
//! polygons produce a degenerate (zero-area) intersection, i.e. IoU 0.

/// Maximum number of vertices a clipped polygon can reach in this module.
pub const MAX_VERTS: usize = 32;

/// A small fixed-capacity polygon (counter-clockwise vertices).
#[derive(Clone, Copy)]
pub struct Poly {
    /// Vertex storage.
    pub v: [[f64; 2]; MAX_VERTS],
    /// Number of valid vertices.
    pub n: usize,
}

impl Poly {
    /// An empty polygon.
    pub fn empty() -> Self {
        Poly { v: [[0.0; 2]; MAX_VERTS], n: 0 }
    }

    /// From a slice of vertices (at most `MAX_VERTS`, extra vertices are ignored).
    pub fn from_slice(pts: &[[f64; 2]]) -> Self {
        let mut p = Poly::empty();
        let n = pts.len().min(MAX_VERTS);
        p.v[..n].copy_from_slice(&pts[..n]);
        p.n = n;
        p
    }

    /// Signed area (positive when counter-clockwise).
    pub fn signed_area(&self) -> f64 {
        signed_area(&self.v[..self.n])
    }
}

/// Shoelace signed area of a closed polygon.
#[inline]
pub fn signed_area(v: &[[f64; 2]]) -> f64 {
    let n = v.len();
    if n < 3 {
        return 0.0;
    }
    let mut acc = 0.0;
    for i in 0..n {
        let a = v[i];
        let b = v[(i + 1) % n];
        acc += a[0] * b[1] - a[1] * b[0];
    }
    0.5 * acc
}

/// Clip `subject` by the half-plane left of the directed line `a -> b` (inclusive).
#[inline]
fn clip_half_plane(subject: &Poly, a: [f64; 2], b: [f64; 2], out: &mut Poly) {
    out.n = 0;
    let n = subject.n;
    if n == 0 {
        return;
    }
    let ex = b[0] - a[0];
    let ey = b[1] - a[1];
    let side = |p: [f64; 2]| ex * (p[1] - a[1]) - ey * (p[0] - a[0]);
    let mut prev = subject.v[n - 1];
    let mut dprev = side(prev);
    for i in 0..n {
        let cur = subject.v[i];
        let dcur = side(cur);
        let cur_in = dcur >= 0.0;
        let prev_in = dprev >= 0.0;
        if cur_in != prev_in {
            let t = dprev / (dprev - dcur);
            if out.n < MAX_VERTS {
                out.v[out.n] = [prev[0] + t * (cur[0] - prev[0]), prev[1] + t * (cur[1] - prev[1])];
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

/// Intersection of two convex counter-clockwise polygons (Sutherland-Hodgman).
pub fn clip_convex(subject: &Poly, clip: &Poly) -> Poly {
    let mut cur = *subject;
    let mut tmp = Poly::empty();
    for i in 0..clip.n {
        let a = clip.v[i];
        let b = clip.v[(i + 1) % clip.n];
        clip_half_plane(&cur, a, b, &mut tmp);
        std::mem::swap(&mut cur, &mut tmp);
        if cur.n == 0 {
            break;
        }
    }
    cur
}

/// Area of the intersection of two convex counter-clockwise polygons (>= 0).
pub fn convex_intersection_area(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    let pa = Poly::from_slice(a);
    let pb = Poly::from_slice(b);
    clip_convex(&pa, &pb).signed_area().max(0.0)
}

/// Intersection area of a convex counter-clockwise polygon with an axis-aligned rectangle
/// `[x1, y1, x2, y2]` (x1 <= x2, y1 <= y2).
pub fn convex_rect_intersection_area(poly: &Poly, rect: [f64; 4]) -> f64 {
    if rect[2] <= rect[0] || rect[3] <= rect[1] {
        return 0.0;
    }
    let r = Poly::from_slice(&[
        [rect[0], rect[1]],
        [rect[2], rect[1]],
        [rect[2], rect[3]],
        [rect[0], rect[3]],
    ]);
    clip_convex(poly, &r).signed_area().max(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(x: f64, y: f64, h: f64) -> Vec<[f64; 2]> {
        vec![[x - h, y - h], [x + h, y - h], [x + h, y + h], [x - h, y + h]]
    }

    #[test]
    fn identical_squares() {
        let a = square(0.0, 0.0, 1.0);
        assert!((convex_intersection_area(&a, &a) - 4.0).abs() < 1e-12);
    }

    #[test]
    fn touching_squares_have_zero_area() {
        let a = square(0.0, 0.0, 1.0);
        let b = square(2.0, 0.0, 1.0);
        assert_eq!(convex_intersection_area(&a, &b), 0.0);
    }

    #[test]
    fn half_overlap() {
        let a = square(0.0, 0.0, 1.0);
        let b = square(1.0, 0.0, 1.0);
        assert!((convex_intersection_area(&a, &b) - 2.0).abs() < 1e-12);
    }

    #[test]
    fn containment() {
        let a = square(0.0, 0.0, 2.0);
        let b = square(0.5, 0.5, 0.5);
        assert!((convex_intersection_area(&a, &b) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn rect_clip() {
        let p = Poly::from_slice(&square(0.0, 0.0, 1.0));
        let a = convex_rect_intersection_area(&p, [0.0, 0.0, 5.0, 5.0]);
        assert!((a - 1.0).abs() < 1e-12);
    }
}
