"""Type stub of the Rust extension ``wlst._core`` (checked by ``mypy.stubtest``).

Boxes are ``(N, 7)`` arrays ``(x, y, z, dx, dy, dz, heading)``, LiDAR frame, metres, z at
the box centre, heading counter-clockwise from +x. float32 and float64 are accepted in any
memory layout; results are float32 unless stated.
"""

from typing import Any, Literal, final, overload

import numpy as np
import numpy.typing as npt

_ArrayLike = npt.ArrayLike
_F32 = npt.NDArray[np.float32]
_I64 = npt.NDArray[np.int64]

__all__ = [
    "SimScene",
    "__version__",
    "affine_points",
    "build_profile",
    "consistency_fusion",
    "consistency_fusion_batch",
    "existence_probabilities",
    "fgr_boxes",
    "fgr_boxes_batch",
    "frustum_points",
    "get_num_threads",
    "hull_box_iou",
    "iou_3d",
    "iou_bev",
    "iou_sparse_pairs",
    "nms_bev",
    "nms_bev_batched",
    "points_in_boxes",
    "points_in_boxes_count",
    "project_corners",
    "segment_argmax",
    "set_num_threads",
]
__version__: str
build_profile: str

def set_num_threads(n: int) -> None: ...
def get_num_threads() -> int: ...
def iou_bev(a: _ArrayLike, b: _ArrayLike) -> _F32: ...
def iou_3d(a: _ArrayLike, b: _ArrayLike) -> _F32: ...
def iou_sparse_pairs(a: _ArrayLike, b: _ArrayLike, kind: str = "bev", min_iou: float = 0.0) -> tuple[_I64, _I64, _F32]: ...

# NMS and points in boxes (rust/py/nms.rs, rust/py/points.rs)
def nms_bev(
    boxes: _ArrayLike, scores: _ArrayLike, iou_threshold: float, pre_max: int | None = None, post_max: int | None = None
) -> _I64: ...
def nms_bev_batched(
    boxes: _ArrayLike,
    scores: _ArrayLike,
    labels: _ArrayLike,
    iou_threshold: float,
    pre_max: int | None = None,
    post_max: int | None = None,
) -> _I64: ...
def points_in_boxes(points: _ArrayLike, boxes: _ArrayLike) -> npt.NDArray[np.int32]: ...
def points_in_boxes_count(points: _ArrayLike, boxes: _ArrayLike) -> _I64: ...

# per-segment reductions (rust/py/segments.rs)
def segment_argmax(values: _ArrayLike, segments: _ArrayLike, num_segments: int) -> tuple[_I64, _I64]: ...

# affine maps of point clouds (rust/py/transform.rs)
@overload
def affine_points(
    points: _ArrayLike, matrix: _ArrayLike, *, keep_columns: bool = False, float64: Literal[False] = False
) -> _F32: ...
@overload
def affine_points(
    points: _ArrayLike, matrix: _ArrayLike, *, keep_columns: bool = False, float64: Literal[True]
) -> npt.NDArray[np.float64]: ...
@overload
def affine_points(
    points: _ArrayLike, matrix: _ArrayLike, *, keep_columns: bool = False, float64: bool = False
) -> npt.NDArray[np.float32] | npt.NDArray[np.float64]: ...

# frustums and projected hulls (rust/py/frustum.rs, rust/py/hull.rs)
def frustum_points(
    points: _ArrayLike, lidar_to_image: _ArrayLike, boxes2d: _ArrayLike, min_depth: float = 0.0
) -> tuple[_I64, _I64]: ...
def hull_box_iou(
    boxes3d: _ArrayLike,
    boxes2d: _ArrayLike,
    lidar_to_image: _ArrayLike,
    image_size: tuple[float, float] | None,
    mode: str = "hull",
    near: float = 0.1,
) -> _F32: ...
def project_corners(
    boxes: _ArrayLike, lidar_to_image: _ArrayLike, near: float = 0.1, image_size: tuple[float, float] | None = None
) -> tuple[npt.NDArray[np.float64], _I64, npt.NDArray[np.float64]]: ...

# FGR autolabeler (rust/py/fgr.rs); the typed wrapper is wlst.models.autolabeler.fgr
_Fgr = tuple[
    npt.NDArray[np.float64],  # boxes (K, 7), NaN rows: no box
    npt.NDArray[np.int8],  # status (K,): 0 ok, 1 empty, 2 segment, 3 anti-noise, 4 height, 5 length, 6 width
    _I64,  # n_frustum (K,)
    _I64,  # n_segment (K,)
    npt.NDArray[np.float64],  # ground planes (G, 4)
]

def fgr_boxes(
    points: _ArrayLike,
    lidar_to_image: _ArrayLike,
    image_size: tuple[float, float],
    boxes2d: _ArrayLike,
    params: dict[str, Any] | None = None,
) -> _Fgr: ...
def fgr_boxes_batch(frames: Any, params: dict[str, Any] | None = None) -> list[_Fgr]: ...

# consistency fusion (rust/py/fusion.rs); the typed wrapper is wlst.fusion
_Fused = tuple[
    npt.NDArray[np.float64],  # boxes (n, 7)
    _F32,  # scores (n,)
    _F32,  # probs (n,)
    npt.NDArray[np.int8],  # source (n,): 0 detector, 1 autolabeler, 2 both
    _I64,  # det_index (n,), -1 none
    _I64,  # aut_index (n,), -1 none
    _F32,  # det_probs (N,)
    _F32,  # aut_probs (M,)
    tuple[int, int, int, int, int, int, int, int, int],  # counts (see wlst.fusion.FusionCounts)
]

def consistency_fusion(
    det_boxes: _ArrayLike,
    det_scores: _ArrayLike,
    aut_boxes: _ArrayLike,
    aut_scores: _ArrayLike,
    aut_box2d_index: _ArrayLike,
    boxes2d: _ArrayLike,
    box2d_camera: _ArrayLike,
    lidar_to_image: _ArrayLike,
    image_sizes: _ArrayLike,
    *,
    t_exist: float = 0.7,
    match_iou: float = 0.1,
    t_score: float = 0.6,
    require_both: bool = False,
    det_min_score: float = 0.0,
    hull_mode: str = "hull",
    near: float = 0.1,
    autolabeler_scores: str = "iou",
) -> _Fused: ...
def consistency_fusion_batch(
    frames: Any,
    *,
    t_exist: float = 0.7,
    match_iou: float = 0.1,
    t_score: float = 0.6,
    require_both: bool = False,
    det_min_score: float = 0.0,
    hull_mode: str = "hull",
    near: float = 0.1,
    autolabeler_scores: str = "iou",
) -> list[_Fused]: ...
def existence_probabilities(
    det_boxes: _ArrayLike,
    aut_boxes: _ArrayLike,
    aut_box2d_index: _ArrayLike,
    boxes2d: _ArrayLike,
    box2d_camera: _ArrayLike,
    lidar_to_image: _ArrayLike,
    image_sizes: _ArrayLike,
    *,
    hull_mode: str = "hull",
    near: float = 0.1,
) -> tuple[_F32, _F32]: ...

# LiDAR + camera simulator (rust/py/sim.rs); world frame, metres, ground near z = 0
@final
class SimScene:
    def __new__(
        cls,
        parts: _ArrayLike,
        part_object: _ArrayLike,
        part_reflectivity: _ArrayLike,
        part_color: _ArrayLike,
        ground_heights: _ArrayLike,
        ground_origin: tuple[float, float],
        ground_cell: float,
        ground_slope: tuple[float, float] = ...,  # (0.0, 0.0)
        ground_reflectivity: float = 0.2,
        ground_color: tuple[float, float, float] = ...,  # (0.35, 0.35, 0.35)
    ) -> SimScene: ...
    @property
    def num_objects(self) -> int: ...
    @property
    def num_parts(self) -> int: ...
    def ground_height(self, xy: _ArrayLike) -> npt.NDArray[np.float64]: ...
    def cast_rays(
        self, origins: _ArrayLike, dirs: _ArrayLike, max_t: float = 1e4
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int32], npt.NDArray[np.float64]]: ...
    def lidar_scan(
        self,
        origin: _ArrayLike,
        elevation_deg: _ArrayLike,
        azimuth_steps: int,
        *,
        max_range: float,
        min_range: float = 0.5,
        range_noise: float = 0.0,
        intensity_noise: float = 0.0,
        dropout: float = 0.0,
        min_intensity: float = 0.0,
        seed: int = 0,
        azimuth_offset_deg: float = 0.0,
    ) -> tuple[_F32, npt.NDArray[np.int32], npt.NDArray[np.int32]]: ...
    def render(
        self,
        centre: _ArrayLike,
        pixel_to_ray: _ArrayLike,
        width: int,
        height: int,
        render_width: int,
        render_height: int,
        max_depth: float = 250.0,
    ) -> tuple[
        npt.NDArray[np.uint8],
        npt.NDArray[np.int32],
        _I64,
        _I64,
        npt.NDArray[np.float64],
        npt.NDArray[np.float64],
    ]: ...
