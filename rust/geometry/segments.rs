//! Per-segment reductions of point features: which row holds each segment's maximum.
//!
//! A pillar (or voxel) feature net max-pools the features of the points in each pillar.
//! Knowing, per pillar and channel, the row of the maximum lets the pooling be a gather,
//! whose backward pass writes one value per pillar and channel instead of comparing every
//! point's feature with its pillar's maximum again.
//!
//! Rule: for segment `s` and column `c`, the lowest row `n` with `segments[n] == s` whose
//! value is the maximum of the segment's values in column `c`; NaN counts as larger than
//! every number (the lowest NaN row wins), so a NaN feature propagates through the pooling as
//! it does through `amax`. Segments without rows get `-1`. Beside it, the number of the
//! segment's rows whose value equals that maximum (ties; 1 for a NaN maximum, 0 for an empty
//! segment), which a backward pass needs to split the gradient as `amax` does.

use crate::error::{try_filled, GeomError, GeomResult};

/// Row of the per-segment, per-column maximum (module rule) of row-major `(N, cols)`
/// `values`, rows assigned to segments `0..num_segments` by `segments` (length N).
/// Returns row-major `(num_segments, cols)` row indices (`-1`: empty segment) and tie counts.
///
/// One pass over the rows in order, on the calling thread: per row, a branch-free
/// compare-and-select over its columns (vectorised), against that segment's running maxima.
pub fn segment_argmax(values: &[f32], cols: usize, segments: &[i64], num_segments: usize) -> GeomResult<(Vec<i64>, Vec<i64>)> {
    let n = segments.len();
    if cols == 0 || values.len() != n.saturating_mul(cols) {
        return Err(GeomError::shape("values", format!("({n}, C >= 1)"), format!("{} values in rows of {cols}", values.len())));
    }
    if n > i32::MAX as usize {
        return Err(GeomError::value("values", "more than 2^31 - 1 rows"));
    }
    if let Some((i, s)) = segments.iter().enumerate().find(|(_, &s)| s < 0 || s as u64 >= num_segments as u64) {
        return Err(GeomError::Index {
            arg: "segments".to_string(),
            msg: format!("segments[{i}] = {s} is outside 0..{num_segments}"),
        });
    }
    let len = num_segments
        .checked_mul(cols)
        .ok_or_else(|| GeomError::value("num_segments", "num_segments x columns overflows"))?;
    let what = || format!("the ({num_segments}, {cols}) segment maxima");
    let mut best = try_filled(len, f32::NEG_INFINITY, what)?;
    let mut arg = try_filled(len, -1i32, what)?;
    let mut ties = try_filled(len, 0i32, what)?;
    for (row, (&s, vals)) in segments.iter().zip(values.chunks_exact(cols)).enumerate() {
        let base = s as usize * cols;
        let b = &mut best[base..base + cols];
        let a = &mut arg[base..base + cols];
        let t = &mut ties[base..base + cols];
        let r = row as i32;
        for (((bj, aj), tj), &v) in b.iter_mut().zip(a.iter_mut()).zip(t.iter_mut()).zip(vals) {
            // first row of the segment, a larger value, or the first NaN (module rule)
            let take = (*aj < 0) | (v > *bj) | (v.is_nan() & !bj.is_nan());
            let same = v == *bj;
            *tj = if take { 1 } else { *tj + same as i32 };
            *bj = if take { v } else { *bj };
            *aj = if take { r } else { *aj };
        }
    }
    let rows = arg.iter().map(|&a| a as i64).collect();
    let counts = ties.iter().map(|&t| t as i64).collect();
    Ok((rows, counts))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lowest_row_of_the_maximum() {
        // rows: segment, values (2 columns)
        let seg = [1i64, 0, 1, 1, 0];
        let v = [1.0f32, 5.0, 2.0, -1.0, 3.0, 5.0, 3.0, 4.0, 2.0, -1.0];
        let (out, ties) = segment_argmax(&v, 2, &seg, 3).unwrap();
        // segment 0: rows 1 (2, -1), 4 (2, -1): ties -> row 1 in both columns
        // segment 1: rows 0 (1, 5), 2 (3, 5), 3 (3, 4): col 0 max 3 at rows 2, 3 -> 2; col 1 max 5 at 0, 2 -> 0
        assert_eq!(out, vec![1, 1, 2, 0, -1, -1]);
        assert_eq!(ties, vec![2, 2, 2, 2, 0, 0]);
    }

    #[test]
    fn nan_wins_and_many_column_blocks() {
        let cols = 19;
        let n = 50;
        let seg: Vec<i64> = (0..n as i64).map(|i| i % 4).collect();
        let mut v: Vec<f32> = (0..n * cols).map(|k| ((k * 7919) % 101) as f32).collect();
        v[13 * cols + 5] = f32::NAN; // row 13 is in segment 1
        v[17 * cols + 5] = f32::NAN; // row 17 too: the lower NaN row wins
        let (out, ties) = segment_argmax(&v, cols, &seg, 4).unwrap();
        assert_eq!(out[cols + 5], 13);
        assert_eq!(ties[cols + 5], 1);
        for s in 0..4 {
            for c in 0..cols {
                if (s, c) == (1, 5) {
                    continue;
                }
                let rows: Vec<usize> = (0..n).filter(|&r| seg[r] == s as i64).collect();
                let m = rows.iter().map(|&r| v[r * cols + c]).fold(f32::NEG_INFINITY, f32::max);
                let first = rows.iter().copied().find(|&r| v[r * cols + c] == m).unwrap();
                assert_eq!(out[s * cols + c], first as i64, "segment {s} column {c}");
                let n_max = rows.iter().filter(|&&r| v[r * cols + c] == m).count();
                assert_eq!(ties[s * cols + c], n_max as i64, "segment {s} column {c}");
            }
        }
    }

    #[test]
    fn bad_input() {
        assert!(segment_argmax(&[1.0, 2.0], 2, &[0, 0], 1).is_err());
        assert!(matches!(segment_argmax(&[1.0, 2.0], 1, &[0, 3], 2), Err(GeomError::Index { .. })));
        assert!(matches!(segment_argmax(&[1.0], 1, &[-1], 2), Err(GeomError::Index { .. })));
        assert!(segment_argmax(&[], 0, &[], 0).is_err());
        assert_eq!(segment_argmax(&[], 3, &[], 2).unwrap(), (vec![-1; 6], vec![0; 6]));
    }
}
