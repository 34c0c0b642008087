//! The simulated world: a heightfield ground and yaw-oriented boxes in a BVH.
//!
//! Frame: the simulator's *world* frame, metres, +z up, ground near `z = 0` under the sensor
//! (the dataset writer shifts to each preset's LiDAR frame). Every solid is a box with a yaw
//! only (cars, their cabins and wheels, poles, walls, pedestrians), so a ray is intersected
//! with a 2D rotation plus a slab test instead of a general OBB or parry's trait dispatch;
//! parry3d's `Cuboid::cast_ray` is the oracle for that kernel in the tests.
//!
//! The ground is `z = gx * x + gy * y + g(x, y)` where `g` is the bilinear interpolation of
//! a regular height grid (clamped at its border). A ray is intersected with it only inside
//! the band `min g <= z - plane <= max g`, walking the grid cells it crosses there (2D DDA);
//! inside one cell the ray's height above the bilinear surface is a quadratic in `t`, so the
//! *first* crossing is found exactly, even for grazing rays over bumps.

use crate::error::{GeomError, GeomResult};

/// A 3-vector.
pub type V3 = [f64; 3];

#[inline]
fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Normalise `a` (returns `a` unchanged when it is zero).
#[inline]
pub fn normalize(a: V3) -> V3 {
    let n = dot(a, a).sqrt();
    if n > 0.0 {
        [a[0] / n, a[1] / n, a[2] / n]
    } else {
        a
    }
}

/// A ray `o + t d`, `d` of unit length for `t` to be a distance.
#[derive(Debug, Clone, Copy)]
pub struct Ray {
    /// Origin.
    pub o: V3,
    /// Direction.
    pub d: V3,
}

/// Object id reported for ground hits.
pub const GROUND_ID: i32 = -1;

/// The nearest intersection of a ray.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Ray parameter (distance for a unit direction).
    pub t: f64,
    /// Unit surface normal, facing against the ray.
    pub normal: V3,
    /// Object id of the part hit, or [`GROUND_ID`].
    pub object: i32,
    /// Index of the part hit (`u32::MAX` for the ground).
    pub part: u32,
}

/// One solid: a box with a yaw, and its surface properties.
#[derive(Debug, Clone, Copy)]
pub struct Part {
    /// Centre (m).
    pub c: V3,
    /// Half extents along the box's own axes (m).
    pub h: V3,
    /// cos(heading).
    pub cos: f64,
    /// sin(heading).
    pub sin: f64,
    /// Object this part belongs to (>= 0).
    pub object: i32,
    /// LiDAR reflectivity in [0, 1].
    pub reflectivity: f32,
    /// Linear RGB colour in [0, 1].
    pub color: [f32; 3],
}

impl Part {
    /// From a box row `(x, y, z, dx, dy, dz, heading)`.
    pub fn from_box(b: &[f64], object: i32, reflectivity: f32, color: [f32; 3]) -> Self {
        Part {
            c: [b[0], b[1], b[2]],
            h: [0.5 * b[3], 0.5 * b[4], 0.5 * b[5]],
            cos: b[6].cos(),
            sin: b[6].sin(),
            object,
            reflectivity,
            color,
        }
    }

    /// World-axis bounding box `(min, max)`.
    pub fn aabb(&self) -> (V3, V3) {
        let ex = (self.cos * self.h[0]).abs() + (self.sin * self.h[1]).abs();
        let ey = (self.sin * self.h[0]).abs() + (self.cos * self.h[1]).abs();
        let e = [ex, ey, self.h[2]];
        (
            [self.c[0] - e[0], self.c[1] - e[1], self.c[2] - e[2]],
            [self.c[0] + e[0], self.c[1] + e[1], self.c[2] + e[2]],
        )
    }

    /// Entry intersection `(t, normal)` of `ray` with this box for `t` in `(tmin, tmax)`.
    ///
    /// A ray starting inside the box reports no hit (sensors are never inside solids).
    #[inline]
    pub fn intersect(&self, ray: &Ray, tmin: f64, tmax: f64) -> Option<(f64, V3)> {
        let px = ray.o[0] - self.c[0];
        let py = ray.o[1] - self.c[1];
        // Rotate into the box frame by -heading.
        let o = [self.cos * px + self.sin * py, -self.sin * px + self.cos * py, ray.o[2] - self.c[2]];
        let d = [
            self.cos * ray.d[0] + self.sin * ray.d[1],
            -self.sin * ray.d[0] + self.cos * ray.d[1],
            ray.d[2],
        ];
        let mut t0 = f64::NEG_INFINITY;
        let mut t1 = f64::INFINITY;
        let mut axis = 0usize;
        for k in 0..3 {
            if d[k].abs() < 1e-15 {
                if o[k].abs() > self.h[k] {
                    return None;
                }
                continue;
            }
            let inv = 1.0 / d[k];
            let mut a = (-self.h[k] - o[k]) * inv;
            let mut b = (self.h[k] - o[k]) * inv;
            if a > b {
                std::mem::swap(&mut a, &mut b);
            }
            if a > t0 {
                t0 = a;
                axis = k;
            }
            if b < t1 {
                t1 = b;
            }
            if t0 > t1 {
                return None;
            }
        }
        if t0 <= tmin || t0 >= tmax {
            return None;
        }
        let s = if d[axis] > 0.0 { -1.0 } else { 1.0 };
        let n = match axis {
            0 => [s * self.cos, s * self.sin, 0.0],
            1 => [-s * self.sin, s * self.cos, 0.0],
            _ => [0.0, 0.0, s],
        };
        Some((t0, n))
    }
}

/// `floor(x)` without the libm call (x86-64's baseline has no rounding instruction); exact
/// for |x| < 2^52, which grid coordinates always are (saturating beyond, never UB).
#[inline]
fn fast_floor(x: f64) -> f64 {
    let t = (x as i64) as f64;
    if t > x {
        t - 1.0
    } else {
        t
    }
}

/// The integer cell a ray `o + d t` (one axis, grid units) is in just after `t`, and the
/// `t` at which it leaves it (infinity when `d == 0`).
#[inline]
fn dda_cell(o: f64, d: f64, t: f64) -> (f64, f64) {
    let x = o + d * t;
    if d > 0.0 {
        let c = fast_floor(x);
        (c, (c + 1.0 - o) / d)
    } else if d < 0.0 {
        let c = -fast_floor(-x) - 1.0;
        (c, (c - o) / d)
    } else {
        (fast_floor(x), f64::INFINITY)
    }
}

/// Padding (m) of the ground's height band.
const BAND_PAD: f64 = 1e-6;

/// The ground: a sloped plane plus a bilinear height grid.
#[derive(Debug, Clone)]
pub struct Ground {
    /// Plane slope dz/dx.
    pub gx: f64,
    /// Plane slope dz/dy.
    pub gy: f64,
    /// Heights `[iy * nx + ix]` (m), added to the plane.
    pub heights: Vec<f64>,
    /// Grid columns (x).
    pub nx: usize,
    /// Grid rows (y).
    pub ny: usize,
    /// x of column 0 (m).
    pub x0: f64,
    /// y of row 0 (m).
    pub y0: f64,
    /// Grid spacing (m).
    pub cell: f64,
    /// LiDAR reflectivity.
    pub reflectivity: f32,
    /// RGB colour.
    pub color: [f32; 3],
    gmin: f64,
    gmax: f64,
    // Max grid height of each BLOCK x BLOCK block of cells, `[by * nbx + bx]`.
    nbx: usize,
    nby: usize,
    bmax: Vec<f64>,
}

/// Cells per side of the ground's max-height blocks (the coarse level of the ray walk).
const BLOCK: usize = 4;

fn block_max(heights: &[f64], nx: usize, ny: usize) -> (usize, usize, Vec<f64>) {
    let nbx = (nx - 1).div_ceil(BLOCK);
    let nby = (ny - 1).div_ceil(BLOCK);
    let mut bmax = vec![f64::NEG_INFINITY; nbx * nby];
    for by in 0..nby {
        for bx in 0..nbx {
            let (i0, i1) = (bx * BLOCK, ((bx + 1) * BLOCK).min(nx - 1));
            let (j0, j1) = (by * BLOCK, ((by + 1) * BLOCK).min(ny - 1));
            let k = by * nbx + bx;
            for j in j0..=j1 {
                for i in i0..=i1 {
                    bmax[k] = bmax[k].max(heights[j * nx + i]);
                }
            }
        }
    }
    (nbx, nby, bmax)
}

impl Ground {
    /// Build and check a ground. `heights` is row-major `(ny, nx)`, `nx, ny >= 2`.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        gx: f64,
        gy: f64,
        heights: Vec<f64>,
        nx: usize,
        ny: usize,
        x0: f64,
        y0: f64,
        cell: f64,
        reflectivity: f32,
        color: [f32; 3],
    ) -> GeomResult<Self> {
        if nx < 2 || ny < 2 || heights.len() != nx * ny {
            return Err(GeomError::shape("ground_heights", "(ny >= 2, nx >= 2)", format!("({ny}, {nx}) with {} values", heights.len())));
        }
        if !(cell.is_finite() && cell > 0.0) {
            return Err(GeomError::value("ground_cell", "must be finite and > 0"));
        }
        for (name, v) in [("ground_slope", gx), ("ground_slope", gy), ("ground_origin", x0), ("ground_origin", y0)] {
            if !v.is_finite() {
                return Err(GeomError::value(name, "must be finite"));
            }
        }
        crate::error::check_finite("ground_heights", &heights)?;
        let gmin = heights.iter().copied().fold(f64::INFINITY, f64::min);
        let gmax = heights.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let (nbx, nby, bmax) = block_max(&heights, nx, ny);
        Ok(Ground { gx, gy, heights, nx, ny, x0, y0, cell, reflectivity, color, gmin, gmax, nbx, nby, bmax })
    }

    /// A flat ground `z = 0` (tests, benchmarks).
    pub fn flat() -> Self {
        Ground {
            gx: 0.0,
            gy: 0.0,
            heights: vec![0.0; 4],
            nx: 2,
            ny: 2,
            x0: -1.0,
            y0: -1.0,
            cell: 2.0,
            reflectivity: 0.2,
            color: [0.35, 0.35, 0.35],
            gmin: 0.0,
            gmax: 0.0,
            nbx: 1,
            nby: 1,
            bmax: vec![0.0],
        }
    }

    #[inline]
    fn cell_of(&self, x: f64, y: f64) -> (usize, usize, f64, f64) {
        let u = ((x - self.x0) / self.cell).clamp(0.0, (self.nx - 1) as f64);
        let v = ((y - self.y0) / self.cell).clamp(0.0, (self.ny - 1) as f64);
        let ix = (u.floor() as usize).min(self.nx - 2);
        let iy = (v.floor() as usize).min(self.ny - 2);
        (ix, iy, u - ix as f64, v - iy as f64)
    }

    /// The grid part `g(x, y)` (bilinear, clamped outside the grid).
    #[inline]
    pub fn grid(&self, x: f64, y: f64) -> f64 {
        let (ix, iy, fx, fy) = self.cell_of(x, y);
        let i = iy * self.nx + ix;
        let h00 = self.heights[i];
        let h10 = self.heights[i + 1];
        let h01 = self.heights[i + self.nx];
        let h11 = self.heights[i + self.nx + 1];
        let a = h00 + (h10 - h00) * fx;
        let b = h01 + (h11 - h01) * fx;
        a + (b - a) * fy
    }

    /// Ground height `z(x, y)`.
    #[inline]
    pub fn height(&self, x: f64, y: f64) -> f64 {
        self.gx * x + self.gy * y + self.grid(x, y)
    }

    /// Upward unit normal at `(x, y)`.
    pub fn normal(&self, x: f64, y: f64) -> V3 {
        let (ix, iy, fx, fy) = self.cell_of(x, y);
        let i = iy * self.nx + ix;
        let h00 = self.heights[i];
        let h10 = self.heights[i + 1];
        let h01 = self.heights[i + self.nx];
        let h11 = self.heights[i + self.nx + 1];
        let u = (x - self.x0) / self.cell;
        let v = (y - self.y0) / self.cell;
        let inside_x = u > 0.0 && u < (self.nx - 1) as f64;
        let inside_y = v > 0.0 && v < (self.ny - 1) as f64;
        let dgx = if inside_x { ((h10 - h00) * (1.0 - fy) + (h11 - h01) * fy) / self.cell } else { 0.0 };
        let dgy = if inside_y { ((h01 - h00) * (1.0 - fx) + (h11 - h10) * fx) / self.cell } else { 0.0 };
        normalize([-(self.gx + dgx), -(self.gy + dgy), 1.0])
    }

    /// `f(t)` = ray height above the ground at `t`.
    #[inline]
    fn f(&self, ray: &Ray, t: f64) -> f64 {
        let x = ray.o[0] + t * ray.d[0];
        let y = ray.o[1] + t * ray.d[1];
        ray.o[2] + t * ray.d[2] - self.height(x, y)
    }

    /// First crossing of `ray` from above the ground to below it, for `t` in `(0, tmax)`.
    pub fn intersect(&self, ray: &Ray, tmax: f64) -> Option<f64> {
        self.intersect_grad(ray, tmax).map(|h| h.0)
    }

    /// Upward unit normal from the grid gradient returned by [`Ground::intersect_grad`].
    #[inline]
    pub fn normal_from_grad(&self, g: [f64; 2]) -> V3 {
        normalize([-(self.gx + g[0]), -(self.gy + g[1]), 1.0])
    }

    /// [`Ground::intersect`] plus the grid gradient `(dg/dx, dg/dy)` at the hit (cheaper
    /// than a separate [`Ground::normal`] lookup).
    pub fn intersect_grad(&self, ray: &Ray, tmax: f64) -> Option<(f64, [f64; 2])> {
        // Height above the plane: s0 + s1 t; a crossing needs gmin <= s <= gmax.
        // The band is padded by BAND_PAD so that a flat grid (gmin == gmax) has a bracket.
        let (lo, hi) = (self.gmin - BAND_PAD, self.gmax + BAND_PAD);
        let s0 = ray.o[2] - self.gx * ray.o[0] - self.gy * ray.o[1];
        let s1 = ray.d[2] - self.gx * ray.d[0] - self.gy * ray.d[1];
        let (mut ta, mut tb) = if s1 < 0.0 {
            ((hi - s0) / s1, (lo - s0) / s1)
        } else if s1 > 0.0 {
            (f64::NEG_INFINITY, (hi - s0) / s1)
        } else if s0 <= hi {
            (f64::NEG_INFINITY, f64::INFINITY)
        } else {
            return None;
        };
        ta = ta.max(0.0);
        tb = tb.min(tmax);
        // (NaN-safe: a NaN bound means no interval.)
        if ta.partial_cmp(&tb) != Some(std::cmp::Ordering::Less) {
            return None;
        }
        // Entering the band from above, the ray starts above the ground by construction;
        // a ray starting inside the band must be checked.
        if ta == 0.0 && self.f(ray, 0.0) < 0.0 {
            // Starts below the ground.
            return None;
        }
        if self.gmax == self.gmin {
            // A flat grid: the ground is the plane z = slope . (x, y) + g.
            if s1 >= 0.0 {
                return None;
            }
            let t = (self.gmin - s0) / s1;
            return if t > 0.0 && t < tmax { Some((t, [0.0, 0.0])) } else { None };
        }
        // Walk the grid cells the ray crosses inside the band (2D DDA over integer grid
        // coordinates u, v; outside the grid the clamped extension is handled as cells too).
        // Along the ray inside one cell the bilinear height is a quadratic in t, so the
        // first crossing is the smallest root of a quadratic: exact, no tolerance. A coarse
        // walk over BLOCK x BLOCK blocks first skips every block the ray passes above.
        let u0 = (ray.o[0] - self.x0) / self.cell;
        let v0 = (ray.o[1] - self.y0) / self.cell;
        let du = ray.d[0] / self.cell;
        let dv = ray.d[1] / self.cell;
        let bs = BLOCK as f64;
        let (bu0, bv0, bdu, bdv) = (u0 / bs, v0 / bs, du / bs, dv / bs);
        let mut t = ta;
        for _ in 0..1_000_000 {
            let (cu, tu) = dda_cell(bu0, bdu, t);
            let (cv, tv) = dda_cell(bv0, bdv, t);
            let t1 = tu.min(tv).min(tb);
            let bx = (cu.max(0.0) as usize).min(self.nbx - 1);
            let by = (cv.max(0.0) as usize).min(self.nby - 1);
            let k = by * self.nbx + bx;
            // Height above the plane is monotone in t: its smallest value on [t, t1].
            let s_low = (s0 + s1 * t).min(s0 + s1 * t1);
            if s_low <= self.bmax[k] + BAND_PAD {
                if let Some(r) = self.walk_cells(s0, s1, (u0, du), (v0, dv), t, t1) {
                    return Some(r);
                }
            }
            if t1 >= tb {
                return None;
            }
            t = if t1 > t { t1 } else { t + 1e-12 * (1.0 + t) };
        }
        None
    }

    /// The cell-level walk of [`Ground::intersect_grad`] on `[ta, tb]`.
    #[inline]
    fn walk_cells(&self, s0: f64, s1: f64, u: (f64, f64), v: (f64, f64), ta: f64, tb: f64) -> Option<(f64, [f64; 2])> {
        let (u0, du) = u;
        let (v0, dv) = v;
        let mut t = ta;
        for _ in 0..1_000_000 {
            let (cu, tu) = dda_cell(u0, du, t);
            let (cv, tv) = dda_cell(v0, dv, t);
            let t1 = tu.min(tv).min(tb);
            if let Some(r) = self.cell_root(s0, s1, (u0, du, cu), (v0, dv, cv), t, t1) {
                return Some(r);
            }
            if t1 >= tb {
                return None;
            }
            // Guard against a step that does not advance (t1 == t at a cell corner).
            t = if t1 > t { t1 } else { t + 1e-12 * (1.0 + t) };
        }
        None
    }

    /// Fractional coordinate along one grid axis inside cell `c` as `p + q t`, and the
    /// clamped cell index.
    #[inline]
    fn axis_frac(&self, o: f64, d: f64, c: f64, n: usize) -> (usize, f64, f64) {
        if c < 0.0 {
            (0, 0.0, 0.0)
        } else if c > (n - 2) as f64 {
            (n - 2, 1.0, 0.0)
        } else {
            (c as usize, o - c, d)
        }
    }

    /// Smallest root of the ray's height above the ground in `[t0, t1]` within one cell.
    #[inline]
    fn cell_root(&self, s0: f64, s1: f64, ua: (f64, f64, f64), va: (f64, f64, f64), t0: f64, t1: f64) -> Option<(f64, [f64; 2])> {
        let (ix, px, qx) = self.axis_frac(ua.0, ua.1, ua.2, self.nx);
        let (iy, py, qy) = self.axis_frac(va.0, va.1, va.2, self.ny);
        let i = iy * self.nx + ix;
        let h00 = self.heights[i];
        let e1 = self.heights[i + 1] - h00;
        let e2 = self.heights[i + self.nx] - h00;
        let e3 = self.heights[i + self.nx + 1] - h00 - e1 - e2;
        // h(t) = h00 + e1 fx + e2 fy + e3 fx fy with fx = px + qx t, fy = py + qy t.
        let c = s0 - (h00 + e1 * px + e2 * py + e3 * px * py);
        let b = s1 - (e1 * qx + e2 * qy + e3 * (px * qy + qx * py));
        let a = -(e3 * qx * qy);
        let eps = 1e-9 * (1.0 + t1.abs());
        let inside = |r: f64| r >= t0 - eps && r <= t1 + eps;
        let scale = b.abs().max(c.abs()).max(1e-300);
        let mut best: Option<f64> = None;
        let mut take = |r: f64| {
            if r.is_finite() && inside(r) && best.is_none_or(|x| r < x) {
                best = Some(r.max(t0));
            }
        };
        if a.abs() * (t1.abs() + 1.0) <= 1e-12 * scale {
            if b != 0.0 {
                take(-c / b);
            }
        } else {
            let disc = b * b - 4.0 * a * c;
            if disc >= 0.0 {
                let q = -0.5 * (b + b.signum() * disc.sqrt());
                if q != 0.0 {
                    take(q / a);
                    take(c / q);
                } else {
                    take(0.0);
                }
            }
        }
        best.map(|t| {
            // Gradient of the bilinear patch at the root (0 along a clamped axis).
            let fx = px + qx * t;
            let fy = py + qy * t;
            let gx = if qx != 0.0 { (e1 + e3 * fy) / self.cell } else { 0.0 };
            let gy = if qy != 0.0 { (e2 + e3 * fx) / self.cell } else { 0.0 };
            (t, [gx, gy])
        })
    }
}

#[derive(Debug, Clone, Copy)]
struct Node {
    min: V3,
    max: V3,
    /// Leaf: first index into `order`; inner: index of the left child (right = left + 1).
    first: u32,
    /// Leaf: number of parts (> 0); inner: 0.
    count: u32,
}

/// A bounding-volume hierarchy over part AABBs (median split on the longest centroid axis).
#[derive(Debug, Clone, Default)]
pub struct Bvh {
    nodes: Vec<Node>,
    order: Vec<u32>,
}

const LEAF_SIZE: usize = 2;
const STACK: usize = 64;

impl Bvh {
    /// Build over `parts`.
    pub fn build(parts: &[Part]) -> Self {
        if parts.is_empty() {
            return Bvh::default();
        }
        let boxes: Vec<(V3, V3)> = parts.iter().map(Part::aabb).collect();
        let mut order: Vec<u32> = (0..parts.len() as u32).collect();
        let mut nodes = vec![Node { min: [0.0; 3], max: [0.0; 3], first: 0, count: 0 }];
        // (node index, start, end)
        let mut work = vec![(0usize, 0usize, parts.len())];
        while let Some((ni, s, e)) = work.pop() {
            let mut mn = [f64::INFINITY; 3];
            let mut mx = [f64::NEG_INFINITY; 3];
            let mut cmn = [f64::INFINITY; 3];
            let mut cmx = [f64::NEG_INFINITY; 3];
            for &i in &order[s..e] {
                let (a, b) = boxes[i as usize];
                for k in 0..3 {
                    mn[k] = mn[k].min(a[k]);
                    mx[k] = mx[k].max(b[k]);
                    let c = 0.5 * (a[k] + b[k]);
                    cmn[k] = cmn[k].min(c);
                    cmx[k] = cmx[k].max(c);
                }
            }
            nodes[ni].min = mn;
            nodes[ni].max = mx;
            if e - s <= LEAF_SIZE {
                nodes[ni].first = s as u32;
                nodes[ni].count = (e - s) as u32;
                continue;
            }
            let ext = [cmx[0] - cmn[0], cmx[1] - cmn[1], cmx[2] - cmn[2]];
            let axis = if ext[0] >= ext[1] && ext[0] >= ext[2] { 0 } else if ext[1] >= ext[2] { 1 } else { 2 };
            let mid = s + (e - s) / 2;
            let key = |i: &u32| {
                let (a, b) = boxes[*i as usize];
                a[axis] + b[axis]
            };
            order[s..e].select_nth_unstable_by(mid - s, |p, q| key(p).total_cmp(&key(q)));
            let left = nodes.len();
            nodes.push(Node { min: [0.0; 3], max: [0.0; 3], first: 0, count: 0 });
            nodes.push(Node { min: [0.0; 3], max: [0.0; 3], first: 0, count: 0 });
            nodes[ni].first = left as u32;
            nodes[ni].count = 0;
            work.push((left, s, mid));
            work.push((left + 1, mid, e));
        }
        Bvh { nodes, order }
    }

    /// Depth of the tree (1 for a single leaf, 0 when empty).
    pub fn depth(&self) -> usize {
        fn rec(b: &Bvh, i: usize) -> usize {
            let n = b.nodes[i];
            if n.count > 0 {
                1
            } else {
                1 + rec(b, n.first as usize).max(rec(b, n.first as usize + 1))
            }
        }
        if self.nodes.is_empty() {
            0
        } else {
            rec(self, 0)
        }
    }
}

#[inline]
fn slab(min: &V3, max: &V3, o: &V3, inv: &V3, tmax: f64) -> Option<f64> {
    let mut t0: f64 = 0.0;
    let mut t1 = tmax;
    for k in 0..3 {
        let a = (min[k] - o[k]) * inv[k];
        let b = (max[k] - o[k]) * inv[k];
        // NaN (0 * inf on a slab boundary) compares false and leaves t0/t1 unchanged.
        let (a, b) = if a < b { (a, b) } else { (b, a) };
        if a > t0 {
            t0 = a;
        }
        if b < t1 {
            t1 = b;
        }
    }
    if t0 <= t1 {
        Some(t0)
    } else {
        None
    }
}

/// The scene: parts, their BVH and the ground.
#[derive(Debug, Clone)]
pub struct Scene {
    /// Solids.
    pub parts: Vec<Part>,
    /// Ground.
    pub ground: Ground,
    bvh: Bvh,
    /// `max(object) + 1` (0 without parts).
    pub num_objects: usize,
}

impl Scene {
    /// Build the BVH; checks part sizes and ids.
    pub fn new(parts: Vec<Part>, ground: Ground) -> GeomResult<Self> {
        let mut num_objects = 0usize;
        for (i, p) in parts.iter().enumerate() {
            if p.object < 0 {
                return Err(GeomError::value("part_object", format!("part {i} has a negative object id {}", p.object)));
            }
            if p.h.iter().any(|h| !(h.is_finite() && *h >= 0.0)) || p.c.iter().any(|c| !c.is_finite()) {
                return Err(GeomError::value("parts", format!("part {i} is not a finite box with sizes >= 0")));
            }
            num_objects = num_objects.max(p.object as usize + 1);
        }
        let bvh = Bvh::build(&parts);
        Ok(Scene { parts, ground, bvh, num_objects })
    }

    /// BVH depth (for diagnostics).
    pub fn bvh_depth(&self) -> usize {
        self.bvh.depth()
    }

    /// Nearest part hit in `(0, tmax)`.
    pub fn cast_parts(&self, ray: &Ray, tmax: f64) -> Option<Hit> {
        if self.bvh.nodes.is_empty() {
            return None;
        }
        let inv = [1.0 / ray.d[0], 1.0 / ray.d[1], 1.0 / ray.d[2]];
        let mut best: Option<Hit> = None;
        let mut tbest = tmax;
        let mut stack = [0u32; STACK];
        let mut sp = 0usize;
        let root = &self.bvh.nodes[0];
        slab(&root.min, &root.max, &ray.o, &inv, tbest)?;
        stack[sp] = 0;
        sp += 1;
        while sp > 0 {
            sp -= 1;
            let node = self.bvh.nodes[stack[sp] as usize];
            if node.count > 0 {
                let f = node.first as usize;
                for &pi in &self.bvh.order[f..f + node.count as usize] {
                    let p = &self.parts[pi as usize];
                    if let Some((t, n)) = p.intersect(ray, 1e-9, tbest) {
                        tbest = t;
                        best = Some(Hit { t, normal: n, object: p.object, part: pi });
                    }
                }
                continue;
            }
            let l = node.first as usize;
            let a = &self.bvh.nodes[l];
            let b = &self.bvh.nodes[l + 1];
            let ta = slab(&a.min, &a.max, &ray.o, &inv, tbest);
            let tb = slab(&b.min, &b.max, &ray.o, &inv, tbest);
            match (ta, tb) {
                (Some(x), Some(y)) => {
                    // Push the far child first so the near one is visited first.
                    let (near, far) = if x <= y { (l, l + 1) } else { (l + 1, l) };
                    if sp + 2 <= STACK {
                        stack[sp] = far as u32;
                        stack[sp + 1] = near as u32;
                        sp += 2;
                    }
                }
                (Some(_), None) => {
                    if sp < STACK {
                        stack[sp] = l as u32;
                        sp += 1;
                    }
                }
                (None, Some(_)) => {
                    if sp < STACK {
                        stack[sp] = (l + 1) as u32;
                        sp += 1;
                    }
                }
                (None, None) => {}
            }
        }
        best
    }

    /// [`Scene::cast`] for a ray from `fan`'s origin (elevation `el`, azimuth bin `bin`).
    #[inline]
    pub fn cast_fan(&self, fan: &Fan, ray: &Ray, el: f64, bin: usize, tmax: f64) -> Option<Hit> {
        let ground = self.ground.intersect_grad(ray, tmax);
        if let Some(h) = fan.cast_parts(&self.parts, ray, el, bin, ground.map_or(tmax, |g| g.0)) {
            return Some(h);
        }
        ground.map(|(t, g)| self.ground_hit(ray, t, g))
    }

    /// The ground [`Hit`] at `t` with grid gradient `g` (normal facing the ray).
    #[inline]
    pub fn ground_hit(&self, ray: &Ray, t: f64, g: [f64; 2]) -> Hit {
        let mut n = self.ground.normal_from_grad(g);
        if dot(n, ray.d) > 0.0 {
            n = [-n[0], -n[1], -n[2]];
        }
        Hit { t, normal: n, object: GROUND_ID, part: u32::MAX }
    }

    /// Call `f(part index, t)` for every part the ray enters in `(0, tmax)` (any order).
    pub fn for_each_part_hit(&self, ray: &Ray, tmax: f64, mut f: impl FnMut(u32, f64)) {
        if self.bvh.nodes.is_empty() {
            return;
        }
        let inv = [1.0 / ray.d[0], 1.0 / ray.d[1], 1.0 / ray.d[2]];
        let mut stack = [0u32; STACK];
        let mut sp = 1usize;
        while sp > 0 {
            sp -= 1;
            let node = self.bvh.nodes[stack[sp] as usize];
            if slab(&node.min, &node.max, &ray.o, &inv, tmax).is_none() {
                continue;
            }
            if node.count > 0 {
                let first = node.first as usize;
                for &pi in &self.bvh.order[first..first + node.count as usize] {
                    if let Some((t, _)) = self.parts[pi as usize].intersect(ray, 1e-9, tmax) {
                        f(pi, t);
                    }
                }
            } else if sp + 2 <= STACK {
                stack[sp] = node.first;
                stack[sp + 1] = node.first + 1;
                sp += 2;
            }
        }
    }

    /// Nearest hit (parts or ground) in `(0, tmax)`.
    ///
    /// The ground is intersected first: most rays end on it, and its distance then prunes
    /// the BVH traversal.
    pub fn cast(&self, ray: &Ray, tmax: f64) -> Option<Hit> {
        let ground = self.ground.intersect_grad(ray, tmax);
        if let Some(h) = self.cast_parts(ray, ground.map_or(tmax, |g| g.0)) {
            return Some(h);
        }
        ground.map(|(t, g)| self.ground_hit(ray, t, g))
    }
}

/// A sensor-centred acceleration structure for rays that all start at one `origin` (a
/// spinning LiDAR, a camera centre): parts are binned by the azimuth interval they span as
/// seen from the origin, each entry carries a conservative elevation interval and a lower
/// bound of its distance, and bins are sorted by that bound. A nearest-hit query visits only
/// the parts of the ray's azimuth bin, stops at the first bound beyond the best hit so far,
/// and skips parts whose elevation interval misses the ray. Exact: it only prunes, every
/// candidate is intersected with [`Part::intersect`] (tests compare with brute force).
#[derive(Debug, Clone)]
pub struct Fan {
    origin: V3,
    scale: f64,
    nbins: usize,
    start: Vec<u32>,
    entries: Vec<FanEntry>,
}

#[derive(Debug, Clone, Copy)]
struct FanEntry {
    part: u32,
    el_lo: f64,
    el_hi: f64,
    r_min: f64,
}

/// Angular padding (rad) of every part's azimuth and elevation interval in a [`Fan`].
const FAN_PAD: f64 = 1e-7;

impl Fan {
    /// Bin `parts` as seen from `origin` into `nbins` azimuth bins (>= 1).
    pub fn build(parts: &[Part], origin: V3, nbins: usize) -> Self {
        use std::f64::consts::{PI, TAU};
        let nbins = nbins.max(1);
        let scale = nbins as f64 / TAU;
        let mut spans: Vec<(i64, i64, FanEntry)> = Vec::with_capacity(parts.len());
        for (i, p) in parts.iter().enumerate() {
            let (c, s) = (p.cos, p.sin);
            let corners = [[p.h[0], p.h[1]], [-p.h[0], p.h[1]], [-p.h[0], -p.h[1]], [p.h[0], -p.h[1]]];
            let rel: Vec<[f64; 2]> = corners
                .iter()
                .map(|l| [p.c[0] + c * l[0] - s * l[1] - origin[0], p.c[1] + s * l[0] + c * l[1] - origin[1]])
                .collect();
            // Horizontal distance range of the footprint from the origin.
            let lx = c * (origin[0] - p.c[0]) + s * (origin[1] - p.c[1]);
            let ly = -s * (origin[0] - p.c[0]) + c * (origin[1] - p.c[1]);
            let ex = (lx.abs() - p.h[0]).max(0.0);
            let ey = (ly.abs() - p.h[1]).max(0.0);
            let d_min = (ex * ex + ey * ey).sqrt();
            let d_max = rel.iter().map(|r| (r[0] * r[0] + r[1] * r[1]).sqrt()).fold(0.0, f64::max);
            let zt = p.c[2] + p.h[2] - origin[2];
            let zb = p.c[2] - p.h[2] - origin[2];
            let el_hi = if zt >= 0.0 { zt.atan2(d_min) } else { zt.atan2(d_max) } + FAN_PAD;
            let el_lo = if zb <= 0.0 { zb.atan2(d_min) } else { zb.atan2(d_max) } - FAN_PAD;
            let dz = if zb > 0.0 { zb } else if zt < 0.0 { -zt } else { 0.0 };
            let r_min = (d_min * d_min + dz * dz).sqrt();
            let entry = FanEntry { part: i as u32, el_lo, el_hi, r_min };
            let (k0, k1) = if d_min <= 0.0 {
                // The origin is above or below the footprint: every azimuth.
                (0, nbins as i64 - 1)
            } else {
                let ac = (p.c[1] - origin[1]).atan2(p.c[0] - origin[0]);
                let mut lo = f64::INFINITY;
                let mut hi = f64::NEG_INFINITY;
                for r in &rel {
                    let mut a = r[1].atan2(r[0]) - ac;
                    if a > PI {
                        a -= TAU;
                    } else if a < -PI {
                        a += TAU;
                    }
                    lo = lo.min(a);
                    hi = hi.max(a);
                }
                let k0 = ((ac + lo - FAN_PAD) * scale).floor() as i64;
                let k1 = ((ac + hi + FAN_PAD) * scale).floor() as i64;
                if k1 - k0 + 1 >= nbins as i64 {
                    (0, nbins as i64 - 1)
                } else {
                    (k0, k1)
                }
            };
            spans.push((k0, k1, entry));
        }
        let mut count = vec![0u32; nbins + 1];
        for &(k0, k1, _) in &spans {
            for k in k0..=k1 {
                count[k.rem_euclid(nbins as i64) as usize + 1] += 1;
            }
        }
        for b in 0..nbins {
            count[b + 1] += count[b];
        }
        let start = count.clone();
        let mut fill = count;
        let mut entries = vec![FanEntry { part: 0, el_lo: 0.0, el_hi: 0.0, r_min: 0.0 }; start[nbins] as usize];
        for &(k0, k1, e) in &spans {
            for k in k0..=k1 {
                let b = k.rem_euclid(nbins as i64) as usize;
                entries[fill[b] as usize] = e;
                fill[b] += 1;
            }
        }
        for b in 0..nbins {
            entries[start[b] as usize..start[b + 1] as usize].sort_by(|x, y| x.r_min.total_cmp(&y.r_min));
        }
        Fan { origin, scale, nbins, start, entries }
    }

    /// The origin the fan was built for.
    pub fn origin(&self) -> V3 {
        self.origin
    }

    /// `(elevation, azimuth bin)` of a direction.
    #[inline]
    pub fn locate(&self, d: &V3) -> (f64, usize) {
        let el = d[2].atan2((d[0] * d[0] + d[1] * d[1]).sqrt());
        (el, self.bin_of(d[1].atan2(d[0])))
    }

    /// The azimuth bin of azimuth `az` (radians, any value).
    #[inline]
    pub fn bin_of(&self, az: f64) -> usize {
        ((az * self.scale).floor() as i64).rem_euclid(self.nbins as i64) as usize
    }

    #[inline]
    fn bin(&self, b: usize) -> &[FanEntry] {
        &self.entries[self.start[b] as usize..self.start[b + 1] as usize]
    }

    /// Nearest part hit of a ray from the origin with elevation `el` in azimuth bin `bin`,
    /// for `t` in `(0, tmax)`.
    #[inline]
    pub fn cast_parts(&self, parts: &[Part], ray: &Ray, el: f64, bin: usize, tmax: f64) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        let mut tbest = tmax;
        for e in self.bin(bin) {
            if e.r_min >= tbest {
                break;
            }
            if el < e.el_lo || el > e.el_hi {
                continue;
            }
            let p = &parts[e.part as usize];
            if let Some((t, n)) = p.intersect(ray, 1e-9, tbest) {
                tbest = t;
                best = Some(Hit { t, normal: n, object: p.object, part: e.part });
            }
        }
        best
    }

    /// `f(part, t)` for every part a ray from the origin enters in `(0, tmax)`.
    #[inline]
    pub fn for_each_part_hit(&self, parts: &[Part], ray: &Ray, el: f64, bin: usize, tmax: f64, mut f: impl FnMut(u32, f64)) {
        for e in self.bin(bin) {
            if e.r_min >= tmax {
                break;
            }
            if el < e.el_lo || el > e.el_hi {
                continue;
            }
            if let Some((t, _)) = parts[e.part as usize].intersect(ray, 1e-9, tmax) {
                f(e.part, t);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn unit(rng: &mut rand::rngs::StdRng) -> V3 {
        loop {
            let v = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
            let n = dot(v, v);
            if n > 1e-3 && n <= 1.0 {
                return normalize(v);
            }
        }
    }

    #[test]
    fn ray_box_matches_parry_cuboid() {
        use parry3d::math::{Isometry, Point, Vector};
        use parry3d::query::{PointQuery, Ray as PRay, RayCast};
        use parry3d::shape::Cuboid;
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let mut hits = 0;
        for _ in 0..4000 {
            let b = [
                rng.random_range(-5.0..5.0),
                rng.random_range(-5.0..5.0),
                rng.random_range(-1.0..2.0),
                rng.random_range(0.2..5.0),
                rng.random_range(0.2..3.0),
                rng.random_range(0.2..2.0),
                rng.random_range(-4.0..4.0),
            ];
            let part = Part::from_box(&b, 0, 0.5, [1.0; 3]);
            let o = [rng.random_range(-15.0..15.0), rng.random_range(-15.0..15.0), rng.random_range(-3.0..4.0)];
            // Aim near the box so that about half the rays hit.
            let target = [b[0] + rng.random_range(-3.0..3.0), b[1] + rng.random_range(-3.0..3.0), b[2] + rng.random_range(-1.5..1.5)];
            let d = normalize([target[0] - o[0], target[1] - o[1], target[2] - o[2]]);
            let ray = Ray { o, d };
            let ours = part.intersect(&ray, 1e-9, 1e9);
            let iso = Isometry::new(
                Vector::new(b[0] as f32, b[1] as f32, b[2] as f32),
                Vector::new(0.0, 0.0, b[6] as f32),
            );
            let cub = Cuboid::new(Vector::new(0.5 * b[3] as f32, 0.5 * b[4] as f32, 0.5 * b[5] as f32));
            let pr = PRay::new(Point::new(o[0] as f32, o[1] as f32, o[2] as f32), Vector::new(d[0] as f32, d[1] as f32, d[2] as f32));
            let inside = cub.contains_point(&iso, &pr.origin);
            if inside {
                assert!(ours.is_none());
                continue;
            }
            let theirs = cub.cast_ray_and_get_normal(&iso, &pr, 1e9, true);
            match (ours, theirs) {
                (Some((t, n)), Some(h)) => {
                    hits += 1;
                    assert!((t - h.time_of_impact as f64).abs() < 2e-4 * (1.0 + t), "t {t} vs {}", h.time_of_impact);
                    let pn = [h.normal.x as f64, h.normal.y as f64, h.normal.z as f64];
                    assert!(dot(n, pn) > 0.999, "normal {n:?} vs {pn:?}");
                    assert!(dot(n, d) < 0.0);
                }
                (None, None) => {}
                (a, b) => {
                    // Only rays grazing an edge may disagree between f32 parry and f64 ours:
                    // the hit point then lies within 1 mm of two faces.
                    let t = a.map(|x| x.0).or(b.map(|h| h.time_of_impact as f64)).unwrap_or(0.0);
                    let p = [o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]];
                    let lx = part.cos * (p[0] - part.c[0]) + part.sin * (p[1] - part.c[1]);
                    let ly = -part.sin * (p[0] - part.c[0]) + part.cos * (p[1] - part.c[1]);
                    let lz = p[2] - part.c[2];
                    let mut m = [(part.h[0] - lx.abs()).abs(), (part.h[1] - ly.abs()).abs(), (part.h[2] - lz.abs()).abs()];
                    m.sort_by(f64::total_cmp);
                    assert!(m[1] < 1e-3, "disagreement away from an edge: ours {a:?} parry {:?}", b.map(|h| h.time_of_impact));
                }
            }
        }
        assert!(hits > 500, "too few hits to be a test: {hits}");
    }

    #[test]
    fn fast_floor_is_floor() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(2);
        for _ in 0..100_000 {
            let x: f64 = rng.random_range(-1e6..1e6);
            assert_eq!(fast_floor(x), x.floor());
        }
        for x in [-2.0, -1.0, -0.5, -0.0, 0.0, 0.5, 1.0, 3.0, -1e-300, 1e15 + 0.5, -(1e15 + 0.5)] {
            assert_eq!(fast_floor(x), x.floor(), "{x}");
        }
    }

    #[test]
    fn axis_aligned_box_analytic() {
        let part = Part::from_box(&[10.0, 0.0, 1.0, 4.0, 2.0, 2.0, 0.0], 3, 0.5, [1.0; 3]);
        let ray = Ray { o: [0.0, 0.0, 1.0], d: [1.0, 0.0, 0.0] };
        let (t, n) = part.intersect(&ray, 0.0, 100.0).unwrap();
        assert!((t - 8.0).abs() < 1e-12);
        assert_eq!(n, [-1.0, 0.0, 0.0]);
        // Rotated by 90 degrees: the half extent along x is now 1.
        let part = Part::from_box(&[10.0, 0.0, 1.0, 4.0, 2.0, 2.0, std::f64::consts::FRAC_PI_2], 3, 0.5, [1.0; 3]);
        let (t, _) = part.intersect(&ray, 0.0, 100.0).unwrap();
        assert!((t - 9.0).abs() < 1e-12);
        // tmax cuts it off, and the box behind the origin is not hit.
        assert!(part.intersect(&ray, 0.0, 8.5).is_none());
        let back = Ray { o: [0.0, 0.0, 1.0], d: [-1.0, 0.0, 0.0] };
        assert!(part.intersect(&back, 0.0, 100.0).is_none());
    }

    #[test]
    fn flat_and_sloped_ground_analytic() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        for _ in 0..2000 {
            let gx = rng.random_range(-0.05..0.05);
            let gy = rng.random_range(-0.05..0.05);
            let c = rng.random_range(-0.3..0.3);
            let g = Ground::new(gx, gy, vec![c; 9], 3, 3, -50.0, -50.0, 50.0, 0.2, [0.3; 3]).unwrap();
            let o = [rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0), rng.random_range(0.5..3.0)];
            let mut d = unit(&mut rng);
            d[2] = -d[2].abs();
            let ray = Ray { o, d: normalize(d) };
            // Plane z = gx x + gy y + c.
            let denom = ray.d[2] - gx * ray.d[0] - gy * ray.d[1];
            let num = gx * o[0] + gy * o[1] + c - o[2];
            let t_ref = num / denom;
            let got = g.intersect(&ray, 1e6);
            if t_ref > 0.0 && t_ref.is_finite() {
                let t = got.expect("plane hit missed");
                assert!((t - t_ref).abs() < 1e-6 * (1.0 + t_ref), "{t} vs {t_ref}");
                let n = g.normal(o[0] + t * ray.d[0], o[1] + t * ray.d[1]);
                let nr = normalize([-gx, -gy, 1.0]);
                assert!(dot(n, nr) > 1.0 - 1e-12);
            } else {
                assert!(got.is_none());
            }
        }
    }

    /// First root by dense sampling: an independent reference for the marching.
    fn brute_first_root(g: &Ground, ray: &Ray, tmax: f64) -> Option<f64> {
        let n = 200_000;
        let mut prev = g.f(ray, 0.0);
        if prev < 0.0 {
            return None;
        }
        for i in 1..=n {
            let t = tmax * i as f64 / n as f64;
            let v = g.f(ray, t);
            if v <= 0.0 {
                // Linear interpolation inside the sample interval.
                let t0 = tmax * (i - 1) as f64 / n as f64;
                return Some(t0 + (t - t0) * prev / (prev - v));
            }
            prev = v;
        }
        None
    }

    #[test]
    fn rough_ground_first_crossing_matches_brute_force() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        let (nx, ny) = (41, 41);
        let mut heights: Vec<f64> = (0..nx * ny).map(|_| rng.random_range(-0.15..0.15)).collect();
        // A hill makes the block maxima differ, so the coarse walk prunes (and must not skip
        // the hill's first crossing).
        for j in 0..ny {
            for i in 0..nx {
                let (x, y) = (-40.0 + 2.0 * i as f64, -40.0 + 2.0 * j as f64);
                heights[j * nx + i] += 1.2 * (-((x - 15.0).powi(2) + (y - 5.0).powi(2)) / 60.0).exp();
            }
        }
        let g = Ground::new(0.01, -0.02, heights, nx, ny, -40.0, -40.0, 2.0, 0.2, [0.3; 3]).unwrap();
        let mut checked = 0;
        for _ in 0..600 {
            let o = [rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0), rng.random_range(1.0..2.5)];
            let az: f64 = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
            // Mostly grazing rays, the hard case.
            let el: f64 = -rng.random_range(0.02..0.4);
            let d = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
            let ray = Ray { o, d };
            let tmax = 60.0;
            let got = g.intersect(&ray, tmax);
            let want = brute_first_root(&g, &ray, tmax);
            match (got, want) {
                (Some(a), Some(b)) => {
                    checked += 1;
                    let (t, grad) = g.intersect_grad(&ray, tmax).unwrap();
                    let n = g.normal(ray.o[0] + t * ray.d[0], ray.o[1] + t * ray.d[1]);
                    assert!(dot(n, g.normal_from_grad(grad)) > 1.0 - 1e-12);
                    // The reference has a 0.3 mm grid; a double crossing within one
                    // quarter-cell step may be skipped by design, never a true first crossing far away.
                    assert!((a - b).abs() < 5e-3, "{a} vs {b}");
                }
                (None, None) => {}
                (a, b) => panic!("disagree: {a:?} vs {b:?}"),
            }
        }
        assert!(checked > 400);
    }

    #[test]
    fn bvh_nearest_matches_brute_force() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        let mut parts = Vec::new();
        for i in 0..300 {
            let b = [
                rng.random_range(-60.0..60.0),
                rng.random_range(-60.0..60.0),
                rng.random_range(0.0..2.0),
                rng.random_range(0.1..5.0),
                rng.random_range(0.1..3.0),
                rng.random_range(0.1..3.0),
                rng.random_range(-3.2..3.2),
            ];
            parts.push(Part::from_box(&b, i / 3, 0.5, [0.5; 3]));
        }
        let scene = Scene::new(parts.clone(), Ground::flat()).unwrap();
        assert!(scene.bvh_depth() >= 8);
        let mut n_hits = 0;
        for _ in 0..3000 {
            let o = [rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0), 1.5];
            let u = unit(&mut rng);
            let d = normalize([u[0], u[1], 0.05 * u[2]]);
            let ray = Ray { o, d };
            let brute = parts
                .iter()
                .enumerate()
                .filter_map(|(i, p)| p.intersect(&ray, 1e-9, 200.0).map(|(t, _)| (t, i)))
                .min_by(|a, b| a.0.total_cmp(&b.0));
            let got = scene.cast_parts(&ray, 200.0);
            assert_eq!(got.map(|h| h.part as usize), brute.map(|b| b.1));
            let mut all = Vec::new();
            scene.for_each_part_hit(&ray, 200.0, |p, _| all.push(p as usize));
            all.sort();
            let mut want: Vec<usize> = parts.iter().enumerate().filter(|(_, p)| p.intersect(&ray, 1e-9, 200.0).is_some()).map(|(i, _)| i).collect();
            want.sort();
            assert_eq!(all, want);
            n_hits += usize::from(got.is_some());
        }
        assert!(n_hits > 300);
    }

    #[test]
    fn fan_matches_brute_force() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(9);
        let mut parts = Vec::new();
        for i in 0..200 {
            let b = [
                rng.random_range(-40.0..40.0),
                rng.random_range(-40.0..40.0),
                rng.random_range(-1.0..4.0),
                rng.random_range(0.1..8.0),
                rng.random_range(0.1..3.0),
                rng.random_range(0.1..4.0),
                rng.random_range(-3.2..3.2),
            ];
            parts.push(Part::from_box(&b, i, 0.5, [0.5; 3]));
        }
        // A long wall, a box right above the origin and one straddling the -x axis (wrap).
        parts.push(Part::from_box(&[3.0, 0.0, 1.5, 100.0, 0.3, 3.0, 0.1], 200, 0.5, [0.5; 3]));
        parts.push(Part::from_box(&[0.2, 0.1, 4.0, 2.0, 2.0, 0.5, 0.3], 201, 0.5, [0.5; 3]));
        parts.push(Part::from_box(&[-10.0, 0.0, 1.0, 1.0, 4.0, 2.0, 0.0], 202, 0.5, [0.5; 3]));
        let origin = [0.3, -0.2, 1.7];
        for nbins in [1, 7, 360, 1024] {
            let fan = Fan::build(&parts, origin, nbins);
            for k in 0..4000 {
                let d = if k % 2 == 0 {
                    unit(&mut rng)
                } else {
                    let u = unit(&mut rng);
                    normalize([u[0], u[1], 0.1 * u[2]])
                };
                let ray = Ray { o: origin, d };
                let (el, bin) = fan.locate(&d);
                let brute = parts
                    .iter()
                    .enumerate()
                    .filter_map(|(i, p)| p.intersect(&ray, 1e-9, 150.0).map(|(t, _)| (t, i)))
                    .min_by(|a, b| a.0.total_cmp(&b.0));
                let got = fan.cast_parts(&parts, &ray, el, bin, 150.0);
                assert_eq!(got.map(|h| h.part as usize), brute.map(|b| b.1), "nbins {nbins}");
                let mut all = Vec::new();
                fan.for_each_part_hit(&parts, &ray, el, bin, 150.0, |p, _| all.push(p as usize));
                all.sort();
                let want: Vec<usize> = parts.iter().enumerate().filter(|(_, p)| p.intersect(&ray, 1e-9, 150.0).is_some()).map(|(i, _)| i).collect();
                assert_eq!(all, want, "nbins {nbins}");
            }
        }
    }

    #[test]
    fn ground_occludes_and_is_occluded() {
        let parts = vec![Part::from_box(&[10.0, 0.0, 0.75, 4.0, 2.0, 1.5, 0.0], 0, 0.5, [1.0; 3])];
        let scene = Scene::new(parts, Ground::flat()).unwrap();
        // Hits the car's side at x = 8.
        let h = scene.cast(&Ray { o: [0.0, 0.0, 1.0], d: [1.0, 0.0, 0.0] }, 100.0).unwrap();
        assert_eq!(h.object, 0);
        assert!((h.t - 8.0).abs() < 1e-12);
        // Steeply down in front of the car: ground at t = sqrt(2).
        let d = normalize([1.0, 0.0, -1.0]);
        let h = scene.cast(&Ray { o: [0.0, 0.0, 1.0], d }, 100.0).unwrap();
        assert_eq!(h.object, GROUND_ID);
        assert!((h.t - 2f64.sqrt()).abs() < 1e-9);
        assert!(scene.cast(&Ray { o: [0.0, 0.0, 1.0], d: [0.0, 0.0, 1.0] }, 100.0).is_none());
    }

    #[test]
    fn bad_inputs_are_errors() {
        assert!(Ground::new(0.0, 0.0, vec![0.0; 3], 2, 2, 0.0, 0.0, 1.0, 0.2, [0.3; 3]).is_err());
        assert!(Ground::new(0.0, 0.0, vec![0.0; 4], 2, 2, 0.0, 0.0, 0.0, 0.2, [0.3; 3]).is_err());
        assert!(Ground::new(0.0, 0.0, vec![f64::NAN; 4], 2, 2, 0.0, 0.0, 1.0, 0.2, [0.3; 3]).is_err());
        let p = Part::from_box(&[0.0; 7], -1, 0.5, [1.0; 3]);
        assert!(Scene::new(vec![p], Ground::flat()).is_err());
    }
}
