"""The triangulation node's bookkeeping, free of DDS so that it is tested without processes.

- ``NodeSettings`` / ``validate_settings``: the node's parameters, checked all at once (every
  problem is reported, not only the first) before anything is subscribed.
- ``resolve_preset``: the ``method`` parameter's rule for choosing a model preset.
- ``CameraMonitor``: per-camera arrival times, rates, stamps, calibration and per-frame problems,
  and from them each camera's state (ok / missing / stale / bad_calibration / bad_image) and the
  set of cameras the synchroniser should wait for.
- ``LatestSlot``: the one-item hand-over from the synchroniser callback to the worker thread.
- ``RateMeter``, ``LatencyStats``: the numbers of the diagnostics.
- ``expand_result``: a pipeline result over the usable views widened to all configured cameras.
- ``DiagnosticEntry`` builders: what /diagnostics says, as plain values.

Times given to these classes are ``time.monotonic()`` seconds unless a name says ``_ns`` (ROS
stamps, integer nanoseconds).
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import threading
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

# Camera states, the names used in diagnostics and lt_msgs/CameraContribution (same meanings).
OK = "ok"
MISSING = "missing"
STALE = "stale"
BAD_CALIBRATION = "bad_calibration"
BAD_IMAGE = "bad_image"
CAMERA_STATES = (OK, MISSING, STALE, BAD_CALIBRATION, BAD_IMAGE)

# diagnostic_msgs/DiagnosticStatus levels.
LEVEL_OK, LEVEL_WARN, LEVEL_ERROR = 0, 1, 2

IMAGE_TRANSPORTS = ("raw", "compressed")
PRECISIONS = ("fp32", "bf16")
METHODS = ("ransac", "algebraic", "volumetric")
# The preset chosen within a family (``live``, ``tiny``, ``paper_h36m``) for each method.
METHOD_SUFFIX = {"algebraic": "alg", "ransac": "ransac", "volumetric": "vol_softmax"}
_PRESET_SUFFIXES = ("alg_noconf", "alg", "ransac", "vol_softmax", "vol_sum", "vol_conf")
RIG_SUFFIXES = (".toml", ".yaml", ".yml")

# A stamp more than this far behind the camera's previous one is a time jump (bag loop, clock
# reset), not reordering.
TIME_JUMP_S = 1.0


class ConfigError(ValueError):
    """Invalid node parameters; the message lists every problem found."""

    def __init__(self, problems: Sequence[str]):
        self.problems = list(problems)
        super().__init__("invalid parameters:\n  - " + "\n  - ".join(self.problems))


def preset_family(preset: str) -> str:
    """``live_vol_sum`` -> ``live``; ``paper_h36m_alg`` -> ``paper_h36m``."""
    for suffix in _PRESET_SUFFIXES:
        if preset.endswith("_" + suffix):
            return preset[: -len(suffix) - 1]
    return preset


def resolve_preset(model: str, method: str, presets: Mapping[str, Any]) -> str:
    """The model preset to run for the ``model`` and ``method`` parameters.

    Rule: ``method`` empty -> ``model`` itself. Otherwise, if ``model`` already uses that method
    it is kept (so ``live_vol_sum`` + ``volumetric`` stays ``live_vol_sum``); else the preset of
    the same family for the method: ``<family>_alg``, ``<family>_ransac`` or
    ``<family>_vol_softmax`` (``live_vol_softmax`` + ``ransac`` -> ``live_ransac``).

    Args:
        presets: name -> config with a ``method`` attribute (``lt_core.models.PRESETS``).

    Raises:
        ValueError: unknown preset or method, or no preset of that family for the method.
    """
    if model not in presets:
        raise ValueError(f"model: unknown preset {model!r}; valid presets: {sorted(presets)}")
    if not method:
        return model
    if method not in METHODS:
        raise ValueError(f"method must be '' (the preset's own) or one of {METHODS}, got {method!r}")
    if presets[model].method == method:
        return model
    candidate = f"{preset_family(model)}_{METHOD_SUFFIX[method]}"
    if candidate not in presets:
        raise ValueError(f"method {method!r}: the family of preset {model!r} has no {method} preset "
                         f"(looked for {candidate!r}); choose the model preset directly")
    return candidate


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
    model: str = "live_alg"
    weights: str = ""
    device: str = "cpu"
    precision: str = "fp32"
    num_threads: int = 0
    decode_threads: int = 1
    method: str = ""
    min_views: int = 2
    sync_slop: float = 0.02
    sync_queue_size: int = 10
    max_rate: float = 0.0
    publish_markers: bool = True
    camera_timeout: float = 1.0
    temporal_filter: bool = False
    filter_min_cutoff: float = 1.0
    filter_beta: float = 0.0
    pipeline_config: str = ""

    def image_topics(self) -> dict[str, str]:
        suffix = "/compressed" if self.image_transport == "compressed" else ""
        return {c: expand_topic(self.image_topic, c) + suffix for c in self.cameras}

    def camera_info_topics(self) -> dict[str, str]:
        return {c: expand_topic(self.camera_info_topic, c) for c in self.cameras}


_FRAME_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_./-]*$")


WEIGHTS_RANDOM = "random"  # the weights value that asks for a (seeded) random initialisation


def validate_settings(values: Mapping[str, Any], presets: Mapping[str, Any],
                      shipped_weights: Callable[[str], str | None] = lambda preset: None) -> tuple[NodeSettings, str]:
    """Check parameter values; returns the settings and the model preset to run.

    ``weights`` comes back resolved: '' (the default) becomes ``shipped_weights(preset)``, the
    weights the package ships for that preset, or stays '' (random) where it ships none;
    ``random`` becomes '' (random initialisation); anything else must be an existing file.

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
        problems.append("cameras is required: a non-empty list of camera names, e.g. cameras:=\"[cam0, cam1]\"")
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
            problems.append(f"{name} {pattern!r} has no '{{camera}}' placeholder: all {len(cameras)} cameras would "
                            "share one topic")
        elif pattern.replace("{camera}", "").count("{") or pattern.replace("{camera}", "").count("}"):
            problems.append(f"{name} {pattern!r}: the only placeholder is '{{camera}}'")
    if settings.image_transport not in IMAGE_TRANSPORTS:
        problems.append(f"image_transport must be one of {IMAGE_TRANSPORTS}, got {settings.image_transport!r}")
    if not settings.rig_file and not settings.rig_topic:
        problems.append("no extrinsics: set rig_file (a .toml/.yaml rig) and/or rig_topic (lt_msgs/CameraRig)")
    if settings.rig_file:
        if not settings.rig_file.lower().endswith(RIG_SUFFIXES):
            problems.append(f"rig_file {settings.rig_file!r} must end in one of {RIG_SUFFIXES}")
        elif not os.path.isfile(settings.rig_file):
            problems.append(f"rig_file {settings.rig_file!r} does not exist")
    if not settings.world_frame or not _FRAME_RE.match(settings.world_frame):
        problems.append(f"world_frame must be a tf2 frame id (no leading '/', no spaces), got {settings.world_frame!r}")
    try:
        preset = resolve_preset(settings.model, settings.method, presets)
    except ValueError as exc:
        problems.append(str(exc))
        preset = settings.model
    if settings.weights == WEIGHTS_RANDOM:
        settings = dataclasses.replace(settings, weights="")
    elif not settings.weights:
        settings = dataclasses.replace(settings, weights=shipped_weights(preset) or "")
    elif not os.path.isfile(settings.weights):
        problems.append(f"weights file not found: {settings.weights!r} (weights:='' for the preset's shipped "
                        f"weights, weights:={WEIGHTS_RANDOM} for a random initialisation)")
    if settings.pipeline_config and not os.path.isfile(settings.pipeline_config):
        problems.append(f"pipeline_config {settings.pipeline_config!r} does not exist")
    if settings.precision not in PRECISIONS:
        problems.append(f"precision must be one of {PRECISIONS}, got {settings.precision!r}")
    if not settings.device:
        problems.append("device must not be empty (cpu, cuda, cuda:1, ...)")

    def number(name: str, low: float, high: float = math.inf, *, low_open: bool = False, integer: bool = False):
        value = getattr(settings, name)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or (integer and not isinstance(value, int)):
            problems.append(f"{name} must be {'an integer' if integer else 'a number'}, got {value!r}")
            return
        if not math.isfinite(value) or value < low or (low_open and value == low) or value > high:
            bound = f"> {low}" if low_open else f">= {low}"
            problems.append(f"{name} must be {bound}" + (f" and <= {high}" if high != math.inf else "") + f", got {value!r}")

    number("min_views", 1, integer=True)
    number("num_threads", 0, integer=True)  # 0: torch's default
    number("decode_threads", 1, integer=True)
    number("sync_slop", 0.0)
    number("sync_queue_size", 1, integer=True)
    number("max_rate", 0.0)
    number("camera_timeout", 0.0, low_open=True)
    number("filter_min_cutoff", 0.0, low_open=True)
    number("filter_beta", 0.0)
    if isinstance(settings.min_views, int) and cameras and settings.min_views > len(cameras):
        problems.append(f"min_views {settings.min_views} is more than the {len(cameras)} configured camera(s): "
                        "no skeleton could ever be valid")
    if problems:
        raise ConfigError(problems)
    return settings, preset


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


@dataclass
class CameraRecord:
    """What the node knows about one camera."""

    name: str
    rate: RateMeter = field(default_factory=RateMeter)
    received: int = 0  # images
    matched: int = 0  # images that were part of a synchronised set
    last_arrival: float | None = None
    last_stamp_ns: int | None = None
    calibration: Any = None  # lt_core Camera in the model's unit, or None
    calibration_problem: str = "no camera_info received yet"
    info_received: int = 0
    frame_state: str = OK  # from the last set this camera was part of
    frame_problem: str = ""
    frame_time: float | None = None
    stale_since: float | None = None  # first time the stamps looked off (stale after camera_timeout)
    stale: bool = False
    time_jumps: int = 0


class CameraMonitor:
    """Per-camera state from arrivals, stamps, calibrations and per-frame results.

    States, in order of precedence:
      missing          no image for ``timeout`` seconds (or none yet);
      stale            images arrive, but their stamps have been more than ``timeout`` seconds
                       away from the majority of the other cameras' stamps for ``timeout``
                       seconds (a camera with a wrong clock or a huge delay: never matchable);
      bad_calibration  no valid camera_info / no extrinsics, or the image size does not match
                       the camera_info;
      bad_image        the last image could not be decoded (and that was less than ``timeout``
                       seconds ago);
      ok.

    Missing and stale cameras are left out of synchronisation (``live_cameras``) so the others
    keep producing sets; they are taken back as soon as they are healthy again. Thread-safe.
    """

    def __init__(self, names: Sequence[str], timeout: float):
        self.names = tuple(names)
        self.timeout = float(timeout)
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
            return jumped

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

    def report_frame(self, name: str, state: str, problem: str, now: float) -> None:
        """What happened to this camera's image in the last processed set."""
        with self._lock:
            rec = self.records[name]
            rec.frame_state, rec.frame_problem, rec.frame_time = state, problem, now

    # -- evaluation ----------------------------------------------------------------------------
    def update(self, now: float) -> None:
        """Re-evaluate staleness (call periodically)."""
        with self._lock:
            arriving = [r for r in self.records.values() if self._arriving(r, now) and r.last_stamp_ns is not None]
            limit = int(self.timeout * 1e9)
            for rec in self.records.values():
                if rec not in arriving or len(arriving) < 3:
                    # With fewer than three cameras there is no majority to tell which is off.
                    rec.stale_since, rec.stale = None, False
                    continue
                others = [r.last_stamp_ns for r in arriving if r is not rec]
                agreeing = sum(abs(s - rec.last_stamp_ns) <= limit for s in others)
                off = agreeing == 0 and self._others_agree(others, limit)
                if not off:
                    rec.stale_since, rec.stale = None, False
                elif rec.stale_since is None:
                    rec.stale_since = now
                elif now - rec.stale_since >= self.timeout:
                    rec.stale = True

    @staticmethod
    def _others_agree(stamps: Sequence[int], limit: int) -> bool:
        """Whether a strict majority of ``stamps`` lie within ``limit`` of their median."""
        median = float(np.median(stamps))
        close = sum(abs(s - median) <= limit for s in stamps)
        return close * 2 > len(stamps)

    def _arriving(self, rec: CameraRecord, now: float) -> bool:
        return rec.last_arrival is not None and now - rec.last_arrival <= self.timeout

    def live_cameras(self, now: float) -> tuple[str, ...]:
        """Cameras the synchroniser should wait for (configured order): arriving and not stale."""
        with self._lock:
            return tuple(n for n, r in self.records.items() if self._arriving(r, now) and not r.stale)

    def state(self, name: str, now: float) -> tuple[str, str]:
        """(state, reason) of one camera."""
        with self._lock:
            rec = self.records[name]
            if rec.last_arrival is None:
                return MISSING, "no image received yet"
            silent = now - rec.last_arrival
            if silent > self.timeout:
                return MISSING, f"no image for {silent:.1f} s (camera_timeout {self.timeout:g} s)"
            if rec.stale:
                return STALE, "image stamps are more than camera_timeout away from the other cameras'"
            if rec.calibration is None:
                return BAD_CALIBRATION, rec.calibration_problem
            recent = rec.frame_time is not None and now - rec.frame_time <= self.timeout
            if recent and rec.frame_state in (BAD_CALIBRATION, BAD_IMAGE):
                return rec.frame_state, rec.frame_problem
            return OK, ""

    def states(self, now: float) -> dict[str, tuple[str, str]]:
        with self._lock:
            return {n: self.state(n, now) for n in self.names}

    def snapshot(self, now: float) -> dict[str, dict[str, Any]]:
        """Per camera: state, reason, rate (Hz), counters, age of the last image."""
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
                    "last_image_age_s": (now - rec.last_arrival) if rec.last_arrival is not None else math.inf,
                    "time_jumps": rec.time_jumps,
                }
            return out


def expand_result(result, used: Sequence[int], n: int, statuses: Sequence[str]):
    """A ``PoseResult`` over the views ``used`` (indices into n cameras) widened to all n views.

    Views not in ``used`` get ``statuses[i]``, no 2D joints, no box, not used. ``statuses`` has
    one entry per view; the entries of used views are replaced by the result's own.
    """
    used = list(used)
    if len(used) != len(result.view_status):
        raise ValueError(f"{len(used)} used views for a result with {len(result.view_status)} views")
    j = result.keypoints_3d.shape[0]
    kp2d = np.full((n, j, 2), np.nan)
    boxes = np.full((n, 4), np.nan)
    errors = np.full(n, np.nan)
    view_used = np.zeros(n, dtype=bool)
    status = list(statuses)
    for k, i in enumerate(used):
        kp2d[i] = result.keypoints_2d[k]
        boxes[i] = result.boxes[k]
        errors[i] = result.reprojection_errors[k]
        view_used[i] = bool(result.view_used[k])
        status[i] = result.view_status[k]
    return dataclasses.replace(result, keypoints_2d=kp2d, boxes=boxes, reprojection_errors=errors,
                               view_used=view_used, view_status=status)


# -- diagnostics ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class DiagnosticEntry:
    """One diagnostic_msgs/DiagnosticStatus as plain values."""

    level: int
    name: str
    message: str
    hardware_id: str = ""
    values: tuple[tuple[str, str], ...] = ()


_CAMERA_LEVELS = {OK: LEVEL_OK, STALE: LEVEL_WARN, BAD_IMAGE: LEVEL_WARN, MISSING: LEVEL_ERROR,
                  BAD_CALIBRATION: LEVEL_ERROR}


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if math.isinf(value) else f"{value:.3f}")
    return str(value)


def camera_diagnostic(prefix: str, name: str, info: Mapping[str, Any]) -> DiagnosticEntry:
    """Status of one camera from a ``CameraMonitor.snapshot`` entry."""
    state = info["state"]
    message = state if not info["reason"] else f"{state}: {info['reason']}"
    values = (
        ("state", state),
        ("input_rate_hz", _fmt(info["rate_hz"])),
        ("images_received", _fmt(info["received"])),
        ("images_in_sets", _fmt(info["matched"])),
        ("camera_info_received", _fmt(info["camera_info_received"])),
        ("last_image_age_s", _fmt(info["last_image_age_s"])),
        ("time_jumps", _fmt(info["time_jumps"])),
    )
    return DiagnosticEntry(_CAMERA_LEVELS[state], f"{prefix}: camera {name}", message, name, values)


@dataclass
class PipelineSnapshot:
    """Counters of the synchronisation and of the worker, for ``pipeline_diagnostics``."""

    model: str
    method: str
    device: str
    precision: str
    weights: str
    output_rate_hz: float
    latency_mean_s: float
    latency_p95_s: float
    sets_received: int
    sets_dropped: int  # replaced before the worker took them
    sets_processed: int
    valid_outputs: int
    frame_errors: int
    last_error: str
    last_reason: str  # why the last result was invalid ("" if valid)
    live_cameras: Sequence[str]
    usable_cameras: int  # cameras neither missing, stale nor badly calibrated
    min_views: int
    set_rate_hz: float
    images_unmatched: int
    sync_rebuilds: int
    time_jumps: int
    slop_s: float
    synchronizer: str
    seconds_since_set: float  # inf when none yet
    cameras_arriving: int
    threads: int = 0  # torch intra-op threads the model runs with
    decode_threads: int = 1  # threads decoding a set's images (1: the worker itself)


def pipeline_diagnostics(prefix: str, s: PipelineSnapshot, timeout: float) -> list[DiagnosticEntry]:
    """The node's pipeline and synchronisation statuses."""
    values = (
        ("model", s.model),
        ("method", s.method),
        ("device", s.device),
        ("precision", s.precision),
        ("threads", _fmt(s.threads)),
        ("decode_threads", _fmt(s.decode_threads)),
        ("weights", s.weights or "(random initialisation)"),
        ("output_rate_hz", _fmt(s.output_rate_hz)),
        ("latency_mean_ms", _fmt(s.latency_mean_s * 1000.0)),
        ("latency_p95_ms", _fmt(s.latency_p95_s * 1000.0)),
        ("sets_processed", _fmt(s.sets_processed)),
        ("sets_dropped", _fmt(s.sets_dropped)),
        ("valid_outputs", _fmt(s.valid_outputs)),
        ("frame_errors", _fmt(s.frame_errors)),
        ("last_error", s.last_error),
        ("last_invalid_reason", s.last_reason),
        ("usable_cameras", _fmt(s.usable_cameras)),
        ("min_views", _fmt(s.min_views)),
    )
    if s.usable_cameras < s.min_views:
        level, msg = LEVEL_ERROR, f"{s.usable_cameras} usable camera(s), min_views is {s.min_views}"
    elif not s.weights:
        level, msg = LEVEL_WARN, "random weights: the output is meaningless"
    elif s.frame_errors and s.last_error:
        level, msg = LEVEL_WARN, f"frame errors: {s.last_error}"
    else:
        level, msg = LEVEL_OK, f"{s.output_rate_hz:.1f} Hz"
    pipeline = DiagnosticEntry(level, f"{prefix}: pipeline", msg, s.device, values)

    sync_values = (
        ("synchronizer", s.synchronizer),
        ("slop_s", _fmt(s.slop_s)),
        ("live_cameras", ",".join(s.live_cameras)),
        ("sets_received", _fmt(s.sets_received)),
        ("set_rate_hz", _fmt(s.set_rate_hz)),
        ("images_unmatched", _fmt(s.images_unmatched)),
        ("rebuilds", _fmt(s.sync_rebuilds)),
        ("time_jumps", _fmt(s.time_jumps)),
        ("seconds_since_last_set", _fmt(s.seconds_since_set)),
    )
    if s.cameras_arriving == 0:
        level, msg = LEVEL_ERROR, "no camera is publishing"
    elif s.seconds_since_set > timeout:
        level, msg = LEVEL_WARN, (f"no synchronised set for {_fmt(s.seconds_since_set)} s although "
                                  f"{s.cameras_arriving} camera(s) publish: stamps further apart than "
                                  f"sync_slop {s.slop_s:g} s?")
    else:
        level, msg = LEVEL_OK, f"{s.set_rate_hz:.1f} sets/s over {len(s.live_cameras)} camera(s)"
    sync = DiagnosticEntry(level, f"{prefix}: synchronization", msg, "", sync_values)
    return [pipeline, sync]
