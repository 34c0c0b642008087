"""Type stub of the Rust extension ``wlst._core`` (checked by ``mypy.stubtest``).

Boxes are ``(N, 7)`` arrays ``(x, y, z, dx, dy, dz, heading)``, LiDAR frame, metres, z at
the box centre, heading counter-clockwise from +x. float32 and float64 are accepted in any
memory layout; results are float32 unless stated.
"""

from typing import Any

import numpy as np
import numpy.typing as npt

_ArrayLike = npt.ArrayLike
_F32 = npt.NDArray[np.float32]
_I64 = npt.NDArray[np.int64]

__all__ = [
    "__version__",
    "build_profile",
    "get_num_threads",
    "iou_3d",
    "iou_bev",
    "iou_sparse_pairs",
    "set_num_threads",
]
__version__: str
build_profile: str

def set_num_threads(n: int) -> None: ...
def get_num_threads() -> int: ...
def iou_bev(a: _ArrayLike, b: _ArrayLike) -> _F32: ...
def iou_3d(a: _ArrayLike, b: _ArrayLike) -> _F32: ...
def iou_sparse_pairs(a: _ArrayLike, b: _ArrayLike, kind: str = "bev", min_iou: float = 0.0) -> tuple[_I64, _I64, _F32]: ...
