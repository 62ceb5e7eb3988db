"""One synchronised set of N camera views -> every person's 3D pose: the node's work, free of ROS.

The node decodes a set's messages into ``View``s (one per configured camera, in the ``cameras``
order) and hands them to ``SetProcessor.process``, which

- negotiates one channel order for the set (``lt_core``'s pipeline takes one and swaps channels
  on the small crops; only a set that mixes rgb and bgr cameras converts whole images, the bgr
  ones; mono images have no order);
- restarts tracking (every track ends, and with it its temporal filter) when time goes back: a
  stamp at or before the last processed one, or a reset requested from another thread (a
  camera's stamps jumped back);
- runs ``PosePipeline.process`` over all N views (``None`` image or camera where a view is not
  usable) with the set's stamp (the tracks' clock), so the result always has N views: a view
  without image keeps the status its ``View`` gives (missing, stale, bad_image,
  bad_calibration), the others get the pipeline's (ok, no_person, or bad_calibration for an
  image whose size differs from its camera);
- hands the optional One-Euro filter's settings to the pipeline, where every track smooths its
  own joints (``PosePipeline.set_filter``; settings changed from another thread take effect at
  the next set, in the worker);
- counts what it did in ``SetStats``, the one place of the node's counters: per set (valid
  outputs, people seen, tracks born and ended, whole-frame searches, refused track hints) and per
  person (the joints the pipeline's plausibility rules made invalid, by reason, and the skeletons
  they rejected whole: no plausible joint left of those the model triangulated).

The result has every person of the set (``PoseResult.people``); what the node publishes of it is
``conversions``' business. ``SetOutcome.skeleton_rejected`` marks a set whose people were ALL
rejected by the plausibility rules (nobody valid): the node then publishes nothing but its People
message (without them) and diagnostics.

Units: cameras and results in the pipeline's model unit (millimetres for every preset); the
filter's ``beta`` is given in 1/m (the node's parameter) and converted by the pipeline's tracker.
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
from lt_core.camera import Camera
from lt_core.filters import OneEuroFilter
from lt_core.pipeline import REJECTION_REASONS, PersonPose, PosePipeline, PoseResult, ViewStatus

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

    result: PoseResult  # all N views and every person, in the pipeline's unit
    problems: tuple[str, ...]  # (N,) what was wrong with a view's image in this set, "" if nothing was
    # Every person of the set was rejected by the plausibility rules (none of the joints the model
    # triangulated was left) and nobody is valid: the node publishes the set's People message
    # (without them) and diagnostics, no skeleton, poses or markers (an all-invalid skeleton
    # would read as "nobody seen").
    skeleton_rejected: bool = False


@dataclass(frozen=True)
class FilterSettings:
    """The One-Euro filter's settings, named as the node's parameters."""

    temporal_filter: bool = False  # on or off
    filter_min_cutoff: float = 1.0  # Hz
    filter_beta: float = 0.0  # 1/m: the cutoff rises by beta Hz per m/s of joint speed

    def pipeline_arguments(self) -> tuple[float | None, float]:
        """``PosePipeline.set_filter``'s arguments: (min_cutoff Hz or None for off, beta 1/m)."""
        return (self.filter_min_cutoff if self.temporal_filter else None), self.filter_beta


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
    valid_outputs: int = 0  # sets with at least one valid person
    tracking_resets: int = 0  # restarts because time went back
    people: int = 0  # valid people in the last set
    people_max: int = 0  # the most valid people of any set
    tracks_born: int = 0  # tracks confirmed (PipelineConfig.track_birth_frames)
    tracks_ended: int = 0  # confirmed tracks that ended (lost for track_lost_timeout_s, or a reset)
    last_track_id: int = 0  # the highest track id handed out: a restarted model process goes on after it
    refused_hints: int = 0  # people read through a track's crops but too far from it: id switches avoided
    detector_runs: int = 0  # sets in which the whole-frame person search ran
    frame_errors: int = 0
    last_error: str = ""
    last_reason: str = ""  # why the last result was invalid ("" if it was valid)
    # Joints made invalid by the plausibility rules, by reason (lt_core.pipeline.REJECTION_REASONS),
    # and people's skeletons left with no plausible joint: what a robot must not have acted on.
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
    "people",
    "people_max",
    "tracks_born",
    "tracks_ended",
    "refused_hints",
    "detector_runs",
    "last_track_id",
    "last_reason",
    "skeletons_rejected",
    "last_rejection",
    "last_rejection_time",  # time.monotonic(): one clock for all processes of the machine
)


def _in_full_size_pixels(result: PoseResult, views: Sequence[View]) -> PoseResult:
    """``result``'s 2D figures of reduced views (``View.reduction``): every person's 2D joints,
    crop boxes and reprojection errors, in the pixels of their cameras' full-size images (what
    the cameras' users measure in)."""
    factors = np.array([v.reduction for v in views], dtype=np.float64)
    if (factors == 1.0).all():
        return result
    return dataclasses.replace(result, people=tuple(_person_in_full_size(p, factors) for p in result.people))


def _person_in_full_size(person: PersonPose, factors: np.ndarray) -> PersonPose:
    # Reduced pixel k covers full-size pixels [k f, (k + 1) f): x_full = (x + 0.5) f - 0.5.
    keypoints_2d = (np.asarray(person.keypoints_2d) + 0.5) * factors[:, None, None] - 0.5
    boxes = (np.asarray(person.boxes) + 0.5) * factors[:, None] - 0.5
    errors = np.asarray(person.reprojection_errors) * factors
    return dataclasses.replace(person, keypoints_2d=keypoints_2d, boxes=boxes, reprojection_errors=errors)


def plausibility_rejected(person: PersonPose) -> bool:
    """The plausibility rules removed joints of ``person`` and none is left valid."""
    return not person.is_valid and any(person.rejected.values())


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
        self._filter_lock = threading.Lock()
        # Track ids are never reused, also by a model process started again after a crash.
        pipeline.tracker.reserve_ids_through(self.stats.last_track_id)
        self.set_filter(filter_settings or FilterSettings())
        self._apply_filter()  # before the first set: the pipeline validates it as well

    # -- settings and events from other threads -----------------------------------------------------
    @property
    def filter_settings(self) -> FilterSettings:
        return self._filter_settings

    def set_filter(self, settings: FilterSettings) -> None:
        """New filter settings; every track's filter starts afresh with the next set. Invalid
        values raise here, in the caller's thread."""
        OneEuroFilter(settings.filter_min_cutoff, settings.filter_beta)  # validates
        # The pipeline's tracks are the worker's: the settings reach them at its next set.
        with self._filter_lock:
            self._filter_settings = settings
            self._filter_changed = True

    def _apply_filter(self) -> None:
        with self._filter_lock:
            changed, settings = self._filter_changed, self._filter_settings
            self._filter_changed = False
        if changed:
            self.pipeline.set_filter(*settings.pipeline_arguments())

    def input_reductions(self, cameras: Sequence[Camera | None]) -> list[int]:
        """Per camera, the factor its next image may be decoded smaller by
        (``PosePipeline.input_reduction``); callable from the decoding thread."""
        return self.pipeline.input_reduction(cameras)

    def request_reset(self) -> None:
        """End every track (and its filter) at the next set (time jumped back on a camera)."""
        self._reset_requested.set()

    # -- the worker's side ------------------------------------------------------------------------
    def process(self, stamp_ns: int, views: Sequence[View]) -> SetOutcome:
        """Every person of one set: ``views`` one per camera, ``stamp_ns`` the set's stamp (ns)."""
        self._check_units(views)
        if self._reset_requested.is_set():  # a camera's stamps jumped back (the camera monitor)
            self._reset_requested.clear()
            self.pipeline.reset()
            self.stats.tracking_resets += 1
        self._apply_filter()
        images, color_order = self._negotiate_colour(views)
        result = self.pipeline.process(
            images, [v.camera for v in views], color_order=color_order, stamp_s=stamp_ns * 1e-9
        )
        # A set not later than the one before: the pipeline ended the tracks (its one rule).
        self.stats.tracking_resets += int(result.tracking_reset)
        statuses, problems = self._view_statuses(views, result.view_status)
        result = _in_full_size_pixels(dataclasses.replace(result, view_status=tuple(statuses)), views)
        rejected = self._count(result)
        self.stats.views_reduced += sum(v.reduction > 1 for v in views)
        return SetOutcome(result, problems, rejected)

    def _check_units(self, views: Sequence[View]) -> None:
        for v in views:
            if v.camera is not None and v.camera.unit != self.unit:
                raise ValueError(
                    f"camera {v.camera.name!r} is in {v.camera.unit}, the pipeline works in {self.unit}"
                )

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

    def _count(self, result: PoseResult) -> bool:
        """Counts ``result``; True if the plausibility rules rejected every person of the set
        (``SetOutcome.skeleton_rejected``)."""
        stats = self.stats
        stats.sets_processed += 1
        rejected_people = 0
        for person in result.people:
            for reason, n in person.rejected.items():
                if n:
                    stats.joints_rejected[reason] = stats.joints_rejected.get(reason, 0) + n
            if plausibility_rejected(person):
                rejected_people += 1
                stats.last_rejection = person.reason
                stats.last_rejection_time = time.monotonic()
        stats.skeletons_rejected += rejected_people
        valid = len(result.valid_people)
        stats.people = valid
        stats.people_max = max(stats.people_max, valid)
        stats.tracks_born += len(result.tracks_born)
        stats.tracks_ended += len(result.tracks_ended)
        stats.refused_hints += result.refused_hints
        stats.detector_runs += bool(result.detector_ran)
        stats.last_track_id = max([stats.last_track_id, *(p.track_id for p in result.people)])
        if valid:
            stats.valid_outputs += 1
            stats.last_reason = ""
        else:
            stats.last_reason = result.reason or "no valid joint"
        return bool(result.people) and not valid and rejected_people == len(result.people)
