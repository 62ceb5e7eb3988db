"""``triangulation_node``: N synchronised camera streams -> the 3D skeleton of every person seen.

Subscribes (sensor-data QoS: best effort, keep last 5)
    ``image_topic`` per camera (``sensor_msgs/Image``; with ``image_transport:=compressed``
    ``<image_topic>/compressed``, ``sensor_msgs/CompressedImage``) and ``camera_info_topic`` per
    camera (``sensor_msgs/CameraInfo``); ``rig_topic`` (``lt_msgs/CameraRig``, reliable,
    transient local: a latched calibration) if set.

Publishes (reliable, keep last 10), stamped with the input stamp, in ``world_frame``, metres
    ``~/people`` (lt_msgs/People: every person of the set with its track id, REP-155 body id
    ``b<id>`` and Skeleton3D, ordered by track id, and the track ids that ended; one message per
    processed set, an empty list when nobody is seen);
    ``~/skeleton`` (lt_msgs/Skeleton3D) and ``~/poses`` (geometry_msgs/PoseArray, one pose per
    joint, NaN for invalid joints): the PRIMARY person only (``PoseResult.primary``: the valid
    person tracked longest, i.e. of the lowest track id, confirmed tracks first), for consumers
    of one skeleton;
    ``~/markers`` (visualization_msgs/MarkerArray, if ``publish_markers``): the people of
    ``~/people``, namespace ``body_<id>`` and a colour per track, the id above the head;
    ``/diagnostics`` (diagnostic_msgs/DiagnosticArray, 1 Hz).

Several people (``max_people``, ``track_birth_frames``)
    The pipeline finds up to ``max_people`` people per set and tracks them
    (``lt_core.pipeline.tracking``): a person gets a track id (>= 1, never reused) that stays
    while it is seen, survives short occlusions and is re-identified nearby. A new person is
    tentative until seen in ``track_birth_frames`` consecutive sets: ``~/people`` and the markers
    carry confirmed tracks only (``~/skeleton`` takes a tentative person while nobody is
    confirmed). A track ends when its person stays unseen for the pipeline config's
    ``track_lost_timeout_s``, or at a tracking reset (time going back): its id is then in
    ``ended_track_ids`` and its markers are deleted. The other tracking settings
    (``detect_interval``, ``association_threshold``, ``track_threshold``,
    ``track_reid_radius_m``, ``track_max_speed_m_s``) come from ``pipeline_config``. The
    temporal filter smooths each track on its own. The pipeline diagnostics report people (last
    set), people_max, tracks_born, tracks_ended, id_conflicts (refused track hints: would-be id
    switches) and detector_runs.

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
    replaced and counted as dropped). The model side (``set_runner``) takes it from there: its
    decoding thread turns it into one view per camera (``conversions.decode_views``) while its
    worker thread runs the model on the previous one, taking it just in time for the worker
    (``node_state.DecodeSchedule``); the worker hands all N views to
    ``set_processor.SetProcessor`` (pipeline with the set's stamp, colour order, reset when time
    goes back, the per-track One-Euro filter's settings, counters), and the node publishes the
    N-view result of every person (``conversions`` builds the messages). With ``model_process`` (the
    default) the model side runs in a child process with its own GIL (``model_process``: the
    executor's Python no longer slows the model down); a set crosses only when the child asks for
    one. So the executor never blocks on the model, decoding overlaps it, and memory stays bounded
    (one set waiting, one decoded, one in the model).

    Cameras are built in the model's unit (mm) by ``calibration``, results converted to metres
    only in ``conversions``. A camera's state in a set is a ``lt_core.pipeline.ViewStatus`` (ok,
    missing, stale, bad_calibration, bad_image, no_person), shown as ``VIEW_STATUS_ROS`` says.

No person visible / too few views
    ``~/people`` is published with an empty list, the skeleton with every joint ``valid = false``
    and NaN positions (the PoseArray with NaN positions, the markers as one DELETEALL), so
    consumers can tell "nobody seen" from "node dead". The reason is in the diagnostics
    (``last_invalid_reason``).

Implausible joints (``lt_core.pipeline.plausibility``)
    A joint outside the capture volume (the rig's camera box plus ``capture_margin_m``, or the
    pipeline config's ``capture_volume_m``), not in front of and agreeing with min(2, views) of
    its views, or with an inhuman bone is published invalid; the reasons are counted in the
    pipeline diagnostics (``joints_rejected_<reason>``). A person left with none of the joints
    the model triangulated is rejected (``skeletons_rejected`` counts each, the pipeline status
    WARN for 5 s) and not in ``~/people``. When every person of a set is rejected and nobody is
    valid, the set gives ``~/people`` (without them, with its ended tracks) and diagnostics only:
    no skeleton, poses or markers (an all-invalid skeleton would read as "nobody seen"), and a
    throttled warning.

Settings
    ``method`` picks a preset of ``model``'s family (``lt_core.models.resolve_preset``).
    ``pipeline_config`` (a PipelineConfig YAML) gives the advanced settings; ``model``/``method``,
    ``weights``, ``device``, ``precision`` (default auto: bf16 only where it is native),
    ``min_views``, ``max_people`` and ``track_birth_frames`` override its values. Invalid
    parameters, a missing rig file, missing or mismatched weights: the node logs one error listing
    every problem and exits with status 2 before it subscribes to anything.
"""

from __future__ import annotations

import dataclasses
import functools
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
    ns_to_stamp,
    pose_result_to_markers,
    pose_result_to_people,
    pose_result_to_pose_array,
    pose_result_to_skeleton,
    stamp_to_ns,
)
from learnable_triangulation.live_sync import LiveSynchronizer, SyncedSet
from learnable_triangulation.model_process import ModelProcess
from learnable_triangulation.parameters import PARAMETERS, declare_parameters, topic_problems
from learnable_triangulation.set_processor import FilterSettings, SetOutcome, SetStats
from learnable_triangulation.set_runner import Job, LocalModel, tune_interpreter
from learnable_triangulation.time_sync import message_filters_module
from lt_msgs.msg import CameraRig, People, Skeleton3D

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
        except BaseException:
            self.stop()  # a model process already started must not outlive a failed start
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
        self._monitor = ns.CameraMonitor(settings.cameras, settings.camera_timeout, settings.sync_slop)
        self._stats = SetStats()
        self._stop = threading.Event()
        self._slot = ns.LatestSlot()  # synchronised sets -> the model side (set_runner)
        self._min_views = settings.min_views
        filter_values = {f.name: getattr(settings, f.name) for f in dataclasses.fields(FilterSettings)}
        if settings.model_process:
            self._model = ModelProcess(
                settings, preset, FilterSettings(**filter_values), self._stats,
                self._next_job, self._on_outcome, self._on_failure, log,
            )  # fmt: skip
        else:
            self._model = LocalModel(
                settings, preset, FilterSettings(**filter_values), self._stats, self._next_job,
                lambda job, outcome, had_image: self._on_outcome(job.stamp_ns, outcome, had_image),
                lambda job, exc: self._on_failure(job.stamp_ns, exc),
            )  # fmt: skip
        info, overridden = self._model.build()  # ConfigError: before any subscription
        if overridden:
            log.info(f"node parameters override pipeline_config values: {', '.join(overridden)}")
        mf, mf_native = message_filters_module()
        self._calibration = CalibrationTracker(settings, info.unit, self._monitor, extrinsics, log)
        self._camera_logs = {c: log.get_child(c) for c in settings.cameras}
        self._sync = LiveSynchronizer(mf, settings, self._monitor, self._stats, self._on_set, log)
        self._start_time = time.monotonic()
        self._diag_info = diagnostics.NodeInfo.of(
            settings, preset, info, settings.decode_pool_size, mf_native, settings.model_process
        )
        self._create_interfaces(settings)
        self._model.start()
        message, warnings = diagnostics.start_report(settings, self._diag_info)
        log.info(message)
        for warning in warnings:
            log.warning(warning)

    def _create_interfaces(self, settings: ns.NodeSettings) -> None:
        # Outputs: reliable, so a slow subscriber gets every skeleton the node computes.
        out_qos = QoSProfile(
            depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST
        )
        self._pub_people = self.create_publisher(People, "~/people", out_qos)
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
            self._min_views = int(updates["min_views"])
            self._model.set_min_views(self._min_views)
        if "max_rate" in updates:
            self._model.set_max_rate(float(updates["max_rate"]))
        filter_updates = {
            f.name: updates[f.name] for f in dataclasses.fields(FilterSettings) if f.name in updates
        }
        if filter_updates:
            self._model.set_filter(dataclasses.replace(self._model.filter_settings, **filter_updates))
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
            self._model.request_reset()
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

    # == the model side's hand-over (its threads, or the model process's feeder and receiver) =======
    def _next_job(self, timeout: float) -> Job | None:
        """The newest synchronised set with the cameras' state as of now, or None after ``timeout``."""
        item = self._slot.take(timeout=timeout)
        if item is None:
            return None
        now, names = time.monotonic(), self.settings.cameras
        return Job(
            item.stamp_ns,
            tuple(item.msgs.get(n) for n in names),
            tuple(self._monitor.calibration(n) for n in names),
            tuple(self._monitor.absent_status(n, now) for n in names),
        )

    def _on_failure(self, stamp_ns: int, error: BaseException | str) -> None:
        self._stats.record_error(error)
        if self._stop.is_set() or not self.context.ok():
            return
        self.get_logger().error(
            f"frame {stamp_ns} failed: {self._stats.last_error}", throttle_duration_sec=THROTTLE_S
        )

    def _on_outcome(self, stamp_ns: int, outcome: SetOutcome, had_image: list[bool]) -> None:
        try:
            now, names = time.monotonic(), self.settings.cameras
            for name, warning in self._monitor.report_set(names, had_image, outcome, now):
                self._camera_logs[name].warning(warning, throttle_duration_sec=THROTTLE_S)
            if outcome.skeleton_rejected:
                # Everyone implausible as a whole (far outside the rig, no view agreeing, inhuman
                # bones): a robot must not act on them, and an all-invalid skeleton would read as
                # "nobody seen". The set's People (nobody in it, its ended tracks) still goes out.
                people = len(outcome.result.people)
                self.get_logger().warning(
                    f"skeleton rejected as implausible ({people} person(s), none plausible): "
                    f"{outcome.result.reason}",
                    throttle_duration_sec=THROTTLE_S,
                )
                self._publish(outcome.result, stamp_ns, people_only=True)
                return
            self._publish(outcome.result, stamp_ns)
        except Exception as exc:  # never let one set stop the model side's thread
            self._on_failure(stamp_ns, exc)

    def _publish(self, result, stamp_ns: int, people_only: bool = False) -> None:
        """The set's outputs; ``people_only``: ``~/people`` alone (every person rejected)."""
        header = Header(stamp=ns_to_stamp(stamp_ns), frame_id=self.settings.world_frame)
        latency_ns = self.get_clock().now().nanoseconds - stamp_ns
        cameras = self.settings.cameras
        people = pose_result_to_people(result, header, cameras, self._preset, latency_ns)
        if people_only:
            if not self._stop.is_set():
                self._pub_people.publish(people)
            return
        skeleton = pose_result_to_skeleton(result, header, cameras, self._preset, latency_ns)
        poses = pose_result_to_pose_array(result, header)
        markers = pose_result_to_markers(result, header) if self._pub_markers is not None else None
        if self._stop.is_set():
            return
        self._pub_people.publish(people)
        self._pub_skeleton.publish(skeleton)
        self._pub_poses.publish(poses)
        if markers is not None:
            self._pub_markers.publish(markers)
        # Counted with the skeleton (outputs_published: what a recorder of ~/skeleton should have).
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
            min_views=self._min_views,
            now=now,
            start_time=self._start_time,
            sync_drops=self._sync.dropped,
        )
        self._pub_diag.publish(diagnostics.diagnostic_array(entries, self.get_clock().now().to_msg()))

    def stop(self) -> None:
        """Stop the model side (its threads, or the model process) before destroy_node; also
        after a start that failed half-way."""
        if getattr(self, "_stop", None) is not None:
            self._stop.set()
        if getattr(self, "_slot", None) is not None:
            self._slot.close()
        if getattr(self, "_model", None) is not None:
            self._model.stop()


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
    # The executor's side too: no full garbage collection over rclpy (and the model, if here).
    node.get_logger().info(f"node process: {tune_interpreter()}")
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
