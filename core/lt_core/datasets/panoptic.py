"""CMU Panoptic Studio: calibration, 3D body poses and HD images of single-person sequences.

Layout per sequence ``<root>/<seq>/``:

- ``calibration_<seq>.json``: ``{"cameras": [{"name": "00_03", "type": "hd", "resolution":
  [1920, 1080], "K": 3x3, "distCoef": [k1, k2, p1, p2, k3], "R": 3x3, "t": 3x1}, ...]}`` with
  ``x_cam = R X + t``, world in centimetres;
- ``hdPose3d_stage1_coco19/body3DScene_%08d.json``: ``{"bodies": [{"id": ..., "joints19":
  [x, y, z, confidence] x 19}]}``, cm, the file number is the HD frame number;
- ``hdImgs/<camera>/<camera>_%08d.jpg``: HD frames (same number).

Skeleton: the COCO 17-joint subset of Panoptic's 19 joints (the paper's protocol), in COCO
order. This is NOT the Human3.6M skeleton of the rest of lt_core (no head top, spine, thorax or
pelvis joint; ears and eyes instead): models for it need ``num_joints=17`` trained on this
order, and the pelvis (cube centre) is derived as the mean of the two hips, as the published
implementation does. Panoptic's own "body centre" (joint 2) is not used.

Units: centimetres by default (the paper's cube side for Panoptic is 250 cm), ``unit="mm"``
converts keypoints and projection matrices to millimetres. The vertical world axis is y
(``VERTICAL_AXIS``: give it to the volumetric model's ``vertical_axis``).

Boxes: Panoptic has no person boxes (the paper used a Mask R-CNN detector); here each view's box
is the square around the projections of the valid joints, enlarged by ``scale_bbox``.

Distortion: by default crops are undistorted through the camera model (``crop_view``);
``ignore_distortion=True`` treats the frames as pinhole images, as the paper did.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from ..camera import Camera
from ..pipeline.preprocess import box_around_points
from .augment import Augmentation
from .multiview import MultiViewDataset, View, collate_multiview

__all__ = [
    "COCO17_JOINT_NAMES",
    "PANOPTIC_JOINT_NAMES",
    "PANOPTIC_TO_COCO17",
    "PanopticFormatError",
    "PanopticMultiView",
    "VERTICAL_AXIS",
    "coco17_from_panoptic",
    "collate_multiview",
    "load_panoptic_calibration",
    "load_panoptic_bodies",
    "panoptic_image_path",
]

PANOPTIC_JOINT_NAMES = (
    "neck",
    "nose",
    "body_centre",
    "left_shoulder",
    "left_elbow",
    "left_wrist",
    "left_hip",
    "left_knee",
    "left_ankle",
    "right_shoulder",
    "right_elbow",
    "right_wrist",
    "right_hip",
    "right_knee",
    "right_ankle",
    "left_eye",
    "left_ear",
    "right_eye",
    "right_ear",
)
COCO17_JOINT_NAMES = (
    "nose",
    "left_eye",
    "right_eye",
    "left_ear",
    "right_ear",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
)
# COCO joint i is Panoptic joint PANOPTIC_TO_COCO17[i].
PANOPTIC_TO_COCO17 = tuple(PANOPTIC_JOINT_NAMES.index(name) for name in COCO17_JOINT_NAMES)
COCO17_HIPS = (COCO17_JOINT_NAMES.index("left_hip"), COCO17_JOINT_NAMES.index("right_hip"))
VERTICAL_AXIS = 1
MM_PER_CM = 10.0
POSE_FOLDER = "hdPose3d_stage1_coco19"
_POSE_FILE = re.compile(r"^body3DScene_(\d{8})\.json$")


class PanopticFormatError(ValueError):
    """A Panoptic file is missing, unreadable or does not have the expected content."""


def panoptic_image_path(root, sequence: str, camera: str, frame: int) -> Path:
    """``<root>/<sequence>/hdImgs/<camera>/<camera>_%08d.jpg``."""
    return Path(os.fspath(root)) / sequence / "hdImgs" / camera / f"{camera}_{int(frame):08d}.jpg"


def _read_json(path: Path):
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise PanopticFormatError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise PanopticFormatError(f"{path}: cannot read: {exc}") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise PanopticFormatError(f"{path}: bad JSON syntax: {exc}") from None


def _matrix(value, shape, path: Path, where: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise PanopticFormatError(f"{path}: {where} must be numeric, got {value!r}") from None
    if arr.size != int(np.prod(shape)):
        raise PanopticFormatError(f"{path}: {where} must have shape {shape}, got {arr.shape}")
    arr = arr.reshape(shape)
    if not np.all(np.isfinite(arr)):
        raise PanopticFormatError(f"{path}: {where} contains NaN or inf")
    return arr


def load_panoptic_calibration(path, camera_type: str | None = "hd") -> dict[str, Camera]:
    """Cameras of a ``calibration_<seq>.json``: ``{name: Camera}`` in millimetres.

    Panoptic translations are in cm; ``Camera`` knows mm and m, so they are converted to mm
    here (the datasets scale projection matrices back to the world unit they use).

    Args:
        camera_type: keep cameras of this ``type`` ("hd", "vga", "kinect-color"); None: all.
    """
    path = Path(os.fspath(path))
    data = _read_json(path)
    if not isinstance(data, dict) or not isinstance(data.get("cameras"), list):
        raise PanopticFormatError(f"{path}: expected an object with a 'cameras' list")
    cameras: dict[str, Camera] = {}
    for i, entry in enumerate(data["cameras"]):
        where = f"cameras[{i}]"
        if not isinstance(entry, dict):
            raise PanopticFormatError(f"{path}: {where} must be an object")
        missing = [k for k in ("name", "K", "distCoef", "R", "t", "resolution") if k not in entry]
        if missing:
            raise PanopticFormatError(f"{path}: {where} is missing field(s) {missing}")
        if camera_type is not None and entry.get("type") != camera_type:
            continue
        name = str(entry["name"])
        where = f"camera {name!r}"
        resolution = entry["resolution"]
        if (
            not isinstance(resolution, (list, tuple))
            or len(resolution) != 2
            or not all(isinstance(v, int) and v > 0 for v in resolution)
        ):
            raise PanopticFormatError(
                f"{path}: {where}: resolution must be [width, height], got {resolution!r}"
            )
        dist = np.array(entry["distCoef"], dtype=np.float64).reshape(-1)
        if dist.size > 5:
            raise PanopticFormatError(
                f"{path}: {where}: distCoef must have at most 5 values, got {dist.size}"
            )
        try:
            cameras[name] = Camera(
                name=name,
                K=_matrix(entry["K"], (3, 3), path, f"{where}.K"),
                R=_matrix(entry["R"], (3, 3), path, f"{where}.R"),
                t=_matrix(entry["t"], (3,), path, f"{where}.t") * MM_PER_CM,
                dist=dist,
                distortion_model="plumb_bob",
                width=resolution[0],
                height=resolution[1],
                unit="mm",
            )
        except ValueError as exc:
            raise PanopticFormatError(f"{path}: {where}: {exc}") from None
    return cameras


def load_panoptic_bodies(path) -> list[np.ndarray]:
    """The bodies of one ``body3DScene_*.json``: list of (19, 4) arrays (x, y, z in cm, confidence)."""
    path = Path(os.fspath(path))
    data = _read_json(path)
    if not isinstance(data, dict) or not isinstance(data.get("bodies"), list):
        raise PanopticFormatError(f"{path}: expected an object with a 'bodies' list")
    bodies = []
    for i, body in enumerate(data["bodies"]):
        if not isinstance(body, dict) or "joints19" not in body:
            raise PanopticFormatError(f"{path}: bodies[{i}] has no 'joints19'")
        try:
            joints = np.array(body["joints19"], dtype=np.float64)
        except (TypeError, ValueError):
            raise PanopticFormatError(f"{path}: bodies[{i}].joints19 must be numbers") from None
        if joints.size != 19 * 4:
            raise PanopticFormatError(
                f"{path}: bodies[{i}].joints19 must hold 76 numbers (x, y, z, confidence "
                f"for 19 joints), got {joints.size}"
            )
        bodies.append(joints.reshape(19, 4))
    return bodies


def coco17_from_panoptic(joints19: np.ndarray, min_confidence: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """(..., 19, 4) Panoptic joints -> (..., 17, 3) COCO-order positions and (..., 17) validity.

    A joint is valid when its confidence exceeds ``min_confidence`` (Panoptic marks joints it
    could not reconstruct with confidence -1) and its position is finite; invalid ones are NaN.
    """
    joints19 = np.asarray(joints19, dtype=np.float64)
    if joints19.shape[-2:] != (19, 4):
        raise ValueError(f"joints19 must have shape (..., 19, 4), got {joints19.shape}")
    picked = joints19[..., PANOPTIC_TO_COCO17, :]
    valid = (picked[..., 3] > min_confidence) & np.isfinite(picked[..., :3]).all(axis=-1)
    return np.where(valid[..., None], picked[..., :3], np.nan), valid


class PanopticMultiView(MultiViewDataset):
    """Single-person multi-view frames of CMU Panoptic sequences (sample dict: ``multiview``).

    Args:
        root: folder holding the sequence folders.
        sequences: sequence names, e.g. ``["171204_pose1", "171026_pose1"]``.
        cameras: HD camera names to use, in this order (default: every HD camera of the first
            sequence's calibration, sorted); every sequence must have them.
        unit: "cm" (Panoptic's, default) or "mm": the unit of keypoints, pelvis and
            ``proj_matrices``. Returned crop ``cameras`` are in mm either way.
        every_nth_frame: keep frames whose number is a multiple of it.
        min_confidence: joints at or below this confidence are invalid.
        scale_bbox: box side = scale x the extent of the projected valid joints (the joints are
            inside the body outline, so a margin is needed; default 1.3).
        min_views: frames with fewer views whose box overlaps the image are left out.
        ignore_distortion: treat the images as pinhole (the paper's choice), see module docstring.
        config, image_size, pixel_convention, augment, seed, missing_image, return_cameras,
        proj_dtype: as for ``Human36MMultiView``.

    Frames with no body or several bodies are skipped (``num_skipped_not_single``), so are
    frames whose pelvis is unknown (``num_skipped_no_pelvis``). Attributes for evaluation:
    ``actions`` and ``subjects`` (the sequence name per sample), ``frame_indices``.
    """

    def __init__(
        self,
        root,
        sequences: Sequence[str],
        *,
        cameras: Sequence[str] | None = None,
        unit: str = "cm",
        every_nth_frame: int = 1,
        min_confidence: float = 0.1,
        scale_bbox: float = 1.3,
        min_views: int = 1,
        ignore_distortion: bool = False,
        config=None,
        image_size=None,
        pixel_convention=None,
        augment: Augmentation | None = None,
        seed: int | None = None,
        missing_image: str = "mask",
        return_cameras: bool = False,
        proj_dtype: torch.dtype = torch.float32,
    ):
        super().__init__(
            config=config,
            image_size=image_size,
            pixel_convention=pixel_convention,
            scale_bbox=scale_bbox,
            augment=augment,
            seed=seed,
            missing_image=missing_image,
            return_cameras=return_cameras,
            proj_dtype=proj_dtype,
        )
        self.root = Path(os.fspath(root))
        if isinstance(sequences, str):
            sequences = [sequences]
        sequences = [str(s) for s in sequences]
        if not sequences:
            raise ValueError("sequences must name at least one sequence")
        if unit not in ("cm", "mm"):
            raise ValueError(f"unit must be 'cm' or 'mm', got {unit!r}")
        self.unit = unit
        for name, value in (("every_nth_frame", every_nth_frame), ("min_views", min_views)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        self.every_nth_frame = int(every_nth_frame)
        self.min_confidence = float(min_confidence)

        self._calibrations: dict[str, dict[str, Camera]] = {}
        for seq in sequences:
            calib = load_panoptic_calibration(self.root / seq / f"calibration_{seq}.json")
            if ignore_distortion:
                calib = {name: cam.undistorted() for name, cam in calib.items()}
            self._calibrations[seq] = calib
        if cameras is None:
            cameras = sorted(self._calibrations[sequences[0]])
            if not cameras:
                raise PanopticFormatError(f"{self.root / sequences[0]}: its calibration has no HD camera")
        self.camera_names = [str(c) for c in cameras]
        if not self.camera_names or len(set(self.camera_names)) != len(self.camera_names):
            raise ValueError(f"cameras must name distinct cameras, got {list(cameras)}")
        for seq, calib in self._calibrations.items():
            missing = [c for c in self.camera_names if c not in calib]
            if missing:
                raise PanopticFormatError(
                    f"{self.root / seq / f'calibration_{seq}.json'}: no HD camera(s) {missing}"
                )

        seqs, frames, poses19 = [], [], []
        self.num_skipped_not_single = 0
        for seq in sequences:
            folder = self.root / seq / POSE_FOLDER
            if not folder.is_dir():
                raise PanopticFormatError(f"{folder}: pose folder not found")
            for entry in sorted(folder.iterdir()):
                match = _POSE_FILE.match(entry.name)
                if match is None:
                    continue
                frame = int(match.group(1))
                if frame % self.every_nth_frame:
                    continue
                bodies = load_panoptic_bodies(entry)
                if len(bodies) != 1:
                    self.num_skipped_not_single += 1
                    continue
                seqs.append(seq)
                frames.append(frame)
                poses19.append(bodies[0])
        poses19 = np.array(poses19, dtype=np.float64).reshape(-1, 19, 4)
        keypoints, valid = coco17_from_panoptic(poses19, self.min_confidence)
        pelvis_ok = valid[:, COCO17_HIPS].all(axis=1)
        self.num_skipped_no_pelvis = int((~pelvis_ok).sum())

        # Boxes from the projected joints, for all frames at once per camera (mm world).
        boxes = np.full((len(frames), len(self.camera_names), 4), np.nan)
        for i, (seq, pose) in enumerate(zip(seqs, poses19)):
            ok = (pose[:, 3] > self.min_confidence) & np.isfinite(pose[:, :3]).all(axis=1)
            points_mm = pose[ok, :3] * MM_PER_CM
            for c, name in enumerate(self.camera_names):
                boxes[i, c] = self._box(self._calibrations[seq][name], points_mm)
        enough = np.isfinite(boxes).all(axis=2).sum(axis=1) >= min_views
        self.num_skipped_few_views = int((pelvis_ok & ~enough).sum())
        keep = np.flatnonzero(pelvis_ok & enough)

        self.subjects = [seqs[i] for i in keep]
        self.actions = list(self.subjects)
        self.frame_indices = np.array([frames[i] for i in keep], dtype=np.int64)
        scale = 1.0 if unit == "cm" else MM_PER_CM
        self._keypoints = keypoints[keep] * scale
        self._valid = valid[keep]
        self._boxes = boxes[keep]

    @staticmethod
    def _box(camera: Camera, points_mm: np.ndarray) -> np.ndarray:
        """Box around the pinhole projections of the points in front of the camera; NaN if none
        (fewer than 2 points in front, or a box that does not overlap the image)."""
        nan = np.full(4, np.nan)
        if len(points_mm) < 2:
            return nan
        front = camera.depth(points_mm) > 0
        if front.sum() < 2:
            return nan
        box = box_around_points(camera.project(points_mm[front], distort=False), scale=1.0, min_size=1.0)
        if box is None or box[2] <= 0 or box[3] <= 0 or box[0] >= camera.width or box[1] >= camera.height:
            return nan
        return box

    def __len__(self) -> int:
        return len(self.frame_indices)

    def _views(self, index: int) -> list[View]:
        seq, frame = self.subjects[index], int(self.frame_indices[index])
        views = []
        for c, name in enumerate(self.camera_names):
            box = self._boxes[index, c]
            views.append(
                View(
                    name=name,
                    camera=self._calibrations[seq][name],
                    path=panoptic_image_path(self.root, seq, name, frame),
                    box=box if np.isfinite(box).all() else None,
                )
            )
        return views

    def _target(self, index: int) -> dict:
        keypoints = self._keypoints[index]
        return {
            "keypoints_3d": keypoints,
            "keypoints_valid": self._valid[index],
            "pelvis": keypoints[list(COCO17_HIPS)].mean(axis=0),
            "pelvis_valid": True,  # frames without both hips were left out
            "subject": self.subjects[index],
            "action": self.actions[index],
            "frame_idx": int(self.frame_indices[index]),
            "translation_scale": 1.0 / MM_PER_CM if self.unit == "cm" else 1.0,
        }
