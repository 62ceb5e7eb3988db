"""The triangulation node's bookkeeping, free of DDS so that it is tested without processes.

- ``NodeSettings`` / ``validate_settings``: the node's parameters, checked all at once (every
  problem is reported, not only the first) before anything is subscribed; the ``method`` rule
  is ``lt_core.models.resolve_preset``.
- ``build_pipeline``: the ``PosePipeline`` those settings ask for.
- ``CameraMonitor``: per-camera arrival times, rates, recent stamps, calibration and per-frame
  problems, and from them each camera's state (a ``lt_core.pipeline.ViewStatus``: ok / missing /
  stale / bad_calibration / bad_image) and the set of cameras the synchroniser should wait for.
- ``stamp_problem``: the header stamps an image is dropped for before synchronisation.
- ``describe_rebuild``: the log line of a synchroniser rebuilt over other cameras.
- ``LatestSlot``: the one-item hand-overs from the synchroniser callback to the decoding thread
  and from it to the worker; ``DecodeSchedule``: when the decoding thread takes the next set.
- ``RateMeter``, ``LatencyStats``: the numbers of the diagnostics.

Times given to these classes are ``time.monotonic()`` seconds unless a name says ``_ns`` (ROS
stamps, integer nanoseconds).
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import threading
import warnings
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lt_core.models import WEIGHTS_RANDOM, WEIGHTS_SHIPPED, resolve_preset, resolve_weights
from lt_core.pipeline import ViewStatus
from lt_core.precision import PRECISIONS
from lt_core.sync import TIME_JUMP_S

IMAGE_TRANSPORTS = ("raw", "compressed")
RIG_SUFFIXES = (".toml", ".yaml", ".yml")
SYNC_SLOP_PROBLEM = (
    "sync_slop must be > 0 (message_filters matches a set only when its stamp spread is strictly "
    "below the slop)"
)

# The recent stamps kept per camera to judge whether it can be synchronised (by arrival time, and at
# most that many: bounded memory whatever the frame rate). Several frames of a camera, because with
# periodic streams the nearest frame of the others matters, not their last one; and short, because
# one fitting stamp in it keeps a camera live for that long after its stamps went off (the grace,
# camera_timeout, only starts then).
STAMP_HISTORY_S = 1.0
STAMP_HISTORY_MAX = 64
NS_PER_S = 1_000_000_000


class ConfigError(ValueError):
    """Invalid node parameters; the message lists every problem found."""

    def __init__(self, problems: Sequence[str]):
        self.problems = list(problems)
        super().__init__("invalid parameters:\n  - " + "\n  - ".join(self.problems))


def stamp_problem(sec: int, nanosec: int) -> str:
    """Why an image with this header stamp (``builtin_interfaces/Time`` fields) must not reach the
    synchroniser; "" if it may.

    Negative seconds (before 1970, or a wrapped clock) and ``nanosec`` of a second or more (not a
    normalised Time: ``sec * 10**9 + nanosec`` would silently move it by seconds) are no instant to
    match; a zero stamp is a driver that never set it (small non-zero stamps are fine: simulation
    time starts at 0).
    """
    if sec < 0:
        return f"negative stamp (sec {sec})"
    if not 0 <= nanosec < NS_PER_S:
        return f"stamp nanosec {nanosec} is not below 10^9"
    if sec == 0 and nanosec == 0:
        return "zero stamp (header.stamp never set)"
    return ""


def matching_groups(stamps: Mapping[str, Sequence[int]], slop_ns: int) -> set[frozenset[str]]:
    """The sets of cameras whose stamps (per camera, integer ns) can be matched together: for every
    stamp, the cameras with a stamp in [stamp, stamp + slop) (a spread strictly below the slop, as
    the synchroniser matches). Every set of cameras that could form a set is part of one of them."""
    items = sorted((s, name) for name, camera_stamps in stamps.items() for s in camera_stamps)
    groups: set[frozenset[str]] = set()
    end = 0
    for i, (start, _) in enumerate(items):
        end = max(end, i)
        while end < len(items) and items[end][0] - start < slop_ns:
            end += 1
        groups.add(frozenset(name for _, name in items[i:end]))
    return groups


def _duration(ns: float) -> str:
    """'+60 ms', '-5.0 s': milliseconds up to a second."""
    return f"{ns / 1e6:+.0f} ms" if abs(ns) < NS_PER_S else f"{ns / NS_PER_S:+.1f} s"


def expand_topic(pattern: str, camera: str) -> str:
    """``/{camera}/image_raw`` -> ``/cam0/image_raw``."""
    return pattern.replace("{camera}", camera)


@dataclass(frozen=True)
class NodeSettings:
    """The node's parameters (see the node's README table for their meaning)."""

    cameras: tuple[str, ...]
    image_topic: str = "/{camera}/image_raw"
    camera_info_topic: str = "/{camera}/camera_info"
    image_transport: str = "raw"
    rectified: bool = False
    rig_file: str = ""
    rig_topic: str = "/camera_rig"
    world_frame: str = "world"
    model: str = "blazepose_vol_softmax"
    weights: str = WEIGHTS_SHIPPED
    device: str = "cpu"
    precision: str = "auto"
    num_threads: int = 0
    decode_threads: int = 1
    reduced_decoding: bool = True
    model_process: bool = True
    method: str = ""
    min_views: int = 2
    max_people: int = 8
    track_birth_frames: int = 3
    sync_slop: float = 0.02
    sync_queue_size: int = 10
    max_rate: float = 0.0
    publish_markers: bool = True
    camera_timeout: float = 1.0
    temporal_filter: bool = False
    filter_min_cutoff: float = 1.0
    filter_beta: float = 0.0
    pipeline_config: str = ""

    @property
    def decode_pool_size(self) -> int:
        """Threads decoding a set's images: ``decode_threads``, at most one per camera."""
        return min(self.decode_threads, len(self.cameras))

    def image_topics(self) -> dict[str, str]:
        suffix = "/compressed" if self.image_transport == "compressed" else ""
        return {c: expand_topic(self.image_topic, c) + suffix for c in self.cameras}

    def camera_info_topics(self) -> dict[str, str]:
        return {c: expand_topic(self.camera_info_topic, c) for c in self.cameras}


_FRAME_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_./-]*$")


MAX_PEOPLE = 64  # max_people's upper bound (a set's people share one batched 3D call)
MAX_TRACK_BIRTH_FRAMES = 1000


def validate_settings(
    values: Mapping[str, Any],
    shipped_weights: Callable[[str], str | None] = lambda preset: None,
) -> tuple[NodeSettings, str]:
    """Check parameter values; returns the settings and the model preset to run
    (``lt_core.models.resolve_preset`` of ``model`` and ``method``).

    ``weights`` comes back resolved to the file to load, '' for none: ``shipped`` (the default)
    becomes ``shipped_weights(preset)``, the weights the package ships for that preset ('' where
    it ships none or builds the preset with its weights); ``random`` becomes ''; anything else
    must be an existing file (``lt_core.models.resolve_weights``).

    Raises:
        ConfigError: listing every invalid value.
    """
    problems: list[str] = []
    known = {f.name for f in dataclasses.fields(NodeSettings)}
    unknown = sorted(set(values) - known)
    if unknown:
        problems.append(f"unknown setting(s) {unknown}")
    v = {k: values[k] for k in values if k in known}

    cameras = v.get("cameras")
    if cameras is None or isinstance(cameras, str) or len(cameras) == 0:
        problems.append('cameras is required: a non-empty list of camera names, e.g. cameras:="[cam0, cam1]"')
        cameras = ()
    cameras = tuple(str(c) for c in cameras)
    if any(not c.strip() for c in cameras):
        problems.append(f"cameras: names must not be empty, got {list(cameras)}")
    if len(set(cameras)) != len(cameras):
        problems.append(f"cameras: names must be distinct, got {list(cameras)}")
    if any("{" in c or "}" in c for c in cameras):
        problems.append(f"cameras: names must not contain braces, got {list(cameras)}")
    v["cameras"] = cameras
    try:
        settings = NodeSettings(**v)
    except TypeError as exc:  # a required field missing: only reachable with unknown keys removed
        raise ConfigError(problems + [str(exc)]) from None

    for name in ("image_topic", "camera_info_topic"):
        pattern = getattr(settings, name)
        if not pattern:
            problems.append(f"{name} must not be empty")
        elif "{camera}" not in pattern and len(cameras) > 1:
            problems.append(
                f"{name} {pattern!r} has no '{{camera}}' placeholder: all {len(cameras)} cameras would "
                "share one topic"
            )
        elif pattern.replace("{camera}", "").count("{") or pattern.replace("{camera}", "").count("}"):
            problems.append(f"{name} {pattern!r}: the only placeholder is '{{camera}}'")
    if settings.image_transport not in IMAGE_TRANSPORTS:
        problems.append(
            f"image_transport must be one of {IMAGE_TRANSPORTS}, got {settings.image_transport!r}"
        )
    if not settings.rig_file and not settings.rig_topic:
        problems.append(
            "no extrinsics: set rig_file (a .toml/.yaml rig) and/or rig_topic (lt_msgs/CameraRig)"
        )
    if settings.rig_file:
        if not settings.rig_file.lower().endswith(RIG_SUFFIXES):
            problems.append(f"rig_file {settings.rig_file!r} must end in one of {RIG_SUFFIXES}")
        elif not os.path.isfile(settings.rig_file):
            problems.append(f"rig_file {settings.rig_file!r} does not exist")
    if not settings.world_frame or not _FRAME_RE.match(settings.world_frame):
        problems.append(
            f"world_frame must be a tf2 frame id (no leading '/', no spaces), got {settings.world_frame!r}"
        )
    try:
        preset = resolve_preset(settings.model, settings.method)
        known_preset = True
    except ValueError as exc:
        problems.append(str(exc))
        preset, known_preset = settings.model, False
    # lt_core's one vocabulary of weights (lt_core.models.resolve_weights); resolved here to the
    # file to load, '' for none.
    resolved = None
    if settings.weights == WEIGHTS_SHIPPED:
        resolved = shipped_weights(preset)
    else:
        try:
            # An unknown preset is reported above; its weights are still checked (preset None).
            resolved = resolve_weights(preset if known_preset else None, settings.weights)
        except (FileNotFoundError, ValueError) as exc:
            problems.append(str(exc))
    settings = dataclasses.replace(settings, weights=resolved or "")
    if settings.pipeline_config and not os.path.isfile(settings.pipeline_config):
        problems.append(f"pipeline_config {settings.pipeline_config!r} does not exist")
    if settings.precision not in PRECISIONS:
        problems.append(f"precision must be one of {PRECISIONS}, got {settings.precision!r}")
    if not settings.device:
        problems.append("device must not be empty (cpu, cuda, cuda:1, ...)")

    def number(
        name: str, low: float, high: float = math.inf, *, low_open: bool = False, integer: bool = False
    ):
        value = getattr(settings, name)
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float))
            or (integer and not isinstance(value, int))
        ):
            problems.append(f"{name} must be {'an integer' if integer else 'a number'}, got {value!r}")
            return
        if not math.isfinite(value) or value < low or (low_open and value == low) or value > high:
            bound = f"> {low}" if low_open else f">= {low}"
            problems.append(
                f"{name} must be {bound}"
                + (f" and <= {high}" if high != math.inf else "")
                + f", got {value!r}"
            )

    number("min_views", 1, integer=True)
    number("max_people", 1, MAX_PEOPLE, integer=True)
    number("track_birth_frames", 1, MAX_TRACK_BIRTH_FRAMES, integer=True)
    number("num_threads", 0, integer=True)  # 0: torch's default
    number("decode_threads", 1, integer=True)
    if type(settings.sync_slop) in (int, float) and settings.sync_slop == 0:
        problems.append(SYNC_SLOP_PROBLEM)  # the usual mistake, said in words
    else:
        number("sync_slop", 0.0, low_open=True)
    number("sync_queue_size", 1, integer=True)
    number("max_rate", 0.0)
    number("camera_timeout", 0.0, low_open=True)
    number("filter_min_cutoff", 0.0, low_open=True)
    number("filter_beta", 0.0)
    if isinstance(settings.min_views, int) and cameras and settings.min_views > len(cameras):
        problems.append(
            f"min_views {settings.min_views} is more than the {len(cameras)} configured camera(s): "
            "no skeleton could ever be valid"
        )
    if problems:
        raise ConfigError(problems)
    return settings, preset


def shipped_weights(preset: str) -> str | None:
    """The weights file lt_core ships for ``preset``, or None (none ships, the preset is unknown, or
    it is built with its weights, blazepose_*: their model loads its own files, e.g. the V2V)."""
    try:
        return resolve_weights(preset, WEIGHTS_SHIPPED)
    except ValueError:  # an unknown preset, reported by the caller
        return None


def build_pipeline(settings: NodeSettings, preset: str):
    """The ``lt_core.pipeline.PosePipeline`` of the settings, and the ``pipeline_config`` values
    the node's parameters override (``"field: old -> new"``, to be logged).

    ``pipeline_config`` (a PipelineConfig YAML) gives the advanced settings; ``model`` (the
    resolved ``preset``), ``weights``, ``device``, ``precision`` (as given: "auto" is resolved by
    the pipeline), ``min_views``, ``max_people``, ``track_birth_frames`` and ``num_threads`` always
    override its values.

    Raises:
        ConfigError: unreadable config, unknown device, weights missing or not of the preset.
    """
    import torch

    from lt_core.pipeline import PipelineConfig, PosePipeline

    try:
        base = (
            PipelineConfig.from_yaml(settings.pipeline_config)
            if settings.pipeline_config
            else PipelineConfig()
        )
    except (OSError, ValueError) as exc:
        raise ConfigError([f"pipeline_config: {exc}"]) from None
    node_values = dict(
        model=preset,
        weights=settings.weights or WEIGHTS_RANDOM,  # resolved: a file, or none (random)
        device=settings.device,
        precision=settings.precision,
        min_views=settings.min_views,
        max_people=settings.max_people,
        track_birth_frames=settings.track_birth_frames,
        max_threads=settings.num_threads or base.max_threads,
    )
    overridden = []
    if settings.pipeline_config:
        overridden = [
            f"{k}: {getattr(base, k)!r} -> {v!r}" for k, v in node_values.items() if getattr(base, k) != v
        ]
    try:
        device = torch.device(settings.device)
    except (RuntimeError, ValueError) as exc:
        raise ConfigError([f"device {settings.device!r} is not a torch device: {exc}"]) from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError([f"device {settings.device!r}: CUDA is not available on this machine"])
    if not settings.weights:
        # Random weights, but the same ones every run: reproducible tests and timings.
        torch.manual_seed(0)
    try:
        with warnings.catch_warnings():
            # The node logs lt_core.precision.precision_warning itself, through ROS logging.
            warnings.filterwarnings("ignore", message="precision bf16", category=RuntimeWarning)
            return PosePipeline(dataclasses.replace(base, **node_values)), overridden
    except FileNotFoundError as exc:
        raise ConfigError([f"weights: {exc}"]) from None
    except ValueError as exc:  # WeightsMismatchError, unreadable checkpoints, invalid settings
        raise ConfigError([f"cannot build the model: {exc}"]) from None
    except RuntimeError as exc:  # torch: device errors, out of memory
        raise ConfigError([f"cannot build the model on {settings.device}: {exc}"]) from None


class RateMeter:
    """Events per second over the last ``window`` seconds."""

    def __init__(self, window: float = 2.0, max_events: int = 4096):
        self.window = float(window)
        self._times: deque[float] = deque(maxlen=max_events)
        self.count = 0

    def tick(self, now: float) -> None:
        self._times.append(now)
        self.count += 1

    def rate(self, now: float) -> float:
        times = self._times
        while times and times[0] <= now - self.window:
            times.popleft()
        # Events in the window over the window length: a stream that stops decays to 0 within
        # one window, and a single early event does not read as a huge rate.
        return len(times) / self.window


class LatencyStats:
    """Mean and 95th percentile of the last ``size`` values (seconds)."""

    def __init__(self, size: int = 200):
        self._values: deque[float] = deque(maxlen=size)

    def add(self, seconds: float) -> None:
        if math.isfinite(seconds):
            self._values.append(float(seconds))

    def __len__(self) -> int:
        return len(self._values)

    def mean(self) -> float:
        return float(np.mean(self._values)) if self._values else math.nan

    def p95(self) -> float:
        return float(np.percentile(np.asarray(self._values), 95)) if self._values else math.nan


class LatestSlot:
    """Single-item hand-over between threads: ``put`` replaces an unconsumed item (counted in
    ``dropped``), ``take`` waits for one. Memory stays at one item however fast producers are."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._item: Any = None
        self._full = False
        self._closed = False
        self.put_count = 0
        self.dropped = 0

    def put(self, item: Any) -> bool:
        """Store ``item``; True if it replaced one the consumer had not taken."""
        with self._cond:
            replaced = self._full
            if replaced:
                self.dropped += 1
            self._item, self._full = item, True
            self.put_count += 1
            self._cond.notify()
            return replaced

    def take(self, timeout: float | None = None) -> Any:
        """The newest item (and empty the slot), or None after ``timeout`` or once closed."""
        with self._cond:
            if not self._full and not self._closed:
                self._cond.wait(timeout)
            if not self._full:
                return None
            item, self._item, self._full = self._item, None, False
            return item

    def clear(self) -> bool:
        """Drop a waiting item (not counted as dropped: used on resets); True if there was one."""
        with self._cond:
            had = self._full
            self._item, self._full = None, False
            return had

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    @property
    def closed(self) -> bool:
        return self._closed


class DecodeSchedule:
    """When the decoding thread should take the next set: just in time for the worker.

    The node decodes set k + 1 while the worker runs the model on set k (decoding releases the
    GIL, so the two overlap on two cores). Taken as soon as the worker starts, set k + 1 would wait
    decoded for the rest of the model's run and be that much older when published; so it is taken
    ``decode_s`` (a running mean) before the worker is expected to be free, ``process_s`` (a
    running mean) after the worker's start, and not before ``max_rate`` allows the next start.
    While a decoded set waits for the worker, nothing is due (the next set is taken once the
    worker takes it); with the worker free, the next set is due at once. Thread-safe.
    """

    SMOOTHING = 0.2  # weight of the newest duration in the running means

    def __init__(self) -> None:
        self._cond = threading.Condition()  # re-entrant: due() is called under it
        self.decode_s = 0.0  # running mean of fetching and decoding a set, s
        self.process_s = 0.0  # running mean of the worker's run on a set, s
        self._busy_since: float | None = None  # the worker's start on its current set
        self._next_start = -math.inf  # the earliest next start max_rate allows
        self._waiting = False  # a decoded set waits for the worker

    def _mean(self, mean: float, value: float) -> float:
        return value if mean == 0.0 else mean + self.SMOOTHING * (value - mean)

    def due(self) -> float:
        """When the decoding thread should take the next set (inf: not before the worker takes
        the one waiting)."""
        with self._cond:
            if self._waiting:
                return math.inf
            free = self._busy_since + self.process_s if self._busy_since is not None else -math.inf
            return max(free, self._next_start) - self.decode_s

    def wait_until_due(self, stop: threading.Event, clock: Callable[[], float], poll: float = 0.2) -> bool:
        """Block until the next set is due (True) or ``stop`` is set (False); looks at ``stop`` at
        least every ``poll`` seconds and at the schedule whenever the worker starts or finishes."""
        while not stop.is_set():
            with self._cond:
                wait = self.due() - clock()
                if wait <= 0.0:
                    return True
                self._cond.wait(min(wait, poll))
        return False

    def decoded(self, seconds: float) -> None:
        """A set was fetched and decoded in ``seconds`` (from the request for it) and handed to
        the worker."""
        with self._cond:
            self.decode_s = self._mean(self.decode_s, seconds)
            self._waiting = True

    def started(self, now: float, min_interval: float = 0.0) -> None:
        """The worker took the decoded set at ``now``; its next start is ``min_interval`` later at
        the earliest (``1 / max_rate``)."""
        with self._cond:
            self._busy_since, self._waiting = now, False
            self._next_start = now + min_interval
            self._cond.notify_all()

    def finished(self, now: float) -> None:
        """The worker is done with its set at ``now``."""
        with self._cond:
            if self._busy_since is not None:
                self.process_s = self._mean(self.process_s, now - self._busy_since)
            self._busy_since = None
            self._cond.notify_all()


@dataclass
class CameraRecord:
    """What the node knows about one camera."""

    name: str
    rate: RateMeter = field(default_factory=RateMeter)
    received: int = 0  # images with a usable stamp (those offered to the synchroniser)
    matched: int = 0  # images that were part of a synchronised set
    last_arrival: float | None = None
    last_stamp_ns: int | None = None
    # (arrival, stamp_ns) of the recent images: what staleness is judged by (see STAMP_HISTORY_S).
    stamps: deque = field(default_factory=lambda: deque(maxlen=STAMP_HISTORY_MAX))
    calibration: Any = None  # lt_core Camera in the model's unit, or None
    calibration_problem: str = "no camera_info received yet"
    info_received: int = 0
    frame_state: ViewStatus = ViewStatus.OK  # from the last set this camera was part of
    frame_problem: str = ""
    frame_time: float | None = None
    stale_since: float | None = None  # first update that found its stamps unmatchable
    stale: bool = False
    stale_reason: str = ""
    time_jumps: int = 0
    bad_stamps: int = 0  # images dropped before synchronisation for their stamp (stamp_problem)
    bad_stamp_problem: str = ""  # the last one's
    bad_stamp_time: float | None = None


class CameraMonitor:
    """Per-camera state from arrivals, stamps, calibrations and per-frame results.

    States, in order of precedence:
      missing          no image with a usable stamp for ``timeout`` seconds (or none yet; the
                       reason names dropped images with bad stamps, ``on_bad_stamp``);
      stale            images arrive, but for ``timeout`` seconds (the grace) none of their recent
                       stamps (``STAMP_HISTORY_S``) could be matched within ``slop`` with the
                       consensus: the largest group of cameras (at least two) whose stamps can be
                       matched together, on a tie the one whose cameras come first in ``names``.
                       A camera with a wrong clock, or stamps a constant offset off: waiting for it
                       would stop every set;
      bad_calibration  no valid camera_info / no extrinsics, or the image size does not match
                       the camera_info;
      bad_image        the last image could not be decoded (and that was less than ``timeout``
                       seconds ago);
      ok.

    Without a consensus (fewer than two cameras, or no two whose stamps match) no camera is
    stale: there is no telling which one is off, and the synchroniser's diagnostics say that no set
    forms. Missing and stale cameras are left out of synchronisation (``live_cameras``) so the
    others keep producing sets; a missing camera is taken back at its next image, a stale one at
    the first ``update`` after one of its stamps fits the consensus again. Thread-safe.

    Args:
        names: the configured cameras.
        timeout: ``camera_timeout``, seconds.
        slop: the synchroniser's ``sync_slop``, seconds (a set's stamp spread is below it).
    """

    def __init__(self, names: Sequence[str], timeout: float, slop: float = NodeSettings.sync_slop):
        self.names = tuple(names)
        self.timeout = float(timeout)
        self.slop = float(slop)
        self._slop_ns = int(round(self.slop * NS_PER_S))
        self._order = {n: i for i, n in enumerate(self.names)}
        self._lock = threading.RLock()
        self.records = {n: CameraRecord(n) for n in self.names}

    # -- inputs --------------------------------------------------------------------------------
    def on_image(self, name: str, stamp_ns: int, now: float) -> bool:
        """Record an image arrival; True if its stamp jumped back (> TIME_JUMP_S) on this camera."""
        with self._lock:
            rec = self.records[name]
            rec.received += 1
            rec.rate.tick(now)
            rec.last_arrival = now
            jumped = rec.last_stamp_ns is not None and stamp_ns < rec.last_stamp_ns - int(TIME_JUMP_S * 1e9)
            if jumped:
                rec.time_jumps += 1
            rec.last_stamp_ns = stamp_ns
            rec.stamps.append((now, stamp_ns))
            self._trim(rec, now)
            return jumped

    def on_bad_stamp(self, name: str, problem: str, now: float) -> int:
        """Count an image dropped for its stamp (``stamp_problem``: no arrival, the camera is
        missing if all its images are such); returns the camera's count of them."""
        with self._lock:
            rec = self.records[name]
            rec.bad_stamps += 1
            rec.bad_stamp_problem, rec.bad_stamp_time = problem, now
            return rec.bad_stamps

    def set_calibration(self, name: str, camera: Any, problem: str = "") -> None:
        """The camera (None with a ``problem`` when its calibration is unusable)."""
        with self._lock:
            rec = self.records[name]
            rec.calibration = camera
            rec.calibration_problem = "" if camera is not None else (problem or "invalid calibration")

    def count_info(self, name: str) -> None:
        with self._lock:
            self.records[name].info_received += 1

    def calibration(self, name: str):
        with self._lock:
            return self.records[name].calibration

    def on_matched(self, names: Sequence[str]) -> None:
        with self._lock:
            for n in names:
                self.records[n].matched += 1

    def report_frame(self, name: str, state: ViewStatus, problem: str, now: float) -> None:
        """What happened to this camera's image in the last processed set (only bad_image and
        bad_calibration change the camera's state, for ``timeout`` seconds)."""
        with self._lock:
            rec = self.records[name]
            rec.frame_state, rec.frame_problem, rec.frame_time = state, problem, now

    def report_set(
        self, names: Sequence[str], had_image: Sequence[bool], outcome, now: float
    ) -> list[tuple[str, str]]:
        """Record a processed set (``outcome``: a ``set_processor.SetOutcome`` over ``names``,
        ``had_image``: per camera whether its image was decoded); returns (camera, warning) for the
        cameras whose image had a problem (bad image, size not that of its camera_info)."""
        warnings = []
        for name, decoded, status, problem in zip(
            names, had_image, outcome.result.view_status, outcome.problems
        ):
            if problem:
                self.report_frame(name, status, problem, now)
                what = (
                    f"bad image, skipped: {problem}"
                    if status == ViewStatus.BAD_IMAGE
                    else f"{problem}; camera excluded"
                )
                warnings.append((name, f"camera {name}: {what}"))
            elif decoded:
                self.report_frame(name, ViewStatus.OK, "", now)
        return warnings

    # -- evaluation ----------------------------------------------------------------------------
    def update(self, now: float) -> None:
        """Re-evaluate staleness (call periodically: the grace and the taking back happen here)."""
        with self._lock:
            judged = []
            for rec in self.records.values():
                self._trim(rec, now)
                if not self._arriving(rec, now):
                    rec.stale_since, rec.stale, rec.stale_reason = None, False, ""  # missing instead
                elif rec.stamps:
                    judged.append(rec)
                # An arriving camera with no recent stamp (slower than STAMP_HISTORY_S) keeps its
                # state until its next image: there is nothing new to judge it by.
            consensus = self._consensus(judged)
            for rec in judged:
                if not consensus or rec.name in consensus:
                    rec.stale_since, rec.stale, rec.stale_reason = None, False, ""
                    continue
                if rec.stale_since is None:
                    rec.stale_since = now
                if now - rec.stale_since >= self.timeout:
                    rec.stale = True
                    rec.stale_reason = self._stale_reason(rec, consensus)

    def _trim(self, rec: CameraRecord, now: float) -> None:
        while rec.stamps and rec.stamps[0][0] < now - STAMP_HISTORY_S:
            rec.stamps.popleft()

    def _consensus(self, recs: Sequence[CameraRecord]) -> frozenset[str]:
        """The largest group of cameras whose recent stamps can be matched within the slop (a tie
        goes to the group of the earlier configured cameras: deterministic, and stable from one
        update to the next); empty if no two cameras match."""
        groups = matching_groups({r.name: [s for _, s in r.stamps] for r in recs}, self._slop_ns)
        best = min(groups, key=lambda g: (-len(g), sorted(self._order[n] for n in g)), default=frozenset())
        return best if len(best) >= 2 else frozenset()

    def _stale_reason(self, rec: CameraRecord, consensus: frozenset[str]) -> str:
        # The offset to the consensus cameras' images that arrived closest to this camera's newest:
        # the frame it belongs to (the nearest stamp could be a neighbouring frame's).
        arrival, stamp = rec.stamps[-1]
        peers = [
            min(self.records[n].stamps, key=lambda e: abs(e[0] - arrival))[1]
            for n in sorted(consensus, key=self._order.__getitem__)
        ]
        slop = f"{self.slop * 1e3:g} ms" if self.slop < 1.0 else f"{self.slop:g} s"
        return (
            f"stamps {_duration(stamp - float(np.median(peers)))} off the other cameras' (slop {slop}): "
            "left out of synchronisation"
        )

    def _arriving(self, rec: CameraRecord, now: float) -> bool:
        return rec.last_arrival is not None and now - rec.last_arrival <= self.timeout

    def _bad_stamp_note(self, rec: CameraRecord, now: float) -> str:
        """The last bad stamp if it was less than ``timeout`` seconds ago, else ''."""
        recent = rec.bad_stamp_time is not None and now - rec.bad_stamp_time <= self.timeout
        return rec.bad_stamp_problem if recent else ""

    def live_cameras(self, now: float) -> tuple[str, ...]:
        """Cameras the synchroniser should wait for (configured order): arriving and not stale."""
        with self._lock:
            return tuple(n for n, r in self.records.items() if self._arriving(r, now) and not r.stale)

    def state(self, name: str, now: float) -> tuple[ViewStatus, str]:
        """(state, reason) of one camera."""
        with self._lock:
            rec = self.records[name]
            bad_stamp = self._bad_stamp_note(rec, now)
            dropped = f"images dropped for their stamps ({rec.bad_stamps} so far, last: {bad_stamp})"
            if rec.last_arrival is None:
                return ViewStatus.MISSING, dropped if bad_stamp else "no image received yet"
            silent = now - rec.last_arrival
            if silent > self.timeout:
                usable = " with a usable stamp" if bad_stamp else ""
                why = f": {dropped}" if bad_stamp else f" (camera_timeout {self.timeout:g} s)"
                return ViewStatus.MISSING, f"no image{usable} for {silent:.1f} s{why}"
            if rec.stale:
                return ViewStatus.STALE, rec.stale_reason
            if rec.calibration is None:
                return ViewStatus.BAD_CALIBRATION, rec.calibration_problem
            recent = rec.frame_time is not None and now - rec.frame_time <= self.timeout
            if recent and rec.frame_state in (ViewStatus.BAD_CALIBRATION, ViewStatus.BAD_IMAGE):
                return rec.frame_state, rec.frame_problem
            return ViewStatus.OK, ""

    def absent_status(self, name: str, now: float) -> ViewStatus:
        """The status of a camera that has no image in a set: stale if its stamps are off, else missing."""
        return ViewStatus.STALE if self.state(name, now)[0] == ViewStatus.STALE else ViewStatus.MISSING

    def states(self, now: float) -> dict[str, tuple[ViewStatus, str]]:
        with self._lock:
            return {n: self.state(n, now) for n in self.names}

    def snapshot(self, now: float) -> dict[str, dict[str, Any]]:
        """Per camera: state, reason, rate (Hz), counters, age of the last image, and the last bad
        stamp (``stamp_problem``, '' unless one came in the last ``timeout`` seconds)."""
        with self._lock:
            out = {}
            for n, rec in self.records.items():
                state, reason = self.state(n, now)
                out[n] = {
                    "state": state,
                    "reason": reason,
                    "rate_hz": rec.rate.rate(now),
                    "received": rec.received,
                    "matched": rec.matched,
                    "camera_info_received": rec.info_received,
                    "last_image_age_s": (now - rec.last_arrival)
                    if rec.last_arrival is not None
                    else math.inf,
                    "time_jumps": rec.time_jumps,
                    "bad_stamps": rec.bad_stamps,
                    "stamp_problem": self._bad_stamp_note(rec, now),
                }
            return out


def describe_rebuild(
    previous: Sequence[str], live: Sequence[str], ever_live: set[str], states: Mapping[str, tuple[str, str]]
) -> tuple[str, bool]:
    """The log line of a synchroniser rebuilt from the cameras ``previous`` to ``live``, and
    whether it is a warning (a camera was left out). ``ever_live``: cameras synchronised before
    this rebuild; ``states``: ``CameraMonitor.states``."""
    gone = [n for n in previous if n not in live]
    back = [n for n in live if n not in previous and n in ever_live]
    new = [n for n in live if n not in previous and n not in ever_live]
    parts = []
    if gone:
        parts.append("without " + ", ".join(f"{n} ({states[n][0]}: {states[n][1]})" for n in gone))
    if back:
        parts.append(", ".join(back) + " back")
    if new:
        parts.append("first images from " + ", ".join(new))
    message = f"synchronising {list(live)}" + (f": {'; '.join(parts)}" if parts else "")
    return message, bool(gone)
