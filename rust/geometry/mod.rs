//! Pure geometry: no pyo3 here. Every function works on plain slices and nalgebra /
//! parry types and is tested with `cargo test`.
//!
//! Box convention (see `python/wlst/boxes.py` for the full statement): a box is
//! `[x, y, z, dx, dy, dz, heading]` in the LiDAR frame, metres, `z` at the box centre,
//! `heading` in radians counter-clockwise from +x about +z; `dx` is the extent along the
//! heading direction.

pub mod boxes;
pub mod fgr;
pub mod frustum;
pub mod fusion;
pub mod hull;
pub mod iou;
pub mod nms;
pub mod points;
pub mod polygon;
pub mod segments;
pub mod transform;
