"""The triangulation node's ROS parameters: their specs (name, default, descriptor) and their
declaration, which collects every problem instead of stopping at the first.

``PARAMETERS`` is the reference of every parameter; ``config/triangulation_node.yaml`` repeats
the defaults (a test keeps the two equal). ``read_only=False`` ones may be changed at run time.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterUninitializedException,
)
from rclpy.parameter import Parameter

from learnable_triangulation.node_state import MAX_PEOPLE, MAX_TRACK_BIRTH_FRAMES, NodeSettings

_ONE_NS = 1e-9  # seconds: the smallest positive slop of integer-nanosecond stamps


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
        d = ParameterDescriptor(
            name=self.name,
            description=self.description,
            read_only=self.read_only,
            additional_constraints=self.additional_constraints,
        )
        if self.floating_point_range:
            d.floating_point_range = self.floating_point_range
        if self.integer_range:
            d.integer_range = self.integer_range
        return d


# The node's parameters. read_only=False ones may be changed at run time (ros2 param set).
PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec(
        "cameras",
        Parameter.Type.STRING_ARRAY,
        "Camera names (required), e.g. [cam0, cam1, cam2]; substituted for {camera} in the topic "
        "patterns and matched by name against the rig's cameras.",
    ),
    ParameterSpec("image_topic", "/{camera}/image_raw", "Image topic pattern ({camera} = camera name)."),
    ParameterSpec(
        "camera_info_topic", "/{camera}/camera_info", "CameraInfo topic pattern ({camera} = camera name)."
    ),
    ParameterSpec(
        "image_transport",
        "raw",
        "raw: sensor_msgs/Image on image_topic; compressed: "
        "sensor_msgs/CompressedImage on <image_topic>/compressed.",
        additional_constraints="raw | compressed",
    ),
    ParameterSpec(
        "rectified",
        False,
        "Images are rectified: intrinsics from CameraInfo P (no distortion) instead of K and D.",
    ),
    ParameterSpec(
        "rig_file",
        "",
        "Rig calibration (.toml anipose/Pose2Sim rig or .yaml OpenCV/ROS camera) giving "
        "each camera's extrinsics by name, in the file's unit; '' for none.",
    ),
    ParameterSpec(
        "rig_topic",
        "/camera_rig",
        "lt_msgs/CameraRig topic (transient local) with the extrinsics; "
        "'' for none. The latest rig overrides rig_file.",
    ),
    ParameterSpec("world_frame", "world", "Frame of the rig and of every output (REP-103, metres)."),
    ParameterSpec(
        "model",
        "blazepose_vol_softmax",
        "Model preset (lt_core.models.list_presets(): blazepose_* for real cameras (BlazePose GHUM "
        "2D + triangulation), live_* trained on the renderer, paper_h36m_* for the published "
        "checkpoints, tiny_* for tests).",
    ),
    ParameterSpec(
        "weights",
        "shipped",
        "shipped: the weights lt_core ships for the preset (live_alg, live_alg_noconf, "
        "live_vol_softmax; built in for blazepose_*), random where none ship; random: a seeded "
        "random initialisation (output meaningless: tests and timing only); else a weights file.",
        additional_constraints="shipped | random | a file",
    ),
    ParameterSpec("device", "cpu", "Torch device: cpu, cuda, cuda:1, ..."),
    ParameterSpec(
        "precision",
        "auto",
        "auto: bf16 where the device computes it natively (CPUs with AVX512-BF16/AMX, CUDA), else "
        "fp32; fp32; bf16 (autocast; emulated, hence much slower, on other CPUs).",
        additional_constraints="auto | fp32 | bf16",
    ),
    ParameterSpec(
        "num_threads",
        0,
        "Torch intra-op threads of the model; 0 = torch's default (one per core). "
        "Where camera drivers or a bag player share the cores, fewer threads leave them room.",
        integer_range=_int_range(0, 1024),
    ),
    ParameterSpec(
        "decode_threads",
        1,
        "Threads decoding a set's images (OpenCV releases the GIL); 1 = the decoding thread "
        "alone, which decodes the next set while the model runs. More cut a set's decoding time "
        "where a core has room.",
        integer_range=_int_range(1, 64),
    ),
    ParameterSpec(
        "reduced_decoding",
        True,
        "While tracking, decode each JPEG image at 1/2, 1/4 or 1/8 of its size where the person's "
        "crop keeps 1.25x the 2D model's input side (BlazePose presets; the JPEG decoder scales in "
        "its DCT: less work, no resize). Results stay in the cameras' full-size pixels. false: "
        "every image at full size.",
    ),
    ParameterSpec(
        "model_process",
        True,
        "Run the model (decoding, 2D stage, triangulation) in a child process with its own Python "
        "interpreter, so the executor's message handling never holds up the model (they share "
        "one GIL otherwise); restarted if it dies. false: threads of the node's process.",
    ),
    ParameterSpec(
        "method",
        "",
        "'' = the preset's method; ransac | algebraic | volumetric pick the preset of the "
        "model's family (<family>_ransac, <family>_alg, <family>_vol_softmax) unless the model already "
        "uses that method.",
    ),
    ParameterSpec(
        "min_views",
        2,
        "Fewest usable views for a valid skeleton.",
        read_only=False,
        integer_range=_int_range(1, 64),
    ),
    ParameterSpec(
        "max_people",
        8,
        "At most this many people per set (each published on ~/people with its track id); 1 = the "
        "single best-supported person. Fixed at start (the pipeline's tracking).",
        integer_range=_int_range(1, MAX_PEOPLE),
    ),
    ParameterSpec(
        "track_birth_frames",
        3,
        "Consecutive sets a new person must be seen in before its track is confirmed and it is "
        "published on ~/people (1 = at once); fewer: faster, more spurious people.",
        integer_range=_int_range(1, MAX_TRACK_BIRTH_FRAMES),
    ),
    ParameterSpec(
        "sync_slop",
        0.02,
        "A synchronised set's stamp spread (s) is strictly below it (> 0: message_filters matches "
        "nothing with 0); keep it below half the frame period.",
        floating_point_range=_float_range(_ONE_NS, 10.0),
        additional_constraints="> 0: message_filters matches a set only when its stamp spread is strictly "
        "below the slop",
    ),
    ParameterSpec(
        "sync_queue_size",
        10,
        "Unmatched images kept per camera by the synchroniser.",
        integer_range=_int_range(1, 10000),
    ),
    ParameterSpec(
        "max_rate",
        0.0,
        "Output rate cap (Hz); 0 = as fast as the model runs.",
        read_only=False,
        floating_point_range=_float_range(0.0, 10000.0),
    ),
    ParameterSpec("publish_markers", True, "Publish ~/markers (RViz MarkerArray)."),
    ParameterSpec(
        "camera_timeout",
        1.0,
        "Seconds after which a silent camera is missing (and the synchroniser continues without it).",
        floating_point_range=_float_range(0.01, 3600.0),
    ),
    ParameterSpec(
        "temporal_filter",
        False,
        "One-Euro filter on the joint positions, each person's track on its own (a new track starts afresh).",
        read_only=False,
    ),
    ParameterSpec(
        "filter_min_cutoff",
        1.0,
        "One-Euro cutoff at rest (Hz): lower = smoother, more lag.",
        read_only=False,
        floating_point_range=_float_range(0.001, 1000.0),
    ),
    ParameterSpec(
        "filter_beta",
        0.0,
        "One-Euro speed coefficient (1/m): higher = less lag on fast motion.",
        read_only=False,
        floating_point_range=_float_range(0.0, 1000.0),
    ),
    ParameterSpec(
        "pipeline_config",
        "",
        "Optional lt_core PipelineConfig YAML for advanced settings "
        "(box margin, tracking, confidence thresholds, threads); the node's model/weights/device/"
        "precision/min_views/max_people/track_birth_frames parameters override its values.",
    ),
)


def declare_parameters(node) -> tuple[dict[str, Any], list[str]]:
    """Declare ``PARAMETERS`` on ``node``: the declared values, and the problems of those that
    could not be declared (wrong type, out of range); the values of the latter are left out, so
    validation checks their defaults."""
    problems, values = [], {}
    for spec in PARAMETERS:
        try:
            value = node.declare_parameter(spec.name, spec.default, spec.descriptor()).value
        except ParameterUninitializedException:
            value = None
        except InvalidParameterTypeException as exc:
            expected = (
                "string list" if isinstance(spec.default, Parameter.Type) else type(spec.default).__name__
            )
            hint = " (write e.g. 1.0, not 1)" if isinstance(spec.default, float) else ""
            problems.append(f"{spec.name}: wrong type, expected {expected}{hint}: {exc}")
            continue
        except InvalidParameterValueException as exc:
            rule = f" ({spec.name} {spec.additional_constraints})" if spec.additional_constraints else ""
            problems.append(f"{spec.name}: {exc}{rule}")
            continue
        if value is not None:  # None: declared by type only and not given (validation says so)
            values[spec.name] = value
    return values, problems


def topic_problems(settings: NodeSettings) -> list[str]:
    """The topics of ``settings`` that are not valid ROS topic names, as problems."""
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
    return problems
