//! Bindings for `geometry::frustum`, and the `(K, 4)` 2D-box reader shared with `py::hull`.

use numpy::{IntoPyArray, PyArray1};
use pyo3::prelude::*;

use super::arrays::{read_f64_2d, read_matrix, read_points, Cols, PointsView};
use super::errors::invalid;
use super::threads::detach;
use crate::geometry::frustum::frustum_points as frustum_core;

/// Read `(K, 4)` 2D boxes `[x1, y1, x2, y2]` (pixels): finite, `x2 >= x1`, `y2 >= y1`.
pub fn read_boxes2d(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<f64>> {
    let m = read_f64_2d(obj, name, Cols::Exact(4), true)?;
    for (i, b) in m.data.chunks_exact(4).enumerate() {
        if b[2] < b[0] || b[3] < b[1] {
            return Err(invalid(name, format!("box {i} has x2 < x1 or y2 < y1 ({}, {}, {}, {})", b[0], b[1], b[2], b[3])));
        }
    }
    Ok(m.data)
}

/// Read the `(3, 4)` projection matrix as a fixed array.
pub fn read_projection(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<[f64; 12]> {
    let v = read_matrix(obj, name, 3, 4)?;
    v.try_into().map_err(|_| invalid(name, "expected 12 values"))
}

/// Points inside each 2D box's frustum, in CSR form.
///
/// points: (P, >=3) LiDAR points (x, y, z, ...), metres, float32 or float64 (C-contiguous
/// input is read without a copy). lidar_to_image: (3, 4) projection (KITTI
/// `P2 @ R0_rect @ Tr_velo_to_cam`). boxes2d: (K, 4) `[x1, y1, x2, y2]` pixels.
/// Point i is in box k when depth > min_depth, x1 <= u < x2 and y1 <= v < y2, with
/// `(u, v, depth)` computed in float64. Only the first three columns are read; a NaN/inf
/// among them is an error naming `points` (with the flat index).
/// Returns `(offsets (K+1,) int64, indices int64)`: box k holds
/// `indices[offsets[k]:offsets[k+1]]`, ascending.
#[pyfunction]
#[pyo3(signature = (points, lidar_to_image, boxes2d, min_depth=0.0))]
#[allow(clippy::type_complexity)]
pub fn frustum_points<'py>(
    py: Python<'py>,
    points: &Bound<'py, PyAny>,
    lidar_to_image: &Bound<'py, PyAny>,
    boxes2d: &Bound<'py, PyAny>,
    min_depth: f64,
) -> PyResult<(Bound<'py, PyArray1<i64>>, Bound<'py, PyArray1<i64>>)> {
    if !min_depth.is_finite() {
        return Err(invalid("min_depth", "must be finite"));
    }
    let pts = read_points(points, "points", 3)?;
    let m = read_projection(lidar_to_image, "lidar_to_image")?;
    let b2 = read_boxes2d(boxes2d, "boxes2d")?;
    let cols = pts.cols;
    let view = pts.view();
    let csr = detach(py, || match view {
        PointsView::F32(p) => frustum_core(p, cols, &m, &b2, min_depth),
        PointsView::F64(p) => frustum_core(p, cols, &m, &b2, min_depth),
    })?;
    Ok((csr.offsets.into_pyarray(py), csr.indices.into_pyarray(py)))
}
