//! Points in rotated 3D boxes: the box each point lies in, and the points per box.
//!
//! Rule: a point is inside a box when it is **strictly** inside in all three axes of the
//! box frame: `|lx| < dx/2`, `|ly| < dy/2`, `|z - cz| < dz/2`, where
//! `lx = (x - cx) cos h + (y - cy) sin h` and `ly = -(x - cx) sin h + (y - cy) cos h`.
//! Points on a face are outside; zero-size boxes contain nothing. Each point is computed in
//! f64 relative to the box centre (float32 points are widened first), so there is no
//! cancellation at real LiDAR ranges and no containment margin.
//!
//! Speed: the boxes are binned into a coarse uniform BEV grid over their axis-aligned
//! bounding rectangles (each cell lists the boxes touching it, in ascending index order),
//! so a point costs one cell lookup and, only when that cell is not empty, exact tests
//! against a few boxes. Point chunks run in parallel on the current rayon pool.

use rayon::prelude::*;

use super::boxes::BOX_DIM;
use crate::error::{check_boxes, try_filled, GeomError, GeomResult};

/// Points per parallel work item.
const CHUNK: usize = 8192;

/// Per-box data for the exact test.
#[derive(Clone, Copy, Debug)]
struct LocalBox {
    cx: f64,
    cy: f64,
    cz: f64,
    c: f64,
    s: f64,
    hx: f64,
    hy: f64,
    hz: f64,
}

impl LocalBox {
    fn from_row(b: &[f64]) -> Self {
        let (s, c) = b[6].sin_cos();
        LocalBox { cx: b[0], cy: b[1], cz: b[2], c, s, hx: 0.5 * b[3], hy: 0.5 * b[4], hz: 0.5 * b[5] }
    }

    /// Strictly inside (see the module rule); same operation order as the numpy reference.
    #[inline(always)]
    fn contains(&self, x: f64, y: f64, z: f64) -> bool {
        if (z - self.cz).abs() >= self.hz {
            return false;
        }
        let sx = x - self.cx;
        let sy = y - self.cy;
        let lx = sx * self.c + sy * self.s;
        let ly = -sx * self.s + sy * self.c;
        lx.abs() < self.hx && ly.abs() < self.hy
    }

    fn aabb(&self) -> [f64; 4] {
        let ex = (self.c * self.hx).abs() + (self.s * self.hy).abs();
        let ey = (self.s * self.hx).abs() + (self.c * self.hy).abs();
        [self.cx - ex, self.cy - ey, self.cx + ex, self.cy + ey]
    }
}

/// A uniform BEV grid over the boxes' bounding rectangles, cells in CSR form.
struct BoxGrid {
    boxes: Vec<LocalBox>,
    x0: f64,
    y0: f64,
    inv_cell: f64,
    nx: usize,
    ny: usize,
    /// `cell_start[c]..cell_start[c + 1]` indexes `cell_boxes` for cell `c = iy * nx + ix`.
    cell_start: Vec<u32>,
    /// Box indices per cell, ascending.
    cell_boxes: Vec<u32>,
}

impl BoxGrid {
    fn new(boxes: &[f64]) -> Self {
        let all: Vec<LocalBox> = boxes.chunks_exact(BOX_DIM).map(LocalBox::from_row).collect();
        // Boxes with a zero extent contain no point: leave them out of the grid.
        let live: Vec<(u32, [f64; 4])> = all
            .iter()
            .enumerate()
            .filter(|(_, b)| b.hx > 0.0 && b.hy > 0.0 && b.hz > 0.0)
            .map(|(i, b)| (i as u32, b.aabb()))
            .collect();
        let mut grid = BoxGrid {
            boxes: all,
            x0: 0.0,
            y0: 0.0,
            inv_cell: 0.0,
            nx: 0,
            ny: 0,
            cell_start: vec![0],
            cell_boxes: vec![],
        };
        if live.is_empty() {
            return grid;
        }
        let mut ext = [f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY];
        let mut side_sum = 0.0;
        for (_, r) in &live {
            ext[0] = ext[0].min(r[0]);
            ext[1] = ext[1].min(r[1]);
            ext[2] = ext[2].max(r[2]);
            ext[3] = ext[3].max(r[3]);
            side_sum += (r[2] - r[0]).max(r[3] - r[1]);
        }
        let (w, h) = (ext[2] - ext[0], ext[3] - ext[1]);
        // Cells about half a typical box, with the number of cells capped (about 3 x cap)
        // and the number of (cell, box) entries bounded: grow the cell until both hold.
        let cap = (32 * live.len()).clamp(1 << 12, 1 << 22) as f64;
        let budget = 64 * live.len() as u64 + (1 << 16);
        let mut cell = (0.5 * side_sum / live.len() as f64)
            .max((w * h / cap).sqrt())
            .max(w / cap)
            .max(h / cap)
            .max(f64::MIN_POSITIVE);
        let (x0, y0) = (ext[0], ext[1]);
        // Monotone in the coordinate, so a point inside [lo, hi] maps into this range.
        let cell_range = |lo: f64, hi: f64, origin: f64, inv: f64, n: usize| -> (usize, usize) {
            let a = ((lo - origin) * inv).floor().max(0.0) as usize;
            let b = ((hi - origin) * inv).floor().max(0.0) as usize;
            (a.min(n - 1), b.min(n - 1))
        };
        let (inv, nx, ny) = loop {
            let inv = 1.0 / cell;
            // (NaN or inf products -> 0 as usize: one cell, still exact.)
            let nx = (w * inv).floor() as usize + 1;
            let ny = (h * inv).floor() as usize + 1;
            let entries: u64 = live
                .iter()
                .map(|(_, r)| {
                    let (ax, bx) = cell_range(r[0], r[2], x0, inv, nx);
                    let (ay, by) = cell_range(r[1], r[3], y0, inv, ny);
                    ((bx - ax + 1) * (by - ay + 1)) as u64
                })
                .sum();
            if (entries <= budget && (nx * ny) as f64 <= 4.0 * cap) || (nx == 1 && ny == 1) {
                break (inv, nx, ny);
            }
            cell *= 2.0;
        };
        let mut counts = vec![0u32; nx * ny + 1];
        let mut spans = Vec::with_capacity(live.len());
        for (i, r) in &live {
            let (ax, bx) = cell_range(r[0], r[2], x0, inv, nx);
            let (ay, by) = cell_range(r[1], r[3], y0, inv, ny);
            for iy in ay..=by {
                for ix in ax..=bx {
                    counts[iy * nx + ix + 1] += 1;
                }
            }
            spans.push((*i, ax, bx, ay, by));
        }
        for c in 1..counts.len() {
            counts[c] += counts[c - 1];
        }
        let mut fill = counts.clone();
        let mut cell_boxes = vec![0u32; counts[nx * ny] as usize];
        for (i, ax, bx, ay, by) in spans {
            for iy in ay..=by {
                for ix in ax..=bx {
                    let c = iy * nx + ix;
                    cell_boxes[fill[c] as usize] = i;
                    fill[c] += 1;
                }
            }
        }
        grid.x0 = x0;
        grid.y0 = y0;
        grid.inv_cell = inv;
        grid.nx = nx;
        grid.ny = ny;
        grid.cell_start = counts;
        grid.cell_boxes = cell_boxes;
        grid
    }

    /// The candidate boxes (ascending indices) of the cell containing `(x, y)`.
    #[inline(always)]
    fn candidates(&self, x: f64, y: f64) -> &[u32] {
        let fx = (x - self.x0) * self.inv_cell;
        let fy = (y - self.y0) * self.inv_cell;
        // For fx >= 0, `fx as usize < nx` iff `fx < nx`; the casts saturate (NaN -> 0), and
        // `fx >= 0.0` is false for NaN. Non-short-circuit `&`: one branch per point, not
        // four (points outside the grid are the common case, in no predictable order).
        let (ix, iy) = (fx as usize, fy as usize);
        if !((fx >= 0.0) & (ix < self.nx) & (fy >= 0.0) & (iy < self.ny)) {
            return &[];
        }
        let c = iy * self.nx + ix;
        &self.cell_boxes[self.cell_start[c] as usize..self.cell_start[c + 1] as usize]
    }
}

fn check_args(n_values: usize, cols: usize, boxes: &[f64]) -> GeomResult<()> {
    if cols < 3 || n_values % cols != 0 {
        return Err(GeomError::shape("points", "(P, >=3)", format!("{n_values} values in rows of {cols}")));
    }
    if boxes.len() % BOX_DIM != 0 {
        return Err(GeomError::shape("boxes", "(B, 7)", format!("{} values", boxes.len())));
    }
    check_boxes("boxes", boxes)
}

/// First non-finite x, y or z among `rows` (flat index into the full array), as an error.
fn non_finite(first_bad: Option<usize>) -> GeomResult<()> {
    match first_bad {
        None => Ok(()),
        Some(index) => Err(GeomError::NonFinite { arg: "points".to_string(), index }),
    }
}

/// Per point, the lowest index of a box that contains it, or -1: a `(P,)` vector.
///
/// `points` is row-major `(P, cols)` with `cols >= 3` (x, y, z first; other columns are
/// ignored), float32 or float64; `boxes` flat `(B, 7)`. NaN or inf in x, y or z is an
/// error naming `points`.
pub fn points_in_boxes<T>(points: &[T], cols: usize, boxes: &[f64]) -> GeomResult<Vec<i32>>
where
    T: Copy + Into<f64> + Sync,
{
    let n = points.len().checked_div(cols).unwrap_or(0);
    let mut out = try_filled(n, -1i32, || format!("the ({n},) int32 box index of {n} points"))?;
    points_in_boxes_into(points, cols, boxes, &mut out)?;
    Ok(out)
}

/// [`points_in_boxes`] into a caller's buffer of length P (fully overwritten).
pub fn points_in_boxes_into<T>(points: &[T], cols: usize, boxes: &[f64], out: &mut [i32]) -> GeomResult<()>
where
    T: Copy + Into<f64> + Sync,
{
    check_args(points.len(), cols, boxes)?;
    if out.len() * cols != points.len() {
        return Err(GeomError::shape("out", format!("({},)", points.len() / cols), format!("({},)", out.len())));
    }
    if boxes.len() / BOX_DIM > i32::MAX as usize {
        return Err(GeomError::value("boxes", "more than 2^31 - 1 boxes"));
    }
    let grid = BoxGrid::new(boxes);
    let bad = out
        .par_chunks_mut(CHUNK)
        .zip(points.par_chunks(CHUNK * cols))
        .enumerate()
        .filter_map(|(k, (o, pts))| {
            let mut first_bad = None;
            for (i, (dst, p)) in o.iter_mut().zip(pts.chunks_exact(cols)).enumerate() {
                let (x, y, z): (f64, f64, f64) = (p[0].into(), p[1].into(), p[2].into());
                *dst = -1;
                if !(x.is_finite() && y.is_finite() && z.is_finite()) {
                    if first_bad.is_none() {
                        let col = [x, y, z].iter().position(|v| !v.is_finite()).unwrap_or(0);
                        first_bad = Some((k * CHUNK + i) * cols + col);
                    }
                    continue;
                }
                for &b in grid.candidates(x, y) {
                    if grid.boxes[b as usize].contains(x, y, z) {
                        *dst = b as i32;
                        break;
                    }
                }
            }
            first_bad
        })
        .min();
    non_finite(bad)
}

/// Per box, the number of points strictly inside it. A point inside several overlapping
/// boxes counts once for **every** box that contains it (unlike [`points_in_boxes`], which
/// assigns it to the lowest index only). Same arguments and errors as [`points_in_boxes`].
pub fn points_in_boxes_count<T>(points: &[T], cols: usize, boxes: &[f64]) -> GeomResult<Vec<i64>>
where
    T: Copy + Into<f64> + Sync,
{
    check_args(points.len(), cols, boxes)?;
    let nb = boxes.len() / BOX_DIM;
    let grid = BoxGrid::new(boxes);
    let (counts, bad) = points
        .par_chunks(CHUNK * cols)
        .enumerate()
        .fold(
            || (vec![0i64; nb], None::<usize>),
            |(mut counts, mut first_bad), (k, pts)| {
                for (i, p) in pts.chunks_exact(cols).enumerate() {
                    let (x, y, z): (f64, f64, f64) = (p[0].into(), p[1].into(), p[2].into());
                    if !(x.is_finite() && y.is_finite() && z.is_finite()) {
                        let col = [x, y, z].iter().position(|v| !v.is_finite()).unwrap_or(0);
                        let idx = (k * CHUNK + i) * cols + col;
                        first_bad = Some(first_bad.map_or(idx, |f: usize| f.min(idx)));
                        continue;
                    }
                    for &b in grid.candidates(x, y) {
                        if grid.boxes[b as usize].contains(x, y, z) {
                            counts[b as usize] += 1;
                        }
                    }
                }
                (counts, first_bad)
            },
        )
        .reduce(
            || (vec![0i64; nb], None),
            |(mut a, ba), (b, bb)| {
                for (x, y) in a.iter_mut().zip(b) {
                    *x += y;
                }
                let bad = match (ba, bb) {
                    (Some(p), Some(q)) => Some(p.min(q)),
                    (p, q) => p.or(q),
                };
                (a, bad)
            },
        );
    non_finite(bad)?;
    Ok(counts)
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::geometry::iou::TestRng as Rng;

    fn brute(points: &[f64], boxes: &[f64]) -> (Vec<i32>, Vec<i64>) {
        let bx: Vec<LocalBox> = boxes.chunks_exact(7).map(LocalBox::from_row).collect();
        let mut first = vec![-1; points.len() / 3];
        let mut counts = vec![0i64; bx.len()];
        for (i, p) in points.chunks_exact(3).enumerate() {
            for (k, b) in bx.iter().enumerate() {
                if b.contains(p[0], p[1], p[2]) {
                    if first[i] < 0 {
                        first[i] = k as i32;
                    }
                    counts[k] += 1;
                }
            }
        }
        (first, counts)
    }

    #[test]
    fn grid_matches_brute_force() {
        let mut rng = Rng(777);
        for round in 0..5 {
            let nb = 1 + 10 * round;
            let mut boxes = vec![];
            for _ in 0..nb {
                boxes.extend_from_slice(&[
                    60.0 + 20.0 * rng.next(),
                    -10.0 + 20.0 * rng.next(),
                    -1.0 + rng.next(),
                    0.5 + 5.0 * rng.next(),
                    0.5 + 2.0 * rng.next(),
                    0.5 + 2.0 * rng.next(),
                    6.4 * rng.next() - 3.2,
                ]);
            }
            let pts: Vec<f64> = (0..30_000)
                .flat_map(|_| [55.0 + 30.0 * rng.next(), -15.0 + 30.0 * rng.next(), -2.0 + 3.0 * rng.next()])
                .collect();
            let (want_first, want_counts) = brute(&pts, &boxes);
            assert_eq!(points_in_boxes(&pts, 3, &boxes).unwrap(), want_first);
            assert_eq!(points_in_boxes_count(&pts, 3, &boxes).unwrap(), want_counts);
            assert!(want_first.iter().filter(|&&v| v >= 0).count() > 100);
        }
    }

    #[test]
    fn faces_are_outside_and_overlaps_pick_lowest() {
        let boxes = [0.0, 0.0, 0.0, 2.0, 2.0, 2.0, 0.0, 0.5, 0.0, 0.0, 2.0, 2.0, 2.0, 0.0];
        let pts = [1.0, 0.0, 0.0, 0.9, 0.0, 0.0, 1.2, 0.0, 0.0, 0.0, 0.0, 1.0, -1.0, 0.0, 0.0];
        assert_eq!(points_in_boxes(&pts, 3, &boxes).unwrap(), vec![1, 0, 1, -1, -1]);
        assert_eq!(points_in_boxes_count(&pts, 3, &boxes).unwrap(), vec![1, 3]);
    }

    #[test]
    fn f32_extra_columns_empty_and_errors() {
        let boxes = [70.0, -20.0, 0.0, 4.0, 2.0, 2.0, 0.3];
        let pts: [f32; 8] = [70.1, -20.1, 0.2, 9.0, 0.0, 0.0, 0.0, 1.0];
        assert_eq!(points_in_boxes(&pts, 4, &boxes).unwrap(), vec![0, -1]);
        assert!(points_in_boxes::<f32>(&[], 4, &boxes).unwrap().is_empty());
        let mut got = vec![7; 2];
        points_in_boxes_into(&pts, 4, &[], &mut got).unwrap();
        assert_eq!(got, vec![-1, -1]);
        assert!(points_in_boxes_into(&pts, 4, &boxes, &mut [0; 3]).is_err());
        let bad: [f32; 8] = [0.0, 0.0, 0.0, 1.0, 0.0, f32::NAN, 0.0, 1.0];
        let e = points_in_boxes(&bad, 4, &boxes).unwrap_err();
        assert_eq!(e, GeomError::NonFinite { arg: "points".into(), index: 5 });
        let e = points_in_boxes_count(&bad, 4, &boxes).unwrap_err();
        assert_eq!(e, GeomError::NonFinite { arg: "points".into(), index: 5 });
        // intensity (column 3) may be anything
        let ok: [f32; 4] = [0.0, 0.0, 0.0, f32::NAN];
        assert_eq!(points_in_boxes_count(&ok, 4, &boxes).unwrap(), vec![0]);
        assert!(points_in_boxes(&pts, 2, &boxes).is_err());
        assert!(points_in_boxes(&pts, 0, &boxes).is_err());
    }
}
