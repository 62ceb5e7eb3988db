"""What the multi-view datasets share: the input specification, view rendering, the sample dict
and ``collate_multiview``.

A sample (one multi-view frame) is a dict:

- ``images``: (V, 3, H, W) float32, crops normalised for the model (``InputSpec``); zeros for
  masked views.
- ``proj_matrices``: (V, 3, 4) projection matrices of the crops (world -> crop pixels), float32
  by default (``proj_dtype``), in the dataset's world unit. A masked view gets the matrix of its
  whole frame (finite, so that no model sees NaN for a view it ignores).
- ``view_mask``: (V,) bool, False for a missing view (no box, or image file missing).
- ``keypoints_3d``: (J, 3) float32 world coordinates; 0 where not valid.
- ``keypoints_valid``: (J,) bool.
- ``pelvis``: (3,) float32 (cube centre for the volumetric model), ``pelvis_valid``: () bool.
- ``cube_rotation``: () float32 radians (0 unless the augmentation draws one).
- ``subject``, ``action``: str; ``frame_idx``, ``index``: int; ``camera_names``: list of V str.
- ``cameras``: list of V crop ``Camera`` objects (pinhole), only with ``return_cameras``.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from ..camera import Camera
from ..models.presets import ModelConfig, get_config
from ..pipeline.preprocess import crop_view, full_image_box, normalize_patches, square_box
from .augment import Augmentation

__all__ = [
    "InputSpec",
    "MissingImageError",
    "MultiViewDataset",
    "View",
    "collate_multiview",
]

MISSING_IMAGE_MODES = ("mask", "error")


class MissingImageError(FileNotFoundError):
    """An image file a sample needs does not exist (with ``missing_image="error"``, or no view left)."""


@dataclass(frozen=True)
class InputSpec:
    """How crops are made and normalised for a model: from a ``ModelConfig`` or given directly.

    ``mean``/``std`` apply position by position to the channels in ``channel_order`` (the paper
    presets: BGR with the ImageNet RGB statistics, unswapped, as their checkpoints were trained).
    """

    image_size: tuple[int, int] = (384, 384)  # (H, W)
    pixel_convention: str = "published"
    channel_order: str = "BGR"
    mean: tuple[float, float, float] = (0.485, 0.456, 0.406)
    std: tuple[float, float, float] = (0.229, 0.224, 0.225)
    max_value: float = 255.0

    def __post_init__(self):
        size = tuple(self.image_size)
        if len(size) != 2 or any(isinstance(s, bool) or int(s) != s or s <= 0 for s in size):
            raise ValueError(f"image_size must be (H, W) positive integers, got {self.image_size!r}")
        object.__setattr__(self, "image_size", (int(size[0]), int(size[1])))
        if self.pixel_convention not in ("exact", "published"):
            raise ValueError(
                f"pixel_convention must be 'exact' or 'published', got {self.pixel_convention!r}"
            )
        if str(self.channel_order).upper() not in ("RGB", "BGR"):
            raise ValueError(f"channel_order must be 'RGB' or 'BGR', got {self.channel_order!r}")
        object.__setattr__(self, "channel_order", str(self.channel_order).upper())
        for name in ("mean", "std"):
            values = tuple(float(v) for v in getattr(self, name))
            if len(values) != 3:
                raise ValueError(f"{name} must have 3 values, got {getattr(self, name)!r}")
            object.__setattr__(self, name, values)
        if min(self.std) <= 0 or self.max_value <= 0:
            raise ValueError(
                f"std and max_value must be positive, got std={self.std}, max_value={self.max_value}"
            )

    @classmethod
    def from_config(cls, config: ModelConfig | str) -> InputSpec:
        if isinstance(config, str):
            config = get_config(config)
        if not isinstance(config, ModelConfig):
            raise TypeError(f"config must be a ModelConfig or a preset name, got {type(config).__name__}")
        return cls(
            image_size=config.image_size,
            pixel_convention=config.pixel_convention,
            channel_order=config.input_channel_order,
            mean=config.input_mean,
            std=config.input_std,
            max_value=config.input_max_value,
        )

    @classmethod
    def resolve(cls, config=None, image_size=None, pixel_convention=None) -> InputSpec:
        """The spec of ``config`` (default: the paper preset's), with ``image_size`` /
        ``pixel_convention`` overriding it when given."""
        spec = cls() if config is None else cls.from_config(config)
        changes: dict[str, Any] = {}
        if image_size is not None:
            changes["image_size"] = tuple(image_size)
        if pixel_convention is not None:
            changes["pixel_convention"] = pixel_convention
        return dataclasses.replace(spec, **changes) if changes else spec


@dataclass(frozen=True)
class View:
    """One camera of one frame, before rendering.

    ``camera`` holds the calibration; when ``size_from_image`` its width/height are replaced by
    the image's (formats that store no image size), else the image must have that size.
    ``box`` is (left, top, right, bottom) in the pinhole image plane, or None: view missing.
    """

    name: str
    camera: Camera
    path: Path
    box: np.ndarray | None
    size_from_image: bool = False


def _check_choice(value, choices, name: str):
    if value not in choices:
        raise ValueError(f"{name} must be one of {choices}, got {value!r}")
    return value


class MultiViewDataset(Dataset):
    """Base of the multi-view datasets: reading, augmentation, cropping and the sample dict.

    Subclasses provide ``__len__``, ``_views(index)`` (list of ``View``) and ``_target(index)``
    (dict with ``keypoints_3d`` (J, 3) float (NaN = unknown), ``keypoints_valid``, ``pelvis``,
    ``pelvis_valid``, ``subject``, ``action``, ``frame_idx``, optional ``translation_scale``: cameras
    are in mm, a world in another unit u needs their translations x 1 / (mm per u)).

    Randomness: with ``seed`` given, sample ``i`` of epoch ``e`` (``set_epoch``) draws from
    ``np.random.default_rng([seed, e, i])``: reproducible, independent of data loader workers
    and of the order samples are read; without it each read draws fresh OS entropy.
    """

    def __init__(
        self,
        *,
        config=None,
        image_size=None,
        pixel_convention=None,
        scale_bbox: float = 1.0,
        augment: Augmentation | None = None,
        seed: int | None = None,
        missing_image: str = "mask",
        return_cameras: bool = False,
        proj_dtype: torch.dtype = torch.float32,
    ):
        self.spec = InputSpec.resolve(config, image_size, pixel_convention)
        if not (isinstance(scale_bbox, (int, float)) and scale_bbox > 0):
            raise ValueError(f"scale_bbox must be a positive number, got {scale_bbox!r}")
        self.scale_bbox = float(scale_bbox)
        if augment is not None and not isinstance(augment, Augmentation):
            raise TypeError(f"augment must be an Augmentation or None, got {type(augment).__name__}")
        self.augment = augment
        if seed is not None and (
            isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0
        ):
            raise ValueError(f"seed must be a non-negative integer or None, got {seed!r}")
        self.seed = None if seed is None else int(seed)
        self.epoch = 0
        self.missing_image = _check_choice(missing_image, MISSING_IMAGE_MODES, "missing_image")
        self.return_cameras = bool(return_cameras)
        if proj_dtype not in (torch.float32, torch.float64):
            raise ValueError(f"proj_dtype must be torch.float32 or torch.float64, got {proj_dtype!r}")
        self.proj_dtype = proj_dtype

    # --- subclass interface ----------------------------------------------------------------
    def _views(self, index: int) -> list[View]:
        raise NotImplementedError

    def _target(self, index: int) -> dict:
        raise NotImplementedError

    # --- randomness ------------------------------------------------------------------------
    def set_epoch(self, epoch: int) -> None:
        """Change the augmentation stream (call once per epoch, as with a DistributedSampler)."""
        self.epoch = int(epoch)

    def sample_rng(self, index: int) -> np.random.Generator:
        if self.seed is None:
            return np.random.default_rng()
        return np.random.default_rng([self.seed, self.epoch, int(index)])

    # --- reading ---------------------------------------------------------------------------
    def _read_image(self, path: Path) -> np.ndarray | None:
        """BGR uint8 image, or None when the file is missing and missing images are masked."""
        if not path.is_file():
            if self.missing_image == "error":
                raise MissingImageError(f"{path}: image file not found")
            return None
        image = cv2.imread(os.fspath(path), cv2.IMREAD_COLOR)
        if image is None:
            # A file that exists but does not decode is a damaged dataset, never silently masked.
            raise ValueError(f"{path}: cannot decode the image file (damaged or not an image)")
        return image

    @staticmethod
    def _camera_for(view: View, image: np.ndarray | None) -> Camera:
        camera = view.camera
        if image is None:
            return camera
        h, w = image.shape[:2]
        if view.size_from_image:
            return camera if (camera.width, camera.height) == (w, h) else camera.replace(width=w, height=h)
        if (camera.width, camera.height) != (w, h):
            raise ValueError(
                f"{view.path}: image is {w}x{h} but camera {view.name!r} is calibrated for "
                f"{camera.width}x{camera.height}"
            )
        return camera

    # --- the sample ------------------------------------------------------------------------
    def __getitem__(self, index: int) -> dict:
        if not -len(self) <= index < len(self):
            raise IndexError(f"index {index} out of range for a dataset of {len(self)} samples")
        index = int(index) % len(self)
        rng = self.sample_rng(index)
        views = self._views(index)
        target = self._target(index)

        draw = None
        if self.augment is not None:
            # The subset is drawn among views that have a box: a missing view teaches nothing.
            available = [i for i, v in enumerate(views) if v.box is not None]
            draw = self.augment.draw(len(available), rng)
            views = [views[available[i]] for i in draw.views] if self.augment.random_views else views
        H, W = self.spec.image_size
        patches = np.zeros((len(views), H, W, 3), dtype=np.uint8)
        mask = np.zeros(len(views), dtype=bool)
        crop_cameras: list[Camera] = []
        missing: list[str] = []
        # ``draw`` holds one box treatment per view that has a box, in view order.
        treatment = iter(range(len(views)))
        for k, view in enumerate(views):
            j = next(treatment) if view.box is not None else None
            image = self._read_image(view.path) if view.box is not None else None
            camera = self._camera_for(view, image)
            if image is None:
                if view.box is not None:
                    missing.append(str(view.path))
                # A masked view still gets a finite camera: its whole frame at the crop size,
                # rendered from a blank frame so that the camera follows crop_view's rules.
                blank = np.zeros((camera.height, camera.width, 3), np.uint8)
                _, crop_camera = crop_view(
                    blank, camera.undistorted(), full_image_box(camera), (H, W), self.spec.pixel_convention
                )
                crop_cameras.append(crop_camera)
                continue
            box = square_box(view.box, scale=self.scale_bbox)
            if draw is not None and j < len(draw.whole_frame):
                box = self.augment.box(box, camera, bool(draw.whole_frame[j]), bool(draw.jitter[j]), draw.rng)
            patch, crop_camera = crop_view(image, camera, box, (H, W), self.spec.pixel_convention)
            patches[k] = patch
            mask[k] = True
            crop_cameras.append(crop_camera)
        if not mask.any():
            where = f"{target['subject']} {target['action']} frame {target['frame_idx']}"
            raise MissingImageError(
                f"sample {index} ({where}) has no view left: image files missing: "
                f"{missing if missing else 'none (no view has a box)'}"
            )

        images = normalize_patches(
            patches,
            "bgr",
            self.spec.channel_order.lower(),
            self.spec.mean,
            self.spec.std,
            max_value=self.spec.max_value,
        )
        images[~torch.from_numpy(mask)] = 0.0
        proj = np.stack([c.projection_matrix for c in crop_cameras])
        scale = target.get("translation_scale", 1.0)
        if scale != 1.0:
            # Cameras are in mm; a world in another unit scales only the translation column
            # (x_pix ~ K (R X + t) is homogeneous in (X, t)).
            proj = proj.copy()
            proj[:, :, 3] *= scale
        keypoints = np.asarray(target["keypoints_3d"], dtype=np.float64)
        valid = np.asarray(target["keypoints_valid"], dtype=bool) & np.isfinite(keypoints).all(axis=-1)
        pelvis = np.asarray(target["pelvis"], dtype=np.float64)
        pelvis_valid = bool(target["pelvis_valid"]) and bool(np.isfinite(pelvis).all())
        sample = {
            "images": images,
            "proj_matrices": torch.from_numpy(proj).to(self.proj_dtype),
            "view_mask": torch.from_numpy(mask),
            "keypoints_3d": torch.from_numpy(np.where(valid[:, None], keypoints, 0.0)).float(),
            "keypoints_valid": torch.from_numpy(valid),
            "pelvis": torch.from_numpy(np.where(pelvis_valid, pelvis, 0.0)).float(),
            "pelvis_valid": torch.tensor(pelvis_valid),
            "cube_rotation": torch.tensor(
                draw.cube_rotation if draw is not None else 0.0, dtype=torch.float32
            ),
            "subject": target["subject"],
            "action": target["action"],
            "frame_idx": int(target["frame_idx"]),
            "index": index,
            "camera_names": [v.name for v in views],
        }
        if self.return_cameras:
            sample["cameras"] = crop_cameras
        return sample


_STACKED = ("keypoints_3d", "keypoints_valid", "pelvis", "pelvis_valid", "cube_rotation")
_LISTED = ("subject", "action", "camera_names", "cameras")


def collate_multiview(batch: Sequence[dict]) -> dict:
    """Batch samples with possibly different view counts: pad to the largest V and mask.

    Padded views have zero images, ``view_mask`` False and repeat the sample's first projection
    matrix (finite). Returns ``images`` (B, V, 3, H, W), ``proj_matrices`` (B, V, 3, 4),
    ``view_mask`` (B, V), the per-frame tensors stacked (B, ...), ``frame_idx`` / ``index`` as
    int64 tensors (B,), and the strings, ``camera_names`` and ``cameras`` as lists (padded
    ``camera_names`` entries are "").
    """
    if not batch:
        raise ValueError("collate_multiview: empty batch")
    num_views = [s["images"].shape[0] for s in batch]
    V = max(num_views)
    images, projs, masks = [], [], []
    for s, n in zip(batch, num_views):
        pad = V - n
        img, proj, mask = s["images"], s["proj_matrices"], s["view_mask"]
        if pad:
            img = torch.cat([img, img.new_zeros((pad,) + tuple(img.shape[1:]))])
            proj = torch.cat([proj, proj[:1].expand(pad, 3, 4)])
            mask = torch.cat([mask, mask.new_zeros(pad)])
        images.append(img)
        projs.append(proj)
        masks.append(mask)
    out = {
        "images": torch.stack(images),
        "proj_matrices": torch.stack(projs),
        "view_mask": torch.stack(masks),
        "frame_idx": torch.tensor([s["frame_idx"] for s in batch], dtype=torch.int64),
        "index": torch.tensor([s["index"] for s in batch], dtype=torch.int64),
    }
    for key in _STACKED:
        out[key] = torch.stack([s[key] for s in batch])
    for key in _LISTED:
        if key in batch[0]:
            values = [list(s[key]) if isinstance(s[key], list) else s[key] for s in batch]
            if key == "camera_names":
                values = [v + [""] * (V - len(v)) for v in values]
            out[key] = values
    return out
