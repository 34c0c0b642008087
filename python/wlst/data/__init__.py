"""Datasets: the typed frame, readers for KITTI / Waymo (KITTI format) / nuScenes, writers,
loading for training and augmentations."""

from typing import Any

from wlst.data.cache import FrameCache
from wlst.data.frame import Camera, Frame
from wlst.data.kitti import KittiDataset
from wlst.data.kitti_format import KittiObjects, read_kitti_labels
from wlst.data.nuscenes import NuScenesDataset, NuScenesInfoDataset
from wlst.data.reader import FrameReader
from wlst.data.waymo import WaymoKittiDataset
from wlst.data.weak_labels import project_boxes_to_image, weak_labels_from_boxes
from wlst.data.writers import write_kitti_labels

__all__ = [
    "Camera", "Frame",
    "FrameReader", "KittiDataset", "WaymoKittiDataset", "NuScenesDataset", "NuScenesInfoDataset",
    "FrameCache", "KittiObjects", "read_kitti_labels", "write_kitti_labels",
    "project_boxes_to_image", "weak_labels_from_boxes",
    "FrameDataset", "FrameBatch", "FrameCollate", "collate_frames",
]

_TORCH_NAMES = ("FrameDataset", "FrameBatch", "FrameCollate", "collate_frames")


def __getattr__(name: str) -> Any:
    """The torch loading classes, imported on first use (``import wlst.data`` stays torch-free)."""
    if name in _TORCH_NAMES:
        from wlst.data import torch_dataset

        return getattr(torch_dataset, name)
    raise AttributeError(f"module 'wlst.data' has no attribute {name!r}")
