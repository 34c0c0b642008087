"""The KITTI object dataset reader (and any dataset written in its layout, e.g. the simulator's).

Layout (``root`` is the dataset folder, or directly its ``training``/``testing`` folder)::

    root/training/velodyne/000000.bin   float32 (N, 4) x, y, z, reflectance, velodyne frame
    root/training/calib/000000.txt      P0..P3, R0_rect, Tr_velo_to_cam (wlst.calib parses it)
    root/training/label_2/000000.txt    15-field label lines (absent for the test split)
    root/training/image_2/000000.png    only its PNG header is read (the image size)
    root/ImageSets/{train,val,...}.txt  frame ids of each split (when ``split`` is given)
    root/wlst_sim.json                  (simulator output) its ``z_shift`` is the default

Frames (see :mod:`wlst.data.frame`):

* The LiDAR frame is, by default, the **camera-aligned** frame of
  :func:`wlst.boxes.kitti_camera_aligned_frame` (origin at the velodyne, axes along the
  rectified camera's forward/left/up): KITTI boxes are upright in the camera frame, so
  there they convert exactly, and points-in-box counts agree with the labels' own frame.
  ``frame="velodyne"`` keeps the raw velodyne axes (OpenPCDet's choice: boxes tilted by the
  ~0.85 degree velodyne-camera pitch are approximated by upright ones). Either way the
  ground shift ``z_shift`` (default 1.6 m) is added, and each :class:`Camera` maps
  unified-frame points to pixels.
* boxes3d: every labelled object but ``DontCare`` (names as written, ``Car`` is the car
  class), with KITTI difficulty; boxes2d: the same objects' 2D boxes (the weak labels),
  linked by ``box2d_to_box3d``.
* ``fov_only`` drops points that do not project into the image (depth > 0, inside).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import numpy as np
import numpy.typing as npt

from wlst.boxes import GROUND_SHIFT, kitti_camera_aligned_frame, kitti_camera_to_lidar, velo_to_rect
from wlst.calib import read_kitti_calib
from wlst.data.frame import Camera, Frame
from wlst.data.image_header import png_size
from wlst.data.kitti_format import KittiObjects, kitti_difficulty, read_kitti_labels, read_points_bin
from wlst.data.points import affine_points, project_xyz
from wlst.data.reader import FrameReader
from wlst.errors import DataFormatError, InvalidInputError
from wlst.kitti_labels import check_frame_id, read_image_set

__all__ = ["KittiDataset", "KittiFrameAxes", "locate_layout", "read_sim_meta", "read_image_set", "unshift_matrix", "fov_mask"]

#: The LiDAR frame a KITTI reader produces (see the module docstring).
KittiFrameAxes = Literal["camera_aligned", "velodyne"]

_SIM_META = "wlst_sim.json"


def read_sim_meta(root: Path) -> dict[str, object]:
    """The simulator's ``wlst_sim.json`` in ``root`` (or its parent), ``{}`` when absent."""
    for d in (root, root.parent):
        p = d / _SIM_META
        if p.is_file():
            try:
                meta = json.loads(p.read_text())
            except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
                raise DataFormatError(p, f"cannot read simulator metadata: {e}") from e
            if not isinstance(meta, dict):
                raise DataFormatError(p, "simulator metadata must be a JSON object")
            if "z_shift" in meta and not isinstance(meta["z_shift"], (int, float)):
                raise DataFormatError(p, f"z_shift must be a number, got {meta['z_shift']!r}")
            return meta
    return {}


def locate_layout(root: str | Path, split: str | None, dataset: str, z_shift: float | None
                  ) -> tuple[Path, Path, dict[str, object], float, list[str]]:
    """Resolve a KITTI-layout dataset: ``(base, split_dir, sim_meta, z_shift, frame_ids)``.

    ``root`` is the dataset folder (with ``training``/``testing``) or a split folder itself;
    ``split == "test"`` picks ``testing``. ``z_shift`` None -> ``wlst_sim.json``'s value, else
    the dataset's :data:`~wlst.boxes.GROUND_SHIFT`. Frame ids: ``ImageSets/<split>.txt`` or
    every ``velodyne/*.bin``.
    """
    r = Path(root)
    if (r / "velodyne").is_dir():
        base, split_dir = r.parent, r
    else:
        base = r
        split_dir = r / ("testing" if split == "test" and (r / "testing").is_dir() else "training")
    if not (split_dir / "velodyne").is_dir():
        raise DataFormatError(split_dir / "velodyne", "velodyne folder not found (not a KITTI-layout dataset)")
    meta = read_sim_meta(base)
    if z_shift is None:
        z = meta.get("z_shift", GROUND_SHIFT[dataset])
        z_shift = float(z)  # type: ignore[arg-type]
    if split is None:
        ids = sorted(p.stem for p in (split_dir / "velodyne").glob("*.bin"))
    else:
        ids = read_image_set(base / "ImageSets" / f"{split}.txt")
    return base, split_dir, meta, float(z_shift), ids


def unshift_matrix(z_shift: float) -> npt.NDArray[np.float64]:
    """4x4 taking unified-frame points back to the dataset's LiDAR frame (``z -= z_shift``)."""
    t = np.eye(4)
    t[2, 3] = -z_shift
    return t


def fov_mask(points: npt.NDArray[np.floating], camera: Camera) -> npt.NDArray[np.bool_]:
    """(N,) True where a point projects into ``camera``'s image with positive depth."""
    u, v, d = project_xyz(points, camera.lidar_to_image)
    w, hh = camera.image_size
    return (d > 0) & (u >= 0) & (u < w) & (v >= 0) & (v < hh)


def _read_calib(path: Path, camera: int) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """``(P_camera (3, 4), R0_rect (3, 3), LiDAR -> camera (3, 4))`` of a KITTI calib file."""
    c = read_kitti_calib(path)
    return c.projection(camera), c.r0_rect, c.extrinsic(camera)


class KittiDataset(FrameReader):
    """KITTI object frames (a lazy ``Sequence[Frame]``).

    Args:
        root: dataset folder (with ``training/``) or a ``training``/``testing`` folder.
        split: ``ImageSets/<split>.txt`` ids (``"test"`` reads ``testing/``); None = every
            ``velodyne/*.bin``.
        fov_only: drop points outside the camera's field of view.
        z_shift: metres added to z; None = ``wlst_sim.json``'s ``z_shift`` if present, else
            1.6 (:data:`wlst.boxes.GROUND_SHIFT`).
        skip_bad_frames, weak: see :class:`~wlst.data.reader.FrameReader`.
        classes: keep only objects with these names (3D and 2D); None = all but DontCare.
        frame: ``"camera_aligned"`` (default) or ``"velodyne"``, see the module docstring.
        camera: the camera index of the labels and images (2 for KITTI's ``image_2``).
    """

    dataset = "kitti"

    def __init__(
        self,
        root: str | Path,
        split: str | None = None,
        fov_only: bool = False,
        z_shift: float | None = None,
        skip_bad_frames: bool = False,
        weak: bool = False,
        classes: Sequence[str] | None = None,
        frame: KittiFrameAxes = "camera_aligned",
        camera: int = 2,
    ) -> None:
        super().__init__(skip_bad_frames=skip_bad_frames, weak=weak)
        if frame not in ("camera_aligned", "velodyne"):
            raise InvalidInputError(f"argument 'frame': 'camera_aligned' or 'velodyne', got {frame!r}")
        self.base, self.split_dir, _, self.z_shift, ids = locate_layout(root, split, self.dataset, z_shift)
        self.fov_only = bool(fov_only)
        self.classes = None if classes is None else tuple(classes)
        self.frame = frame
        self.camera = int(camera)
        self.split = split
        self._finish_init(ids)

    def describe(self) -> str:
        """A string naming the reader and every option that changes its frames (a cache key)."""
        return (f"KittiDataset(root={str(self.split_dir.resolve())!r}, split={self.split!r}, fov_only={self.fov_only}, "
                f"z_shift={self.z_shift!r}, classes={self.classes!r}, frame={self.frame!r}, camera={self.camera}, "
                f"weak={self.weak})")

    def _paths(self, fid: str) -> tuple[Path, Path, Path, Path]:
        d = self.split_dir
        return (d / "velodyne" / f"{fid}.bin", d / "calib" / f"{fid}.txt",
                d / f"label_{self.camera}" / f"{fid}.txt", d / f"image_{self.camera}" / f"{fid}.png")

    def objects(self, frame_id: str) -> KittiObjects | None:
        """The raw label file of ``frame_id`` (DontCare included; camera frame) or None when
        the split has no labels (for evaluation and ignore regions)."""
        lab = self._paths(check_frame_id(frame_id))[2]
        if not lab.parent.is_dir():
            return None
        return read_kitti_labels(lab)

    def _unified_to_rect(self, calib_path: Path) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """``(P (3, 4), unified -> rect (4, 4), velodyne -> unified (4, 4))``."""
        p, r0, tr = _read_calib(calib_path, self.camera)
        if self.frame == "camera_aligned":
            velo_to_frame, frame_to_rect = kitti_camera_aligned_frame(r0, tr)
        else:
            velo_to_frame, frame_to_rect = np.eye(4), velo_to_rect(r0, tr)
        unshift = unshift_matrix(self.z_shift)
        return p, frame_to_rect @ unshift, np.linalg.inv(unshift) @ velo_to_frame

    def _check(self, frame_id: str) -> None:
        bin_path, calib_path, label_path, image_path = self._paths(frame_id)
        _read_calib(calib_path, self.camera)
        png_size(image_path)
        read_points_bin(bin_path, 4)
        if label_path.parent.is_dir():
            read_kitti_labels(label_path)

    def _load(self, frame_id: str) -> Frame:
        bin_path, calib_path, label_path, image_path = self._paths(frame_id)
        p, to_rect, velo_to_unified = self._unified_to_rect(calib_path)
        size = png_size(image_path)
        cam = Camera(name=f"image_{self.camera}", lidar_to_image=p @ to_rect, image_size=size, lidar_to_camera=to_rect)
        raw = read_points_bin(bin_path, 4)
        pts = affine_points(raw, velo_to_unified)
        if self.fov_only:
            pts = pts[fov_mask(pts, cam)]
        objs = read_kitti_labels(label_path) if label_path.parent.is_dir() else None
        if objs is None:
            return Frame(frame_id=frame_id, dataset=self.dataset, points=pts, cameras=(cam,),
                         z_shift=self.z_shift, image_paths=(str(image_path),))
        keep = objs.names != "DontCare"
        if self.classes is not None:
            keep &= np.isin(objs.names, self.classes)
        o = objs.select(keep)
        boxes = kitti_camera_to_lidar(o.location, o.dimensions_hwl, o.rotation_y, np.eye(3), to_rect[:3])
        n = len(o)
        return Frame(
            frame_id=frame_id, dataset=self.dataset, points=pts, boxes3d=boxes, names=o.names,
            difficulty=kitti_difficulty(o.bbox, o.occluded, o.truncated), boxes2d=o.bbox.copy(),
            box2d_names=o.names.copy(), box2d_camera=np.zeros(n, np.int32),
            box2d_to_box3d=np.arange(n, dtype=np.int32), cameras=(cam,), z_shift=self.z_shift,
            image_paths=(str(image_path),),
        )
