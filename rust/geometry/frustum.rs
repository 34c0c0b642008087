//! Frustum cropping: for each 2D image box, the LiDAR points that project into it.
//!
//! Projection as in `hull.rs`: `h = M [x, y, z, 1]` with `M` the row-major 3x4
//! `lidar_to_image`, `u = h0 / h2`, `v = h1 / h2`, depth `h2`, all in f64 (float32 points
//! are widened first), with true divisions, so the result matches a float64 numpy
//! reference bit for bit up to the summation order of the matrix product.
//!
//! Rule: point `i` belongs to box `[x1, y1, x2, y2]` when `depth > min_depth`,
//! `x1 <= u < x2` and `y1 <= v < y2` (half-open, so a pixel grid tiles without overlap).
//! Boxes with `x2 <= x1` or `y2 <= y1` hold no points.
//!
//! One pass over the points: each point is projected once and looked up in a coarse
//! uniform grid over the union of the boxes' extents; each grid cell lists the boxes that
//! may cover it (conservatively, one cell of margin), and only those are tested exactly.
//! Points are processed in chunks in parallel on the current rayon pool; the per-chunk hits
//! are merged in chunk order, so every box's indices come out ascending.

use rayon::prelude::*;

use crate::error::{GeomError, GeomResult};

/// Frustum membership in CSR form: box `k` holds `indices[offsets[k]..offsets[k + 1]]`
/// (ascending point indices).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Csr {
    /// `K + 1` offsets into `indices`, starting at 0.
    pub offsets: Vec<i64>,
    /// Point indices, grouped by box.
    pub indices: Vec<i64>,
}

/// Grid cell of coordinate `c >= o` (origin `o`, cells per unit `s`, `n` cells): a
/// monotonic (non-decreasing) function of `c`, since subtraction, multiplication by a
/// positive constant, truncation and `min` all are.
#[inline]
fn cell(c: f64, o: f64, s: f64, n: usize) -> usize {
    (((c - o) * s) as usize).min(n - 1)
}

/// Uniform grid over the union of the valid boxes, each cell listing candidate boxes.
struct BoxGrid {
    x0: f64,
    y0: f64,
    x1: f64,
    y1: f64,
    sx: f64,
    sy: f64,
    nx: usize,
    ny: usize,
    /// `nx * ny + 1` offsets into `boxes`.
    cell_off: Vec<u32>,
    /// Candidate box indices per cell (ascending).
    boxes: Vec<u32>,
    /// All boxes `[x1, y1, x2, y2]`, indexed by box index.
    rects: Vec<[f64; 4]>,
}

impl BoxGrid {
    fn new(boxes2d: &[f64]) -> Option<Self> {
        let valid = |b: &[f64]| b[2] > b[0] && b[3] > b[1];
        let mut ext = [f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY];
        let mut nvalid = 0usize;
        for b in boxes2d.chunks_exact(4).filter(|b| valid(b)) {
            ext[0] = ext[0].min(b[0]);
            ext[1] = ext[1].min(b[1]);
            ext[2] = ext[2].max(b[2]);
            ext[3] = ext[3].max(b[3]);
            nvalid += 1;
        }
        if nvalid == 0 {
            return None;
        }
        // About 8 cells per box side overall; a few hundred to a few thousand cells.
        let side = ((8.0 * (nvalid as f64).sqrt()).ceil() as usize).clamp(8, 256);
        let (nx, ny) = (side, side);
        let sx = nx as f64 / (ext[2] - ext[0]);
        let sy = ny as f64 / (ext[3] - ext[1]);
        // The same rounding as the lookup (`cell` is monotonic in its argument), so any
        // u in [x1, x2) lands in a cell between cell(x1) and cell(x2): no margin needed.
        let cell_range = |lo: f64, hi: f64, o: f64, s: f64, n: usize| (cell(lo, o, s, n), cell(hi, o, s, n));
        let mut counts = vec![0u32; nx * ny + 1];
        let mut ranges = Vec::with_capacity(nvalid);
        for (k, b) in boxes2d.chunks_exact(4).enumerate() {
            if !valid(b) {
                continue;
            }
            let (ax, bx) = cell_range(b[0], b[2], ext[0], sx, nx);
            let (ay, by) = cell_range(b[1], b[3], ext[1], sy, ny);
            for iy in ay..=by {
                for ix in ax..=bx {
                    counts[iy * nx + ix + 1] += 1;
                }
            }
            ranges.push((k as u32, ax, bx, ay, by));
        }
        for i in 1..counts.len() {
            counts[i] += counts[i - 1];
        }
        let mut fill = counts.clone();
        let mut boxes = vec![0u32; counts[nx * ny] as usize];
        for &(k, ax, bx, ay, by) in &ranges {
            for iy in ay..=by {
                for ix in ax..=bx {
                    let c = iy * nx + ix;
                    boxes[fill[c] as usize] = k;
                    fill[c] += 1;
                }
            }
        }
        let rects = boxes2d.chunks_exact(4).map(|b| [b[0], b[1], b[2], b[3]]).collect();
        Some(BoxGrid { x0: ext[0], y0: ext[1], x1: ext[2], y1: ext[3], sx, sy, nx, ny, cell_off: counts, boxes, rects })
    }

    /// The union extent widened by a relative margin, for the division-free test
    /// `x0' * d <= h0 <= x1' * d` (d > 0): a point it rejects has `fl(h0 / d)` outside
    /// `[x0, x1)`, since the margin (1e-9 relative) is far above the rounding of the
    /// products (1e-16 relative).
    fn prefilter(&self) -> [f64; 4] {
        let m = |v: f64| 1e-9 * (v.abs() + 1.0);
        [self.x0 - m(self.x0), self.y0 - m(self.y0), self.x1 + m(self.x1), self.y1 + m(self.y1)]
    }

    /// Box `b` as `[x1, y1, x2, y2]` (`b` comes from a cell list, so it is in range).
    #[inline]
    fn rect(&self, b: u32) -> [f64; 4] {
        self.rects.get(b as usize).copied().unwrap_or([0.0; 4])
    }

    #[inline]
    fn candidates(&self, u: f64, v: f64) -> &[u32] {
        if !(u >= self.x0 && u < self.x1 && v >= self.y0 && v < self.y1) {
            return &[];
        }
        let ix = cell(u, self.x0, self.sx, self.nx);
        let iy = cell(v, self.y0, self.sy, self.ny);
        let c = iy * self.nx + ix;
        &self.boxes[self.cell_off[c] as usize..self.cell_off[c + 1] as usize]
    }
}

/// The hits of one chunk as a local CSR: box `b` holds the global point indices
/// `idx[off[b]..off[b + 1]]`, ascending.
struct ChunkHits {
    off: Vec<u32>,
    idx: Vec<i64>,
}

/// Per-worker buffers reused across chunks (sized for one chunk).
struct Scratch {
    flags: Vec<u8>,
    cand: Vec<u32>,
    uv: Vec<[f64; 2]>,
    hits: Vec<(u32, u32)>,
    cursor: Vec<u32>,
}

impl Scratch {
    fn new() -> Self {
        Scratch { flags: vec![0; CHUNK], cand: vec![0; CHUNK], uv: vec![[0.0; 2]; CHUNK], hits: vec![(0, 0); 1024], cursor: Vec::new() }
    }
}

/// Why a chunk failed: the first point (global index) whose projection is not finite.
struct BadPoint(usize);

/// Points per parallel task.
const CHUNK: usize = 8192;

/// Flag bit: the point may be inside a box (passes depth and the union-extent test).
const FLAG_CANDIDATE: u8 = 1;
/// Flag bit: the point's depth is not finite (NaN/inf coordinates or overflow).
const FLAG_BAD: u8 = 2;

/// What the vectorised flag pass needs.
struct Prefilter {
    m: [f64; 12],
    /// Widened union extent `[x0, y0, x1, y1]` (see [`BoxGrid::prefilter`]).
    bounds: [f64; 4],
    min_depth: f64,
}

/// Branch-free flag of every point of a block (one byte per point), written so that LLVM
/// vectorises it. The products are the same f64 expressions as the exact test, so a point
/// the flag rejects is certainly outside every box.
#[inline(always)]
fn flag_kernel<T: Copy + Into<f64>>(pts: &[T], cols: usize, pf: &Prefilter, flags: &mut [u8]) {
    let m = &pf.m;
    let b = &pf.bounds;
    for (f, p) in flags.iter_mut().zip(pts.chunks_exact(cols)) {
        let (x, y, z): (f64, f64, f64) = (p[0].into(), p[1].into(), p[2].into());
        let d = m[8] * x + m[9] * y + m[10] * z + m[11];
        let hu = m[0] * x + m[1] * y + m[2] * z + m[3];
        let hv = m[4] * x + m[5] * y + m[6] * z + m[7];
        let cand = (d > pf.min_depth) & (hu >= b[0] * d) & (hu <= b[2] * d) & (hv >= b[1] * d) & (hv <= b[3] * d);
        let bad = !d.is_finite();
        *f = ((cand as u8) * FLAG_CANDIDATE) | ((bad as u8) * FLAG_BAD);
    }
}

/// [`flag_kernel`] compiled for AVX-512 (F, VL, BW, DQ), a constant column count.
///
/// # Safety
/// The CPU must support the enabled features (checked by the caller).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx512bw,avx512dq,avx2,fma")]
unsafe fn flag_avx512<T: Copy + Into<f64>, const C: usize>(pts: &[T], pf: &Prefilter, flags: &mut [u8]) {
    flag_kernel(pts, C, pf, flags)
}

/// [`flag_kernel`] compiled for AVX2, a constant column count.
///
/// # Safety
/// The CPU must support AVX2 and FMA (checked by the caller).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn flag_avx2<T: Copy + Into<f64>, const C: usize>(pts: &[T], pf: &Prefilter, flags: &mut [u8]) {
    flag_kernel(pts, C, pf, flags)
}

/// Baseline build of [`flag_kernel`] for a constant column count.
fn flag_base<T: Copy + Into<f64>, const C: usize>(pts: &[T], pf: &Prefilter, flags: &mut [u8]) {
    flag_kernel(pts, C, pf, flags)
}

/// Runtime CPU dispatch for a constant column count. (No fused multiply-adds are formed:
/// Rust never contracts `a * b + c`, so every ISA gives bit-identical flags.)
#[inline(always)]
fn flag_isa<T: Copy + Into<f64>, const C: usize>(pts: &[T], pf: &Prefilter, flags: &mut [u8]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx512vl")
            && std::arch::is_x86_feature_detected!("avx512bw")
            && std::arch::is_x86_feature_detected!("avx512dq")
            && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the features were detected on this CPU just above.
            unsafe { flag_avx512::<T, C>(pts, pf, flags) };
            return;
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: the features were detected on this CPU just above.
            unsafe { flag_avx2::<T, C>(pts, pf, flags) };
            return;
        }
    }
    flag_base::<T, C>(pts, pf, flags)
}

/// Flag a block of points with `cols` values each (constant-column builds for the usual
/// 3..6 columns, a generic loop otherwise).
fn flag_block<T: Copy + Into<f64>>(pts: &[T], cols: usize, pf: &Prefilter, flags: &mut [u8]) {
    match cols {
        3 => flag_isa::<T, 3>(pts, pf, flags),
        4 => flag_isa::<T, 4>(pts, pf, flags),
        5 => flag_isa::<T, 5>(pts, pf, flags),
        6 => flag_isa::<T, 6>(pts, pf, flags),
        _ => flag_kernel(pts, cols, pf, flags),
    }
}

/// For every 2D box `[x1, y1, x2, y2]` (pixels, rows of 4 in `boxes2d`) the indices of the
/// points (rows of `cols >= 3` values `x, y, z, ...` in the LiDAR frame, metres) whose
/// projection through `lidar_to_image` (row-major 3x4) falls inside it with depth >
/// `min_depth`. See the module docs for the exact rule.
///
/// Errors: a point with NaN/inf coordinates (or whose projection overflows) ->
/// `GeomError` naming `points`; `cols < 3` -> a shape error.
pub fn frustum_points<T>(points: &[T], cols: usize, lidar_to_image: &[f64; 12], boxes2d: &[f64], min_depth: f64) -> GeomResult<Csr>
where
    T: Copy + Into<f64> + Sync,
{
    if cols < 3 {
        return Err(GeomError::shape("points", "(P, >=3)", format!("(P, {cols})")));
    }
    let k = boxes2d.len() / 4;
    let boxes2d = &boxes2d[..4 * k];
    let n = points.len() / cols;
    let grid = match BoxGrid::new(boxes2d) {
        Some(g) if n > 0 => g,
        _ => {
            // No point can be inside; still reject non-finite points for a uniform contract.
            // (x, y, z only, as in the main path: extra columns are never read)
            for (i, p) in points.chunks_exact(cols).enumerate() {
                if let Some(j) = p[..3].iter().position(|v| !(*v).into().is_finite()) {
                    return Err(GeomError::NonFinite { arg: "points".to_string(), index: i * cols + j });
                }
            }
            return Ok(Csr { offsets: vec![0; k + 1], indices: vec![] });
        }
    };
    let m = *lidar_to_image;
    let pf = Prefilter { m, bounds: grid.prefilter(), min_depth };
    let chunk_rows = CHUNK;
    let results: Vec<Result<ChunkHits, BadPoint>> = points[..n * cols]
        .par_chunks(chunk_rows * cols)
        .enumerate()
        .map_init(Scratch::new, |sc, (ci, chunk)| {
            let rows = chunk.len() / cols;
            let flags = &mut sc.flags[..rows];
            flag_block(chunk, cols, &pf, flags);
            // The stages below avoid data-dependent branches and per-chunk allocations
            // (both cost more than the arithmetic here).
            // 1. compact the flagged points
            let cand = &mut sc.cand[..rows];
            let mut nc = 0usize;
            let mut all = 0u8;
            for (li, &f) in flags.iter().enumerate() {
                cand[nc] = li as u32;
                nc += (f != 0) as usize;
                all |= f;
            }
            if all & FLAG_BAD != 0 {
                let li = flags.iter().position(|&f| f & FLAG_BAD != 0).unwrap_or(0);
                return Err(BadPoint(ci * chunk_rows + li));
            }
            let cand = &cand[..nc];
            // 2. exact pixel coordinates: the same f64 expressions as the flag pass, then true
            //    divisions (independent across points, so they pipeline)
            let uv = &mut sc.uv[..nc];
            for (o, &li) in uv.iter_mut().zip(cand.iter()) {
                let li = li as usize;
                if let Some(p) = chunk.get(li * cols..li * cols + 3) {
                    let (x, y, z): (f64, f64, f64) = (p[0].into(), p[1].into(), p[2].into());
                    let d = m[8] * x + m[9] * y + m[10] * z + m[11];
                    *o = [(m[0] * x + m[1] * y + m[2] * z + m[3]) / d, (m[4] * x + m[5] * y + m[6] * z + m[7]) / d];
                }
            }
            // 3. exact box tests against the cell's candidates, hits appended branch-free
            let hits = &mut sc.hits;
            let mut nh = 0usize;
            let mut off = vec![0u32; k + 1];
            for (&[u, v], &li) in uv.iter().zip(cand.iter()) {
                let list = grid.candidates(u, v);
                if hits.len() < nh + list.len() {
                    hits.resize(2 * (nh + list.len()), (0, 0));
                }
                for &b in list {
                    let r = grid.rect(b);
                    let inside = (r[0] <= u) & (u < r[2]) & (r[1] <= v) & (v < r[3]);
                    hits[nh] = (b, li);
                    nh += inside as usize;
                    off[b as usize + 1] += inside as u32;
                }
            }
            // 4. stable counting sort by box -> the chunk's local CSR
            for b in 0..k {
                off[b + 1] += off[b];
            }
            let cursor = &mut sc.cursor;
            cursor.clear();
            cursor.extend_from_slice(&off[..k]);
            let mut idx = vec![0i64; nh];
            let base = (ci * chunk_rows) as i64;
            for &(b, li) in &hits[..nh] {
                let c = &mut cursor[b as usize];
                idx[*c as usize] = base + li as i64;
                *c += 1;
            }
            Ok(ChunkHits { off, idx })
        })
        .collect();
    let mut chunks = Vec::with_capacity(results.len());
    for r in results {
        match r {
            Ok(c) => chunks.push(c),
            Err(BadPoint(i)) => {
                let row = &points[i * cols..i * cols + 3];
                return Err(match row.iter().position(|v| !(*v).into().is_finite()) {
                    Some(j) => GeomError::NonFinite { arg: "points".to_string(), index: i * cols + j },
                    None => GeomError::value("points", format!("point {i} projects to a non-finite value (coordinates too large)")),
                });
            }
        }
    }
    // Concatenate per box, chunks in order (so indices stay ascending).
    let mut offsets = vec![0i64; k + 1];
    for c in &chunks {
        for b in 0..k {
            offsets[b + 1] += (c.off[b + 1] - c.off[b]) as i64;
        }
    }
    for b in 0..k {
        offsets[b + 1] += offsets[b];
    }
    let mut indices = Vec::with_capacity(offsets[k] as usize);
    for b in 0..k {
        for c in &chunks {
            indices.extend_from_slice(&c.idx[c.off[b] as usize..c.off[b + 1] as usize]);
        }
    }
    Ok(Csr { offsets, indices })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// u = x / z, v = y / z, depth = z.
    const PINHOLE: [f64; 12] = [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0];

    fn brute(points: &[f64], m: &[f64; 12], boxes2d: &[f64], min_depth: f64) -> Vec<Vec<i64>> {
        boxes2d
            .chunks_exact(4)
            .map(|r| {
                points
                    .chunks_exact(3)
                    .enumerate()
                    .filter(|(_, p)| {
                        let d = m[8] * p[0] + m[9] * p[1] + m[10] * p[2] + m[11];
                        let u = (m[0] * p[0] + m[1] * p[1] + m[2] * p[2] + m[3]) / d;
                        let v = (m[4] * p[0] + m[5] * p[1] + m[6] * p[2] + m[7]) / d;
                        d > min_depth && r[0] <= u && u < r[2] && r[1] <= v && v < r[3]
                    })
                    .map(|(i, _)| i as i64)
                    .collect()
            })
            .collect()
    }

    fn split(c: &Csr) -> Vec<Vec<i64>> {
        c.offsets.windows(2).map(|w| c.indices[w[0] as usize..w[1] as usize].to_vec()).collect()
    }

    #[test]
    fn half_open_boundaries_and_depth() {
        // points at z = 1 so u = x, v = y exactly
        let pts = [
            0.0, 0.0, 1.0, // on x1, y1: in
            2.0, 1.0, 1.0, // on x2: out
            1.0, 2.0, 1.0, // on y2: out
            1.0, 1.0, 1.0, // inside
            1.0, 1.0, 0.5, // u = 2: out (x2)
            0.5, 0.5, 0.25, // u = 2: out
            0.1, 0.1, 0.2, // u = v = 0.5 but depth 0.2 <= min_depth 0.2: out
            -1.0, -1.0, -1.0, // behind: u = v = 1 would be inside
        ];
        let c = frustum_points(&pts, 3, &PINHOLE, &[0.0, 0.0, 2.0, 2.0], 0.2).unwrap();
        assert_eq!(c.offsets, vec![0, 2]);
        assert_eq!(c.indices, vec![0, 3]);
    }

    #[test]
    fn matches_brute_force_on_a_grid_of_points() {
        let mut pts = Vec::new();
        for i in 0..60 {
            for j in 0..50 {
                for z in [0.5, 1.0, 3.0, -2.0] {
                    pts.extend_from_slice(&[(i as f64 - 30.0) * 0.37 * z, (j as f64 - 25.0) * 0.41 * z, z]);
                }
            }
        }
        let boxes = [-5.0, -5.0, 3.0, 2.0, 0.0, 0.0, 10.0, 10.0, -3.0, -1.0, -3.0, 4.0, 1.0, 1.0, 1.0, 1.0, -2.0, -8.0, 9.0, 1.5];
        let c = frustum_points(&pts, 3, &PINHOLE, &boxes, 0.0).unwrap();
        assert_eq!(split(&c), brute(&pts, &PINHOLE, &boxes, 0.0));
        assert_eq!(c.offsets.len(), 6);
    }

    #[test]
    fn more_than_one_chunk_stays_ascending() {
        let n = 3 * CHUNK + 17;
        let pts: Vec<f32> = (0..n).flat_map(|i| [((i * 7919) % 101) as f32 / 10.0 - 5.0, ((i * 104729) % 89) as f32 / 10.0 - 4.0, 1.0]).collect();
        let boxes = [-2.0, -2.0, 2.0, 2.0, -5.0, -4.0, 0.0, 0.0];
        let c = frustum_points(&pts, 3, &PINHOLE, &boxes, 0.0).unwrap();
        let p64: Vec<f64> = pts.iter().map(|&v| v as f64).collect();
        assert_eq!(split(&c), brute(&p64, &PINHOLE, &boxes, 0.0));
    }

    #[test]
    fn empty_inputs_and_bad_points() {
        let c = frustum_points::<f64>(&[], 3, &PINHOLE, &[0.0, 0.0, 1.0, 1.0], 0.0).unwrap();
        assert_eq!(c.offsets, vec![0, 0]);
        let c = frustum_points(&[0.0, 0.0, 1.0], 3, &PINHOLE, &[], 0.0).unwrap();
        assert_eq!(c.offsets, vec![0]);
        let e = frustum_points(&[0.0, 0.0, 1.0, 0.0, f64::NAN, 1.0], 3, &PINHOLE, &[0.0, 0.0, 1.0, 1.0], 0.0).unwrap_err();
        assert_eq!(e, GeomError::NonFinite { arg: "points".into(), index: 4 });
        assert!(frustum_points(&[0.0, 0.0], 2, &PINHOLE, &[], 0.0).is_err());
        // degenerate boxes hold nothing
        let c = frustum_points(&[0.5, 0.5, 1.0], 3, &PINHOLE, &[0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0, 0.0], 0.0).unwrap();
        assert_eq!(c.offsets, vec![0, 0, 0]);
    }
}
