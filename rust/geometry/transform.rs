//! Affine maps of point clouds: `(x', y', z') = A (x, y, z) + t` for every point.
//!
//! Arithmetic: each output coordinate is `((a0 * x + a1 * y) + a2 * z) + t` in f64 (float32
//! points are widened first), evaluated in that order without fused multiply-adds, then
//! rounded to the output type: bit for bit what numpy computes for
//! `m[i, 0] * x + m[i, 1] * y + m[i, 2] * z + m[i, 3]` on float64 columns. Columns after the
//! third are copied (converted to the output type) or left out. Non-finite coordinates are
//! not an error: they propagate as in that numpy expression. Point chunks run in parallel on
//! the current rayon pool.

use rayon::prelude::*;

use crate::error::{check_finite, try_filled, GeomError, GeomResult};

/// Points per parallel work item.
const CHUNK: usize = 8192;

/// A float element type the maps read and write.
pub trait Float: Copy + Send + Sync + Default {
    /// Widen to f64 (exact).
    fn to_f64(self) -> f64;
    /// Round from f64 to this type (to nearest, ties to even).
    fn from_f64(v: f64) -> Self;
}

impl Float for f32 {
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self as f64
    }
    #[inline(always)]
    fn from_f64(v: f64) -> Self {
        v as f32
    }
}

impl Float for f64 {
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self
    }
    #[inline(always)]
    fn from_f64(v: f64) -> Self {
        v
    }
}

/// Check a row-major `(3, 4)` or `(4, 4)` affine matrix (finite; a fourth row is ignored)
/// and return its first three rows.
pub fn affine_rows(matrix: &[f64], rows: usize, cols: usize) -> GeomResult<[f64; 12]> {
    if !(cols == 4 && (rows == 3 || rows == 4)) || matrix.len() != rows * cols {
        return Err(GeomError::shape("matrix", "(3, 4) or (4, 4)", format!("({rows}, {cols})")));
    }
    check_finite("matrix", &matrix[..12])?;
    let mut m = [0.0; 12];
    m.copy_from_slice(&matrix[..12]);
    Ok(m)
}

/// Map row-major `(P, cols)` points (`cols >= 3`, x, y, z first) by the affine rows `m`
/// (row-major `(3, 4)`). Returns row-major `(P, 3)` (`keep_columns == false`) or
/// `(P, cols)` with the other columns copied (`keep_columns == true`), as `U`.
pub fn affine_points<T: Float, U: Float>(points: &[T], cols: usize, m: &[f64; 12], keep_columns: bool) -> GeomResult<Vec<U>> {
    if cols < 3 || points.len() % cols != 0 {
        return Err(GeomError::shape("points", "(P, >=3)", format!("{} values in rows of {cols}", points.len())));
    }
    let n = points.len() / cols;
    let out_cols = if keep_columns { cols } else { 3 };
    let len = n.checked_mul(out_cols).ok_or_else(|| GeomError::value("points", "too many points"))?;
    let mut out = try_filled(len, U::default(), || format!("the ({n}, {out_cols}) transformed points"))?;
    out.par_chunks_mut(CHUNK * out_cols)
        .zip(points.par_chunks(CHUNK * cols))
        .for_each(|(o, p)| {
            for (dst, src) in o.chunks_exact_mut(out_cols).zip(p.chunks_exact(cols)) {
                let (x, y, z) = (src[0].to_f64(), src[1].to_f64(), src[2].to_f64());
                for i in 0..3 {
                    let r = &m[4 * i..4 * i + 4];
                    dst[i] = U::from_f64(r[0] * x + r[1] * y + r[2] * z + r[3]);
                }
                for c in 3..out_cols {
                    dst[c] = U::from_f64(src[c].to_f64());
                }
            }
        });
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    const M: [f64; 12] = [0.6, -0.8, 0.0, 1.5, 0.8, 0.6, 0.0, -2.0, 0.0, 0.0, 1.0, 0.25];

    #[test]
    fn maps_xyz_and_copies_the_rest() {
        let pts: Vec<f32> = vec![1.0, 2.0, 3.0, 0.5, -4.0, 0.0, 1.0, 0.25];
        let full: Vec<f32> = affine_points(&pts, 4, &M, true).unwrap();
        let xyz: Vec<f64> = affine_points(&pts, 4, &M, false).unwrap();
        assert_eq!(full.len(), 8);
        assert_eq!(xyz.len(), 6);
        for (k, p) in pts.chunks_exact(4).enumerate() {
            let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
            for i in 0..3 {
                let want = M[4 * i] * x + M[4 * i + 1] * y + M[4 * i + 2] * z + M[4 * i + 3];
                assert_eq!(xyz[3 * k + i], want);
                assert_eq!(full[4 * k + i], want as f32);
            }
            assert_eq!(full[4 * k + 3], p[3]);
        }
    }

    #[test]
    fn empty_and_bad_shapes() {
        let none: Vec<f64> = affine_points::<f64, f64>(&[], 3, &M, true).unwrap();
        assert!(none.is_empty());
        assert!(affine_points::<f64, f64>(&[1.0, 2.0], 2, &M, false).is_err());
        assert!(affine_points::<f64, f64>(&[1.0, 2.0, 3.0, 4.0], 3, &M, false).is_err());
        assert!(affine_rows(&[0.0; 9], 3, 3).is_err());
        let mut bad = [0.0; 16];
        bad[5] = f64::NAN;
        assert!(matches!(affine_rows(&bad, 4, 4), Err(GeomError::NonFinite { .. })));
        assert_eq!(affine_rows(&[1.0; 16], 4, 4).unwrap(), [1.0; 12]);
    }

    #[test]
    fn non_finite_points_propagate() {
        // 0 * NaN is NaN, as in numpy: every coordinate of that point; the next one is exact
        let out: Vec<f64> = affine_points(&[f64::NAN, 0.0, 0.0, 1.0, 0.0, 0.0], 3, &M, false).unwrap();
        assert!(out[..3].iter().all(|v| v.is_nan()));
        assert_eq!(&out[3..], &[0.6 + 1.5, 0.8 - 2.0, 0.25]);
    }

    #[test]
    fn chunks_cover_every_point() {
        let n = 3 * CHUNK + 17;
        let pts: Vec<f64> = (0..n * 3).map(|v| v as f64 * 0.01).collect();
        let out: Vec<f64> = affine_points(&pts, 3, &M, false).unwrap();
        let last = n - 1;
        let (x, y) = (pts[3 * last], pts[3 * last + 1]);
        assert_eq!(out[3 * last], 0.6 * x + -0.8 * y + 0.0 * pts[3 * last + 2] + 1.5);
    }
}
