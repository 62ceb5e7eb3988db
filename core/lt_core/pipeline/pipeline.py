"""The inference pipeline: N images + N cameras -> one 3D skeleton. The one entry point that the
ROS node, the bag tools and the evaluation call.

Per frame:
1. Person boxes per view: given by the caller, else the previous frame's 3D result reprojected
   into each camera (with a margin) while tracking is trustworthy, else a *coarse pass*: the
   whole image (letterboxed square) goes through the same backbone and each view's box is drawn
   around that view's 2D joints. The coarse pass costs one extra backbone pass, only on frames
   where tracking is lost.
2. Crop + resize (+ undistortion, one remap) of every usable view to the model's input size; the
   cameras are updated to the crops.
3. One batched model call over all views (under ``torch.inference_mode()``, bf16 autocast where
   the precision says so: ``"auto"`` picks bf16 only where the device computes it natively, see
   :mod:`lt_core.precision`). While tracking, the previous frame's pelvis goes to the model: the
   volumetric model centres its cube on it, the others ignore it; without it the volumetric model
   triangulates the centre from its own heatmaps (same backbone pass).
4. Per-joint confidence from multi-view agreement: for each joint, the mean over used views of
   exp(-e^2 / (2 sigma^2)), e being the distance (pixels of the original image) between the
   reprojected 3D joint and that view's 2D detection, sigma a fraction of the view's box size.
   This is method independent, so RANSAC, algebraic and volumetric results read the same way.
5. Plausibility (:mod:`lt_core.pipeline.plausibility`): a joint stays valid only inside the
   capture volume, in front of and agreeing with at least two of its views, and with human bone
   lengths; what was removed is counted by reason in ``PoseResult.rejected``.

Missing views (``None`` images), views without a camera (``None``), images whose size does not
match their camera, and cameras that cannot see the person are excluded and reported per view as a
:class:`ViewStatus`, so callers pass all N views and get all N back; fewer than ``min_views``
usable views gives an all-invalid result with a reason, never an exception.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..camera import MAX_ENCODER_CROP_PX, Camera, check_camera_list, pad_to_camera
from ..models import build_model, fuse_batch_norms, get_config, load_weights
from ..models.weights import default_weights_path
from ..precision import PRECISIONS, autocast, precision_warning, resolve_precision
from ..skeleton import JOINT_NAMES, PELVIS
from ..units import convert
from .blazepose import LANDMARK_INPUT_SIZE, SubjectFinder, crop_patch, patch_to_pinhole, roi_box, rois_from_3d
from .plausibility import PlausibilityLimits, capture_volume, check_plausibility, view_support
from .preprocess import (
    as_three_channel_uint8,
    box_around_points,
    boxes_from_3d,
    crop_view,
    full_image_box,
    normalize_patches,
    square_box,
)
from .status import ViewStatus

WEIGHTS_SHIPPED = "shipped"  # PipelineConfig.weights: the preset's weights, found without a path
# PosePipeline.input_reduction: a reduced image keeps this many times the landmark model's input
# side across the tracked crop, and is reduced at most this much (what JPEG decoders offer).
REDUCTION_MARGIN = 1.25
MAX_INPUT_REDUCTION = 8


@dataclass
class PipelineConfig:
    """Settings of :class:`PosePipeline` (``config/pipeline/*.yaml`` hold named sets of them)."""

    model: str = "live_vol_softmax"
    model_overrides: dict = field(default_factory=dict)
    # A file; "shipped": the preset's weights shipped with lt_core (or built in: BlazePose's);
    # None: randomly initialised (for timing and tests only).
    weights: str | None = None
    device: str = "cpu"
    # "auto": bf16 autocast where the device computes bf16 natively, else fp32 (lt_core.precision).
    precision: str = "auto"
    min_views: int = 2
    # Images up to this many pixels narrower / shorter than their calibration are taken as the
    # calibrated frame cropped on the right / bottom (video encoders do) and padded back with
    # black (lt_core.camera.encoder_crop_padding); 0: any size mismatch is bad_calibration.
    max_pad_px: int = MAX_ENCODER_CROP_PX
    box_margin: float = 1.25  # box side = margin x the extent of the reprojected joints
    min_box_size: float = 32.0  # pixels of the original image
    coarse_pass: bool = True  # find the person in whole frames when no box is known
    track: bool = True  # boxes and cube centre from the previous frame's result
    min_tracked_joints: int = 12  # valid joints needed to keep tracking
    min_tracked_confidence: float = 0.3  # mean joint confidence needed to keep tracking
    agreement_sigma: float = 0.05  # sigma of the confidence term, as a fraction of the box side
    min_joint_confidence: float = 0.05  # joints below this are reported invalid
    # Geometric plausibility (lt_core.pipeline.plausibility): a joint is valid only inside the
    # capture volume, supported by min(2, views) views and with human bone lengths.
    plausibility: bool = True
    capture_volume_m: list[float] | None = None  # (xmin, ymin, zmin, xmax, ymax, zmax), world, m
    capture_margin_m: float = 10.0  # else the camera centres' box enlarged by this, m
    max_reprojection: float = 0.25  # a view supports a joint within this fraction of its box side
    bone_tolerance: float = 1.6  # factor a bone may be off the person's scale ...
    bone_slack_m: float = 0.08  # ... plus this, m
    max_threads: int | None = None  # torch intra-op threads (None: leave torch's default)

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> PipelineConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown pipeline setting(s) {unknown}; valid: {sorted(known)}")
        cfg = cls(**dict(values))
        cfg.validate()
        return cfg

    @classmethod
    def from_yaml(cls, path: str | Path) -> PipelineConfig:
        import yaml

        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"pipeline config {path} does not exist")
        try:
            values = yaml.safe_load(path.read_text()) or {}
        except yaml.YAMLError as exc:
            raise ValueError(f"pipeline config {path} is not valid YAML: {exc}") from exc
        if not isinstance(values, dict):
            raise ValueError(f"pipeline config {path} must be a mapping, got {type(values).__name__}")
        try:
            return cls.from_mapping(values)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"pipeline config {path}: {exc}") from exc

    def validate(self) -> None:
        if self.precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {PRECISIONS}, got {self.precision!r}")
        if self.min_views < 1:
            raise ValueError(f"min_views must be >= 1, got {self.min_views}")
        if isinstance(self.max_pad_px, bool) or not isinstance(self.max_pad_px, int) or self.max_pad_px < 0:
            raise ValueError(f"max_pad_px must be an integer >= 0, got {self.max_pad_px!r}")
        if self.box_margin < 1.0:
            raise ValueError(f"box_margin must be >= 1, got {self.box_margin}")
        if not 0.0 < self.agreement_sigma:
            raise ValueError(f"agreement_sigma must be > 0, got {self.agreement_sigma}")
        self.plausibility_limits.validate()
        get_config(self.model, **self.model_overrides)  # unknown preset or field -> ValueError

    @property
    def plausibility_limits(self) -> PlausibilityLimits:
        volume = self.capture_volume_m
        return PlausibilityLimits(
            capture_volume_m=tuple(volume) if volume is not None else None,
            capture_margin_m=self.capture_margin_m,
            max_reprojection=self.max_reprojection,
            bone_tolerance=self.bone_tolerance,
            bone_slack_m=self.bone_slack_m,
        )


@dataclass
class PoseResult:
    """One frame's 3D pose. Arrays are numpy; world coordinates in ``unit``."""

    keypoints_3d: np.ndarray  # (J, 3), NaN where invalid
    confidences: np.ndarray  # (J,) in [0, 1]
    valid: np.ndarray  # (J,) bool
    keypoints_2d: np.ndarray  # (N, J, 2) per input view, original (raw) image pixels; NaN if unused
    view_used: np.ndarray  # (N,) bool, per input view
    view_status: list[ViewStatus]  # (N,) per input view
    reprojection_errors: np.ndarray  # (N,) mean pixels over valid joints; NaN if unused
    boxes: np.ndarray  # (N, 4) pinhole-plane boxes used (left, top, right, bottom); NaN if none
    box_source: str  # "given" | "tracking" | "coarse"
    method: str
    model: str
    unit: str
    joint_names: tuple[str, ...] = JOINT_NAMES
    timings_ms: dict = field(default_factory=dict)
    reason: str = ""  # why the result is invalid, when it is
    # Joints the plausibility rules made invalid, by reason (plausibility.REJECTION_REASONS).
    rejected: dict = field(default_factory=dict)

    @property
    def is_valid(self) -> bool:
        return bool(self.valid.any())

    @property
    def num_views_used(self) -> int:
        return int(self.view_used.sum())


class PosePipeline:
    """Stateful (tracking) multi-view 3D pose estimation over a fixed camera set.

    ``precision`` is the resolved precision the model runs in ("fp32" or "bf16"): the config's
    ``"auto"`` is decided once here, for ``device``. Forcing "bf16" where it is emulated works but
    warns (it can be many times slower than fp32).
    """

    def __init__(self, config: PipelineConfig | None = None, model: torch.nn.Module | None = None):
        self.config = config or PipelineConfig()
        self.config.validate()
        if self.config.max_threads:
            torch.set_num_threads(self.config.max_threads)
        self.model_config = get_config(self.config.model, **self.config.model_overrides)
        self.device = torch.device(self.config.device)
        self.precision = resolve_precision(
            self.config.precision, self.device, bf16_accurate=self.model_config.bf16_accurate
        )
        warning = precision_warning(self.config.precision, self.device)
        if warning:
            warnings.warn(warning, RuntimeWarning, stacklevel=2)
        weights = self.config.weights
        if weights == WEIGHTS_SHIPPED:
            weights = None if self.model_config.builtin_weights else default_weights_path(self.config.model)
        elif weights and self.model_config.builtin_weights:
            raise ValueError(
                f"preset {self.config.model!r} comes with its trained weights (BlazePose's): "
                f"weights must be empty or {WEIGHTS_SHIPPED!r}, got {weights!r}"
            )
        if model is None:
            model = build_model(self.config.model, **self.config.model_overrides)
            if weights:
                load_weights(model, weights, map_location=self.device)
            # Inference only from here on: batch norms folded into the convolutions.
            model = fuse_batch_norms(model)
        self.model = model.to(self.device).eval()
        # Real-image presets find people with BlazePose's detector and crop them rotated upright;
        # the renderer-trained ones with a coarse pass of their own backbone and axis-aligned boxes.
        self._finder = (
            SubjectFinder(self._landmarks_2d, self.device)
            if self.model_config.backbone == "blazepose"
            else None
        )
        self._previous: PoseResult | None = None

    # -- state -----------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the previous frame (tracking lost, bag looped, cameras changed)."""
        self._previous = None

    @property
    def tracking(self) -> bool:
        return self._trusted(self._previous)

    def input_reduction(self, cameras: Sequence[Camera | None]) -> list[int]:
        """Per view, the factor (1, 2, 4 or 8) by which the next image may be smaller than its
        camera without losing what the model reads, for decoders that reduce as they decode (JPEG:
        about half the decoding time at 1/4, see the node's ``bench_decode --reductions``, and no
        resize of the crop's window after it). Give ``process`` the reduced image with
        ``camera.reduced(factor)``.

        Only while tracking with the BlazePose 2D stage: the crop about to be read, from the
        tracked skeleton as ``process`` will place it, keeps at least ``REDUCTION_MARGIN`` times
        the landmark model's input side in reduced pixels (the skeleton moves between frames;
        the crop is resampled to that side anyway). 1 elsewhere: the detector and the other
        presets' crops read full images. May be called from another thread than ``process``.
        """
        previous = self._previous  # one read: process() may replace it meanwhile
        if self._finder is None or not self._trusted(previous):
            return [1] * len(cameras)
        cameras = self._in_model_unit(cameras)  # the tracked skeleton's unit (see process)
        rois = rois_from_3d(previous.keypoints_3d, self.model_config.pelvis_index, cameras)
        room = rois[:, 2] / (LANDMARK_INPUT_SIZE * REDUCTION_MARGIN)  # NaN: no crop in that view
        room = np.where(np.isfinite(room) & (room > 1.0), room, 1.0)
        factors = np.minimum(2.0 ** np.floor(np.log2(room)), MAX_INPUT_REDUCTION)
        return [int(f) for f in factors]

    def _in_model_unit(self, cameras: Sequence[Camera | None]) -> list[Camera | None]:
        unit = self.model_config.unit
        return [c if c is None or c.unit == unit else c.with_unit(unit) for c in cameras]

    def _trusted(self, result: PoseResult | None) -> bool:
        if result is None or not self.config.track:
            return False
        n_valid = int(result.valid.sum())
        if n_valid < self.config.min_tracked_joints:
            return False
        return float(result.confidences[result.valid].mean()) >= self.config.min_tracked_confidence

    # -- main entry --------------------------------------------------------------------------------
    def process(
        self,
        images: Sequence[np.ndarray | None],
        cameras: Sequence[Camera | None],
        boxes: Sequence[Sequence[float] | None] | None = None,
        color_order: str = "rgb",
    ) -> PoseResult:
        """Estimate the pose in one synchronised set.

        Args:
            images: N images, uint8 (H, W, 3) in ``color_order`` or (H, W) grey; None = missing.
            cameras: N cameras of those images (raw, with their distortion), world in one unit;
                None = no usable calibration for that view (reported ``bad_calibration``).
            boxes: optional N person boxes (left, top, right, bottom) in pinhole-plane pixels,
                squared about their centre (side = the longer side) as in training; None or an
                empty box: that view has no person.
        """
        t_start = time.perf_counter()
        timings: dict[str, float] = {}
        n = len(images)
        if len(cameras) != n:
            raise ValueError(f"got {n} images but {len(cameras)} cameras")
        if boxes is not None and len(boxes) != n:
            raise ValueError(f"got {n} images but {len(boxes)} boxes")
        known = [c for c in cameras if c is not None]
        model_unit = self.model_config.unit
        unit = check_camera_list(known)[0].unit if known else model_unit
        # The models' sizes (cube sides, bone lengths, margins) are in their own unit: the world
        # goes into it here, and the result comes back in the cameras' unit at the end.
        cameras = self._in_model_unit(cameras)

        status = [ViewStatus.OK] * n
        rgb: list[np.ndarray | None] = [None] * n
        for i, (image, camera) in enumerate(zip(images, cameras)):
            if image is None:
                status[i] = ViewStatus.MISSING
            elif camera is None:
                status[i] = ViewStatus.BAD_CALIBRATION
            else:
                try:
                    rgb[i] = pad_to_camera(as_three_channel_uint8(image), camera, self.config.max_pad_px)
                except ValueError:
                    status[i] = ViewStatus.BAD_IMAGE
                if rgb[i] is None and status[i] == ViewStatus.OK:
                    status[i] = ViewStatus.BAD_CALIBRATION  # the calibration is of another image size

        if self._finder is not None:
            view_rois, box_source = self._locate_rois(rgb, cameras, boxes, color_order, timings)
            view_boxes = roi_box(view_rois)
        else:
            view_rois = None
            view_boxes, box_source = self._locate_boxes(rgb, cameras, boxes, color_order, timings)

        for i in range(n):
            if status[i] == ViewStatus.OK and not np.isfinite(view_boxes[i]).all():
                status[i] = ViewStatus.NO_PERSON
        usable = [i for i in range(n) if status[i] == ViewStatus.OK]
        prior = None
        if box_source == "tracking" and self._previous is not None:
            prior = np.where(self._previous.valid[:, None], self._previous.keypoints_3d, np.nan)

        result = self._fine_pass(
            rgb, cameras, view_boxes, view_rois, usable, status, color_order, prior, model_unit, timings
        )
        result.box_source = box_source
        self._previous = result if self._trusted(result) else None  # tracked in the model's unit
        result.timings_ms["total"] = _ms(t_start)
        if unit != model_unit:
            result = replace(result, keypoints_3d=convert(result.keypoints_3d, model_unit, unit), unit=unit)
        return result

    # -- stages ------------------------------------------------------------------------------------
    def _locate_boxes(self, rgb, cameras, boxes, color_order, timings) -> tuple[np.ndarray, str]:
        """(N, 4) axis-aligned person boxes (pinhole plane) and where they came from."""
        n = len(rgb)
        view_boxes = np.full((n, 4), np.nan)
        if boxes is not None:
            box_source = "given"
            for i, b in enumerate(boxes):
                if b is not None and rgb[i] is not None:
                    # Square, as the networks were trained: a detector's tall box would otherwise
                    # be squeezed into the square crop.
                    try:
                        view_boxes[i] = square_box(b)
                    except (TypeError, ValueError):  # not 4 finite numbers, or empty: no_person
                        pass
        elif self._trusted(self._previous):
            box_source = "tracking"
            prev = self._previous
            view_boxes = boxes_from_3d(
                prev.keypoints_3d[prev.valid], cameras, self.config.box_margin, self.config.min_box_size
            )
        else:
            box_source = "coarse"
        if box_source == "coarse" and self.config.coarse_pass:
            t0 = time.perf_counter()
            view_boxes = self._coarse_boxes(rgb, cameras, color_order)
            timings["coarse_pass"] = _ms(t0)
        elif box_source == "coarse":
            for i in range(n):
                if rgb[i] is not None:
                    view_boxes[i] = full_image_box(cameras[i])
        return view_boxes, box_source

    def _locate_rois(self, rgb, cameras, boxes, color_order, timings) -> tuple[np.ndarray, str]:
        """(N, 4) rotated person crops (cx, cy, side, angle; pinhole plane) and their source: given
        boxes (upright), the previous skeleton (tracking), or detection + the cross-view choice."""
        n = len(rgb)
        rois = np.full((n, 4), np.nan)
        if boxes is not None:
            for i, b in enumerate(boxes):
                if b is not None and rgb[i] is not None:
                    try:
                        left, top, right, bottom = square_box(b)
                    except (TypeError, ValueError):  # not 4 finite numbers, or empty: no_person
                        continue
                    rois[i] = (0.5 * (left + right), 0.5 * (top + bottom), right - left, 0.0)
            return rois, "given"
        if self._trusted(self._previous):
            prev = self._previous
            present = [c if rgb[i] is not None else None for i, c in enumerate(cameras)]
            return rois_from_3d(prev.keypoints_3d, self.model_config.pelvis_index, present), "tracking"
        if not self.config.coarse_pass:
            return rois, "coarse"
        t0 = time.perf_counter()
        candidates = self._finder.detect(rgb, cameras, color_order)
        timings["detector"] = _ms(t0)
        t0 = time.perf_counter()
        rois = self._finder.choose(rgb, cameras, candidates, color_order, self._normalize)
        timings["subject_choice"] = _ms(t0)
        return rois, "coarse"

    def _normalize(self, patches: np.ndarray, color_order: str) -> torch.Tensor:
        """(V, H, W, 3) uint8 patches -> (V, 3, H, W) model input on the device."""
        cfg = self.model_config
        return normalize_patches(
            patches,
            color_order,
            cfg.input_channel_order.lower(),
            cfg.input_mean,
            cfg.input_std,
            self.device,
            max_value=cfg.input_max_value,
        )

    def _landmarks_2d(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The 2D stage alone (BlazePose presets): crops -> (keypoints, confidences)."""
        with torch.inference_mode(), autocast(self.precision, self.device):
            pose = self.model.detect_2d(images)
        return pose.keypoints_2d, pose.confidences

    def _run_model(self, patches: np.ndarray, proj: np.ndarray, color_order: str, pelvis=None, prior=None):
        images = self._normalize(patches, color_order)
        proj_t = torch.as_tensor(proj, dtype=torch.float32, device=self.device)[None]
        pelvis_t = None
        if pelvis is not None:
            pelvis_t = torch.as_tensor(pelvis, dtype=torch.float32, device=self.device)[None]
        extra = {}
        if prior is not None and getattr(self.model, "uses_prior", False):
            extra["prior"] = torch.as_tensor(prior, dtype=torch.float32, device=self.device)[None]
        with torch.inference_mode(), autocast(self.precision, self.device):
            return self.model(images[None], proj_t, pelvis=pelvis_t, **extra)

    def _crop_all(self, rgb, cameras, view_boxes, views, view_rois=None):
        """Crops of ``views`` (rotated ``view_rois`` when given, else the axis-aligned boxes)."""
        size = tuple(self.model_config.image_size)
        patches, patch_cameras = [], []
        for i in views:
            if view_rois is not None:
                patch, patch_cam = crop_patch(rgb[i], cameras[i], view_rois[i], size[0])
            else:
                patch, patch_cam = crop_view(
                    rgb[i], cameras[i], view_boxes[i], size, self.model_config.pixel_convention
                )
            patches.append(patch)
            patch_cameras.append(patch_cam)
        return np.stack(patches), patch_cameras

    def _coarse_boxes(self, rgb, cameras, color_order) -> np.ndarray:
        """Whole-frame pass: per view, a box around that view's 2D joints."""
        n = len(cameras)
        boxes = np.full((n, 4), np.nan)
        views = [i for i in range(n) if rgb[i] is not None]
        if not views:
            return boxes
        full_boxes = np.full((n, 4), np.nan)
        for i in views:
            full_boxes[i] = full_image_box(cameras[i])
        patches, patch_cams = self._crop_all(rgb, cameras, full_boxes, views)
        proj = np.stack([c.projection_matrix for c in patch_cams])
        out = self._run_model(patches, proj, color_order)
        kp2d = out.keypoints_2d[0].float().cpu().numpy()  # (V, J, 2) patch pixels
        for k, i in enumerate(views):
            pinhole = patch_to_pinhole(kp2d[k], patch_cams[k], cameras[i])
            box = box_around_points(pinhole, self.config.box_margin, self.config.min_box_size)
            if box is not None:
                boxes[i] = box
        return boxes

    def _fine_pass(
        self, rgb, cameras, view_boxes, view_rois, usable, status, color_order, prior, unit, timings
    ) -> PoseResult:
        """``prior``: the tracked skeleton (J, 3), NaN where it was invalid, or None: its pelvis
        centres the cube, all of it judges views read mirrored."""
        cfg = self.model_config
        n, j = len(cameras), cfg.num_joints
        kp2d_all = np.full((n, j, 2), np.nan)
        reproj = np.full(n, np.nan)
        view_used = np.zeros(n, dtype=bool)
        invalid = PoseResult(
            keypoints_3d=np.full((j, 3), np.nan),
            confidences=np.zeros(j),
            valid=np.zeros(j, dtype=bool),
            keypoints_2d=kp2d_all,
            view_used=view_used,
            view_status=list(status),
            reprojection_errors=reproj,
            boxes=view_boxes,
            box_source="",
            method=cfg.method,
            model=self.config.model,
            unit=unit,
            timings_ms=timings,
        )
        if len(usable) < self.config.min_views:
            invalid.reason = f"{len(usable)} usable view(s), {self.config.min_views} needed"
            return invalid

        t0 = time.perf_counter()
        patches, patch_cams = self._crop_all(rgb, cameras, view_boxes, usable, view_rois)
        proj = np.stack([c.projection_matrix for c in patch_cams])
        timings["crop"] = _ms(t0)
        t0 = time.perf_counter()
        pelvis = prior[PELVIS] if prior is not None and np.isfinite(prior[PELVIS]).all() else None
        out = self._run_model(patches, proj, color_order, pelvis, prior)
        timings["model"] = _ms(t0)

        t0 = time.perf_counter()
        points = out.keypoints_3d[0].float().cpu().numpy().astype(np.float64)  # (J, 3)
        valid = out.valid[0].cpu().numpy().astype(bool) & np.isfinite(points).all(axis=1)
        kp2d_patch = out.keypoints_2d[0].float().cpu().numpy()  # (V, J, 2)

        # Multi-view agreement in original-image pixels (pinhole plane: distortion would only
        # bend both sides of the comparison the same way).
        used_cams = [cameras[i] for i in usable]
        errors = np.full((len(usable), j), np.nan)
        for k, i in enumerate(usable):
            detected = patch_to_pinhole(kp2d_patch[k], patch_cams[k], cameras[i])
            kp2d_all[i] = (
                cameras[i].distort_points(detected) if cameras[i].distortion_model != "none" else detected
            )
            with np.errstate(invalid="ignore", over="ignore"):
                projected = cameras[i].project(np.where(valid[:, None], points, 0.0), distort=False)
                errors[k] = np.linalg.norm(projected - detected, axis=1)
            view_used[i] = True
        box_sides = np.array([view_boxes[i, 2] - view_boxes[i, 0] for i in usable])
        sigma = self.config.agreement_sigma * box_sides[:, None]
        with np.errstate(invalid="ignore", over="ignore"):
            agreement = np.exp(-0.5 * (errors / sigma) ** 2)
        agreement[~np.isfinite(agreement)] = 0.0
        confidences = np.where(valid, agreement.mean(axis=0), 0.0)
        rejected: dict[str, int] = {}
        if self.config.plausibility and valid.any():
            support = view_support(points, errors, used_cams, box_sides, self.config.max_reprojection)
            # The whole rig's volume (every calibrated camera, used or not): two cameras side by
            # side bound no volume in front of them.
            rig = [c for c in cameras if c is not None]
            volume = capture_volume(rig, self.config.plausibility_limits, unit)
            check = check_plausibility(points, valid, support, volume, self.config.plausibility_limits, unit)
            valid, rejected = check.valid, check.rejected
            invalid.reason = check.reason
            confidences = np.where(valid, confidences, 0.0)
        # Reprojection errors over every plausible joint the model triangulated, before the
        # agreement gate: they are what tells a user which camera disagrees. A joint's error is
        # capped at the image diagonal (one that projects off the image, or to infinity near the
        # camera plane, is as wrong as can be), so the figure stays finite and in range.
        for k, i in enumerate(usable):
            diagonal = float(np.hypot(cameras[i].width, cameras[i].height))
            e = np.where(np.isfinite(errors[k][valid]), np.minimum(errors[k][valid], diagonal), diagonal)
            reproj[i] = float(e.mean()) if e.size else np.nan
        valid &= confidences >= self.config.min_joint_confidence
        points[~valid] = np.nan
        timings["post"] = _ms(t0)

        result = invalid
        result.keypoints_3d, result.confidences, result.valid = points, confidences, valid
        result.rejected = rejected
        if not valid.any() and not result.reason:
            removed = {k: v for k, v in rejected.items() if v}
            result.reason = (
                f"no plausible joint (rejected: {removed})"
                if removed
                else "no joint passed the multi-view agreement check (no person visible?)"
            )
        return result


def _ms(t0: float) -> float:
    return 1000.0 * (time.perf_counter() - t0)
