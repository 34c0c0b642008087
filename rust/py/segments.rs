//! Bindings for `geometry::segments`.

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2};
use pyo3::prelude::*;

use super::arrays::{read_i64_1d, read_points, read_usize, PointsView};
use super::errors::invalid;
use super::threads::detach;
use crate::geometry::segments::segment_argmax as argmax_core;

/// `(rows, ties)` of [`segment_argmax`].
type ArgmaxPy<'py> = (Bound<'py, PyArray2<i64>>, Bound<'py, PyArray2<i64>>);

/// Largest `num_segments` accepted.
const MAX_SEGMENTS: usize = 1 << 40;

/// Row of each segment's maximum, per column, and the number of rows that tie for it.
///
/// values: (N, C) float32 (e.g. the point features of a pillar feature net; C-contiguous
/// input is read without a copy). segments: (N,) integer segment of every row, in
/// `0..num_segments`. Returns (num_segments, C) int64: for segment s and column c the lowest
/// row of that segment holding the column's maximum; NaN counts as larger than every number;
/// -1 for a segment without rows. `take_along_axis(values, rows, 0)` (a gather) equals
/// `scatter_reduce(..., "amax")` of the values into the segments. Returns `(rows, ties)`,
/// both (num_segments, C) int64; `ties`: how many of the segment's rows equal the maximum
/// (1 for a NaN maximum, 0 for an empty segment).
#[pyfunction]
pub fn segment_argmax<'py>(
    py: Python<'py>,
    values: &Bound<'py, PyAny>,
    segments: &Bound<'py, PyAny>,
    num_segments: &Bound<'py, PyAny>,
) -> PyResult<ArgmaxPy<'py>> {
    let vals = read_points(values, "values", 1)?;
    let (n, cols) = (vals.rows, vals.cols);
    let PointsView::F32(data) = vals.view() else {
        return Err(invalid("values", "dtype must be float32, got float64"));
    };
    let seg = read_i64_1d(segments, "segments", Some(n))?;
    let p = read_usize(num_segments, "num_segments", MAX_SEGMENTS)?;
    let (rows, ties) = detach(py, || argmax_core(data, cols, &seg, p))?;
    let rows = Array2::from_shape_vec((p, cols), rows).map_err(|e| invalid("values", e.to_string()))?;
    let ties = Array2::from_shape_vec((p, cols), ties).map_err(|e| invalid("values", e.to_string()))?;
    Ok((rows.into_pyarray(py), ties.into_pyarray(py)))
}
