//! Bindings for `geometry::transform`.

use numpy::ndarray::Array2;
use numpy::IntoPyArray;
use pyo3::prelude::*;

use super::arrays::{read_f64_2d, read_points, Cols, PointsView};
use super::errors::invalid;
use super::threads::detach;
use crate::geometry::transform::{affine_points as affine_core, affine_rows, Float};

fn to_array<'py, U: Float + numpy::Element>(py: Python<'py>, data: Vec<U>, rows: usize, cols: usize) -> PyResult<Bound<'py, PyAny>> {
    let a = Array2::from_shape_vec((rows, cols), data).map_err(|e| invalid("points", e.to_string()))?;
    Ok(a.into_pyarray(py).into_any())
}

/// An affine map of the points' x, y, z.
///
/// points: (P, >=3) points `(x, y, z, ...)`, float32 or float64 (C-contiguous input is read
/// without a copy). matrix: (3, 4) or (4, 4) affine `[A | t]` (a fourth row is ignored),
/// finite. Each coordinate is `((a0 x + a1 y) + a2 z) + t` in float64, then rounded to the
/// output type: equal, bit for bit, to numpy's `m[i, 0] * x + m[i, 1] * y + m[i, 2] * z +
/// m[i, 3]` on the float64 columns. NaN / inf coordinates propagate. Returns a new array:
/// (P, 3) of the mapped x, y, z, or with `keep_columns` (P, C) with the other columns
/// copied; float32, or float64 with `float64=True`.
#[pyfunction]
#[pyo3(signature = (points, matrix, *, keep_columns=false, float64=false))]
pub fn affine_points<'py>(
    py: Python<'py>,
    points: &Bound<'py, PyAny>,
    matrix: &Bound<'py, PyAny>,
    keep_columns: bool,
    float64: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let pts = read_points(points, "points", 3)?;
    let mat = read_f64_2d(matrix, "matrix", Cols::Exact(4), false)?;
    let m = affine_rows(&mat.data, mat.rows, mat.cols).map_err(super::errors::to_pyerr)?;
    let (rows, cols) = (pts.rows, pts.cols);
    let out_cols = if keep_columns { cols } else { 3 };
    let view = pts.view();
    if float64 {
        let out = detach(py, || match view {
            PointsView::F32(p) => affine_core::<f32, f64>(p, cols, &m, keep_columns),
            PointsView::F64(p) => affine_core::<f64, f64>(p, cols, &m, keep_columns),
        })?;
        to_array(py, out, rows, out_cols)
    } else {
        let out = detach(py, || match view {
            PointsView::F32(p) => affine_core::<f32, f32>(p, cols, &m, keep_columns),
            PointsView::F64(p) => affine_core::<f64, f32>(p, cols, &m, keep_columns),
        })?;
        to_array(py, out, rows, out_cols)
    }
}
