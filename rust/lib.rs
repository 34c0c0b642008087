//! wlst's geometry core (`wlst._core`). This file is only the manifest: modules and exports.
//!
//! Pure geometry lives in `geometry/` (no pyo3), the bindings in `py/`.
#![warn(missing_docs)]

pub mod error;
pub mod geometry;
pub mod py;
pub mod sim;

use pyo3::prelude::*;

/// The extension module imported as `wlst._core`.
#[pymodule]
mod _core {
    use super::*;

    // threads
    #[pymodule_export]
    use py::threads::{get_num_threads, set_num_threads};
    // rotated IoU
    #[pymodule_export]
    use py::iou::{iou_3d, iou_bev, iou_sparse_pairs};
    // NMS and points in boxes
    #[pymodule_export]
    use py::nms::{nms_bev, nms_bev_batched};
    #[pymodule_export]
    use py::points::{points_in_boxes, points_in_boxes_count};
    // affine maps of point clouds
    #[pymodule_export]
    use py::transform::affine_points;
    // per-segment reductions (pillar max-pooling)
    #[pymodule_export]
    use py::segments::segment_argmax;
    // frustums and projected hulls
    #[pymodule_export]
    use py::frustum::frustum_points;
    #[pymodule_export]
    use py::hull::{hull_box_iou, project_corners};
    // FGR autolabeler boxes
    #[pymodule_export]
    use py::fgr::{fgr_boxes, fgr_boxes_batch};
    // consistency fusion
    #[pymodule_export]
    use py::fusion::{consistency_fusion, consistency_fusion_batch, existence_probabilities};

    // LiDAR + camera simulator
    #[pymodule_export]
    use py::sim::SimScene;

    #[pymodule_init]
    fn init(m: &Bound<'_, PyModule>) -> PyResult<()> {
        m.add("__version__", env!("CARGO_PKG_VERSION"))?;
        m.add("build_profile", if cfg!(debug_assertions) { "debug" } else { "release" })?;
        Ok(())
    }
}
