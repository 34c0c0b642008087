//! Bindings for `geometry::points`.

use numpy::{IntoPyArray, PyArray1};
use pyo3::prelude::*;

use super::arrays::{read_boxes, read_points, PointsView};
use super::threads::detach;
use crate::error::GeomResult;
use crate::geometry::points::{points_in_boxes as pib_core, points_in_boxes_count as count_core};

/// Read `(points, boxes)`, then run `on_f32` or `on_f64` (by the points' dtype) on
/// `(points, cols, boxes)` with the GIL released.
fn run_detached<'py, T, F32F, F64F>(
    py: Python<'py>,
    points: &Bound<'py, PyAny>,
    boxes: &Bound<'py, PyAny>,
    on_f32: F32F,
    on_f64: F64F,
) -> PyResult<T>
where
    T: Send,
    F32F: FnOnce(&[f32], usize, &[f64]) -> GeomResult<T> + Send,
    F64F: FnOnce(&[f64], usize, &[f64]) -> GeomResult<T> + Send,
{
    let pts = read_points(points, "points", 3)?;
    let b = read_boxes(boxes, "boxes")?;
    let cols = pts.cols;
    let view = pts.view();
    detach(py, || match view {
        PointsView::F32(p) => on_f32(p, cols, &b.data),
        PointsView::F64(p) => on_f64(p, cols, &b.data),
    })
}

/// The box each point lies in.
///
/// points: (P, >=3) LiDAR points `(x, y, z, ...)`, metres, float32 or float64
/// (C-contiguous input is read without a copy; x, y, z must be finite, other columns are
/// ignored). boxes: (B, 7) `(x, y, z, dx, dy, dz, heading)`. A point is inside when it is
/// strictly inside in the box frame (points on a face are outside), computed in float64
/// relative to the box centre. Returns (P,) int32: the lowest index of a box containing
/// the point, or -1.
#[pyfunction]
pub fn points_in_boxes<'py>(
    py: Python<'py>,
    points: &Bound<'py, PyAny>,
    boxes: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray1<i32>>> {
    let out = run_detached(py, points, boxes, pib_core::<f32>, pib_core::<f64>)?;
    Ok(out.into_pyarray(py))
}

/// Number of points strictly inside each box.
///
/// Same arguments and rule as `points_in_boxes`, but a point inside several overlapping
/// boxes counts for every one of them. Returns (B,) int64.
#[pyfunction]
pub fn points_in_boxes_count<'py>(
    py: Python<'py>,
    points: &Bound<'py, PyAny>,
    boxes: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray1<i64>>> {
    let out = run_detached(py, points, boxes, count_core::<f32>, count_core::<f64>)?;
    Ok(out.into_pyarray(py))
}
