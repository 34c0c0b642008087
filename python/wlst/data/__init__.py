"""Datasets: the typed frame, readers for KITTI / Waymo (KITTI format) / nuScenes, writers,
loading for training and augmentations."""

from wlst.data.frame import Camera, Frame
from wlst.data.kitti_format import KittiObjects, read_kitti_labels
from wlst.data.nuscenes import NuScenesDataset, NuScenesInfoDataset
from wlst.data.reader import FrameReader
from wlst.data.weak_labels import project_boxes_to_image, weak_labels_from_boxes

__all__ = [
    "Camera", "Frame",
    "FrameReader", "NuScenesDataset", "NuScenesInfoDataset",
    "KittiObjects", "read_kitti_labels",
    "project_boxes_to_image", "weak_labels_from_boxes",
]
