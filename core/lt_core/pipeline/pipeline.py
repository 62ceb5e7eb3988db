"""The inference pipeline: N images + N cameras -> every person's 3D skeleton, with a track id.
The one entry point of the ROS node, the bag tools and the evaluation.

Per set:
1. People to read, tracks first: every person tracked in the previous set is cropped where its
   skeleton, moved at its velocity, projects (:func:`.blazepose.rois_from_3d`). The whole-frame
   person search (BlazePose's detector on every view, or the renderer-trained presets' coarse
   pass) runs when nobody is tracked, when a tracked person was lost in the previous set, and
   every ``detect_interval`` sets otherwise (a person walking in is found within that many
   sets), never once ``max_people`` are tracked.
2. One 2D call over every crop of every view and person (BlazePose presets: the 2D stage alone).
   Per view, the readings are given to the tracks by an optimal gated assignment on a robust
   reprojection distance (:func:`lt_core.geometry.match_readings_to_tracks`; two tracks' crops
   reading the same body count once); the detector's people left over are associated across
   views into new people (:func:`lt_core.geometry.associate_people`, supported by ``min_views``).
   A 2D person belongs to at most one 3D person. The renderer-trained presets find at most one
   person (their coarse pass reads one per view) and run their nets on the crops directly.
3. One batched 3D call for all people of the set (people on the batch dimension, a view mask
   per person): the algebraic triangulation, then the volumetric one at each person's pelvis, the
   fine stage, the left/right repair (each person's previous skeleton as a judge). Under
   ``torch.inference_mode()``, bf16 autocast where the precision says so (``"auto"``: bf16 only
   where the device computes it natively, :mod:`lt_core.precision`).
4. Per person, per-joint confidence from multi-view agreement: the mean over the person's views
   of exp(-e^2 / (2 sigma^2)), e the pixel distance between the reprojected joint and that view's
   2D joint, sigma a fraction of the view's box; then plausibility
   (:mod:`lt_core.pipeline.plausibility`: inside the capture volume, supported by two views,
   human bone lengths), what was removed counted by reason.
5. Tracking (:mod:`lt_core.pipeline.tracking`): ids, births after ``track_birth_frames`` sets,
   survival through ``track_lost_timeout_s`` of occlusion, re-identification, deaths, and each
   track's One-Euro smoothing when asked (:meth:`PosePipeline.set_filter`).

Missing views (``None`` images), views without a camera (``None``), images whose size does not
match their camera are reported per view as a :class:`ViewStatus`, so callers pass all N views and
get all N back; fewer than ``min_views`` usable views gives nobody, with a reason, never an
exception. The result type is :class:`lt_core.pipeline.result.PoseResult`.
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
from ..geometry.association import associate_people, match_readings_to_tracks, same_person
from ..models import build_model, fuse_batch_norms, get_config, load_weights
from ..models.weights import WEIGHTS_RANDOM, resolve_weights
from ..pose2d import BLAZEPOSE_MIRROR, NUM_BODY_LANDMARKS
from ..precision import PRECISIONS, autocast, precision_warning, resolve_precision
from ..skeleton import MIRROR, NUM_JOINTS
from ..units import convert
from .blazepose import (
    LANDMARK_INPUT_SIZE,
    PersonDetector,
    crop_patch,
    paint_out,
    patch_to_pinhole,
    roi_box,
    rois_from_3d,
)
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
from .result import PersonPose, PoseResult
from .status import ViewStatus
from .tracking import PersonTracker, TrackerConfig

# PosePipeline.input_reduction: a reduced image keeps this many times the landmark model's input
# side across the tracked crop, and is reduced at most this much (what JPEG decoders offer).
REDUCTION_MARGIN = 1.25
MAX_INPUT_REDUCTION = 8
# Sets without a stamp (``process(stamp_s=None)``) are taken this far apart, for the tracker.
DEFAULT_SET_PERIOD_S = 1.0 / 25.0
# A detector candidate centred this close (x its side) to a tracked crop of the same view is that
# tracked person: not read a second time.
TRACKED_OVERLAP = 0.25


@dataclass
class PipelineConfig:
    """Settings of :class:`PosePipeline` (``config/pipeline/*.yaml`` hold named sets of them)."""

    model: str = "live_vol_softmax"
    model_overrides: dict = field(default_factory=dict)
    # "shipped": the preset's weights shipped with lt_core (or built in: BlazePose's); "random": a
    # random initialisation (timing and tests only); else a file (lt_core.models.resolve_weights).
    weights: str = WEIGHTS_RANDOM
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
    # Several people (lt_core.pipeline.tracking, lt_core.geometry.association).
    max_people: int = 8  # at most this many people per set (1: the single best-supported person)
    detect_interval: int = 5  # while everyone is tracked, the whole-frame search every this many sets
    # BlazePose's detector score threshold (MediaPipe's 0.5). Lower finds more people in crowded
    # scenes, with more false boxes for the association to reject (README, several people).
    detector_min_score: float = 0.5
    association_threshold: float = 0.1  # a view supports a new person within this relative 2D error
    track_threshold: float = 0.25  # a view's reading continues a track within this relative 2D error
    track_birth_frames: int = 3  # consecutive sets before a track is confirmed
    track_lost_timeout_s: float = 1.0  # a confirmed track survives this long unseen
    track_reid_radius_m: float = 0.5  # re-identification gate around a track's prediction ...
    track_max_speed_m_s: float = 2.5  # ... growing by this speed while it is unseen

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
        for name in ("max_people", "detect_interval"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        for name in ("association_threshold", "track_threshold", "detector_min_score"):
            if not 0.0 < getattr(self, name) < 1.0:
                raise ValueError(f"{name} must be in (0, 1), got {getattr(self, name)!r}")
        self.tracker_config.validate()
        self.plausibility_limits.validate()
        get_config(self.model, **self.model_overrides)  # unknown preset or field -> ValueError

    @property
    def tracker_config(self) -> TrackerConfig:
        return TrackerConfig(
            birth_frames=self.track_birth_frames,
            lost_timeout_s=self.track_lost_timeout_s,
            reid_radius_m=self.track_reid_radius_m,
            max_speed_m_s=self.track_max_speed_m_s,
        )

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
class _Person:
    """A person to lift in this set (internal): where it is read in each of the N views.

    ``rois``: (N, 4) BlazePose's rotated crops (cx, cy, side, angle) or, for the renderer-trained
    presets, axis-aligned boxes (left, top, right, bottom); NaN rows: not in that view.
    ``readings``: (N,) index of the view's 2D reading in the set's batch, -1: none (BlazePose).
    ``hint``: the track whose crops found it; ``prior``: that track's predicted skeleton (J, 3).
    """

    rois: np.ndarray
    source: str
    readings: np.ndarray | None = None
    hint: int | None = None
    prior: np.ndarray | None = None


@dataclass
class _Readings:
    """The set's 2D readings (BlazePose presets): one per crop, R crops."""

    views: np.ndarray  # (R,) int, the view of each reading
    rois: np.ndarray  # (R, 4) the crop read
    patch_cameras: list  # (R,) the crops' cameras
    keypoints_2d: torch.Tensor | None = None  # (R, J, 2) crop pixels
    confidences: torch.Tensor | None = None  # (R, J)
    heatmaps: torch.Tensor | None = None  # (R, J, h, w)
    pinhole: np.ndarray | None = None  # (R, J, 2) the joints in their camera's pinhole pixels
    landmarks: np.ndarray | None = None  # (R, 33, 2) BlazePose's landmarks, pinhole pixels
    landmark_confidences: np.ndarray | None = None  # (R, 33)

    def extended(self, other: _Readings) -> _Readings:
        """These readings, then ``other``'s (indices of these stay valid)."""
        return _Readings(
            views=np.concatenate([self.views, other.views]),
            rois=np.concatenate([self.rois, other.rois]),
            patch_cameras=self.patch_cameras + other.patch_cameras,
            keypoints_2d=torch.cat([self.keypoints_2d, other.keypoints_2d]),
            confidences=torch.cat([self.confidences, other.confidences]),
            heatmaps=torch.cat([self.heatmaps, other.heatmaps]),
            pinhole=np.concatenate([self.pinhole, other.pinhole]),
            landmarks=_joined(self.landmarks, other.landmarks),
            landmark_confidences=_joined(self.landmark_confidences, other.landmark_confidences),
        )


def _joined(a: np.ndarray | None, b: np.ndarray | None) -> np.ndarray | None:
    """Two optional per-reading arrays one after the other (None unless both have them)."""
    return None if a is None or b is None else np.concatenate([a, b])


def _project_known(camera: Camera, points_3d: np.ndarray) -> np.ndarray:
    """(J, 2) pixels of the finite (J, 3) world joints in front of ``camera``, NaN elsewhere."""
    out = np.full((len(points_3d), 2), np.nan)
    known = np.isfinite(points_3d).all(axis=1)
    if known.any():
        known[known] = camera.depth(points_3d[known]) > 0
    if known.any():
        out[known] = camera.project(points_3d[known])
    return out


def _inside(points: np.ndarray, size: int) -> bool:
    """Whether any of the (..., 2) points falls inside a ``size`` x ``size`` crop."""
    with np.errstate(invalid="ignore"):
        return bool(((points >= 0) & (points < size)).all(axis=-1).any())


def _raw_pixels(camera: Camera, points_3d: np.ndarray | None, pinhole: np.ndarray | None = None):
    """(J, 2) raw (distorted) image pixels of world joints, or of pinhole pixels; NaN kept."""
    if pinhole is None:
        known = np.isfinite(points_3d).all(axis=1)
        out = np.full((len(points_3d), 2), np.nan)
        if known.any():
            out[known] = camera.project(points_3d[known])
        return out
    return camera.distort_points(pinhole) if camera.distortion_model != "none" else pinhole


class PosePipeline:
    """Stateful (tracking) multi-view, multi-person 3D pose estimation over a fixed camera set.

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
        weights = resolve_weights(self.config.model, self.config.weights)
        if model is None:
            model = build_model(self.config.model, **self.config.model_overrides)
            if weights:
                load_weights(model, weights, map_location=self.device)
            # Inference only from here on: batch norms folded into the convolutions.
            model = fuse_batch_norms(model)
        self.model = model.to(self.device).eval()
        # Real-image presets find people with BlazePose's detector, read them with its 2D stage
        # and associate the readings before the 3D stage; the renderer-trained ones find one
        # person with a coarse pass of their own backbone and run their nets on its crops.
        self._finder = (
            PersonDetector(self.device, min_score=self.config.detector_min_score)
            if hasattr(self.model, "triangulate_views")
            else None
        )
        self.tracker = PersonTracker(self.config.tracker_config, self.model_config.unit)
        # Trusted people of the last set: id -> (J, 3) skeleton (input_reduction reads it).
        self._tracked: dict[int, np.ndarray] = {}
        self._lost_last_set = False  # a tracked person was not found again in the last set
        self._sets_since_detection = 0
        self._pending_ended: tuple[int, ...] = ()  # ended by reset(), reported with the next set
        self._last_time: float | None = None
        self._sets = 0

    # -- state -----------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget every track (time went back, bag looped, cameras changed); the tracks ended are
        reported in the next result's ``tracks_ended``."""
        self._pending_ended += self.tracker.reset()
        self._tracked = {}
        self._lost_last_set = False
        self._last_time = None

    def set_filter(self, min_cutoff_hz: float | None, beta_per_m: float = 0.0) -> None:
        """One-Euro smoothing of each track's joints (None: off); see ``PersonTracker.set_filter``."""
        self.tracker.set_filter(min_cutoff_hz, beta_per_m)

    @property
    def tracking(self) -> bool:
        """Somebody was tracked in the last set (their crops are read next)."""
        return bool(self._tracked)

    def input_reduction(self, cameras: Sequence[Camera | None]) -> list[int]:
        """Per view, the factor (1, 2, 4 or 8) by which the next image may be smaller than its
        camera without losing what the model reads, for decoders that reduce as they decode (JPEG:
        about half the decoding time at 1/4, see the node's ``bench_decode --reductions``, and no
        resize of the crop's window after it). Give ``process`` the reduced image with
        ``camera.reduced(factor)``.

        Only while tracking with the BlazePose 2D stage, and when the next set does not search
        whole frames: every tracked person's crop keeps at least ``REDUCTION_MARGIN`` times the
        landmark model's input side in reduced pixels (the smallest crop of a view decides). 1
        elsewhere. May be called from another thread than ``process``.
        """
        tracked = dict(self._tracked)  # one read: process() may replace it meanwhile
        if self._finder is None or not tracked or self._detection_due(len(tracked)):
            return [1] * len(cameras)
        cameras = self._in_model_unit(cameras)  # the tracked skeletons' unit (see process)
        sides = np.stack(
            [rois_from_3d(s, self.model_config.pelvis_index, cameras)[:, 2] for s in tracked.values()]
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # views nobody is in: all-NaN
            room = np.nanmin(sides, axis=0) / (LANDMARK_INPUT_SIZE * REDUCTION_MARGIN)
        room = np.where(np.isfinite(room) & (room > 1.0), room, 1.0)
        factors = np.minimum(2.0 ** np.floor(np.log2(room)), MAX_INPUT_REDUCTION)
        return [int(f) for f in factors]

    def _in_model_unit(self, cameras: Sequence[Camera | None]) -> list[Camera | None]:
        unit = self.model_config.unit
        return [c if c is None or c.unit == unit else c.with_unit(unit) for c in cameras]

    def _trusted(self, person: PersonPose) -> bool:
        """Whether a person's skeleton is good enough to place next set's crops."""
        if not self.config.track:
            return False
        n_valid = int(person.valid.sum())
        if n_valid < self.config.min_tracked_joints:
            return False
        return float(person.confidences[person.valid].mean()) >= self.config.min_tracked_confidence

    def _detection_due(self, num_tracked: int) -> bool:
        """Whether this set searches whole frames for people (module docstring, step 1)."""
        if not self.config.coarse_pass or num_tracked >= self.config.max_people:
            return False
        if num_tracked == 0 or self._lost_last_set:
            return True
        if self._finder is None:
            return False  # the renderer-trained presets' coarse pass finds one person only
        return self._sets_since_detection + 1 >= self.config.detect_interval

    # -- main entry --------------------------------------------------------------------------------
    def process(
        self,
        images: Sequence[np.ndarray | None],
        cameras: Sequence[Camera | None],
        boxes: Sequence[Sequence[float] | None] | None = None,
        color_order: str = "rgb",
        stamp_s: float | None = None,
    ) -> PoseResult:
        """Every person in one synchronised set.

        Args:
            images: N images, uint8 (H, W, 3) in ``color_order`` or (H, W) grey; None = missing.
            cameras: N cameras of those images (raw, with their distortion), world in one unit;
                None = no usable calibration for that view (reported ``bad_calibration``).
            boxes: optional N boxes (left, top, right, bottom; pinhole-plane pixels) of ONE
                person, squared about their centre as in training; None or an empty box: that
                view has no person. No search and no tracked crops then: that person alone.
            stamp_s: the set's time in seconds, for the tracks (velocity, occlusion timeout);
                None: ``DEFAULT_SET_PERIOD_S`` after the previous set.
        """
        t_start = time.perf_counter()
        timings: dict[str, float] = {}
        n = len(images)
        if len(cameras) != n:
            raise ValueError(f"got {n} images but {len(cameras)} cameras")
        if boxes is not None and len(boxes) != n:
            raise ValueError(f"got {n} images but {len(boxes)} boxes")
        if stamp_s is None:
            t = DEFAULT_SET_PERIOD_S if self._last_time is None else self._last_time + DEFAULT_SET_PERIOD_S
        else:
            t = float(stamp_s)
            if not np.isfinite(t):
                raise ValueError(f"stamp_s must be a finite number of seconds, got {stamp_s!r}")
        # The one rule for a set's time: a set not later than the one before (a bag looped, a clock
        # reset) ends every track, as reset() does; the result says so (tracking_reset).
        restarted = self._last_time is not None and t <= self._last_time
        if restarted:
            self.reset()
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
        usable = [i for i in range(n) if status[i] == ViewStatus.OK]
        present = [cameras[i] if status[i] == ViewStatus.OK else None for i in range(n)]

        tracked = {} if boxes is not None else {k: self.tracker.predicted(k, t) for k in self._tracked}
        tracked = {k: v for k, v in tracked.items() if v is not None}
        detect = boxes is None and self._detection_due(len(tracked))
        reason = ""
        if len(usable) < self.config.min_views:
            people_in, readings = [], None
            reason = f"{len(usable)} usable view(s), {self.config.min_views} needed"
        elif self._finder is not None:
            people_in, readings = self._find_people_2d(
                rgb, present, boxes, tracked, detect, color_order, timings
            )
        else:
            people_in, readings = self._find_people_boxes(
                rgb, present, boxes, tracked, detect, color_order, timings
            )
        if detect:
            self._sets_since_detection = 0
        else:
            self._sets_since_detection += 1

        people = (
            self._lift(rgb, cameras, people_in, readings, color_order, model_unit, timings)
            if people_in
            else []
        )
        t0 = time.perf_counter()
        update = self.tracker.update(
            t, [(p.keypoints_3d, p.valid, src.hint) for p, src in zip(people, people_in)]
        )
        tracked_people = []
        for person, track_id, confirmed, smoothed in zip(
            people, update.track_ids, update.confirmed, update.keypoints_3d
        ):
            if track_id:
                person = replace(
                    person,
                    track_id=track_id,
                    track_confirmed=confirmed,
                    keypoints_3d=np.where(person.valid[:, None], smoothed, np.nan),
                )
            tracked_people.append(person)
        # Next set's crops: this set's trusted people, by id (their unsmoothed skeletons are the
        # tracker's). A tracked person not found again makes the next set search whole frames.
        trusted = {p.track_id for p in tracked_people if p.track_id and self._trusted(p)}
        self._lost_last_set = bool(set(tracked) - trusted)
        self._tracked = {k: self.tracker.predicted(k, t) for k in trusted}  # one assignment: threads
        self._last_time = t
        self._sets += 1
        timings["tracking"] = _ms(t0)

        order = sorted(tracked_people, key=lambda p: (not p.is_valid, p.track_id == 0, p.track_id))
        # A usable view that carried nobody is no_person, unless nobody was searched for at all
        # (too few usable views: the reason says so, and the view itself was fine).
        searched = len(usable) >= self.config.min_views
        view_status = [
            ViewStatus.NO_PERSON
            if status[i] == ViewStatus.OK and searched and not any(p.view_used[i] for p in order)
            else status[i]
            for i in range(n)
        ]
        if not reason and not any(p.is_valid for p in order):
            reasons = [p.reason for p in order if p.reason]
            reason = reasons[0] if reasons else "no person found in at least two views"
        if unit != model_unit:
            order = [replace(p, keypoints_3d=convert(p.keypoints_3d, model_unit, unit)) for p in order]
        ended = self._pending_ended + update.ended
        self._pending_ended = ()
        timings["total"] = _ms(t_start)
        return PoseResult(
            people=tuple(order),
            view_status=view_status,
            method=self.model_config.method,
            model=self.config.model,
            unit=unit,
            timings_ms=timings,
            reason=reason,
            tracks_born=update.born,
            tracks_ended=tuple(sorted(set(ended))),
            detector_ran=detect,
            refused_hints=update.refused_hints,
            tracking_reset=restarted,
        )

    def detect_people(
        self,
        images: Sequence[np.ndarray],
        cameras: Sequence[Camera],
        color_order: str = "rgb",
        hide: Sequence[Sequence[np.ndarray]] | None = None,
    ) -> list[np.ndarray]:
        """BlazePose's person detector alone on whole frames, no 3D: per view the (P_v, 4) crops
        (cx, cy, side, angle; pinhole pixels) of the people found, the highest scoring first.
        ``images`` and ``cameras`` as for :meth:`read_2d`; ``hide``: per view the (J, 2) joints
        (raw image pixels) of people to paint out first (:meth:`PersonDetector.detect`)."""
        rgb = self._prepared(images, cameras)
        return self._blazepose_finder().detect(rgb, cameras, color_order, hide=hide)

    def read_2d(
        self,
        images: Sequence[np.ndarray],
        cameras: Sequence[Camera],
        rois: np.ndarray,
        color_order: str = "rgb",
        landmarks: bool = False,
        mirrored: bool = False,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The 2D stage alone, one crop per view, no 3D (what a calibration from a person reads;
        :meth:`detect_people` gives crops to start from).

        Args:
            images: V images, (H, W, 3) uint8 in ``color_order`` or (H, W) grey.
            cameras: V cameras (their intrinsics and distortion; poses unused).
            rois: (V, 4) the crops to read (cx, cy, side, angle; pinhole pixels); a NaN row: that
                view reads nothing.
            landmarks: BlazePose's 33 landmarks instead of the 17 joints.
            mirrored: read the crops mirrored left to right (and the readings mirrored back): a
                second reading whose errors are partly independent of the first's.
        Returns:
            joints (V, J, 2) pinhole pixels (NaN where nothing was read) and confidences (V, J)
            (0 there); J = 33 with ``landmarks``.
        Raises:
            ValueError: a preset without a BlazePose 2D stage, an image of another size than its
                camera's.
        """
        self._blazepose_finder()
        rgb = self._prepared(images, cameras)
        V = len(images)
        rois = np.array(rois, dtype=np.float64).reshape(V, 4)
        J = NUM_BODY_LANDMARKS if landmarks else NUM_JOINTS
        joints = np.full((V, J, 2), np.nan)
        confidences = np.zeros((V, J))
        views = np.flatnonzero(np.isfinite(rois).all(axis=1))
        if len(views):
            readings = self._read_2d(
                rgb, cameras, rois[views], views, color_order, mirrored=mirrored, landmarks=landmarks
            )
            if landmarks:
                joints[views], confidences[views] = readings.landmarks, readings.landmark_confidences
            else:
                joints[views] = readings.pinhole
                confidences[views] = readings.confidences.double().cpu().numpy()
        return joints, confidences

    def _blazepose_finder(self) -> PersonDetector:
        if self._finder is None:
            raise ValueError(
                f"preset {self.config.model!r} has no separate 2D stage (a blazepose_* preset has)"
            )
        return self._finder

    def _prepared(self, images: Sequence[np.ndarray], cameras: Sequence[Camera]) -> list[np.ndarray]:
        """The images as three-channel uint8 at their cameras' sizes (encoder crops padded back)."""
        rgb = [
            pad_to_camera(as_three_channel_uint8(im), cam, self.config.max_pad_px)
            for im, cam in zip(images, cameras)
        ]
        for i, (image, camera) in enumerate(zip(rgb, cameras)):
            if image is None:
                h, w = np.shape(images[i])[:2]
                raise ValueError(
                    f"view {i} ({camera.name}): a {w}x{h} image for a camera calibrated at "
                    f"{camera.width}x{camera.height}"
                )
        return rgb

    # -- finding people ------------------------------------------------------------------------------
    def _find_people_2d(self, rgb, cameras, boxes, tracked, detect, color_order, timings):
        """BlazePose presets: the people to lift and the set's 2D readings (module docstring)."""
        n = len(rgb)
        pelvis_index = self.model_config.pelvis_index
        rois, views, owners = [], [], []  # the crops to read; owner: tracked person index, -1
        people: list[_Person] = []
        if boxes is not None:
            person_rois = np.full((n, 4), np.nan)
            for i, b in enumerate(boxes):
                if b is not None and cameras[i] is not None:
                    try:
                        left, top, right, bottom = square_box(b)
                    except (TypeError, ValueError):  # not 4 finite numbers, or empty: no_person
                        continue
                    person_rois[i] = (0.5 * (left + right), 0.5 * (top + bottom), right - left, 0.0)
            people.append(_Person(person_rois, "given", readings=np.full(n, -1)))
        for track_id, skeleton in tracked.items():
            people.append(
                _Person(
                    rois_from_3d(skeleton, pelvis_index, cameras),
                    "tracking",
                    readings=np.full(n, -1),
                    hint=track_id,
                    prior=skeleton,
                )
            )
        for k, person in enumerate(people):
            for i in np.flatnonzero(np.isfinite(person.rois).all(axis=1)):
                rois.append(person.rois[i])
                views.append(i)
                owners.append(k)
        # The search, in rounds: the detector looks at every view with the people known so far
        # painted out (the tracked ones where they are predicted, then each round's finds where
        # they were read), until a round finds nobody new. BlazePose's detector mostly reports one
        # person per image, so one pass would miss the others. A tracked person costs no round.
        hide = [[] for _ in range(n)]
        for person in people:
            if person.prior is not None:
                for i in np.flatnonzero(np.isfinite(person.rois).all(axis=1)):
                    hide[i].append(_raw_pixels(cameras[i], person.prior))
        readings, start = None, 0
        searching = [cameras[i] if detect else None for i in range(n)]
        timings["detector"] = timings["landmarks"] = 0.0
        for _ in range(self.config.max_people if detect else 1):
            new: set[int] = set()  # the views where this round found somebody new
            if any(c is not None for c in searching):
                t0 = time.perf_counter()
                candidates = self._finder.detect(rgb, searching, color_order, hide=hide)
                timings["detector"] += _ms(t0)
                for i, found in enumerate(candidates):
                    mine = np.array([r for r, v in zip(rois, views) if v == i]).reshape(-1, 4)
                    for roi in found:
                        near = np.linalg.norm(mine[:, :2] - roi[:2], axis=1) < TRACKED_OVERLAP * mine[:, 2]
                        if not near.any():
                            rois.append(roi)
                            views.append(i)
                            owners.append(-1)
                            new.add(i)
            if len(rois) > start:
                t0 = time.perf_counter()
                others = [_others_of(people, owners[r]) for r in range(start, len(rois))]
                batch = self._read_2d(
                    rgb, cameras, np.array(rois[start:]), np.array(views[start:]), color_order, others
                )
                readings = batch if readings is None else readings.extended(batch)
                timings["landmarks"] += _ms(t0)
                for r in range(start, len(rois)):
                    hide[views[r]].append(_raw_pixels(cameras[views[r]], None, readings.pinhole[r]))
                start = len(rois)
            searching = [cameras[i] if i in new else None for i in range(n)]
            if not new:
                break
        if not detect:
            del timings["detector"]
        if readings is None:
            return [], None

        t0 = time.perf_counter()
        owners = np.array(owners)
        if boxes is not None:
            for r, i in enumerate(readings.views):
                people[0].readings[i] = r
            timings["association"] = _ms(t0)
            return people, readings
        conf = readings.confidences.double().cpu().numpy()
        min_views = max(2, self.config.min_views)
        # Per view, readings of one body count once; the tracks take theirs first (none tracked:
        # only the repeats are found).
        tracked_people = [p for p in people if p.prior is not None]
        owner, duplicate = match_readings_to_tracks(
            np.stack([p.prior for p in tracked_people])
            if tracked_people
            else np.zeros((0, conf.shape[1], 3)),
            readings.pinhole,
            conf,
            readings.views,
            cameras,
            threshold=self.config.track_threshold,
            min_confidence=self._finder.min_confidence,
        )
        for r in np.flatnonzero(owner >= 0):
            tracked_people[owner[r]].readings[readings.views[r]] = r
        kept = [p for p in people if (p.readings >= 0).sum() >= min_views]
        # Leftovers of the search: associated across views into new people.
        spare = np.flatnonzero((owners == -1) & (owner == -1) & ~duplicate)
        room = self.config.max_people - len(kept)
        if len(spare) and room > 0:
            seen = [i for i in range(n) if cameras[i] is not None]  # views without one read nothing
            per_view = [spare[readings.views[spare] == i] for i in seen]
            found = associate_people(
                [readings.pinhole[idx] for idx in per_view],
                [conf[idx] for idx in per_view],
                [cameras[i] for i in seen],
                max_people=room,
                min_confidence=self._finder.min_confidence,
                threshold=self.config.association_threshold,
                min_views=min_views,
                undistort=False,
            )
            for selection in found:
                if any(same_person(selection.points_3d, p.prior) for p in kept if p.prior is not None):
                    continue  # a tracked person found again by the search: not a second person
                chosen = np.full(n, -1)
                for i, idx, k in zip(seen, per_view, selection.indices):
                    if k >= 0:
                        chosen[i] = idx[k]
                person_rois = np.full((n, 4), np.nan)
                person_rois[chosen >= 0] = readings.rois[chosen[chosen >= 0]]
                kept.append(_Person(person_rois, "coarse", readings=chosen))
        timings["association"] = _ms(t0)
        return kept[: self.config.max_people], readings

    def _find_people_boxes(self, rgb, cameras, boxes, tracked, detect, color_order, timings):
        """Renderer-trained presets: axis-aligned boxes of the given, tracked or coarse person."""
        n = len(rgb)
        if boxes is not None:
            person_boxes = np.full((n, 4), np.nan)
            for i, b in enumerate(boxes):
                if b is not None and cameras[i] is not None:
                    # Square, as the networks were trained: a detector's tall box would otherwise
                    # be squeezed into the square crop.
                    try:
                        person_boxes[i] = square_box(b)
                    except (TypeError, ValueError):  # not 4 finite numbers, or empty: no_person
                        pass
            return [_Person(person_boxes, "given")], None
        people = [
            _Person(
                boxes_from_3d(
                    skeleton[np.isfinite(skeleton).all(axis=1)],
                    cameras,
                    self.config.box_margin,
                    self.config.min_box_size,
                ),
                "tracking",
                hint=track_id,
                prior=skeleton,
            )
            for track_id, skeleton in tracked.items()
        ]
        if detect:
            t0 = time.perf_counter()
            people.append(_Person(self._coarse_boxes(rgb, cameras, color_order), "coarse"))
            timings["coarse_pass"] = _ms(t0)
        elif not tracked and not self.config.coarse_pass:
            whole = np.full((n, 4), np.nan)
            for i in range(n):
                if cameras[i] is not None:
                    whole[i] = full_image_box(cameras[i])
            people.append(_Person(whole, "coarse"))
        return people, None

    # -- the model -----------------------------------------------------------------------------------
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

    def _read_2d_raw(self, images: torch.Tensor):
        """The 2D stage alone (BlazePose presets): (R, 3, 256, 256) crops -> ``BlazePose2D``."""
        with torch.inference_mode(), autocast(self.precision, self.device):
            return self.model.detect_2d(images)

    def _read_2d(
        self,
        rgb,
        cameras,
        rois: np.ndarray,
        views: np.ndarray,
        color_order: str,
        others=None,
        mirrored: bool = False,
        landmarks: bool = False,
    ) -> _Readings:
        """One 2D call over the crops ``rois`` (R, 4) of ``views`` (R,).

        ``others``: per crop None, or ``(skeletons (P, J, 3), own (J, 3) or None)``: the world
        joints of the other tracked people, painted out of that crop (except where they overlap
        the crop's own person), so that a crop around one of two people close in the image reads
        that one (:func:`.blazepose.paint_out`). ``mirrored``: the crops are read mirrored left to
        right and the readings mirrored back (a second, independent reading of the same crop).
        ``landmarks``: BlazePose's 33 landmarks in pinhole pixels too (``read_2d``'s; the sets'
        path reads the joints only)."""
        size = self.model_config.image_size[0]
        patches, patch_cameras = [], []
        for k, (roi, i) in enumerate(zip(rois, views)):
            patch, patch_camera = crop_patch(rgb[i], cameras[i], roi, size)
            hide = None if others is None else others[k]
            if hide is not None and len(hide[0]):
                others_px = np.stack([_project_known(patch_camera, x) for x in hide[0]])
                own = None if hide[1] is None else _project_known(patch_camera, hide[1])[None]
                if _inside(others_px, size):
                    patch = paint_out(patch, others_px, keep=own)
            patches.append(patch)
            patch_cameras.append(patch_camera)
        patches = np.stack(patches)
        pose = self._read_2d_raw(self._normalize(patches[:, :, ::-1] if mirrored else patches, color_order))
        if mirrored:
            pose = _mirror_back(pose, size)
        # Joints (and landmarks) in one homography per crop.
        points = torch.cat([pose.keypoints_2d, pose.landmarks], dim=1) if landmarks else pose.keypoints_2d
        pinhole = np.stack(
            [
                patch_to_pinhole(kp, pc, cameras[i])
                for kp, pc, i in zip(points.double().cpu().numpy(), patch_cameras, views)
            ]
        )
        J = pose.keypoints_2d.shape[1]
        return _Readings(
            views=views,
            rois=rois,
            patch_cameras=patch_cameras,
            keypoints_2d=pose.keypoints_2d,
            confidences=pose.confidences,
            heatmaps=pose.heatmaps,
            pinhole=pinhole[:, :J],
            landmarks=pinhole[:, J:] if landmarks else None,
            landmark_confidences=pose.landmark_confidences.double().cpu().numpy() if landmarks else None,
        )

    def _lift(self, rgb, cameras, people: list[_Person], readings, color_order, unit, timings):
        """One batched 3D call for every person (B = people, V = views) -> their PersonPoses."""
        n = len(rgb)
        cfg = self.model_config
        views_of = [np.flatnonzero(p.readings >= 0) if p.readings is not None else
                    np.flatnonzero(np.isfinite(p.rois).all(axis=1)) for p in people]  # fmt: skip
        used = sorted({int(i) for v in views_of for i in v})
        if not used:
            return []
        col = {i: k for k, i in enumerate(used)}
        B, V = len(people), len(used)
        mask = np.zeros((B, V), dtype=bool)
        for b, v in enumerate(views_of):
            mask[b, [col[int(i)] for i in v]] = True
        proj = np.zeros((B, V, 3, 4))
        patch_cams = [[None] * V for _ in range(B)]
        prior = np.full((B, cfg.num_joints, 3), np.nan)
        for b, person in enumerate(people):
            if person.prior is not None:
                prior[b] = person.prior
        pelvis_prior = prior[:, cfg.pelvis_index]
        t0 = time.perf_counter()
        if readings is not None:  # BlazePose presets: the readings associated above
            index = np.full((B, V), 0)
            for b, person in enumerate(people):
                for i in views_of[b]:
                    r = int(person.readings[i])
                    index[b, col[int(i)]] = r
                    patch_cams[b][col[int(i)]] = readings.patch_cameras[r]
                    proj[b, col[int(i)]] = readings.patch_cameras[r].projection_matrix
            timings["crop"] = 0.0  # read with the 2D stage (timings["landmarks"])
            idx = torch.as_tensor(index, device=self.device)
            mask_t = torch.as_tensor(mask, device=self.device)
            with torch.inference_mode(), autocast(self.precision, self.device):
                out = self.model.triangulate_views(
                    readings.keypoints_2d[idx],
                    readings.confidences[idx],
                    readings.heatmaps[idx],
                    torch.as_tensor(proj, dtype=torch.float32, device=self.device),
                    view_mask=mask_t,
                    pelvis=_tensor_or_none(pelvis_prior, self.device),
                    prior=_tensor_or_none(prior, self.device),
                )
        else:  # renderer-trained presets: crop, then the whole net
            size = tuple(cfg.image_size)
            patches = np.zeros((B, V, size[0], size[1], 3), dtype=np.uint8)
            for b, person in enumerate(people):
                for i in views_of[b]:
                    patch, patch_cam = crop_view(
                        rgb[i], cameras[i], person.rois[i], size, cfg.pixel_convention
                    )
                    patches[b, col[int(i)]] = patch
                    patch_cams[b][col[int(i)]] = patch_cam
                    proj[b, col[int(i)]] = patch_cam.projection_matrix
            timings["crop"] = _ms(t0)
            t0 = time.perf_counter()
            images = self._normalize(patches.reshape(B * V, *patches.shape[2:]), color_order)
            images = images.reshape(B, V, *images.shape[1:])
            with torch.inference_mode(), autocast(self.precision, self.device):
                out = self.model(
                    images,
                    torch.as_tensor(proj, dtype=torch.float32, device=self.device),
                    pelvis=_tensor_or_none(pelvis_prior, self.device),
                    view_mask=torch.as_tensor(mask, device=self.device),
                )
        timings["model"] = _ms(t0)
        t0 = time.perf_counter()
        points = out.keypoints_3d.float().cpu().numpy().astype(np.float64)  # (B, J, 3)
        valid = out.valid.cpu().numpy().astype(bool) & np.isfinite(points).all(axis=-1)
        kp2d = out.keypoints_2d.float().cpu().numpy()  # (B, V, J, 2)
        rig = [c for c in cameras if c is not None]
        volume = (
            capture_volume(rig, self.config.plausibility_limits, unit) if self.config.plausibility else None
        )
        poses = []
        for b, person in enumerate(people):
            rois = person.rois
            boxes = roi_box(rois) if readings is not None else rois
            views = [int(i) for i in views_of[b]]
            detected = {
                i: patch_to_pinhole(kp2d[b, col[i]], patch_cams[b][col[i]], cameras[i]) for i in views
            }
            poses.append(
                self._person_pose(
                    points[b], valid[b], detected, boxes, person.source, cameras, volume, unit, n
                )
            )
        timings["post"] = _ms(t0)
        return poses

    def _coarse_boxes(self, rgb, cameras, color_order) -> np.ndarray:
        """Whole-frame pass (renderer-trained presets): per view, a box around its 2D joints."""
        n = len(cameras)
        boxes = np.full((n, 4), np.nan)
        views = [i for i in range(n) if rgb[i] is not None and cameras[i] is not None]
        if not views:
            return boxes
        size = tuple(self.model_config.image_size)
        patches, patch_cams = [], []
        for i in views:
            patch, patch_cam = crop_view(
                rgb[i], cameras[i], full_image_box(cameras[i]), size, self.model_config.pixel_convention
            )
            patches.append(patch)
            patch_cams.append(patch_cam)
        images = self._normalize(np.stack(patches), color_order)[None]
        proj = torch.as_tensor(np.stack([c.projection_matrix for c in patch_cams]), dtype=torch.float32)[None]
        with torch.inference_mode(), autocast(self.precision, self.device):
            out = self.model(images, proj.to(self.device))
        kp2d = out.keypoints_2d[0].float().cpu().numpy()  # (V, J, 2) patch pixels
        for k, i in enumerate(views):
            pinhole = patch_to_pinhole(kp2d[k], patch_cams[k], cameras[i])
            box = box_around_points(pinhole, self.config.box_margin, self.config.min_box_size)
            if box is not None:
                boxes[i] = box
        return boxes

    def _person_pose(self, points, valid, detected, boxes, source, cameras, volume, unit, n) -> PersonPose:
        """One person's agreement confidences, plausibility and per-view figures.

        ``detected``: view -> (J, 2) the person's 2D joints in that camera's pinhole pixels.
        """
        j = len(points)
        views = sorted(detected)
        kp2d_all = np.full((n, j, 2), np.nan)
        reproj = np.full(n, np.nan)
        view_used = np.zeros(n, dtype=bool)
        # Multi-view agreement in original-image pixels (pinhole plane: distortion would only
        # bend both sides of the comparison the same way).
        errors = np.full((len(views), j), np.nan)
        for k, i in enumerate(views):
            kp2d_all[i] = (
                cameras[i].distort_points(detected[i])
                if cameras[i].distortion_model != "none"
                else detected[i]
            )
            with np.errstate(invalid="ignore", over="ignore"):
                projected = cameras[i].project(np.where(valid[:, None], points, 0.0), distort=False)
                errors[k] = np.linalg.norm(projected - detected[i], axis=1)
            view_used[i] = True
        box_sides = np.array([boxes[i, 2] - boxes[i, 0] for i in views])
        sigma = self.config.agreement_sigma * box_sides[:, None]
        with np.errstate(invalid="ignore", over="ignore"):
            agreement = np.exp(-0.5 * (errors / sigma) ** 2)
        agreement[~np.isfinite(agreement)] = 0.0
        confidences = np.where(valid, agreement.mean(axis=0), 0.0)
        rejected: dict[str, int] = {}
        reason = ""
        if self.config.plausibility and valid.any():
            used_cams = [cameras[i] for i in views]
            support = view_support(points, errors, used_cams, box_sides, self.config.max_reprojection)
            check = check_plausibility(points, valid, support, volume, self.config.plausibility_limits, unit)
            valid, rejected, reason = check.valid, check.rejected, check.reason
            confidences = np.where(valid, confidences, 0.0)
        # Reprojection errors over every plausible joint the model triangulated, before the
        # agreement gate: they are what tells a user which camera disagrees. A joint's error is
        # capped at the image diagonal (one that projects off the image, or to infinity near the
        # camera plane, is as wrong as can be), so the figure stays finite and in range.
        for k, i in enumerate(views):
            diagonal = float(np.hypot(cameras[i].width, cameras[i].height))
            e = np.where(np.isfinite(errors[k][valid]), np.minimum(errors[k][valid], diagonal), diagonal)
            reproj[i] = float(e.mean()) if e.size else np.nan
        valid = valid & (confidences >= self.config.min_joint_confidence)
        points = np.where(valid[:, None], points, np.nan)
        if not valid.any() and not reason:
            removed = {k: v for k, v in rejected.items() if v}
            reason = (
                f"no plausible joint (rejected: {removed})"
                if removed
                else "no joint passed the multi-view agreement check (no person visible?)"
            )
        return PersonPose(
            keypoints_3d=points,
            confidences=confidences,
            valid=valid,
            keypoints_2d=kp2d_all,
            view_used=view_used,
            reprojection_errors=reproj,
            boxes=np.where(view_used[:, None], boxes, np.nan),
            box_source=source,
            reason=reason,
            rejected=rejected,
        )


def _mirror_back(pose, size: int):
    """A ``BlazePose2D`` read on crops mirrored left to right, as read on the crops themselves:
    x -> size - 1 - x (pixel centres at integers) and every left joint / landmark the right one."""
    joints, landmarks = list(MIRROR), list(BLAZEPOSE_MIRROR)

    def flip(points):
        return torch.stack([size - 1 - points[..., 0], points[..., 1]], dim=-1)

    return replace(
        pose,
        keypoints_2d=flip(pose.keypoints_2d)[:, joints],
        confidences=pose.confidences[:, joints],
        heatmaps=pose.heatmaps.flip(-1)[:, joints],
        landmarks=flip(pose.landmarks)[:, landmarks],
        landmark_confidences=pose.landmark_confidences[:, landmarks],
    )


def _others_of(people: list[_Person], owner: int):
    """For a crop of person ``owner`` (-1: a detector's candidate), the tracked people to paint out
    of it (``PosePipeline._read_2d``'s ``others``): every other tracked person, and its own
    skeleton to keep; None when there are none."""
    own = people[owner].prior if owner >= 0 else None
    skeletons = [p.prior for k, p in enumerate(people) if k != owner and p.prior is not None]
    return (np.stack(skeletons), own) if skeletons else None


def _tensor_or_none(x: np.ndarray, device) -> torch.Tensor | None:
    """(B, ...) float array with NaN rows for unknowns -> a tensor, or None when all are unknown."""
    if not np.isfinite(x).any():
        return None
    return torch.as_tensor(x, dtype=torch.float32, device=device)


def _ms(t0: float) -> float:
    return 1000.0 * (time.perf_counter() - t0)
