"""What the node says on ``/diagnostics``: one status per camera, one for the pipeline, one for
the synchronisation, built from the ``CameraMonitor`` snapshot and the ``SetStats`` counters as
they are (nothing is copied into an intermediate record).

Levels are ``diagnostic_msgs/DiagnosticStatus`` levels; a camera's level comes from the one
ViewStatus table, ``conversions.VIEW_STATUS_ROS``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from learnable_triangulation.conversions import VIEW_STATUS_ROS
from learnable_triangulation.node_state import NodeSettings
from learnable_triangulation.set_processor import SetStats
from learnable_triangulation.set_runner import PipelineInfo
from lt_core.pipeline import ViewStatus

LEVEL_OK, LEVEL_WARN, LEVEL_ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR
# The pipeline status warns this long (s) after a skeleton was rejected as implausible.
REJECTION_WARN_S = 5.0


@dataclass(frozen=True)
class DiagnosticEntry:
    """One diagnostic_msgs/DiagnosticStatus as plain values."""

    level: bytes
    name: str
    message: str
    hardware_id: str = ""
    values: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True)
class NodeInfo:
    """What the node runs, fixed at start."""

    model: str
    method: str
    device: str
    precision: str  # the one the model runs in: fp32 | bf16
    precision_requested: str  # the parameter: auto | fp32 | bf16
    weights: str  # "" = random initialisation
    threads: int  # torch intra-op threads of the model
    decode_threads: int  # threads decoding a set's images (1: the decoding thread alone)
    reduced_decoding: bool  # JPEGs decoded reduced while tracking (PosePipeline.input_reduction)
    slop_s: float
    synchronizer: str
    camera_timeout: float
    model_process: bool = False  # the model runs in a child process (else in the node's)

    @classmethod
    def of(
        cls,
        settings: NodeSettings,
        preset: str,
        pipeline: PipelineInfo,
        decode_threads: int,
        native_sync: bool,
        model_process: bool = False,
    ) -> NodeInfo:
        """The info of a node running ``pipeline`` for ``settings``."""
        return cls(
            model=preset,
            method=pipeline.method,
            device=settings.device,
            precision=pipeline.precision,  # resolved by the pipeline for its device
            precision_requested=settings.precision,
            # Presets built with their trained weights (BlazePose's) need no file.
            weights=settings.weights or ("(built in)" if pipeline.builtin_weights else ""),
            threads=pipeline.threads,  # what num_threads (or torch's default) gave
            decode_threads=decode_threads,
            reduced_decoding=settings.reduced_decoding,
            slop_s=settings.sync_slop,
            synchronizer="message_filters" if native_sync else "learnable_triangulation.time_sync",
            camera_timeout=settings.camera_timeout,
            model_process=model_process,
        )


def start_report(settings: NodeSettings, info: NodeInfo) -> tuple[str, list[str]]:
    """What the node logs once started: one line of what it runs, and the warnings (bf16 forced
    where it is emulated, random weights)."""
    from lt_core.precision import precision_warning

    s = settings
    message = (
        f"cameras {list(s.cameras)}, {s.image_transport} images on {list(s.image_topics().values())}; "
        f"model {info.model} ({info.method}) on {s.device}, precision {info.precision} (requested "
        f"{s.precision}); synchroniser: {info.synchronizer} (slop {s.sync_slop:g} s); outputs in "
        f"'{s.world_frame}' (metres)"
    )
    warnings = [w for w in (precision_warning(s.precision, s.device),) if w]
    if not info.weights:
        warnings.append(
            f"no weights for {info.model} (weights:=random, or weights:=shipped and none shipped for it) "
            "-> the model is RANDOMLY INITIALISED: the published poses are meaningless (use this for "
            "tests and timing only; set weights to a trained checkpoint)"
        )
    return message, warnings


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if math.isinf(value) else f"{value:.3f}")
    return str(value)


def camera_diagnostic(prefix: str, name: str, info: Mapping[str, Any]) -> DiagnosticEntry:
    """Status of one camera from a ``CameraMonitor.snapshot`` entry.

    The level is the state's; an ok camera that had images dropped for their stamps in the last
    ``camera_timeout`` seconds (``stamp_problem``) is a warning that says so.
    """
    state = ViewStatus(info["state"])
    message = str(state) if not info["reason"] else f"{state}: {info['reason']}"
    level = VIEW_STATUS_ROS[state].level
    # .get: snapshots of an older CameraMonitor (and hand-made ones) lack the stamp counters.
    stamp_problem = info.get("stamp_problem", "")
    if state == ViewStatus.OK and stamp_problem:
        level = max(level, LEVEL_WARN)
        message = f"{state}: some images dropped for their stamps (last: {stamp_problem})"
    values = (
        ("state", str(state)),
        ("input_rate_hz", _fmt(info["rate_hz"])),
        ("images_received", _fmt(info["received"])),
        ("images_in_sets", _fmt(info["matched"])),
        ("camera_info_received", _fmt(info["camera_info_received"])),
        ("last_image_age_s", _fmt(info["last_image_age_s"])),
        ("time_jumps", _fmt(info["time_jumps"])),
        ("bad_stamps", _fmt(info.get("bad_stamps", 0))),
    )
    return DiagnosticEntry(level, f"{prefix}: camera {name}", message, name, values)


def pipeline_diagnostics(
    prefix: str,
    info: NodeInfo,
    stats: SetStats,
    cameras: Mapping[str, Mapping[str, Any]],
    live_cameras: Sequence[str],
    min_views: int,
    now: float,
    start_time: float,
    sync_drops: Mapping[str, int] | None = None,
) -> list[DiagnosticEntry]:
    """The pipeline and synchronisation statuses.

    Args:
        cameras: ``CameraMonitor.snapshot(now)``.
        live_cameras: the cameras the synchroniser waits for.
        start_time, now: monotonic seconds of the node's start and of now.
        sync_drops: the synchroniser's dropped messages by reason, where it counts them.
    """
    states = [c["state"] for c in cameras.values()]
    usable = sum(s in (ViewStatus.OK, ViewStatus.BAD_IMAGE) for s in states)
    arriving = sum(s != ViewStatus.MISSING for s in states)
    return [
        _pipeline_entry(prefix, info, stats, usable, min_views, now),
        _sync_entry(prefix, info, stats, cameras, live_cameras, arriving, now, start_time, sync_drops or {}),
    ]


def _pipeline_entry(
    prefix: str, info: NodeInfo, stats: SetStats, usable: int, min_views: int, now: float
) -> DiagnosticEntry:
    output_rate = stats.output_rate.rate(now)
    values = (
        ("model", info.model),
        ("method", info.method),
        ("device", info.device),
        ("precision", info.precision),
        ("precision_requested", info.precision_requested),
        ("threads", _fmt(info.threads)),
        ("decode_threads", _fmt(info.decode_threads)),
        ("reduced_decoding", _fmt(info.reduced_decoding)),
        ("model_process", f"pid {stats.model_process_pid}" if info.model_process else "(in the node)"),
        ("model_process_restarts", _fmt(stats.model_process_restarts)),
        ("weights", info.weights or "(random initialisation)"),
        ("output_rate_hz", _fmt(output_rate)),
        ("latency_mean_ms", _fmt(stats.latency.mean() * 1000.0)),
        ("latency_p95_ms", _fmt(stats.latency.p95() * 1000.0)),
        ("sets_processed", _fmt(stats.sets_processed)),
        ("views_decoded_reduced", _fmt(stats.views_reduced)),  # JPEGs decoded at 1/2..1/8 while tracking
        # Skeletons published, up to the input stamp below: a recorder can count what it lost
        # exactly, however late this message comes after the last skeleton.
        ("outputs_published", _fmt(stats.outputs_published)),
        (
            "last_output_stamp_ns",
            "" if stats.last_output_stamp_ns is None else str(stats.last_output_stamp_ns),
        ),
        ("sets_dropped", _fmt(stats.sets_dropped)),
        ("valid_outputs", _fmt(stats.valid_outputs)),
        ("tracking_resets", _fmt(stats.tracking_resets)),
        ("frame_errors", _fmt(stats.frame_errors)),
        ("last_error", stats.last_error),
        ("last_invalid_reason", stats.last_reason),
        ("usable_cameras", _fmt(usable)),  # neither missing, stale nor badly calibrated
        ("min_views", _fmt(min_views)),
        # Several people (lt_core.pipeline.tracking): valid people of the last set and the most of
        # any, tracks confirmed and ended, people read through a track's crops but too far from it
        # (id switches the tracker refused), sets in which the whole-frame search ran.
        ("people", _fmt(stats.people)),
        ("people_max", _fmt(stats.people_max)),
        ("tracks_born", _fmt(stats.tracks_born)),
        ("tracks_ended", _fmt(stats.tracks_ended)),
        ("id_conflicts", _fmt(stats.refused_hints)),
        ("detector_runs", _fmt(stats.detector_runs)),
        ("skeletons_rejected", _fmt(stats.skeletons_rejected)),  # people with no plausible joint
        *((f"joints_rejected_{reason}", _fmt(n)) for reason, n in stats.joints_rejected.items()),
    )
    rejected_recently = (
        stats.last_rejection_time is not None and now - stats.last_rejection_time <= REJECTION_WARN_S
    )
    if stats.model_process_down:
        level, msg = LEVEL_ERROR, f"{stats.model_process_down}: a new one is starting"
    elif usable < min_views:
        level, msg = LEVEL_ERROR, f"{usable} usable camera(s), min_views is {min_views}"
    elif not info.weights:
        level, msg = LEVEL_WARN, "random weights: the output is meaningless"
    elif stats.frame_errors and stats.last_error:
        level, msg = LEVEL_WARN, f"frame errors: {stats.last_error}"
    elif rejected_recently:
        n, last = stats.skeletons_rejected, stats.last_rejection
        level, msg = LEVEL_WARN, f"implausible skeletons rejected ({n} so far, last: {last})"
    else:
        level, msg = LEVEL_OK, f"{output_rate:.1f} Hz"
    return DiagnosticEntry(level, f"{prefix}: pipeline", msg, info.device, values)


def _sync_entry(
    prefix: str,
    info: NodeInfo,
    stats: SetStats,
    cameras: Mapping[str, Mapping[str, Any]],
    live_cameras: Sequence[str],
    arriving: int,
    now: float,
    start_time: float,
    sync_drops: Mapping[str, int],
) -> DiagnosticEntry:
    set_rate = stats.set_rate.rate(now)
    if stats.last_set_time is not None:
        since_set = now - stats.last_set_time
    else:
        since_set = now - start_time if arriving else math.inf
    unmatched = sum(max(c["received"] - c["matched"], 0) for c in cameras.values())
    values = (
        ("synchronizer", info.synchronizer),
        ("slop_s", _fmt(info.slop_s)),
        ("live_cameras", ",".join(live_cameras)),
        ("sets_received", _fmt(stats.sets_received)),
        ("set_rate_hz", _fmt(set_rate)),
        ("images_unmatched", _fmt(unmatched)),
        ("rebuilds", _fmt(stats.sync_rebuilds)),
        ("time_jumps", _fmt(stats.time_jumps)),
        ("seconds_since_last_set", _fmt(since_set)),
        *((f"dropped_{reason}", str(count)) for reason, count in sync_drops.items()),
    )
    if arriving == 0:
        level, msg = LEVEL_ERROR, "no camera is publishing"
    elif since_set > info.camera_timeout:
        level, msg = (
            LEVEL_WARN,
            f"no synchronised set for {_fmt(since_set)} s although {arriving} camera(s) publish: "
            f"stamps further apart than sync_slop {info.slop_s:g} s?",
        )
    else:
        level, msg = LEVEL_OK, f"{set_rate:.1f} sets/s over {len(live_cameras)} camera(s)"
    return DiagnosticEntry(level, f"{prefix}: synchronization", msg, "", values)


def diagnostic_array(entries: Sequence[DiagnosticEntry], stamp: Time) -> DiagnosticArray:
    """The ``diagnostic_msgs/DiagnosticArray`` of ``entries``."""
    msg = DiagnosticArray()
    msg.header.stamp = stamp
    msg.status = [
        DiagnosticStatus(
            level=e.level,
            name=e.name,
            message=e.message,
            hardware_id=e.hardware_id,
            values=[KeyValue(key=k, value=v) for k, v in e.values],
        )
        for e in entries
    ]
    return msg
