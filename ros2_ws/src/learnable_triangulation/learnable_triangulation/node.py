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
    Images are matched by header stamp with ``message_filters.ApproximateTimeSynchronizer`` (or
    this package's stand-in where message_filters is not installed, see ``time_sync``). The
    synchroniser waits only for the *live* cameras: a camera silent for ``camera_timeout``
    seconds (missing), or whose stamps have been off from the other cameras' by more than
    ``camera_timeout`` for that long (stale), is left out and the synchroniser is rebuilt over
    the others; it is taken back at its next image. The synchroniser callback only stores the
    newest complete set (an unprocessed older one is replaced and counted as dropped); a worker
    thread decodes the images, runs ``lt_core.pipeline.PosePipeline`` and publishes, so the
    executor never blocks on the model and memory stays bounded.

    Intrinsics come from each camera's latest valid CameraInfo (raw images: K and D; with
    ``rectified``: P), extrinsics from ``rig_file`` and/or ``rig_topic`` (the latest rig wins),
    by camera name. Cameras are converted to the model's unit (millimetres for every preset),
    results to metres when they are published.

    Per set, each camera is ok, missing (not in the set), stale, bad_calibration (no or invalid
    camera_info or extrinsics, or an image whose size differs from its camera_info) or
    bad_image (unknown encoding, truncated or corrupt data); only ok cameras are processed.

No person visible / too few views
    The skeleton is still published, with every joint ``valid = false`` and NaN positions (the
    PoseArray with NaN positions, the markers as DELETE), so consumers can tell "nobody seen"
    from "node dead". The reason is in the diagnostics (``last_invalid_reason``).

``method`` rule
    "" runs ``model`` as it is. "ransac" / "algebraic" / "volumetric" keep ``model`` if it
    already uses that method, else pick the preset of the same family (``live``, ``tiny``,
    ``paper_h36m``): ``<family>_ransac``, ``<family>_alg`` or ``<family>_vol_softmax``.

Settings precedence
    ``pipeline_config`` (an lt_core PipelineConfig YAML) gives the advanced settings; the node's
    ``model``/``method``, ``weights``, ``device``, ``precision`` and ``min_views`` parameters
    always override the file's values for those fields.

Invalid parameters, a missing rig file, missing or mismatched weights: the node logs one error
listing every problem and exits with status 2 before it subscribes to anything.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import functools
import math
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseArray
from lt_msgs.msg import CameraContribution, CameraRig, Skeleton3D
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                              ParameterUninitializedException)
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from std_msgs.msg import Header
from visualization_msgs.msg import MarkerArray

from learnable_triangulation import node_state as ns
from learnable_triangulation.conversions import (ImageConversionError, camera_from_camera_info, decode_images,
                                                 ns_to_stamp, pose_result_to_markers, pose_result_to_pose_array,
                                                 pose_result_to_skeleton, rig_to_cameras, stamp_to_ns)
from learnable_triangulation.one_euro import OneEuroFilter
from learnable_triangulation.time_sync import message_filters_module

NODE_NAME = "triangulation_node"
EXIT_CONFIG_ERROR = 2

_INT_MAX = 2**31 - 1
_THROTTLE_S = 5.0
_RIG_GRACE_S = 5.0  # seconds a camera with camera_info may wait for its extrinsics before a warning


def _float_range(low: float, high: float) -> list[FloatingPointRange]:
    return [FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)]


def _int_range(low: int, high: int) -> list[IntegerRange]:
    return [IntegerRange(from_value=int(low), to_value=int(high), step=1)]


@dataclass(frozen=True)
class ParameterSpec:
    name: str
    default: Any  # a value, or a Parameter.Type for a required parameter without default
    description: str
    read_only: bool = True
    floating_point_range: list | None = None
    integer_range: list | None = None
    additional_constraints: str = ""

    def descriptor(self) -> ParameterDescriptor:
        d = ParameterDescriptor(name=self.name, description=self.description, read_only=self.read_only,
                                additional_constraints=self.additional_constraints)
        if self.floating_point_range:
            d.floating_point_range = self.floating_point_range
        if self.integer_range:
            d.integer_range = self.integer_range
        return d


# The node's parameters. read_only=False ones may be changed at run time (ros2 param set).
PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec("cameras", Parameter.Type.STRING_ARRAY,
                  "Camera names (required), e.g. [cam0, cam1, cam2]; substituted for {camera} in the topic "
                  "patterns and matched by name against the rig's cameras."),
    ParameterSpec("image_topic", "/{camera}/image_raw", "Image topic pattern ({camera} = camera name)."),
    ParameterSpec("camera_info_topic", "/{camera}/camera_info", "CameraInfo topic pattern ({camera} = camera name)."),
    ParameterSpec("image_transport", "raw", "raw: sensor_msgs/Image on image_topic; compressed: "
                  "sensor_msgs/CompressedImage on <image_topic>/compressed.", additional_constraints="raw | compressed"),
    ParameterSpec("rectified", False, "Images are rectified: intrinsics from CameraInfo P (no distortion) "
                  "instead of K and D."),
    ParameterSpec("rig_file", "", "Rig calibration (.toml anipose/Pose2Sim rig or .yaml OpenCV/ROS camera) giving "
                  "each camera's extrinsics by name, in the file's unit; '' for none."),
    ParameterSpec("rig_topic", "/camera_rig", "lt_msgs/CameraRig topic (transient local) with the extrinsics; "
                  "'' for none. The latest rig overrides rig_file."),
    ParameterSpec("world_frame", "world", "Frame of the rig and of every output (REP-103, metres)."),
    ParameterSpec("model", "live_alg", "Model preset (lt_core.models.list_presets(): live_* for CPUs, "
                  "paper_h36m_* for the published checkpoints, tiny_* for tests)."),
    ParameterSpec("weights", "", "Weights file for the preset; '' = the weights shipped with lt_core for the "
                  "preset (live_alg, live_alg_noconf, live_vol_softmax), random where none ship; 'random' = a "
                  "seeded random initialisation (output meaningless: tests and timing only)."),
    ParameterSpec("device", "cpu", "Torch device: cpu, cuda, cuda:1, ..."),
    ParameterSpec("precision", "fp32", "fp32, or bf16 (autocast; CPUs with bf16 units or CUDA).",
                  additional_constraints="fp32 | bf16"),
    ParameterSpec("num_threads", 0, "Torch intra-op threads of the model; 0 = torch's default (one per core). "
                  "Where camera drivers or a bag player share the cores, fewer threads leave them room.",
                  integer_range=_int_range(0, 1024)),
    ParameterSpec("decode_threads", 1, "Threads decoding a set's images (OpenCV releases the GIL); 1 = in the worker "
                  "thread. More cut a set's decoding time where a core has room.", integer_range=_int_range(1, 64)),
    ParameterSpec("method", "", "'' = the preset's method; ransac | algebraic | volumetric pick the preset of the "
                  "model's family (<family>_ransac, <family>_alg, <family>_vol_softmax) unless the model already "
                  "uses that method."),
    ParameterSpec("min_views", 2, "Fewest usable views for a valid skeleton.", read_only=False,
                  integer_range=_int_range(1, 64)),
    ParameterSpec("sync_slop", 0.02, "Largest stamp spread (s) of a synchronised set; keep it below half the "
                  "frame period.", floating_point_range=_float_range(0.0, 10.0)),
    ParameterSpec("sync_queue_size", 10, "Unmatched images kept per camera by the synchroniser.",
                  integer_range=_int_range(1, 10000)),
    ParameterSpec("max_rate", 0.0, "Output rate cap (Hz); 0 = as fast as the model runs.", read_only=False,
                  floating_point_range=_float_range(0.0, 10000.0)),
    ParameterSpec("publish_markers", True, "Publish ~/markers (RViz MarkerArray)."),
    ParameterSpec("camera_timeout", 1.0, "Seconds after which a silent camera is missing (and the synchroniser "
                  "continues without it).", floating_point_range=_float_range(0.01, 3600.0)),
    ParameterSpec("temporal_filter", False, "One-Euro filter on the joint positions (restarts when tracking is "
                  "lost).", read_only=False),
    ParameterSpec("filter_min_cutoff", 1.0, "One-Euro cutoff at rest (Hz): lower = smoother, more lag.",
                  read_only=False, floating_point_range=_float_range(0.001, 1000.0)),
    ParameterSpec("filter_beta", 0.0, "One-Euro speed coefficient (1/m): higher = less lag on fast motion.",
                  read_only=False, floating_point_range=_float_range(0.0, 1000.0)),
    ParameterSpec("pipeline_config", "", "Optional lt_core PipelineConfig YAML for advanced settings "
                  "(box margin, tracking, confidence thresholds, threads); the node's model/weights/device/"
                  "precision/min_views parameters override its values."),
)

_VIEW_TO_STATE = {ns.OK: CameraContribution.STATE_OK, ns.MISSING: CameraContribution.STATE_MISSING,
                  ns.STALE: CameraContribution.STATE_STALE, ns.BAD_CALIBRATION: CameraContribution.STATE_BAD_CALIBRATION,
                  ns.BAD_IMAGE: CameraContribution.STATE_BAD_IMAGE}
_LEVELS = {ns.LEVEL_OK: DiagnosticStatus.OK, ns.LEVEL_WARN: DiagnosticStatus.WARN,
           ns.LEVEL_ERROR: DiagnosticStatus.ERROR}


def _shipped_weights(preset: str) -> str | None:
    """The weights file lt_core ships for ``preset``, or None."""
    from lt_core.models.weights import default_weights_path

    try:
        return str(default_weights_path(preset))
    except FileNotFoundError:
        return None


@dataclass
class _SyncGeneration:
    """One synchroniser over one set of live cameras; replaced when that set changes."""

    names: tuple[str, ...]
    relays: dict
    sync: Any


@dataclass
class _SyncedSet:
    stamp_ns: int
    msgs: dict
    stamps: dict
    received: float  # monotonic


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
        from lt_core.models import PRESETS

        values, problems = self._declare_parameters()
        try:
            settings, preset = ns.validate_settings(values, PRESETS, _shipped_weights)
        except ns.ConfigError as exc:
            raise ns.ConfigError(problems + exc.problems) from None
        if problems:
            raise ns.ConfigError(problems)
        self.settings = settings
        self._check_topics(settings)
        self._mf, self._mf_native = message_filters_module()
        self._extrinsics: dict[str, tuple[np.ndarray, np.ndarray, str]] = {}
        self._rig_source: dict[str, str] = {}
        if settings.rig_file:
            self._load_rig_file(settings)
        self._pipeline = self._build_pipeline(settings, preset)
        import torch

        self._threads = torch.get_num_threads()  # what num_threads (or torch's default) gave
        self._preset = preset
        self._model_unit = self._pipeline.model_config.unit
        self._method = self._pipeline.model_config.method

        log = self.get_logger()
        self._camera_loggers = {c: log.get_child(c) for c in settings.cameras}
        self._monitor = ns.CameraMonitor(settings.cameras, settings.camera_timeout)
        self._infos: dict[str, CameraInfo] = {}
        self._info_keys: dict[str, tuple] = {}
        self._slot = ns.LatestSlot()
        self._stop = threading.Event()
        self._generation: _SyncGeneration | None = None
        self._rebuilds = 0
        self._ever_live: set[str] = set()
        self._first_image_time: float | None = None
        self._time_jumps = 0
        self._reset_requested = threading.Event()
        self._sets_received = 0
        self._set_rate = ns.RateMeter()
        self._last_set_time: float | None = None
        self._out_rate = ns.RateMeter()
        self._latency = ns.LatencyStats()
        self._processed = 0
        self._valid_outputs = 0
        self._frame_errors = 0
        self._last_error = ""
        self._last_reason = ""
        self._last_output_stamp: int | None = None
        self._max_rate = settings.max_rate
        self._temporal_filter = settings.temporal_filter
        self._filter = self._make_filter(settings.filter_min_cutoff, settings.filter_beta)
        self._filter_params = (settings.filter_min_cutoff, settings.filter_beta)
        self._start_time = time.monotonic()

        # Outputs: reliable, so a slow subscriber gets every skeleton the node computes.
        out_qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
        self._pub_poses = self.create_publisher(PoseArray, "~/poses", out_qos)
        self._pub_skeleton = self.create_publisher(Skeleton3D, "~/skeleton", out_qos)
        self._pub_markers = (self.create_publisher(MarkerArray, "~/markers", out_qos)
                             if settings.publish_markers else None)
        self._pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", out_qos)

        # Inputs: sensor-data QoS (best effort, shallow): a late image is worth nothing.
        image_type = CompressedImage if settings.image_transport == "compressed" else Image
        self._image_subs = {}
        for name, topic in settings.image_topics().items():
            sub = self._mf.Subscriber(self, image_type, topic, qos_profile=qos_profile_sensor_data)
            sub.registerCallback(self._on_image, name)
            self._image_subs[name] = sub
        self._info_subs = {
            name: self.create_subscription(CameraInfo, topic, functools.partial(self._on_camera_info, name),
                                           qos_profile_sensor_data)
            for name, topic in settings.camera_info_topics().items()
        }
        self._rig_sub = None
        if settings.rig_topic:
            rig_qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.TRANSIENT_LOCAL, history=HistoryPolicy.KEEP_LAST)
            self._rig_sub = self.create_subscription(CameraRig, settings.rig_topic, self._on_rig, rig_qos)

        check_period = min(max(settings.camera_timeout / 4.0, 0.05), 0.5)
        self._check_timer = self.create_timer(check_period, self._check_cameras)
        self._diag_timer = self.create_timer(1.0, self._publish_diagnostics)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        # The views decode one after the other (7-10 ms a 1000x1000 JPEG here) unless a pool runs them side by side.
        self._n_decoders = min(settings.decode_threads, len(settings.cameras))
        self._decoders = (concurrent.futures.ThreadPoolExecutor(self._n_decoders, thread_name_prefix="decode")
                          if self._n_decoders > 1 else None)
        self._worker = threading.Thread(target=self._work, name="triangulation_worker", daemon=True)
        self._worker.start()

        log.info(f"cameras {list(settings.cameras)}, {settings.image_transport} images on "
                 f"{list(settings.image_topics().values())}; model {preset} ({self._method}) on {settings.device} "
                 f"{settings.precision}; synchroniser: {'message_filters' if self._mf_native else 'built-in'} "
                 f"(slop {settings.sync_slop:g} s); outputs in '{settings.world_frame}' (metres)")
        if not settings.weights:
            log.warning(f"no weights for {preset} (weights:=random, or none given and none shipped for it) -> the model "
                        "is RANDOMLY INITIALISED: the published poses are meaningless (use this for tests and timing "
                        "only; set weights to a trained checkpoint)")

    def _declare_parameters(self) -> tuple[dict, list[str]]:
        """Declared values, and the problems of those that could not be declared (wrong type, out
        of range); the values of the latter are left out, so validation checks their defaults."""
        problems, values = [], {}
        for spec in PARAMETERS:
            try:
                value = self.declare_parameter(spec.name, spec.default, spec.descriptor()).value
            except ParameterUninitializedException:
                value = None
            except InvalidParameterTypeException as exc:
                expected = "string list" if isinstance(spec.default, Parameter.Type) else type(spec.default).__name__
                hint = " (write e.g. 1.0, not 1)" if isinstance(spec.default, float) else ""
                problems.append(f"{spec.name}: wrong type, expected {expected}{hint}: {exc}")
                continue
            except InvalidParameterValueException as exc:
                problems.append(f"{spec.name}: {exc}")
                continue
            if value is not None:  # None: declared by type only and not given (validation says so)
                values[spec.name] = value
        return values, problems

    def _check_topics(self, settings: ns.NodeSettings) -> None:
        from rclpy.validate_topic_name import validate_topic_name

        problems = []
        topics = [*settings.image_topics().values(), *settings.camera_info_topics().values()]
        if settings.rig_topic:
            topics.append(settings.rig_topic)
        for topic in topics:
            try:
                validate_topic_name(topic)
            except Exception as exc:  # rclpy raises InvalidTopicNameException
                problems.append(f"topic {topic!r} is not a valid ROS topic name: {exc}")
        if problems:
            raise ns.ConfigError(problems)

    def _load_rig_file(self, settings: ns.NodeSettings) -> None:
        from lt_core.camera import load_rig

        try:
            cameras = load_rig(settings.rig_file)
        except (OSError, ValueError) as exc:
            raise ns.ConfigError([f"rig_file {settings.rig_file!r}: {exc}"]) from None
        by_name = {c.name: c for c in cameras}
        absent = [c for c in settings.cameras if c not in by_name]
        if absent and not settings.rig_topic:
            raise ns.ConfigError([f"rig_file {settings.rig_file!r} has no camera(s) {absent} (it has "
                                  f"{sorted(by_name)}) and rig_topic is '': no extrinsics for them"])
        if absent:
            self.get_logger().warning(f"rig_file has no camera(s) {absent}: waiting for their extrinsics on "
                                      f"{settings.rig_topic}")
        for name in settings.cameras:
            if name in by_name:
                cam = by_name[name]
                self._extrinsics[name] = (np.array(cam.R), np.array(cam.t), cam.unit)
                self._rig_source[name] = "rig_file"

    def _build_pipeline(self, settings: ns.NodeSettings, preset: str):
        import torch
        from lt_core.pipeline import PipelineConfig, PosePipeline

        try:
            base = PipelineConfig.from_yaml(settings.pipeline_config) if settings.pipeline_config else PipelineConfig()
        except (OSError, ValueError) as exc:
            raise ns.ConfigError([f"pipeline_config: {exc}"]) from None
        if settings.pipeline_config:
            overridden = [f"{k}: {getattr(base, k)!r} -> {v!r}" for k, v in
                          (("model", preset), ("weights", settings.weights or None), ("device", settings.device),
                           ("precision", settings.precision), ("min_views", settings.min_views),
                           ("max_threads", settings.num_threads or base.max_threads))
                          if getattr(base, k) != v]
            if overridden:
                self.get_logger().info(f"node parameters override pipeline_config values: {', '.join(overridden)}")
        config = dataclasses.replace(base, model=preset, weights=settings.weights or None, device=settings.device,
                                     precision=settings.precision, min_views=settings.min_views,
                                     max_threads=settings.num_threads or base.max_threads)
        try:
            device = torch.device(settings.device)
        except (RuntimeError, ValueError) as exc:
            raise ns.ConfigError([f"device {settings.device!r} is not a torch device: {exc}"]) from None
        if device.type == "cuda" and not torch.cuda.is_available():
            raise ns.ConfigError([f"device {settings.device!r}: CUDA is not available on this machine"])
        if not settings.weights:
            # Random weights, but the same ones every run: reproducible tests and timings.
            torch.manual_seed(0)
        try:
            return PosePipeline(config)
        except FileNotFoundError as exc:
            raise ns.ConfigError([f"weights: {exc}"]) from None
        except ValueError as exc:  # WeightsMismatchError, unreadable checkpoints, invalid settings
            raise ns.ConfigError([f"cannot build the model: {exc}"]) from None
        except RuntimeError as exc:  # torch: device errors, out of memory
            raise ns.ConfigError([f"cannot build the model on {settings.device}: {exc}"]) from None

    @staticmethod
    def _make_filter(min_cutoff: float, beta: float) -> OneEuroFilter:
        return OneEuroFilter(min_cutoff=min_cutoff, beta=beta)

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        # Ranges and read_only are enforced by rclpy from the descriptors; only cross-checks here.
        updates = {p.name: p.value for p in params}
        if "min_views" in updates and updates["min_views"] > len(self.settings.cameras):
            return SetParametersResult(successful=False, reason=f"min_views must be <= {len(self.settings.cameras)} "
                                                                "(the number of cameras)")
        if "min_views" in updates:
            self._pipeline.config.min_views = int(updates["min_views"])
        if "max_rate" in updates:
            self._max_rate = float(updates["max_rate"])
        if "temporal_filter" in updates:
            self._temporal_filter = bool(updates["temporal_filter"])
        if "filter_min_cutoff" in updates or "filter_beta" in updates:
            cutoff = float(updates.get("filter_min_cutoff", self._filter_params[0]))
            beta = float(updates.get("filter_beta", self._filter_params[1]))
            self._filter_params = (cutoff, beta)
            self._filter = self._make_filter(cutoff, beta)
        return SetParametersResult(successful=True)

    # == inputs (executor thread) ====================================================================
    def _on_camera_info(self, name: str, msg: CameraInfo) -> None:
        self._monitor.count_info(name)
        key = (msg.width, msg.height, msg.distortion_model, tuple(msg.d), tuple(msg.k), tuple(msg.r), tuple(msg.p),
               msg.binning_x, msg.binning_y, msg.roi.x_offset, msg.roi.y_offset, msg.roi.width, msg.roi.height)
        if self._info_keys.get(name) == key:
            return  # the usual case: the same calibration at the camera's frame rate
        self._info_keys[name] = key
        self._infos[name] = msg
        self._update_calibration(name)

    def _on_rig(self, msg: CameraRig) -> None:
        frame = msg.header.frame_id
        if frame and frame != self.settings.world_frame:
            self.get_logger().error(f"rig on {self.settings.rig_topic} is in frame '{frame}', not world_frame "
                                    f"'{self.settings.world_frame}': ignored (no tf2 here to transform it)",
                                    throttle_duration_sec=_THROTTLE_S)
            return
        try:
            cameras = rig_to_cameras(msg, unit="m")
        except ValueError as exc:  # CameraError is a ValueError
            self.get_logger().error(f"invalid rig on {self.settings.rig_topic}: {exc}", throttle_duration_sec=_THROTTLE_S)
            return
        used = [n for n in self.settings.cameras if n in cameras]
        for name in used:
            cam = cameras[name]
            self._extrinsics[name] = (np.array(cam.R), np.array(cam.t), cam.unit)
            self._rig_source[name] = "rig_topic"
            self._update_calibration(name)
        self.get_logger().info(f"rig received on {self.settings.rig_topic}: extrinsics for {used}"
                               + (f"; not in the rig: {[n for n in self.settings.cameras if n not in cameras]}"
                                  if len(used) < len(self.settings.cameras) else ""))

    def _update_calibration(self, name: str) -> None:
        from lt_core.camera import CameraError

        info = self._infos.get(name)
        extrinsics = self._extrinsics.get(name)
        camera, problem = None, ""
        if info is None:
            problem = "no camera_info received yet"
        elif extrinsics is None:
            problem = "no extrinsics (not in rig_file, nothing on rig_topic yet)"
        else:
            R, t, unit = extrinsics
            try:
                camera = camera_from_camera_info(info, name=name, R=R, t=t, unit=unit,
                                                 use_rectified=self.settings.rectified).with_unit(self._model_unit)
            except (CameraError, ValueError) as exc:
                problem = f"invalid camera_info: {exc}"
        was_ok = self._monitor.calibration(name) is not None
        self._monitor.set_calibration(name, camera, problem)
        logger = self._camera_loggers[name]
        if camera is None and info is not None and extrinsics is None and self.settings.rig_topic:
            # At start-up camera_info usually comes before the latched rig: not yet a problem
            # (the camera's diagnostics say what it lacks; _check_cameras warns if it lasts).
            logger.info(f"camera {name}: waiting for its extrinsics on {self.settings.rig_topic}", once=True)
        elif camera is None and info is not None:
            logger.warning(f"camera {name}: bad calibration, camera excluded: {problem}",
                           throttle_duration_sec=_THROTTLE_S)
        elif camera is not None and not was_ok:
            logger.info(f"camera {name}: calibration ok ({camera.width}x{camera.height}, fx {camera.fx:.1f}, "
                        f"extrinsics from {self._rig_source.get(name)})")

    def _on_image(self, msg, name: str) -> None:
        now = time.monotonic()
        stamp = stamp_to_ns(msg.header.stamp)
        if self._monitor.on_image(name, stamp, now):
            self._time_jumps += 1
            self._reset_requested.set()
            self._camera_loggers[name].warning(
                f"camera {name}: stamp jumped back in time (bag loop or clock reset): tracking restarts",
                throttle_duration_sec=_THROTTLE_S)
        if self._first_image_time is None:
            self._first_image_time = now
        gen = self._generation
        if gen is None or name not in gen.relays:
            live = self._monitor.live_cameras(now)
            if name in live and not self._starting(live, now):
                self._rebuild_sync(live, now)
                gen = self._generation
        if gen is not None and name in gen.relays:
            gen.relays[name].signalMessage(msg)

    def _starting(self, live: tuple[str, ...], now: float) -> bool:
        # At start-up cameras come up one by one: wait (up to camera_timeout after the first
        # image) for all of them rather than matching sets of the first few.
        return (self._generation is None and not self._ever_live and len(live) < len(self.settings.cameras)
                and now - self._first_image_time < self.settings.camera_timeout)

    def _check_cameras(self) -> None:
        now = time.monotonic()
        self._monitor.update(now)
        if now - self._start_time > _RIG_GRACE_S:
            lacking = [n for n in self.settings.cameras if n in self._infos and n not in self._extrinsics]
            if lacking:
                self.get_logger().warning(f"cameras {lacking} excluded: no extrinsics for them (not in rig_file, "
                                          f"nothing on {self.settings.rig_topic or 'rig_topic (disabled)'} "
                                          f"after {_RIG_GRACE_S:g} s)", throttle_duration_sec=_THROTTLE_S)
        live = self._monitor.live_cameras(now)
        current = self._generation.names if self._generation is not None else ()
        if live != current and not (live and self._starting(live, now)):
            self._rebuild_sync(live, now)

    def _rebuild_sync(self, live: tuple[str, ...], now: float) -> None:
        previous = self._generation.names if self._generation is not None else ()
        if live:
            relays = {n: self._mf.SimpleFilter() for n in live}
            sync = self._mf.ApproximateTimeSynchronizer([relays[n] for n in live], self.settings.sync_queue_size,
                                                        self.settings.sync_slop)
            gen = _SyncGeneration(names=live, relays=relays, sync=sync)
            sync.registerCallback(self._on_synced, gen)
            self._generation = gen
        else:
            self._generation = None
        self._rebuilds += 1
        gone = [n for n in previous if n not in live]
        back = [n for n in live if n not in previous and n in self._ever_live]
        new = [n for n in live if n not in previous and n not in self._ever_live]
        self._ever_live.update(live)
        states = self._monitor.states(now)
        parts = []
        if gone:
            parts.append("without " + ", ".join(f"{n} ({states[n][0]}: {states[n][1]})" for n in gone))
        if back:
            parts.append(", ".join(back) + " back")
        if new:
            parts.append("first images from " + ", ".join(new))
        message = f"synchronising {list(live)}" + (f": {'; '.join(parts)}" if parts else "")
        if gone:
            self.get_logger().warning(message)
        else:
            self.get_logger().info(message)

    def _on_synced(self, *args) -> None:
        *msgs, gen = args
        if gen is not self._generation:
            return  # a set from a synchroniser that was just replaced
        stamps = {n: stamp_to_ns(m.header.stamp) for n, m in zip(gen.names, msgs)}
        # The mean stamp: the best estimate of the common capture instant, within slop/2 of each.
        stamp = sum(stamps.values()) // len(stamps)
        now = time.monotonic()
        self._monitor.on_matched(gen.names)
        self._sets_received += 1
        self._set_rate.tick(now)
        self._last_set_time = now
        self._slot.put(_SyncedSet(stamp, dict(zip(gen.names, msgs)), stamps, now))

    # == worker thread ===============================================================================
    def _work(self) -> None:
        last_start = -math.inf
        while not self._stop.is_set():
            if self._max_rate > 0.0:
                wait = last_start + 1.0 / self._max_rate - time.monotonic()
                if wait > 0.0:
                    self._stop.wait(wait)
                    continue
            item = self._slot.take(timeout=0.2)
            if item is None:
                continue
            last_start = time.monotonic()
            try:
                self._process(item)
            except Exception as exc:  # never let one frame kill the node
                self._frame_errors += 1
                self._last_error = f"{type(exc).__name__}: {exc}"
                if self._stop.is_set() or not self.context.ok():
                    return
                self.get_logger().error(f"frame {item.stamp_ns} failed: {self._last_error}",
                                        throttle_duration_sec=_THROTTLE_S)

    def _process(self, item: _SyncedSet) -> None:
        now = time.monotonic()
        names = self.settings.cameras
        if self._reset_requested.is_set() or (self._last_output_stamp is not None
                                              and item.stamp_ns <= self._last_output_stamp):
            # Time went back (bag loop): the previous pose says nothing about this frame.
            self._reset_requested.clear()
            self._pipeline.reset()
            self._filter.reset()
        statuses = [ns.MISSING] * len(names)
        present = []  # (index, name, message, camera) of the views worth decoding
        for i, name in enumerate(names):
            msg = item.msgs.get(name)
            if msg is None:
                state, _ = self._monitor.state(name, now)
                statuses[i] = ns.STALE if state == ns.STALE else ns.MISSING
                continue
            camera = self._monitor.calibration(name)
            if camera is None:
                statuses[i] = ns.BAD_CALIBRATION
                continue
            present.append((i, name, msg, camera))
        decoded = decode_images([msg for _, _, msg, _ in present], self._decoders)
        images, orders, cameras, used = [], [], [], []
        for (i, name, _, camera), out in zip(present, decoded):
            if isinstance(out, ImageConversionError):
                statuses[i] = ns.BAD_IMAGE
                self._monitor.report_frame(name, ns.BAD_IMAGE, str(out), now)
                self._camera_loggers[name].warning(f"camera {name}: bad image, skipped: {out}",
                                                   throttle_duration_sec=_THROTTLE_S)
                continue
            image, order = out
            if image.shape[:2] != (camera.height, camera.width):
                statuses[i] = ns.BAD_CALIBRATION
                problem = (f"image is {image.shape[1]}x{image.shape[0]} but camera_info says "
                           f"{camera.width}x{camera.height}")
                self._monitor.report_frame(name, ns.BAD_CALIBRATION, problem, now)
                self._camera_loggers[name].warning(f"camera {name}: {problem}; camera excluded",
                                                   throttle_duration_sec=_THROTTLE_S)
                continue
            self._monitor.report_frame(name, ns.OK, "", now)
            images.append(image)
            orders.append(order)
            cameras.append(camera)
            used.append(i)

        # The pipeline takes one channel order and swaps channels on the small crops; only a set
        # that mixes rgb and bgr cameras (rare) converts whole images, the bgr ones. Mono images
        # have no order.
        colour = {o for o in orders if o != "mono"}
        color_order = colour.pop() if len(colour) == 1 else "rgb"
        images = [cv2.cvtColor(im, cv2.COLOR_BGR2RGB) if o == "bgr" and color_order == "rgb" else im
                  for im, o in zip(images, orders)]
        was_tracking = self._pipeline.tracking
        result = self._pipeline.process(images, cameras, color_order=color_order)
        result = ns.expand_result(result, used, len(names), statuses)
        result = self._smooth(result, item.stamp_ns, was_tracking)
        self._publish(result, item)

    def _smooth(self, result, stamp_ns: int, was_tracking: bool):
        if not self._temporal_filter:
            return result
        if not result.is_valid or (was_tracking and not self._pipeline.tracking):
            self._filter.reset()
            return result
        from lt_core.units import from_metres, to_metres

        filtered = self._filter(stamp_ns * 1e-9, to_metres(result.keypoints_3d, result.unit), result.valid)
        return dataclasses.replace(result, keypoints_3d=from_metres(filtered, result.unit))

    def _publish(self, result, item: _SyncedSet) -> None:
        header = Header(stamp=ns_to_stamp(item.stamp_ns), frame_id=self.settings.world_frame)
        latency_ns = self.get_clock().now().nanoseconds - item.stamp_ns
        states = {}
        for name, status in zip(self.settings.cameras, result.view_status):
            if status in _VIEW_TO_STATE:
                states[name] = _VIEW_TO_STATE[status]
        skeleton = pose_result_to_skeleton(result, header, self.settings.cameras, self._preset, latency_ns, states)
        poses = pose_result_to_pose_array(result, header)
        markers = pose_result_to_markers(result, header) if self._pub_markers is not None else None
        if self._stop.is_set():
            return
        self._pub_skeleton.publish(skeleton)
        self._pub_poses.publish(poses)
        if markers is not None:
            self._pub_markers.publish(markers)
        now = time.monotonic()
        self._out_rate.tick(now)
        self._latency.add(latency_ns * 1e-9)
        self._processed += 1
        self._last_output_stamp = item.stamp_ns
        if result.is_valid:
            self._valid_outputs += 1
            self._last_reason = ""
        else:
            self._last_reason = result.reason or "no valid joint"

    # == diagnostics =================================================================================
    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        cams = self._monitor.snapshot(now)
        prefix = self.get_name()
        entries = [ns.camera_diagnostic(prefix, n, info) for n, info in cams.items()]
        usable = sum(info["state"] in (ns.OK, ns.BAD_IMAGE) for info in cams.values())
        arriving = sum(info["state"] != ns.MISSING for info in cams.values())
        gen = self._generation
        snapshot = ns.PipelineSnapshot(
            model=self._preset, method=self._method, device=self.settings.device,
            precision=self.settings.precision, weights=self.settings.weights, threads=self._threads,
            decode_threads=self._n_decoders,
            output_rate_hz=self._out_rate.rate(now), latency_mean_s=self._latency.mean(),
            latency_p95_s=self._latency.p95(), sets_received=self._sets_received, sets_dropped=self._slot.dropped,
            sets_processed=self._processed, valid_outputs=self._valid_outputs, frame_errors=self._frame_errors,
            last_error=self._last_error, last_reason=self._last_reason,
            live_cameras=gen.names if gen is not None else (), usable_cameras=usable,
            min_views=self._pipeline.config.min_views, set_rate_hz=self._set_rate.rate(now),
            images_unmatched=sum(max(info["received"] - info["matched"], 0) for info in cams.values()),
            sync_rebuilds=self._rebuilds, time_jumps=self._time_jumps, slop_s=self.settings.sync_slop,
            synchronizer="message_filters" if self._mf_native else "learnable_triangulation.time_sync",
            seconds_since_set=(now - self._last_set_time) if self._last_set_time is not None
            else (now - self._start_time if arriving else math.inf),
            cameras_arriving=arriving,
        )
        entries += ns.pipeline_diagnostics(prefix, snapshot, self.settings.camera_timeout)
        stats = getattr(gen.sync, "stats", None) if gen is not None else None
        if stats is not None:
            sync_entry = entries[-1]
            extra = tuple((f"dropped_{reason}", str(count)) for reason, count in stats.dropped.items())
            entries[-1] = dataclasses.replace(sync_entry, values=sync_entry.values + extra)

        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        for e in entries:
            msg.status.append(DiagnosticStatus(level=_LEVELS[e.level], name=e.name, message=e.message,
                                               hardware_id=e.hardware_id,
                                               values=[KeyValue(key=k, value=v) for k, v in e.values]))
        self._pub_diag.publish(msg)

    # == shutdown ====================================================================================
    def stop(self) -> None:
        """Stop the worker thread (before destroy_node)."""
        self._stop.set()
        self._slot.close()
        worker = getattr(self, "_worker", None)
        if worker is not None and worker.is_alive():
            worker.join(timeout=3.0)  # a frame in the model finishes; the thread is a daemon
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
