"""``triangulation_node``: N synchronised camera streams -> one 3D human skeleton.

Subscribes (sensor-data QoS: best effort, keep last 5)
    ``image_topic`` per camera (``sensor_msgs/Image``; with ``image_transport:=compressed``
    ``<image_topic>/compressed``, ``sensor_msgs/CompressedImage``) and ``camera_info_topic`` per
    camera (``sensor_msgs/CameraInfo``); ``rig_topic`` (``lt_msgs/CameraRig``, reliable,
    transient local: a latched calibration) if set.

Publishes (reliable, keep last 10), stamped with the input stamp, in ``world_frame``, metres
    ``~/poses`` (geometry_msgs/PoseArray, one pose per joint, NaN for invalid joints),
    ``~/skeleton`` (lt_msgs/Skeleton3D), ``~/markers`` (visualization_msgs/MarkerArray, if
    ``publish_markers``), ``/diagnostics`` (diagnostic_msgs/DiagnosticArray, 1 Hz).

How it works
    This module is the ROS adapter: parameters (``parameters``), subscriptions, publishers, the
    synchroniser plumbing and the worker thread. Images are matched by header stamp with
    ``message_filters.ApproximateTimeSynchronizer`` (or this package's stand-in, ``time_sync``;
    a set's stamp spread is strictly below ``sync_slop``). The synchroniser waits only for the
    *live* cameras: a camera silent for ``camera_timeout`` seconds (missing), or none of whose
    stamps fitted the other cameras' within ``sync_slop`` for that long (stale: a clock or stamp
    offset), is left out and the synchroniser is rebuilt over the others; it is taken back at its
    next image (missing) or once a stamp fits again (stale). Images with negative, unnormalised or
    zero stamps are dropped before synchronisation (warned, counted per camera). The
    synchroniser callback only stores the newest complete set (an older unprocessed one is
    replaced and counted as dropped); the decoding thread turns it into one view per camera
    (``conversions.decode_views``) while the worker thread runs the model on the previous one,
    taking it just in time for the worker (``node_state.DecodeSchedule``); the worker hands all N
    views to ``set_processor.SetProcessor`` (pipeline, colour order, reset when time goes back,
    One-Euro filter, counters) and publishes its N-view result. So the executor never blocks on
    the model, decoding overlaps it, and memory stays bounded (one set waiting, one decoded, one
    in the model).

    Cameras are built in the model's unit (mm) by ``calibration``, results converted to metres
    only in ``conversions``. A camera's state in a set is a ``lt_core.pipeline.ViewStatus`` (ok,
    missing, stale, bad_calibration, bad_image, no_person), shown as ``VIEW_STATUS_ROS`` says.

No person visible / too few views
    The skeleton is still published, with every joint ``valid = false`` and NaN positions (the
    PoseArray with NaN positions, the markers as DELETE), so consumers can tell "nobody seen"
    from "node dead". The reason is in the diagnostics (``last_invalid_reason``).

Implausible joints (``lt_core.pipeline.plausibility``)
    A joint outside the capture volume (the rig's camera box plus ``capture_margin_m``, or the
    pipeline config's ``capture_volume_m``), not in front of and agreeing with min(2, views) of
    its views, or with an inhuman bone is published invalid; the reasons are counted in the
    pipeline diagnostics (``joints_rejected_<reason>``). A skeleton left with none of the joints
    the model triangulated is not published at all (``skeletons_rejected``, a throttled warning,
    the pipeline status WARN for 5 s).

Settings
    ``method`` picks a preset of ``model``'s family (``lt_core.models.resolve_preset``).
    ``pipeline_config`` (a PipelineConfig YAML) gives the advanced settings; ``model``/``method``,
    ``weights``, ``device``, ``precision`` (default auto: bf16 only where it is native) and
    ``min_views`` override its values. Invalid parameters, a missing rig file, missing or
    mismatched weights: the node logs one error listing every problem and exits with status 2
    before it subscribes to anything.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import functools
import math
import sys
import threading
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from std_msgs.msg import Header
from visualization_msgs.msg import MarkerArray

from learnable_triangulation import diagnostics
from learnable_triangulation import node_state as ns
from learnable_triangulation.calibration import THROTTLE_S, CalibrationTracker, load_rig_file
from learnable_triangulation.conversions import (
    decode_views,
    ns_to_stamp,
    pose_result_to_markers,
    pose_result_to_pose_array,
    pose_result_to_skeleton,
    stamp_to_ns,
)
from learnable_triangulation.heap import HeapTrimmer
from learnable_triangulation.live_sync import LiveSynchronizer, SyncedSet
from learnable_triangulation.parameters import PARAMETERS, declare_parameters, topic_problems
from learnable_triangulation.set_processor import FilterSettings, SetProcessor, SetStats
from learnable_triangulation.time_sync import message_filters_module
from lt_msgs.msg import CameraRig, Skeleton3D

__all__ = ["PARAMETERS", "TriangulationNode", "main"]

NODE_NAME = "triangulation_node"
EXIT_CONFIG_ERROR = 2


class TriangulationNode(Node):
    """The node (see the module docstring). Raises ``node_state.ConfigError`` on invalid settings,
    before creating any subscription or publisher."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        try:
            self._configure()
        except ns.ConfigError:
            self.destroy_node()
            raise

    # == start-up ===================================================================================
    def _configure(self) -> None:
        values, problems = declare_parameters(self)
        try:
            settings, preset = ns.validate_settings(values, ns.shipped_weights)
        except ns.ConfigError as exc:
            raise ns.ConfigError(problems + exc.problems) from None
        problems += topic_problems(settings)
        if problems:
            raise ns.ConfigError(problems)
        self.settings, self._preset, log = settings, preset, self.get_logger()
        extrinsics = load_rig_file(settings, log)  # before the model: a bad rig file fails fast
        pipeline, overridden = ns.build_pipeline(settings, preset)
        if overridden:
            log.info(f"node parameters override pipeline_config values: {', '.join(overridden)}")
        mf, mf_native = message_filters_module()
        self._monitor = ns.CameraMonitor(settings.cameras, settings.camera_timeout, settings.sync_slop)
        self._calibration = CalibrationTracker(
            settings, pipeline.model_config.unit, self._monitor, extrinsics, log
        )
        self._stats = SetStats()
        self._heap = HeapTrimmer()
        filter_values = {f.name: getattr(settings, f.name) for f in dataclasses.fields(FilterSettings)}
        self._processor = SetProcessor(pipeline, self._stats, FilterSettings(**filter_values))
        self._camera_logs = {c: log.get_child(c) for c in settings.cameras}
        # Synchronised sets -> the decoding thread -> decoded sets -> the worker.
        self._slot, self._decoded, self._stop = ns.LatestSlot(), ns.LatestSlot(), threading.Event()
        self._schedule = ns.DecodeSchedule()
        self._sync = LiveSynchronizer(mf, settings, self._monitor, self._stats, self._on_set, log)
        self._max_rate = settings.max_rate
        self._start_time = time.monotonic()
        # The views decode one after the other (7-10 ms a 1000x1000 JPEG) unless a pool runs them
        # side by side.
        n_decoders = min(settings.decode_threads, len(settings.cameras))
        self._decoders = (
            concurrent.futures.ThreadPoolExecutor(n_decoders, thread_name_prefix="decode")
            if n_decoders > 1
            else None
        )
        self._diag_info = diagnostics.NodeInfo.of(settings, preset, pipeline, n_decoders, mf_native)
        self._create_interfaces(settings)
        self._decoder = threading.Thread(target=self._decode_loop, name="triangulation_decoder", daemon=True)
        self._worker = threading.Thread(target=self._work, name="triangulation_worker", daemon=True)
        self._decoder.start()
        self._worker.start()
        message, warnings = diagnostics.start_report(settings, self._diag_info)
        log.info(message)
        for warning in warnings:
            log.warning(warning)

    def _create_interfaces(self, settings: ns.NodeSettings) -> None:
        # Outputs: reliable, so a slow subscriber gets every skeleton the node computes.
        out_qos = QoSProfile(
            depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST
        )
        self._pub_poses = self.create_publisher(PoseArray, "~/poses", out_qos)
        self._pub_skeleton = self.create_publisher(Skeleton3D, "~/skeleton", out_qos)
        self._pub_markers = (
            self.create_publisher(MarkerArray, "~/markers", out_qos) if settings.publish_markers else None
        )
        self._pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", out_qos)
        # Inputs: sensor-data QoS (best effort, shallow): a late image is worth nothing.
        image_type = CompressedImage if settings.image_transport == "compressed" else Image
        self._image_subs = {}
        for name, topic in settings.image_topics().items():
            sub = self._sync.mf.Subscriber(self, image_type, topic, qos_profile=qos_profile_sensor_data)
            sub.registerCallback(self._on_image, name)
            self._image_subs[name] = sub
        on_info = self._calibration.on_camera_info
        self._info_subs = [
            self.create_subscription(
                CameraInfo, topic, functools.partial(on_info, name), qos_profile_sensor_data
            )
            for name, topic in settings.camera_info_topics().items()
        ]
        if settings.rig_topic:
            rig_qos = QoSProfile(
                depth=1,
                reliability=ReliabilityPolicy.RELIABLE,
                durability=DurabilityPolicy.TRANSIENT_LOCAL,
                history=HistoryPolicy.KEEP_LAST,
            )
            self.create_subscription(CameraRig, settings.rig_topic, self._calibration.on_rig, rig_qos)
        self.create_timer(min(max(settings.camera_timeout / 4.0, 0.05), 0.5), self._check_cameras)
        self.create_timer(1.0, self._publish_diagnostics)
        self.add_on_set_parameters_callback(self._on_set_parameters)

    def _on_set_parameters(self, params) -> SetParametersResult:
        # Ranges and read_only are enforced by rclpy from the descriptors; only cross-checks here.
        updates = {p.name: p.value for p in params}
        n = len(self.settings.cameras)
        if updates.get("min_views", 0) > n:
            return SetParametersResult(
                successful=False, reason=f"min_views must be <= {n} (the number of cameras)"
            )
        if "min_views" in updates:
            self._processor.pipeline.config.min_views = int(updates["min_views"])
        if "max_rate" in updates:
            self._max_rate = float(updates["max_rate"])
        filter_updates = {
            f.name: updates[f.name] for f in dataclasses.fields(FilterSettings) if f.name in updates
        }
        if filter_updates:
            self._processor.set_filter(dataclasses.replace(self._processor.filter_settings, **filter_updates))
        return SetParametersResult(successful=True)

    # == inputs and synchronisation (executor thread) ================================================
    def _on_image(self, msg, name: str) -> None:
        now = time.monotonic()
        stamp = msg.header.stamp
        problem = ns.stamp_problem(stamp.sec, stamp.nanosec)
        if problem:
            # Before the monitor and the synchroniser: such a stamp would read as a time jump (a
            # tracking reset) or sit in the synchroniser's queues matching nothing.
            count = self._monitor.on_bad_stamp(name, problem, now)
            self._camera_logs[name].warning(
                f"camera {name}: image dropped before synchronisation: {problem} ({count} so far)",
                throttle_duration_sec=THROTTLE_S,
            )
            return
        if self._monitor.on_image(name, stamp_to_ns(stamp), now):
            self._stats.time_jumps += 1
            self._processor.request_reset()
            self._camera_logs[name].warning(
                f"camera {name}: stamp jumped back in time (bag loop or clock reset): tracking restarts",
                throttle_duration_sec=THROTTLE_S,
            )
        self._sync.on_image(name, msg, now)

    def _on_set(self, item: SyncedSet) -> None:
        self._stats.record_set(time.monotonic())
        if self._slot.put(item):
            self._stats.sets_dropped += 1

    def _check_cameras(self) -> None:
        now = time.monotonic()
        self._monitor.update(now)
        self._calibration.warn_lacking_extrinsics(now - self._start_time)
        self._sync.check(now)

    # == decoding and worker threads ===============================================================
    def _decode_loop(self) -> None:
        while self._schedule.wait_until_due(self._stop, time.monotonic):
            item = self._slot.take(timeout=0.2)
            if item is None:
                continue
            start, names = time.monotonic(), self.settings.cameras
            try:
                cameras = [self._monitor.calibration(n) for n in names]
                # While tracking, the crops ahead need less than full size (JPEGs decode reduced).
                reductions = (
                    self._processor.input_reductions(cameras) if self.settings.reduced_decoding else None
                )
                views = decode_views(
                    [item.msgs.get(n) for n in names],
                    cameras,
                    [self._monitor.absent_status(n, start) for n in names],
                    self._decoders,
                    reductions,
                )
            except Exception as exc:  # never let one set kill the node
                self._log_frame_error(item, exc)
                continue
            self._schedule.decoded(time.monotonic() - start)
            self._decoded.put((item, views))

    def _work(self) -> None:
        last_start = -math.inf
        while not self._stop.is_set():
            wait = last_start + 1.0 / self._max_rate - time.monotonic() if self._max_rate > 0.0 else 0.0
            if wait > 0.0:
                self._stop.wait(wait)
                continue
            decoded = self._decoded.take(timeout=0.2)
            if decoded is None:
                continue
            last_start = time.monotonic()
            self._schedule.started(last_start, 1.0 / self._max_rate if self._max_rate > 0.0 else 0.0)
            item, views = decoded
            try:
                self._process(item, views)
            except Exception as exc:  # never let one frame kill the node
                self._log_frame_error(item, exc)
            finally:
                self._schedule.finished(time.monotonic())

    def _log_frame_error(self, item: SyncedSet, exc: Exception) -> None:
        self._stats.record_error(exc)
        if self._stop.is_set() or not self.context.ok():
            return
        self.get_logger().error(
            f"frame {item.stamp_ns} failed: {self._stats.last_error}", throttle_duration_sec=THROTTLE_S
        )

    def _process(self, item: SyncedSet, views) -> None:
        now, names = time.monotonic(), self.settings.cameras
        outcome = self._processor.process(item.stamp_ns, views)
        # After input of other sizes or bad views, give the freed image buffers back (heap.py).
        self._heap.note(tuple((v.status, None if v.image is None else v.image.shape) for v in views))
        self._heap.maybe_trim()
        had_image = [v.image is not None for v in views]
        for name, warning in self._monitor.report_set(names, had_image, outcome, now):
            self._camera_logs[name].warning(warning, throttle_duration_sec=THROTTLE_S)
        if outcome.skeleton_rejected:
            # Implausible as a whole (far outside the rig, no view agreeing, inhuman bones): a robot
            # must not act on it, and an all-invalid skeleton would read as "nobody seen".
            self.get_logger().warning(
                f"skeleton rejected as implausible: {outcome.result.reason}", throttle_duration_sec=THROTTLE_S
            )
            return
        self._publish(outcome.result, item.stamp_ns)

    def _publish(self, result, stamp_ns: int) -> None:
        header = Header(stamp=ns_to_stamp(stamp_ns), frame_id=self.settings.world_frame)
        latency_ns = self.get_clock().now().nanoseconds - stamp_ns
        skeleton = pose_result_to_skeleton(result, header, self.settings.cameras, self._preset, latency_ns)
        poses = pose_result_to_pose_array(result, header)
        markers = pose_result_to_markers(result, header) if self._pub_markers is not None else None
        if self._stop.is_set():
            return
        self._pub_skeleton.publish(skeleton)
        self._pub_poses.publish(poses)
        if markers is not None:
            self._pub_markers.publish(markers)
        self._stats.record_output(latency_ns * 1e-9, time.monotonic(), stamp_ns)

    # == diagnostics and shutdown ====================================================================
    def _publish_diagnostics(self) -> None:
        now, prefix = time.monotonic(), self.get_name()
        cams = self._monitor.snapshot(now)
        entries = [diagnostics.camera_diagnostic(prefix, n, info) for n, info in cams.items()]
        entries += diagnostics.pipeline_diagnostics(
            prefix,
            self._diag_info,
            self._stats,
            cams,
            live_cameras=self._sync.live_cameras,
            min_views=self._processor.pipeline.config.min_views,
            now=now,
            start_time=self._start_time,
            sync_drops=self._sync.dropped,
        )
        self._pub_diag.publish(diagnostics.diagnostic_array(entries, self.get_clock().now().to_msg()))

    def stop(self) -> None:
        """Stop the decoding and worker threads (before destroy_node)."""
        self._stop.set()
        for slot in (getattr(self, "_slot", None), getattr(self, "_decoded", None)):
            if slot is not None:
                slot.close()
        for thread in (getattr(self, "_decoder", None), getattr(self, "_worker", None)):
            if thread is not None and thread.is_alive():
                thread.join(timeout=3.0)  # a frame in the model finishes; the threads are daemons
        if getattr(self, "_decoders", None) is not None:
            self._decoders.shutdown(wait=False, cancel_futures=True)


def main(args=None) -> int:
    rclpy.init(args=args)
    node = None
    try:
        node = TriangulationNode()
    except ns.ConfigError as exc:
        rclpy.logging.get_logger(NODE_NAME).fatal(f"{exc}\nnot started.")
        rclpy.try_shutdown()
        return EXIT_CONFIG_ERROR
    except Exception:
        if rclpy.ok():
            raise
        # Interrupted (Ctrl-C / SIGINT) while starting: the context went away under the constructor.
        rclpy.logging.get_logger(NODE_NAME).info("interrupted while starting")
        return 0
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.stop()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
