"""One synchronised set of N camera views -> one N-view 3D pose: the node's work, free of ROS.

The node decodes a set's messages into ``View``s (one per configured camera, in the ``cameras``
order) and hands them to ``SetProcessor.process``, which

- negotiates one channel order for the set (``lt_core``'s pipeline takes one and swaps channels
  on the small crops; only a set that mixes rgb and bgr cameras converts whole images, the bgr
  ones; mono images have no order);
- restarts tracking (and the temporal filter) when time goes back: a stamp at or before the last
  processed one, or a reset requested from another thread (a camera's stamps jumped back);
- runs ``PosePipeline.process`` over all N views (``None`` image or camera where a view is not
  usable), so the result always has N views: a view without image keeps the status its ``View``
  gives (missing, stale, bad_image, bad_calibration), the others get the pipeline's (ok,
  no_person, or bad_calibration for an image whose size differs from its camera);
- smooths the joints with the optional One-Euro filter, in the pipeline's unit;
- counts what it did in ``SetStats``, the one place of the node's counters, among them the joints
  the pipeline's plausibility rules made invalid (by reason) and the skeletons they rejected
  whole (no plausible joint left of those the model triangulated).

Units: cameras and results in the pipeline's model unit (millimetres for every preset); the
filter's ``beta`` is given in 1/m (the node's parameter) and converted once when the filter is built.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np

from learnable_triangulation.node_state import LatencyStats, RateMeter
from learnable_triangulation.one_euro import OneEuroFilter
from lt_core.camera import Camera
from lt_core.pipeline import REJECTION_REASONS, PosePipeline, PoseResult, ViewStatus
from lt_core.units import unit_scale

COLOR_ORDERS = ("rgb", "bgr", "mono")


def size_mismatch(width: int, height: int, camera: Camera) -> str:
    """What is wrong with an image of ``width`` x ``height`` for ``camera`` (another size)."""
    return f"image is {width}x{height} but camera_info says {camera.width}x{camera.height}"


@dataclass(frozen=True)
class View:
    """One camera's part of a set.

    ``image``: (H, W, 3) uint8 in ``order`` ("rgb" or "bgr") or (H, W) uint8 grey ("mono"); None
    when the camera has no usable image in this set, ``status`` saying why (missing, stale,
    bad_image, bad_calibration) and ``reason`` the details (e.g. the decoding error).
    ``camera``: its calibration in the pipeline's unit, None when there is no usable one.
    ``reduction``: the image was decoded at 1 / reduction of the camera's size and ``camera`` is
    ``Camera.reduced(reduction)`` of it; results are reported in the full-size pixels.
    """

    image: np.ndarray | None
    camera: Camera | None
    order: str = "rgb"
    status: ViewStatus = ViewStatus.OK
    reason: str = ""
    reduction: int = 1

    def __post_init__(self) -> None:
        if self.order not in COLOR_ORDERS:
            raise ValueError(f"order must be one of {COLOR_ORDERS}, got {self.order!r}")
        if isinstance(self.reduction, bool) or not isinstance(self.reduction, int) or self.reduction < 1:
            raise ValueError(f"reduction must be a positive integer, got {self.reduction!r}")
        if (self.image is None) == (self.status == ViewStatus.OK):
            raise ValueError(
                f"a view with image {'None' if self.image is None else 'given'} cannot be {self.status}"
            )

    @classmethod
    def unusable(cls, status: ViewStatus, reason: str = "", camera: Camera | None = None) -> View:
        """A view without image: ``status`` says why."""
        return cls(image=None, camera=camera, status=ViewStatus(status), reason=reason)


@dataclass(frozen=True)
class SetOutcome:
    """What became of one set."""

    result: PoseResult  # all N views, in the pipeline's unit
    problems: tuple[str, ...]  # (N,) what was wrong with a view's image in this set, "" if nothing was
    # The plausibility rules left none of the joints the model triangulated: not to be published.
    skeleton_rejected: bool = False


@dataclass(frozen=True)
class FilterSettings:
    """The One-Euro filter's settings, named as the node's parameters."""

    temporal_filter: bool = False  # on or off
    filter_min_cutoff: float = 1.0  # Hz
    filter_beta: float = 0.0  # 1/m: the cutoff rises by beta Hz per m/s of joint speed


@dataclass
class SetStats:
    """Every counter of the node's sets, read directly by the diagnostics.

    Each group is written by one thread only (the executor thread's synchronisation, the worker's
    processing; ``record_error`` also by the decoding thread, for a set whose decoding raised,
    which is a bug: bad images become unusable views); the 1 Hz diagnostics read them without a
    lock (single attribute reads and writes are atomic in CPython). With the model in its own
    process, the processing group is that process's, copied after each set
    (``processing_counters``). Times are ``time.monotonic()`` seconds.
    """

    # Synchronisation (executor thread).
    sets_received: int = 0
    sets_dropped: int = 0  # replaced in the hand-over to the model side before it took them
    sync_rebuilds: int = 0
    time_jumps: int = 0  # camera stamps that jumped back in time (bag loop, clock reset)
    last_set_time: float | None = None
    set_rate: RateMeter = field(default_factory=RateMeter)
    # Processing (worker thread).
    sets_processed: int = 0
    views_reduced: int = 0  # views whose image was decoded reduced (View.reduction > 1)
    valid_outputs: int = 0
    tracking_resets: int = 0  # restarts because time went back
    frame_errors: int = 0
    last_error: str = ""
    last_reason: str = ""  # why the last result was invalid ("" if it was valid)
    # Joints made invalid by the plausibility rules, by reason (lt_core.pipeline.REJECTION_REASONS),
    # and skeletons left with no plausible joint: what a robot must not have acted on.
    joints_rejected: dict = field(default_factory=lambda: dict.fromkeys(REJECTION_REASONS, 0))
    skeletons_rejected: int = 0
    last_rejection: str = ""
    last_rejection_time: float | None = None
    output_rate: RateMeter = field(default_factory=RateMeter)
    latency: LatencyStats = field(default_factory=LatencyStats)  # input stamp -> publication, s
    # Publication (worker thread): what a recorder should have, up to which input stamp.
    outputs_published: int = 0
    last_output_stamp_ns: int | None = None
    # The model process (model_process.ModelProcess's receiver thread).
    model_process_pid: int | None = None
    model_process_restarts: int = 0
    model_process_down: str = ""  # why it is down while a new one starts, "" while it runs

    def processing_counters(self) -> dict:
        """The processing group's values (a copy): what the model process sends the node."""
        return {name: getattr(self, name) for name in PROCESSING_COUNTERS} | {
            "joints_rejected": dict(self.joints_rejected)
        }

    def set_processing_counters(self, counters: dict) -> None:
        """Take the processing group's values from ``processing_counters`` of another process."""
        for name, value in counters.items():
            setattr(self, name, value)

    def record_set(self, now: float) -> None:
        self.sets_received += 1
        self.set_rate.tick(now)
        self.last_set_time = now

    def record_error(self, exc: BaseException | str) -> None:
        """A set whose decoding or processing raised ``exc`` (or its text, from the model process)."""
        self.frame_errors += 1
        self.last_error = exc if isinstance(exc, str) else f"{type(exc).__name__}: {exc}"

    def record_output(self, latency_s: float, now: float, stamp_ns: int | None = None) -> None:
        self.output_rate.tick(now)
        self.latency.add(latency_s)
        self.outputs_published += 1
        if stamp_ns is not None:
            self.last_output_stamp_ns = stamp_ns


# SetStats' processing group as the model process sends it (with joints_rejected, a dict); its
# frame errors come one by one instead ("failed"), counted where they are logged.
PROCESSING_COUNTERS = (
    "sets_processed",
    "views_reduced",
    "valid_outputs",
    "tracking_resets",
    "last_reason",
    "skeletons_rejected",
    "last_rejection",
    "last_rejection_time",  # time.monotonic(): one clock for all processes of the machine
)


def _in_full_size_pixels(result: PoseResult, views: Sequence[View]) -> PoseResult:
    """``result``'s 2D joints and reprojection errors of reduced views (``View.reduction``) in
    the pixels of their cameras' full-size images (what the cameras' users measure in)."""
    factors = np.array([v.reduction for v in views], dtype=np.float64)
    if (factors == 1.0).all():
        return result
    keypoints_2d = (np.asarray(result.keypoints_2d) + 0.5) * factors[:, None, None] - 0.5
    errors = np.asarray(result.reprojection_errors) * factors
    return dataclasses.replace(result, keypoints_2d=keypoints_2d, reprojection_errors=errors)


class SetProcessor:
    """Processes the node's synchronised sets (see the module docstring). ``process`` runs in one
    thread (the worker); ``request_reset`` and ``set_filter`` may be called from any other."""

    def __init__(
        self,
        pipeline: PosePipeline,
        stats: SetStats | None = None,
        filter_settings: FilterSettings | None = None,
    ):
        self.pipeline = pipeline
        self.stats = stats if stats is not None else SetStats()
        self.unit = pipeline.model_config.unit
        self._reset_requested = threading.Event()
        self._last_stamp_ns: int | None = None
        self.set_filter(filter_settings or FilterSettings())

    # -- settings and events from other threads -----------------------------------------------------
    @property
    def filter_settings(self) -> FilterSettings:
        return self._temporal[0]

    def set_filter(self, settings: FilterSettings) -> None:
        """New filter settings; the filter starts afresh with the next set."""
        # One-Euro's beta multiplies a speed: in 1/m for m/s, so per pipeline unit it is beta
        # times metres per unit (1/1000 for millimetres).
        beta = settings.filter_beta * unit_scale(self.unit, "m")
        # One assignment: the worker sees the old settings and filter or the new ones, never a mix.
        self._temporal = (settings, OneEuroFilter(settings.filter_min_cutoff, beta))

    def input_reductions(self, cameras: Sequence[Camera | None]) -> list[int]:
        """Per camera, the factor its next image may be decoded smaller by
        (``PosePipeline.input_reduction``); callable from the decoding thread."""
        return self.pipeline.input_reduction(cameras)

    def request_reset(self) -> None:
        """Restart tracking and filtering at the next set (time jumped back on a camera)."""
        self._reset_requested.set()

    # -- the worker's side ------------------------------------------------------------------------
    def process(self, stamp_ns: int, views: Sequence[View]) -> SetOutcome:
        """The pose of one set: ``views`` one per camera, ``stamp_ns`` the set's stamp (ns)."""
        self._check_units(views)
        self._reset_if_time_went_back(stamp_ns)
        images, color_order = self._negotiate_colour(views)
        was_tracking = self.pipeline.tracking
        result = self.pipeline.process(images, [v.camera for v in views], color_order=color_order)
        statuses, problems = self._view_statuses(views, result.view_status)
        result = _in_full_size_pixels(dataclasses.replace(result, view_status=statuses), views)
        result = self._smooth(result, stamp_ns, was_tracking)
        self._last_stamp_ns = stamp_ns
        rejected = self._count(result)
        self.stats.views_reduced += sum(v.reduction > 1 for v in views)
        return SetOutcome(result, problems, rejected)

    def _check_units(self, views: Sequence[View]) -> None:
        for v in views:
            if v.camera is not None and v.camera.unit != self.unit:
                raise ValueError(
                    f"camera {v.camera.name!r} is in {v.camera.unit}, the pipeline works in {self.unit}"
                )

    def _reset_if_time_went_back(self, stamp_ns: int) -> None:
        went_back = self._last_stamp_ns is not None and stamp_ns <= self._last_stamp_ns
        if self._reset_requested.is_set() or went_back:
            # A bag loop or clock reset: the previous pose says nothing about this frame.
            self._reset_requested.clear()
            self.pipeline.reset()
            self._temporal[1].reset()
            self.stats.tracking_resets += 1

    @staticmethod
    def _negotiate_colour(views: Sequence[View]) -> tuple[list[np.ndarray | None], str]:
        """The images to process and their common channel order."""
        orders = {
            v.order for v in views if v.image is not None and v.camera is not None and v.order != "mono"
        }
        color_order = orders.pop() if len(orders) == 1 else "rgb"
        images = [
            cv2.cvtColor(v.image, cv2.COLOR_BGR2RGB)
            if v.image is not None and v.order == "bgr" and color_order == "rgb"
            else v.image
            for v in views
        ]
        return images, color_order

    @staticmethod
    def _view_statuses(
        views: Sequence[View], pipeline_status: Sequence[ViewStatus]
    ) -> tuple[list[ViewStatus], tuple[str, ...]]:
        """Per view: the status (the caller's for views without image, else the pipeline's) and
        the problem of the view's image, if it had one."""
        statuses, problems = [], []
        for view, status in zip(views, pipeline_status):
            problem = ""
            if view.image is None:
                status, problem = view.status, view.reason
            elif status == ViewStatus.BAD_CALIBRATION and view.camera is not None:
                h, w = view.image.shape[:2]
                problem = size_mismatch(w, h, view.camera)
            elif status == ViewStatus.BAD_IMAGE:
                image = view.image
                problem = f"image of shape {image.shape} and type {image.dtype} is not 8-bit grey or colour"
            statuses.append(ViewStatus(status))
            problems.append(problem)
        return statuses, tuple(problems)

    def _smooth(self, result: PoseResult, stamp_ns: int, was_tracking: bool) -> PoseResult:
        settings, one_euro = self._temporal
        if not settings.temporal_filter:
            return result
        if not result.is_valid or (was_tracking and not self.pipeline.tracking):
            one_euro.reset()  # tracking lost: the next pose must not be pulled towards the old one
            return result
        filtered = one_euro(stamp_ns * 1e-9, result.keypoints_3d, result.valid)
        return dataclasses.replace(result, keypoints_3d=filtered)

    def _count(self, result: PoseResult) -> bool:
        """Counts ``result``; True if the plausibility rules rejected the whole skeleton."""
        self.stats.sets_processed += 1
        rejected = {reason: n for reason, n in result.rejected.items() if n}
        for reason, n in rejected.items():
            self.stats.joints_rejected[reason] = self.stats.joints_rejected.get(reason, 0) + n
        skeleton_rejected = bool(rejected) and not result.is_valid
        if skeleton_rejected:
            self.stats.skeletons_rejected += 1
            self.stats.last_rejection = result.reason
            self.stats.last_rejection_time = time.monotonic()
        if result.is_valid:
            self.stats.valid_outputs += 1
            self.stats.last_reason = ""
        else:
            self.stats.last_reason = result.reason or "no valid joint"
        return skeleton_rejected
