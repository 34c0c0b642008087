"""Datasets: the typed frame, readers for KITTI / Waymo (KITTI format) / nuScenes, writers,
loading for training and augmentations."""

from wlst.data.frame import Camera, Frame

__all__ = ["Camera", "Frame"]
