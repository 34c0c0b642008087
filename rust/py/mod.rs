//! Thin pyo3 wrappers over `crate::geometry`: extract and check arrays while attached,
//! run the work detached on the wlst rayon pool, map errors once.

pub mod arrays;
pub mod errors;
pub mod fgr;
pub mod frustum;
pub mod fusion;
pub mod hull;
pub mod iou;
pub mod nms;
pub mod points;
pub mod segments;
pub mod sim;
pub mod threads;
pub mod transform;
