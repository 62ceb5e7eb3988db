"""Human3.6M multi-view frames in the format prepared for the published implementation.

See ``h36m_format`` for the files and ``multiview`` for the sample dict. Per sample the square
ground-truth box of each view is cropped and resized to the model's input size, and the crop's
projection matrix is returned with it (K's principal point shifted by the box corner, then
scaled by the size ratio under the model's pixel convention), as the paper's pipeline does.

Images: ``undistorted=True`` reads ``imageSequence-undistorted`` (already undistorted with the
same K: the cameras' distortion is ignored); ``undistorted=False`` reads the raw
``imageSequence`` and undistorts while cropping (one ``cv2.remap`` through the camera model in
``crop_view``). Boxes are taken to be in the undistorted image plane in both cases (Human3.6M's
distortion moves a box by a few pixels at most).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch

from ..camera import H36M_IMAGE_SIZES, Camera
from ..skeleton import PELVIS
from . import h36m_format as fmt
from .augment import Augmentation
from .multiview import MultiViewDataset, View, collate_multiview

__all__ = ["H36M_TEST_SUBJECTS", "H36M_TRAIN_SUBJECTS", "Human36MMultiView", "collate_multiview"]

H36M_TRAIN_SUBJECTS = ("S1", "S5", "S6", "S7", "S8")
H36M_TEST_SUBJECTS = ("S9", "S11")


class Human36MMultiView(MultiViewDataset):
    """Multi-view frames of Human3.6M (or of data written in its format, e.g. by ``lt-synth``).

    Args:
        root: folder holding ``<subject>/<action>/imageSequence[-undistorted]/<camera>/``.
        labels: path of the labels ``.npy`` file, or a labels dict (``h36m_format``).
        subjects: subjects to use (default: all in the labels), e.g. ``H36M_TRAIN_SUBJECTS``.
        config: ``ModelConfig`` or preset name giving image size, pixel convention and input
            normalisation (default: the paper preset's, 384x384, "published", BGR ImageNet).
        image_size, pixel_convention: override those of ``config``.
        undistorted: read the undistorted image folders (see the module docstring).
        every_nth_frame: keep rows whose ``frame_idx`` is a multiple of it (the paper evaluates
            every 5th frame); by frame number, so the choice does not depend on which rows exist.
        exclude_damaged: drop the trials with damaged ground truth (``DAMAGED_ACTIONS``).
        actions: trial names to keep (default: all).
        scale_bbox: the square box's side = scale x the longer side of the box (published 1.0).
        views: camera names (or indices into the labels' camera_names) to use, in this order.
        min_views: rows with fewer views that have a box are left out (counted in
            ``num_skipped_few_views``); at least 1.
        augment, seed: training augmentation (``Augmentation``) and its seed (see
            ``MultiViewDataset``).
        missing_image: "mask" (default): a box whose image file is missing masks the view;
            "error": raise ``MissingImageError``. A sample left with no view raises either way.
        image_sizes: ``{camera_name: (width, height)}`` used for masked views whose image is
            not read (default: the Human3.6M sizes, else twice the principal point); views that
            are read take their size from the image (the format stores no image size).
        return_cameras: add the crop cameras to each sample.
        proj_dtype: dtype of ``proj_matrices`` (float32 default, or float64).

    Attributes for evaluation: ``actions``, ``subjects``, ``frame_indices`` (per sample index),
    ``damaged`` (bool array per sample), ``camera_names`` (the views used).
    """

    def __init__(
        self,
        root,
        labels,
        subjects: Sequence[str] | None = None,
        *,
        config=None,
        image_size=None,
        pixel_convention=None,
        undistorted: bool = True,
        every_nth_frame: int = 1,
        exclude_damaged: bool = False,
        actions: Sequence[str] | None = None,
        scale_bbox: float = 1.0,
        views: Sequence[str | int] | None = None,
        min_views: int = 1,
        augment: Augmentation | None = None,
        seed: int | None = None,
        missing_image: str = "mask",
        image_sizes: Mapping[str, tuple[int, int]] | None = None,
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
        if not self.root.is_dir():
            raise FileNotFoundError(f"{self.root}: Human3.6M image root folder not found")
        if isinstance(labels, Mapping):
            self.labels_source = "labels dict"
            self.labels = fmt.validate_labels(labels, self.labels_source)
        else:
            self.labels_source = os.fspath(labels)
            self.labels = fmt.load_labels(labels)
        self.undistorted = bool(undistorted)
        for name, value in (("every_nth_frame", every_nth_frame), ("min_views", min_views)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        self.every_nth_frame = int(every_nth_frame)

        lab = self.labels
        all_subjects, all_cameras, all_actions = (
            lab["subject_names"],
            lab["camera_names"],
            lab["action_names"],
        )
        subjects = list(all_subjects) if subjects is None else [str(s) for s in subjects]
        unknown = [s for s in subjects if s not in all_subjects]
        if unknown:
            raise ValueError(
                f"{self.labels_source}: subjects {unknown} are not in its subject_names {all_subjects}"
            )
        if actions is not None:
            actions = [str(a) for a in actions]
            unknown = [a for a in actions if a not in all_actions]
            if unknown:
                raise ValueError(f"{self.labels_source}: actions {unknown} are not in its action_names")
        self.view_indices = self._resolve_views(views, all_cameras)
        self.camera_names = [all_cameras[i] for i in self.view_indices]

        table = lab["table"]
        keep = np.isin(table["subject_idx"], [all_subjects.index(s) for s in subjects])
        keep &= table["frame_idx"].astype(np.int64) % self.every_nth_frame == 0
        if actions is not None:
            keep &= np.isin(table["action_idx"], [all_actions.index(a) for a in actions])
        damaged = np.zeros(len(table), dtype=bool)
        for subject, trials in fmt.DAMAGED_ACTIONS.items():
            if subject in all_subjects:
                trial_idx = [all_actions.index(a) for a in trials if a in all_actions]
                of_subject = table["subject_idx"] == all_subjects.index(subject)
                damaged |= of_subject & np.isin(table["action_idx"], trial_idx)
        if exclude_damaged:
            keep &= ~damaged
        boxes = table["bbox_by_camera_tlbr"][:, self.view_indices]
        enough = (~fmt.bbox_missing(boxes)).sum(axis=1) >= min_views
        self.num_skipped_few_views = int((keep & ~enough).sum())
        keep &= enough
        self._rows = np.flatnonzero(keep)

        self.subjects = [all_subjects[i] for i in table["subject_idx"][self._rows]]
        self.actions = [all_actions[i] for i in table["action_idx"][self._rows]]
        self.frame_indices = table["frame_idx"][self._rows].astype(np.int64)
        self.damaged = damaged[self._rows]
        self._cameras = self._build_cameras(image_sizes)

    @staticmethod
    def _resolve_views(views, all_cameras: list[str]) -> list[int]:
        if views is None:
            return list(range(len(all_cameras)))
        if isinstance(views, (str, int)):
            views = [views]
        out = []
        for v in views:
            if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
                if not 0 <= v < len(all_cameras):
                    raise ValueError(f"views: camera index {v} out of range for {len(all_cameras)} cameras")
                out.append(int(v))
            elif str(v) in all_cameras:
                out.append(all_cameras.index(str(v)))
            else:
                raise ValueError(f"views: camera {v!r} is not one of {all_cameras}")
        if not out or len(set(out)) != len(out):
            raise ValueError(f"views must name distinct cameras, got {list(views)}")
        return out

    def _build_cameras(self, image_sizes) -> dict[tuple[int, int], Camera]:
        """Cameras per (subject index, camera index) for the subjects in use."""
        sizes = {
            str(k): tuple(v) for k, v in (H36M_IMAGE_SIZES if image_sizes is None else image_sizes).items()
        }
        lab = self.labels
        cams: dict[tuple[int, int], Camera] = {}
        for s in {lab["subject_names"].index(name) for name in self.subjects}:
            for c in self.view_indices:
                rec = lab["cameras"][s, c]
                name = lab["camera_names"][c]
                K = rec["K"].astype(np.float64)
                # Only used until an image is read (masked views): the principal point is near the
                # image centre for these cameras.
                width, height = sizes.get(name, (max(1, round(2 * K[0, 2])), max(1, round(2 * K[1, 2]))))
                dist = np.zeros(0) if self.undistorted else rec["dist"].astype(np.float64)
                try:
                    cams[s, c] = Camera(
                        name=name,
                        K=K,
                        R=rec["R"].astype(np.float64),
                        t=rec["t"].reshape(3),
                        dist=dist,
                        distortion_model="none" if self.undistorted else "plumb_bob",
                        width=width,
                        height=height,
                        unit="mm",
                    )
                except ValueError as exc:
                    raise ValueError(
                        f"{self.labels_source}: cameras[{s}, {c}] ({lab['subject_names'][s]}, {name}): {exc}"
                    ) from None
        return cams

    def __len__(self) -> int:
        return len(self._rows)

    def _views(self, index: int) -> list[View]:
        row = self.labels["table"][self._rows[index]]
        s, a, f = int(row["subject_idx"]), int(row["action_idx"]), int(row["frame_idx"])
        subject, action = self.labels["subject_names"][s], self.labels["action_names"][a]
        views = []
        for c in self.view_indices:
            name = self.labels["camera_names"][c]
            top, left, bottom, right = (int(v) for v in row["bbox_by_camera_tlbr"][c])
            box = (
                None
                if (top, left, bottom, right) == (0, 0, 0, 0)
                else np.array([left, top, right, bottom], float)
            )
            path = fmt.image_path(self.root, subject, action, name, f, undistorted=self.undistorted)
            views.append(
                View(name=name, camera=self._cameras[s, c], path=path, box=box, size_from_image=True)
            )
        return views

    def _target(self, index: int) -> dict:
        row = self.labels["table"][self._rows[index]]
        keypoints = row["keypoints"].astype(np.float64)
        valid = np.isfinite(keypoints).all(axis=-1)
        return {
            "keypoints_3d": keypoints,
            "keypoints_valid": valid,
            "pelvis": keypoints[PELVIS],
            "pelvis_valid": bool(valid[PELVIS]),
            "subject": self.subjects[index],
            "action": self.actions[index],
            "frame_idx": int(self.frame_indices[index]),
        }
