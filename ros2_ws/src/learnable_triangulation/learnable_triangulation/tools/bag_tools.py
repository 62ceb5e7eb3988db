"""``lt-bag``: rosbag2 (MCAP) tools that need no rosbag2 install, built on ``rosbags`` and rclpy.

Subcommands
    from-h36m       write one subject/action of a Human3.6M-format dataset (the prepared real
                    data or ``lt-synth`` output) as a bag: per camera ``/<camera>/image_raw``
                    (``sensor_msgs/Image`` rgb8; a camera name starting with a digit gets a
                    ``cam_`` prefix, in topics and in the rig, since ROS names cannot start so,
                    or ``/<camera>/image_raw/compressed`` with the
                    stored JPEG bytes) and ``/<camera>/camera_info``, ``/camera_rig``
                    (``lt_msgs/CameraRig``, metres, world frame) and ``/ground_truth/skeleton``
                    (``lt_msgs/Skeleton3D``, metres); stamps ``frame_idx / rate``.
    from-synthetic  the same with defaults for an ``lt-synth`` folder (first subject and action).
    from-video      N synchronised video files + a calibration (.toml, .yaml, .qca.txt) -> per
                    camera images (rgb8, or JPEG with ``--compressed``) and ``camera_info``, the
                    rig on ``/camera_rig`` (metres); stamps ``frame / fps`` (or ``--rate``). A
                    video a few pixels smaller than calibrated (1080 vs 1088: an encoder's crop)
                    is padded back with black on the right / bottom, a uniformly resized one
                    gets scaled intrinsics (both with a warning); another aspect ratio is an
                    error (``fit_video_to_camera``).
    play            publish a bag's serialised messages with rclpy in real time x ``--rate``.
    record          subscribe (raw) to topics and write their CDR to a bag.
    eval            MPJPE (mm) of the skeletons of one topic against the ground truth topic,
                    matched by header stamp.
    extract         the synchronised camera images as one image folder per camera, with the
                    intrinsics and rig (``bag_extract``: what ``lt-calibrate`` reads).

Bags are standard rosbag2 bags (metadata.yaml + MCAP, version 9): ``ros2 bag`` reads them.
"""

from __future__ import annotations

import argparse
import collections
import importlib
import signal
import struct
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .bag_extract import ExtractError

GT_TOPIC = "/ground_truth/skeleton"
PRED_TOPIC = "/triangulation_node/skeleton"
PEOPLE_TOPIC = "/triangulation_node/people"  # lt_msgs/People: every tracked person of a set
GT_PEOPLE_TOPIC = "/ground_truth/people"  # lt_msgs/People: every person of a several-person render
RIG_TOPIC = "/camera_rig"
WORLD_FRAME = "world"
NS_PER_S = 1_000_000_000

_MSG_DIR_CANDIDATES = ("ros2_ws/src/lt_msgs/msg",)


class BagToolError(RuntimeError):
    """A user-facing error of ``lt-bag`` (missing file, unknown subject or action, ...)."""


# --- types ------------------------------------------------------------------------------------


def _lt_msgs_dir() -> Path:
    """The folder with lt_msgs' .msg files (source tree, or the installed share folder)."""
    here = Path(__file__).resolve()
    for parent in here.parents:
        for rel in _MSG_DIR_CANDIDATES:
            if (parent / rel).is_dir():
                return parent / rel
    try:
        from ament_index_python.packages import get_package_share_directory

        share = Path(get_package_share_directory("lt_msgs")) / "msg"
        if share.is_dir():
            return share
    except Exception:  # noqa: BLE001 - not installed: fall through to the error
        pass
    raise BagToolError("cannot find the lt_msgs .msg files (ros2_ws/src/lt_msgs/msg)")


def make_typestore():
    """rosbags typestore of ROS 2 Jazzy plus the lt_msgs types."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for path in sorted(_lt_msgs_dir().glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"lt_msgs/msg/{path.stem}"))
    ts.register(types)
    return ts


def rclpy_type(msgtype: str):
    """The rclpy message class of ``pkg/msg/Name``."""
    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def bag_qos(topic: str, msgtype: str):
    """The offered QoS recorded in the bag's metadata (what ``ros2 bag play`` republishes with):
    transient-local for the rig, best effort for sensor data, reliable otherwise."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    zero = QosTime(sec=0, nsec=0)
    if topic == RIG_TOPIC or msgtype == "lt_msgs/msg/CameraRig":
        rel, dur, depth = QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, 1
    elif msgtype.startswith("sensor_msgs/msg/"):
        rel, dur, depth = QosReliability.BEST_EFFORT, QosDurability.VOLATILE, 5
    else:
        rel, dur, depth = QosReliability.RELIABLE, QosDurability.VOLATILE, 10
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=depth,
        reliability=rel,
        durability=dur,
        deadline=zero,
        lifespan=zero,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=zero,
        avoid_ros_namespace_conventions=False,
    )


# --- from-h36m --------------------------------------------------------------------------------


def _connector(writer, typestore):
    """``conn(topic, msgtype)``: a bag connection with the QoS a live publisher would offer."""

    def conn(topic: str, msgtype: str):
        return writer.add_connection(
            topic, msgtype, typestore=typestore, offered_qos_profiles=[bag_qos(topic, msgtype)]
        )

    return conn


def _camera_connections(conn, topic_names: dict, compressed: bool) -> tuple[dict, dict]:
    """Image and CameraInfo connections per camera: key -> ``/<topic name>/image_raw``
    (``.../compressed`` with JPEG) and ``/<topic name>/camera_info``."""
    img_type = "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image"
    img_suffix = "/image_raw/compressed" if compressed else "/image_raw"
    images = {key: conn(f"/{name}{img_suffix}", img_type) for key, name in topic_names.items()}
    infos = {
        key: conn(f"/{name}/camera_info", "sensor_msgs/msg/CameraInfo") for key, name in topic_names.items()
    }
    return images, infos


def ground_truth_message(points_m: np.ndarray, ns: int, method: str = "ground_truth"):
    """(J, 3) world joints in metres (NaN: unknown) -> the ``lt_msgs/Skeleton3D`` of
    ``/ground_truth/skeleton`` at stamp ``ns``."""
    from geometry_msgs.msg import Point
    from std_msgs.msg import Header

    from lt_core.skeleton import JOINT_NAMES
    from lt_msgs.msg import Skeleton3D

    sk = Skeleton3D()
    sk.header = Header(stamp=_stamp(ns), frame_id=WORLD_FRAME)
    sk.joint_names = list(JOINT_NAMES[: len(points_m)])
    valid = np.isfinite(points_m).all(axis=1)
    sk.positions = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in points_m]
    sk.confidences = [1.0 if v else 0.0 for v in valid]
    sk.valid = [bool(v) for v in valid]
    sk.method = method
    sk.model = ""
    return sk


def ground_truth_people_message(points_m: np.ndarray, ids, ns: int):
    """(P, J, 3) world joints in metres of the people present (NaN: unknown) and their (P,)
    identities -> the ``lt_msgs/People`` of ``/ground_truth/people`` at stamp ``ns``."""
    from std_msgs.msg import Header

    from lt_msgs.msg import People, Person

    msg = People()
    msg.header = Header(stamp=_stamp(ns), frame_id=WORLD_FRAME)
    for points, person_id in zip(points_m, ids):
        skeleton = ground_truth_message(points, ns)
        msg.people.append(Person(track_id=int(person_id), body_id=f"b{int(person_id)}", skeleton=skeleton))
    return msg


def _stamp(ns: int):
    """Integer nanoseconds -> ``builtin_interfaces/Time``."""
    from builtin_interfaces.msg import Time

    return Time(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)


def ros_camera_name(name: str, prefix: str = "cam_") -> str:
    """The camera's name in topics and in the rig: ROS name tokens must not start with a digit, so
    Human3.6M's numeric camera ids (``54138969``) become ``cam_54138969``; other names are kept."""
    name = str(name)
    if not name or name[0].isdigit():
        return prefix + name
    return name


def _cameras_of_subject(labels, subject_idx: int, sizes: dict, undistorted: bool):
    from lt_core.camera.model import Camera

    cams = {}
    for c, name in enumerate(labels["camera_names"]):
        rec = labels["cameras"][subject_idx, c]
        width, height = sizes[name]
        dist = np.zeros(5) if undistorted else np.asarray(rec["dist"], dtype=np.float64)
        cams[name] = Camera(
            name=ros_camera_name(name),
            K=rec["K"],
            R=rec["R"],
            t=np.asarray(rec["t"]).reshape(3),
            dist=dist,
            distortion_model="plumb_bob",
            width=width,
            height=height,
            unit="mm",
        ).with_unit("m")
    return cams


def write_h36m_bag(
    root,
    subject: str,
    action: str,
    out,
    *,
    labels_path=None,
    compressed: bool = False,
    rate: float = 50.0,
    undistorted: bool = False,
    progress: bool = True,
) -> dict:
    """Write one subject/action of a Human3.6M-format dataset as an MCAP rosbag2 bag at ``out``.

    Returns a summary dict (frames, cameras, topics, path).
    """
    import cv2
    from rclpy.serialization import serialize_message
    from rosbags.rosbag2 import StoragePlugin, Writer
    from sensor_msgs.msg import CompressedImage
    from std_msgs.msg import Header
    from tqdm import tqdm

    from lt_core.datasets import h36m_format as fmt

    from ..conversions import camera_to_camera_info, cameras_to_rig, numpy_to_image

    root = Path(root)
    if not root.is_dir():
        raise BagToolError(f"dataset root {root} does not exist or is not a folder")
    if not rate > 0:
        raise BagToolError(f"--rate must be positive, got {rate}")
    labels_path = Path(labels_path) if labels_path else root / fmt.LABELS_FILENAME
    try:
        labels = fmt.load_labels(labels_path)
    except fmt.LabelsFileError as exc:
        raise BagToolError(str(exc)) from None
    subjects, actions = list(labels["subject_names"]), list(labels["action_names"])
    if subject not in subjects:
        raise BagToolError(f"unknown subject {subject!r}; the labels have: {', '.join(subjects)}")
    if action not in actions:
        raise BagToolError(f"unknown action {action!r}; the labels have: {', '.join(actions)}")
    s_idx, a_idx = subjects.index(subject), actions.index(action)
    table = labels["table"]
    rows = table[(table["subject_idx"] == s_idx) & (table["action_idx"] == a_idx)]
    if len(rows) == 0:
        raise BagToolError(f"the labels have no frames of {subject} {action}")
    rows = rows[np.argsort(rows["frame_idx"], kind="stable")]
    camera_names = list(labels["camera_names"])
    out = Path(out)
    if out.exists():
        raise BagToolError(f"output {out} exists already")

    def img_path(cam, frame_idx):
        return fmt.image_path(root, subject, action, cam, int(frame_idx), undistorted=undistorted)

    # Image sizes from the first existing image of each camera.
    sizes = {}
    for _c, cam in enumerate(camera_names):
        for row in rows:
            p = img_path(cam, row["frame_idx"])
            if p.is_file():
                img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
                if img is None:
                    raise BagToolError(f"cannot decode image {p}")
                sizes[cam] = (img.shape[1], img.shape[0])
                break
        else:
            raise BagToolError(
                f"no images of camera {cam} found (first expected at {img_path(cam, rows[0]['frame_idx'])})"
            )
    cameras = _cameras_of_subject(labels, s_idx, sizes, undistorted)

    ts = make_typestore()
    with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = _connector(writer, ts)
        img_conns, info_conns = _camera_connections(
            conn, {cam: ros_camera_name(cam) for cam in camera_names}, compressed
        )
        rig_conn = conn(RIG_TOPIC, "lt_msgs/msg/CameraRig")
        gt_conn = conn(GT_TOPIC, "lt_msgs/msg/Skeleton3D")
        people_gt = _people_ground_truth(root, s_idx)  # several-person renders: every person
        people_conn = conn(GT_PEOPLE_TOPIC, "lt_msgs/msg/People") if people_gt else None
        stamp = _stamp

        first_ns = int(round(int(rows[0]["frame_idx"]) / rate * NS_PER_S))
        rig = cameras_to_rig(
            {cameras[c].name: cameras[c] for c in camera_names},
            Header(stamp=stamp(first_ns), frame_id=WORLD_FRAME),
        )
        writer.write(rig_conn, first_ns, serialize_message(rig))
        infos = {cam: camera_to_camera_info(cameras[cam]) for cam in camera_names}
        skipped = 0
        for row in tqdm(rows, desc=f"{subject} {action}", unit="frame", disable=not progress):
            frame_idx = int(row["frame_idx"])
            ns = int(round(frame_idx / rate * NS_PER_S))
            for _c, cam in enumerate(camera_names):
                p = img_path(cam, frame_idx)
                if not p.is_file():
                    skipped += 1
                    continue
                header = Header(stamp=stamp(ns), frame_id=f"{ros_camera_name(cam)}_optical_frame")
                if compressed:
                    msg = CompressedImage(header=header, format="jpeg", data=p.read_bytes())
                else:
                    bgr = cv2.imread(str(p), cv2.IMREAD_COLOR)
                    if bgr is None:
                        raise BagToolError(f"cannot decode image {p}")
                    msg = numpy_to_image(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), "rgb8", header)
                writer.write(img_conns[cam], ns, serialize_message(msg))
                info = infos[cam]
                info.header = header
                writer.write(info_conns[cam], ns, serialize_message(info))
            kp_m = np.asarray(row["keypoints"], dtype=np.float64) / 1000.0
            writer.write(gt_conn, ns, serialize_message(ground_truth_message(kp_m, ns)))
            if people_conn is not None:
                points_mm, ids = people_gt.get(frame_idx, (np.zeros((0, len(kp_m), 3)), ()))
                msg = ground_truth_people_message(points_mm / 1000.0, ids, ns)
                writer.write(people_conn, ns, serialize_message(msg))
    return {
        "path": str(out),
        "frames": int(len(rows)),
        "cameras": [ros_camera_name(c) for c in camera_names],
        "missing_images": skipped,
    }


def _people_ground_truth(root: Path, subject_idx: int) -> dict | None:
    """frame_idx -> ((P, J, 3) mm joints, (P,) ids) of the people present in a several-person
    ``lt-synth`` dataset's sequence ``subject_idx``; None for a one-person dataset."""
    from lt_core.synth import PEOPLE_FILENAME, load_people

    if not (root / PEOPLE_FILENAME).is_file():
        return None
    people = load_people(root)
    rows = np.flatnonzero(people.subject_idx == subject_idx)
    ids = np.asarray(people.person_ids)
    return {
        int(people.frame_idx[r]): (
            people.joints_mm[r][people.present[r]].astype(np.float64),
            ids[people.present[r]],
        )
        for r in rows
    }


# --- from-video -------------------------------------------------------------------------------

# A video up to this many pixels narrower / shorter than its calibration is taken as cropped on
# the right / bottom by the encoder (H.264 codes 16-pixel macroblocks: 1080 is stored as 1088 and
# cropped back, or not, depending on the tool that wrote the file) and padded back.
MAX_PAD_PX = 16  # lt_core.camera.MAX_ENCODER_CROP_PX


def _ros_name(name: str) -> str:
    """A camera name usable as a ROS name token: characters other than [A-Za-z0-9_] become ``_``
    and a leading digit gets the ``cam_`` prefix (``ros_camera_name``)."""
    cleaned = "".join(ch if (ch.isascii() and (ch.isalnum() or ch == "_")) else "_" for ch in str(name))
    return ros_camera_name(cleaned)


def fit_video_to_camera(camera, width: int, height: int):
    """How a (width, height) video is made to match its calibrated ``camera``.

    Returns ``(mode, camera, (pad_right, pad_bottom))``:

    - ``"same"``: sizes match.
    - ``"pad"``: the video is the calibrated frame cropped by at most ``MAX_PAD_PX`` on the right
      / bottom (``lt_core.camera.encoder_crop_padding``, which says how that was checked): it is
      padded back with black and the calibration is used as it is.
    - ``"scale"``: the video is the calibrated frame resized with the same aspect ratio (e.g.
      half size): the intrinsics are scaled (``Camera.resized``).

    Anything else (a different aspect ratio beyond the padding allowance, a larger video) raises
    ``BagToolError``: no geometric reading of it is safe.
    """
    from lt_core.camera import encoder_crop_padding

    W, H = camera.width, camera.height
    if (width, height) == (W, H):
        return "same", camera, (0, 0)
    pad = encoder_crop_padding(camera, width, height, MAX_PAD_PX)
    if pad is not None:
        return "pad", camera, pad
    if width * H == height * W:
        return "scale", camera.resized(width, height), (0, 0)
    raise BagToolError(
        f"camera {camera.name!r}: the video is {width}x{height} but the calibration is {W}x{H}: a "
        f"different aspect ratio ({width / height:.4f} vs {W / H:.4f}) that is not a crop of at most "
        f"{MAX_PAD_PX} px on the right / bottom; recalibrate at the video's size"
    )


def write_video_bag(
    videos,
    calibration,
    out,
    *,
    camera_names=None,
    compressed: bool = False,
    rate: float | None = None,
    jpeg_quality: int = 90,
    max_frames: int | None = None,
    reference_m: np.ndarray | None = None,
    progress: bool = True,
) -> dict:
    """Write N synchronised videos and their calibration as an MCAP rosbag2 bag at ``out``.

    Args:
        videos: N video files (anything OpenCV reads), frame i of each taken at the same instant.
        calibration: ``.toml`` (anipose / Pose2Sim), ``.yaml`` / ``.yml`` or ``.qca.txt``
            (Qualisys) file (``lt_core.camera.load_rig``). Pose2Sim TOML is in metres, the other
            formats in their own unit; the bag is in metres.
        camera_names: the calibration camera of each video (default: the calibration's cameras
            in order, which must then be N).
        compressed: JPEG ``CompressedImage`` on ``/<camera>/image_raw/compressed`` instead of
            rgb8 ``Image`` on ``/<camera>/image_raw``.
        rate: frame rate of the stamps (Hz); default the videos' own (which must agree).
        max_frames: write at most this many frames.
        reference_m: optional (F, J, 3) reference 3D of the videos' frames, metres (NaN where
            unknown), written on ``/ground_truth/skeleton`` with each frame's stamp (``lt-bag eval``
            and the demo score against it).

    Topics: per camera the image and ``/<camera>/camera_info``, and ``/camera_rig``
    (``lt_msgs/CameraRig``, metres) once at the first stamp. Frame i is stamped ``i / rate``.
    Videos whose size differs from the calibration are handled by ``fit_video_to_camera``
    (padded or with scaled intrinsics, with a warning on stderr). Returns a summary dict.
    """
    import cv2
    from rclpy.serialization import serialize_message
    from rosbags.rosbag2 import StoragePlugin, Writer
    from sensor_msgs.msg import CompressedImage
    from std_msgs.msg import Header
    from tqdm import tqdm

    from lt_core.camera import CalibrationFileError, load_rig, pad_right_bottom
    from lt_core.datasets.video import VideoFileError, VideoReader

    from ..conversions import camera_to_camera_info, cameras_to_rig, numpy_to_image

    videos = [Path(v) for v in videos]
    if not videos:
        raise BagToolError("give at least one video")
    out = Path(out)
    if out.exists():
        raise BagToolError(f"output {out} exists already")
    if rate is not None and not rate > 0:
        raise BagToolError(f"--rate must be positive, got {rate}")
    if max_frames is not None and max_frames < 1:
        raise BagToolError(f"--max-frames must be at least 1, got {max_frames}")
    calibration = Path(calibration)
    # Pose2Sim writes its TOML translations in metres without saying so.
    kwargs = {"unit": "m"} if calibration.suffix.lower() == ".toml" else {}
    try:
        rig = load_rig(calibration, **kwargs)
    except CalibrationFileError as exc:
        raise BagToolError(str(exc)) from None
    by_name = {c.name: c for c in rig}
    if camera_names is None:
        if len(rig) != len(videos):
            raise BagToolError(
                f"{len(videos)} videos but the calibration has {len(rig)} cameras "
                f"({', '.join(by_name)}): pass --cameras to say which camera each video is"
            )
        chosen = list(rig)
    else:
        if len(camera_names) != len(videos):
            raise BagToolError(f"{len(videos)} videos but {len(camera_names)} --cameras")
        unknown = [n for n in camera_names if n not in by_name]
        if unknown:
            raise BagToolError(f"cameras {unknown} are not in {calibration} (it has: {', '.join(by_name)})")
        chosen = [by_name[n] for n in camera_names]
    names = [_ros_name(c.name) for c in chosen]
    if len(set(names)) != len(names):
        raise BagToolError(f"camera names must be distinct, got {names}")

    readers = []
    try:
        for v in videos:
            try:
                readers.append(VideoReader(v))
            except VideoFileError as exc:
                raise BagToolError(str(exc)) from None
        fps = [r.fps for r in readers]
        if rate is None:
            if not all(f > 0 for f in fps):
                raise BagToolError("a video reports no frame rate: pass --rate")
            if max(fps) - min(fps) > 1e-3 * max(fps):
                raise BagToolError(f"the videos' frame rates differ ({fps}): pass --rate to choose one")
            rate = fps[0]
        counts = [r.frame_count for r in readers]
        if len(set(counts)) > 1:
            print(
                f"lt-bag: warning: the videos have {counts} frames: writing the first {min(counts)}",
                file=sys.stderr,
            )
        num_frames = min(counts)
        if max_frames is not None:
            num_frames = min(num_frames, max_frames)
        cameras, pads, modes = [], [], []
        for cam, reader, name in zip(chosen, readers, names, strict=True):
            mode, fitted, pad = fit_video_to_camera(cam, reader.width, reader.height)
            if mode != "same":
                what = (
                    f"padded with {pad[0]} black columns on the right and {pad[1]} rows at the bottom"
                    if mode == "pad"
                    else f"intrinsics scaled to {reader.width}x{reader.height}"
                )
                print(
                    f"lt-bag: warning: {reader.path.name} is {reader.width}x{reader.height}, camera "
                    f"{cam.name} is calibrated at {cam.width}x{cam.height}: {what}",
                    file=sys.stderr,
                )
            cameras.append(fitted.replace(name=name).with_unit("m"))
            pads.append(pad)
            modes.append(mode)

        ts = make_typestore()
        written = 0
        short = []
        with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            conn = _connector(writer, ts)
            img_by_name, info_by_name = _camera_connections(conn, {n: n for n in names}, compressed)
            img_conns = [img_by_name[n] for n in names]
            info_conns = [info_by_name[n] for n in names]
            rig_conn = conn(RIG_TOPIC, "lt_msgs/msg/CameraRig")
            gt_conn = conn(GT_TOPIC, "lt_msgs/msg/Skeleton3D") if reference_m is not None else None
            stamp = _stamp

            rig_msg = cameras_to_rig(cameras, Header(stamp=stamp(0), frame_id=WORLD_FRAME))
            writer.write(rig_conn, 0, serialize_message(rig_msg))
            infos = [camera_to_camera_info(c) for c in cameras]
            for i in tqdm(range(num_frames), desc="frames", unit="frame", disable=not progress):
                frames = [r.read() for r in readers]
                if any(f is None for f in frames):
                    short = [r.path.name for r, f in zip(readers, frames, strict=True) if f is None]
                    break
                ns = int(round(i / rate * NS_PER_S))
                for c, (bgr, pad, name) in enumerate(zip(frames, pads, names, strict=True)):
                    bgr = pad_right_bottom(bgr, pad)
                    header = Header(stamp=stamp(ns), frame_id=f"{name}_optical_frame")
                    if compressed:
                        ok, data = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
                        if not ok:
                            raise BagToolError(f"JPEG encoding failed for frame {i} of {videos[c]}")
                        msg = CompressedImage(header=header, format="jpeg", data=data.tobytes())
                    else:
                        msg = numpy_to_image(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), "rgb8", header)
                    writer.write(img_conns[c], ns, serialize_message(msg))
                    info = infos[c]
                    info.header = header
                    writer.write(info_conns[c], ns, serialize_message(info))
                if gt_conn is not None and i < len(reference_m):
                    writer.write(gt_conn, ns, serialize_message(ground_truth_message(reference_m[i], ns)))
                written += 1
    finally:
        for r in readers:
            r.close()
    if short:
        print(f"lt-bag: warning: {', '.join(short)} ended after {written} frames", file=sys.stderr)
    return {
        "path": str(out),
        "frames": written,
        "cameras": names,
        "rate": float(rate),
        "size_fits": dict(zip(names, modes, strict=True)),
    }


# --- play -------------------------------------------------------------------------------------


def _restamp(raw: bytes, ns: int) -> bytes:
    """``raw`` CDR of a message that starts with a std_msgs/Header, with the stamp set to ``ns``."""
    little = raw[1] & 1  # encapsulation kind: 0x0001 CDR_LE, 0x0000 CDR_BE
    packed = struct.pack("<iI" if little else ">iI", ns // NS_PER_S, ns % NS_PER_S)
    # One copy of a (megabytes) image message, not one per slice.
    return b"".join((raw[:4], packed, memoryview(raw)[12:]))


def _stamp_of(raw: bytes) -> int:
    """Header stamp (ns) of the CDR of a message that starts with a std_msgs/Header."""
    sec, nsec = struct.unpack("<iI" if raw[1] & 1 else ">iI", raw[4:12])
    return sec * NS_PER_S + nsec


def _has_header(cls) -> bool:
    fields = list(cls.get_fields_and_field_types().items())
    return bool(fields) and fields[0] == ("header", "std_msgs/Header")


def _qos_for(topic: str, msgtype: str):
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

    if topic == RIG_TOPIC or msgtype == "lt_msgs/msg/CameraRig":
        return QoSProfile(
            depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE
        )
    if msgtype.startswith("sensor_msgs/msg/"):
        return qos_profile_sensor_data
    return QoSProfile(depth=10)


def play_bag(
    bag,
    *,
    rate: float = 1.0,
    loop: bool = False,
    start_offset: float = 0.0,
    restamp: bool = False,
    wait_subscribers: float = 0.0,
) -> int:
    """Publish the bag's messages; returns the number published."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rosbags.rosbag2 import Reader

    bag = Path(bag)
    if not bag.exists():
        raise BagToolError(f"bag {bag} does not exist")
    if not rate > 0:
        raise BagToolError(f"--rate must be positive, got {rate}")
    rclpy.init()
    node = rclpy.create_node("lt_bag_player")
    published = 0
    try:
        with Reader(bag) as reader:
            pubs, header_of = {}, {}
            for c in reader.connections:
                cls = rclpy_type(c.msgtype)
                pubs[c.id] = node.create_publisher(cls, c.topic, _qos_for(c.topic, c.msgtype))
                header_of[c.id] = _has_header(cls)
            deadline = time.monotonic() + wait_subscribers
            while time.monotonic() < deadline and not all(
                p.get_subscription_count() > 0 for p in pubs.values()
            ):
                time.sleep(0.05)
            t0 = reader.start_time + int(start_offset * NS_PER_S)
            last_stamp = 0
            while rclpy.ok():
                wall0 = time.monotonic()
                # Restamping stamps each frame with the clock at the moment its first message is
                # published, as a camera driver stamps at capture and publishes at once: messages
                # that shared a stamp (one frame's images, its ground truth) still do, a loop
                # continues forward in time, and a player that falls behind its schedule (a
                # loaded machine) does not make the data look older than it is to subscribers.
                restamped: collections.OrderedDict[int, int] = collections.OrderedDict()
                for c, t, raw in reader.messages():
                    if t < t0 and c.topic != RIG_TOPIC:
                        continue
                    delay = max(0, t - t0) / NS_PER_S / rate - (time.monotonic() - wall0)
                    if delay > 0:
                        time.sleep(delay)
                    if not rclpy.ok():
                        break
                    data = raw if isinstance(raw, bytes) else bytes(raw)
                    if restamp and header_of[c.id]:
                        original = _stamp_of(data)
                        if original not in restamped:
                            if len(restamped) >= 1024:  # only the newest frames are still being played
                                restamped.popitem(last=False)
                            last_stamp = max(node.get_clock().now().nanoseconds, last_stamp + 1)
                            restamped[original] = last_stamp
                        data = _restamp(data, restamped[original])
                    try:
                        pubs[c.id].publish(data)
                    except Exception:  # noqa: BLE001 - the context was shut down by Ctrl-C meanwhile
                        if rclpy.ok():
                            raise
                        break
                    published += 1
                if not loop:
                    break
            # Leave reliable/transient-local data time to reach late subscribers.
            time.sleep(0.3)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return published


# --- record -----------------------------------------------------------------------------------


def record_bag(out, topics, *, duration: float | None = None, discovery_timeout: float = 10.0) -> dict:
    """Record ``topics`` (raw CDR) into a bag until SIGINT or ``duration`` seconds; returns counts."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rosbags.rosbag2 import StoragePlugin, Writer

    out = Path(out)
    if out.exists():
        raise BagToolError(f"output {out} exists already")
    ts = make_typestore()
    rclpy.init()
    node = rclpy.create_node("lt_bag_recorder")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    counts = {t: 0 for t in topics}
    stop = {"flag": False}
    prev = signal.signal(signal.SIGINT, lambda *_: stop.update(flag=True))
    try:
        types = {}
        deadline = time.monotonic() + discovery_timeout
        while len(types) < len(topics) and time.monotonic() < deadline and not stop["flag"]:
            for name, tlist in node.get_topic_names_and_types():
                if name in counts and tlist:
                    types[name] = tlist[0]
            executor.spin_once(timeout_sec=0.05)
        missing = [t for t in topics if t not in types]
        if missing:
            raise BagToolError(f"no publisher of {', '.join(missing)} found within {discovery_timeout} s")
        with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            conns = {
                t: writer.add_connection(
                    t, types[t], typestore=ts, offered_qos_profiles=[bag_qos(t, types[t])]
                )
                for t in topics
            }

            def callback(topic):
                def cb(raw):
                    writer.write(conns[topic], node.get_clock().now().nanoseconds, bytes(raw))
                    counts[topic] += 1

                return cb

            for t in topics:
                node.create_subscription(
                    rclpy_type(types[t]), t, callback(t), _qos_for(t, types[t]), raw=True
                )
            end = time.monotonic() + duration if duration else None
            while not stop["flag"] and rclpy.ok() and (end is None or time.monotonic() < end):
                executor.spin_once(timeout_sec=0.05)
    except ExternalShutdownException:
        pass
    finally:
        signal.signal(signal.SIGINT, prev)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return counts


# --- eval -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RecordedSkeleton:
    """One lt_msgs/Skeleton3D read back from a bag."""

    stamp_ns: int  # header stamp: the input images' stamp
    received_ns: int  # when the recorder received it (the bag's message time)
    positions_m: np.ndarray  # (J, 3) float64, world frame
    valid: np.ndarray  # (J,) bool: flagged valid and finite
    latency_s: float  # the node's own latency field (image stamp to publication)


def read_skeletons(reader, ts, topic: str) -> list[RecordedSkeleton]:
    """Every Skeleton3D of ``topic`` in an open rosbags ``Reader``, in bag order (none when the bag
    has no such topic)."""
    connections = [c for c in reader.connections if c.topic == topic]
    if not connections:  # rosbags reads an empty connection list as "every message"
        return []
    return [
        _recorded_skeleton(ts.deserialize_cdr(raw, c.msgtype), t)
        for c, t, raw in reader.messages(connections=connections)
    ]


@dataclass(frozen=True)
class RecordedPeople:
    """One lt_msgs/People read back from a bag: every person of a set with its track id."""

    stamp_ns: int  # header stamp: the input images' stamp
    received_ns: int  # when the recorder received it
    people: tuple[tuple[int, RecordedSkeleton], ...]  # (track_id, skeleton), by track id
    ended_track_ids: tuple[int, ...]


def _recorded_skeleton(msg, received_ns: int) -> RecordedSkeleton:
    """A deserialized Skeleton3D as ``read_skeletons`` reads it."""
    pos = np.array([[p.x, p.y, p.z] for p in msg.positions], dtype=np.float64).reshape(-1, 3)
    valid = np.asarray(msg.valid, dtype=bool)
    if valid.size != len(pos):  # a producer that leaves valid empty means all valid
        valid = np.ones(len(pos), dtype=bool)
    return RecordedSkeleton(
        stamp_ns=msg.header.stamp.sec * NS_PER_S + msg.header.stamp.nanosec,
        received_ns=int(received_ns),
        positions_m=pos,
        valid=valid & np.isfinite(pos).all(axis=1),
        latency_s=msg.latency.sec + msg.latency.nanosec * 1e-9,
    )


def read_people(reader, ts, topic: str = PEOPLE_TOPIC) -> list[RecordedPeople]:
    """Every lt_msgs/People of ``topic`` in an open rosbags ``Reader``, in bag order ([] without
    the topic)."""
    connections = [c for c in reader.connections if c.topic == topic]
    out = []
    for c, t, raw in reader.messages(connections=connections) if connections else ():
        msg = ts.deserialize_cdr(raw, c.msgtype)
        people = tuple(
            sorted(
                ((int(p.track_id), _recorded_skeleton(p.skeleton, t)) for p in msg.people), key=lambda x: x[0]
            )
        )
        out.append(
            RecordedPeople(
                stamp_ns=msg.header.stamp.sec * NS_PER_S + msg.header.stamp.nanosec,
                received_ns=int(t),
                people=people,
                ended_track_ids=tuple(int(i) for i in msg.ended_track_ids),
            )
        )
    return out


def joint_errors_mm(predictions, truth) -> tuple[np.ndarray, int, int]:
    """Joint position errors of predictions against the ground truth of the same header stamp
    (``lt_core.metrics.joint_errors`` of the pairs, over the joints valid in both).

    Args:
        predictions: RecordedSkeletons of the estimates.
        truth: RecordedSkeletons of the ground truth (the last one of a stamp counts).
    Returns:
        (errors in mm of every joint valid in both, predictions matched to a truth of the same
        joint count, of those the ones with at least one such joint).
    """
    from lt_core.metrics import joint_errors
    from lt_core.units import from_metres

    by_stamp = {s.stamp_ns: s for s in truth}
    pairs = [
        (p, by_stamp[p.stamp_ns])
        for p in predictions
        if p.stamp_ns in by_stamp and len(by_stamp[p.stamp_ns].positions_m) == len(p.positions_m)
    ]
    scored, flat = 0, []
    for p, g in pairs:  # skeletons of one joint count at a time (a bag may hold several kinds)
        ok = p.valid & g.valid
        if ok.any():
            scored += 1
            errors = joint_errors(p.positions_m[None], g.positions_m[None], ok[None])[0]
            flat.append(from_metres(errors[ok], "mm"))
    return (np.concatenate(flat) if flat else np.zeros(0)), len(pairs), scored


def evaluate_bag(
    bag,
    *,
    gt_topic: str = GT_TOPIC,
    topic: str = PRED_TOPIC,
    people_topic: str = PEOPLE_TOPIC,
    gt_people_topic: str = GT_PEOPLE_TOPIC,
) -> dict:
    """MPJPE in mm of ``topic``'s skeletons against ``gt_topic``'s, matched by header stamp; with
    both ``people_topic`` (the node's ``~/people``) and ``gt_people_topic`` (a several-person
    render's) in the bag, also the multi-person metrics (``lt_core.metrics.evaluate_people``:
    matched per-person MPJPE, PCP, AP, recall, MOTA, IDF1, id switches) under ``"people"``, over
    the ground-truth sets, a set the node did not answer counting as nobody found."""
    from rosbags.rosbag2 import Reader

    bag = Path(bag)
    if not bag.exists():
        raise BagToolError(f"bag {bag} does not exist")
    ts = make_typestore()
    with Reader(bag) as reader:
        topics = sorted({c.topic for c in reader.connections})
        for t in (gt_topic, topic):
            if t not in topics:
                raise BagToolError(f"bag {bag} has no topic {t}; it has: {', '.join(topics)}")
        gt, pred = read_skeletons(reader, ts, gt_topic), read_skeletons(reader, ts, topic)
        people = read_people(reader, ts, people_topic)
        gt_people = read_people(reader, ts, gt_people_topic)
    errors, matched, _ = joint_errors_mm(pred, gt)
    mpjpe = float(np.mean(errors)) if errors.size else float("nan")
    out = {
        "mpjpe_mm": mpjpe,
        "matched": matched,
        "predictions": len(pred),
        "ground_truth": len(gt),
        "joints": int(errors.size),
    }
    if people and gt_people:
        out["people"] = people_metrics(people, gt_people)
    return out


def people_metrics(people: list[RecordedPeople], truth: list[RecordedPeople]) -> dict:
    """``lt_core.metrics.evaluate_people`` of recorded ``~/people`` against recorded ground-truth
    people, set by set (matched by header stamp; mm)."""
    from lt_core.metrics import evaluate_people

    by_stamp = {p.stamp_ns: p for p in people}
    num_joints = next((len(s.positions_m) for t in truth for _, s in t.people), 17)

    def arrays(recorded: RecordedPeople | None):
        if recorded is None:
            return np.zeros((0, num_joints, 3)), np.zeros(0, dtype=int)
        points = [np.where(s.valid[:, None], s.positions_m * 1000.0, np.nan) for _, s in recorded.people]
        ids = np.array([i for i, _ in recorded.people], dtype=int)
        return (np.stack(points) if points else np.zeros((0, num_joints, 3))), ids

    pred, pred_ids, gt, gt_ids = [], [], [], []
    for t in truth:
        points, ids = arrays(t)
        gt.append(points)
        gt_ids.append(ids)
        points, ids = arrays(by_stamp.get(t.stamp_ns))
        pred.append(points)
        pred_ids.append(ids)
    result = evaluate_people(pred, gt, pred_ids=pred_ids, gt_ids=gt_ids)
    result["sets_answered"] = sum(t.stamp_ns in by_stamp for t in truth)
    return result


# --- CLI --------------------------------------------------------------------------------------


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="lt-bag", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="command", required=True)

    def add_convert(p, synthetic):
        p.add_argument("--root", required=True, help="dataset folder (with the labels file)")
        p.add_argument(
            "--labels", help="labels file (default: <root>/human36m-multiview-labels-GTbboxes.npy)"
        )
        p.add_argument(
            "--subject",
            required=not synthetic,
            help="subject, e.g. S9" + (" (default: the first)" if synthetic else ""),
        )
        p.add_argument(
            "--action",
            required=not synthetic,
            help="action folder, e.g. Directions-1" + (" (default: the first)" if synthetic else ""),
        )
        p.add_argument("--out", required=True, help="output bag folder (must not exist)")
        p.add_argument("--compressed", action="store_true", help="write the JPEG bytes as CompressedImage")
        p.add_argument("--rate", type=float, default=50.0, help="frame rate of frame_idx (Hz, default 50)")
        p.add_argument(
            "--undistorted", action="store_true", help="use imageSequence-undistorted, zero distortion"
        )
        p.add_argument("--no-progress", action="store_true")

    add_convert(sub.add_parser("from-h36m", help="Human3.6M-format subject/action -> bag"), False)
    add_convert(sub.add_parser("from-synthetic", help="lt-synth folder -> bag"), True)
    p = sub.add_parser("from-video", help="synchronised video files + a calibration -> bag")
    p.add_argument("--videos", nargs="+", required=True, help="one video file per camera")
    p.add_argument(
        "--calibration", required=True, help="calibration file: .toml (Pose2Sim/anipose), .yaml, .qca.txt"
    )
    p.add_argument(
        "--cameras", nargs="+", help="the calibration camera of each video (default: calibration order)"
    )
    p.add_argument("--out", required=True, help="output bag folder (must not exist)")
    p.add_argument("--compressed", action="store_true", help="JPEG CompressedImage instead of rgb8 Image")
    p.add_argument("--jpeg-quality", type=int, default=90, help="JPEG quality with --compressed (default 90)")
    p.add_argument("--rate", type=float, help="frame rate of the stamps (Hz, default: the videos')")
    p.add_argument("--max-frames", type=int, help="write at most this many frames")
    p.add_argument("--no-progress", action="store_true")
    p = sub.add_parser("play", help="publish a bag")
    p.add_argument("--bag", required=True)
    p.add_argument("--rate", type=float, default=1.0, help="speed factor")
    p.add_argument("--loop", action="store_true")
    p.add_argument("--start-offset", type=float, default=0.0, help="seconds into the bag to start at")
    p.add_argument(
        "--restamp",
        action="store_true",
        help="stamp each frame with the clock when it is published (messages sharing a stamp keep "
        "sharing one)",
    )
    p.add_argument(
        "--wait-subscribers",
        type=float,
        default=0.0,
        help="wait up to this many seconds for a subscriber on every topic before playing",
    )
    p = sub.add_parser("record", help="record topics to a bag")
    p.add_argument("--out", required=True)
    p.add_argument("--topics", nargs="+", required=True)
    p.add_argument("--duration", type=float, help="seconds (default: until Ctrl-C)")
    p.add_argument(
        "--discovery-timeout",
        type=float,
        default=10.0,
        help="seconds to wait for a publisher of every topic (default 10)",
    )
    p = sub.add_parser(
        "eval",
        help="MPJPE of recorded skeletons vs ground truth; the multi-person metrics with people topics",
    )
    p.add_argument("--bag", required=True)
    p.add_argument("--gt-topic", default=GT_TOPIC)
    p.add_argument("--topic", default=PRED_TOPIC)
    p.add_argument("--people-topic", default=PEOPLE_TOPIC)
    p.add_argument("--gt-people-topic", default=GT_PEOPLE_TOPIC)
    p = sub.add_parser("extract", help="synchronised camera images -> one image folder per camera")
    p.add_argument("--bag", required=True)
    p.add_argument("--out", required=True, help="output folder (must be empty without --force)")
    p.add_argument("--slop-ms", type=float, default=5.0, help="images of a set within this (default 5 ms)")
    p.add_argument("--step", type=int, default=1, help="every STEP-th set")
    p.add_argument("--max-frames", type=int, help="at most this many sets (evenly spread)")
    p.add_argument("--force", action="store_true", help="write into a folder that holds files")
    return ap


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command in ("from-h36m", "from-synthetic"):
            subject, action = args.subject, args.action
            if args.command == "from-synthetic" and (subject is None or action is None):
                from lt_core.datasets import h36m_format as fmt

                labels_path = Path(args.labels) if args.labels else Path(args.root) / fmt.LABELS_FILENAME
                if not Path(args.root).is_dir():
                    raise BagToolError(f"dataset root {args.root} does not exist or is not a folder")
                try:
                    labels = fmt.load_labels(labels_path)
                except fmt.LabelsFileError as exc:
                    raise BagToolError(str(exc)) from None
                subject = subject or labels["subject_names"][0]
                action = action or labels["action_names"][0]
            s = write_h36m_bag(
                args.root,
                subject,
                action,
                args.out,
                labels_path=args.labels,
                compressed=args.compressed,
                rate=args.rate,
                undistorted=args.undistorted,
                progress=not args.no_progress,
            )
            print(
                f"wrote {s['path']}: {s['frames']} frames x {len(s['cameras'])} cameras"
                + (f" ({s['missing_images']} images missing)" if s["missing_images"] else "")
            )
        elif args.command == "from-video":
            s = write_video_bag(
                args.videos,
                args.calibration,
                args.out,
                camera_names=args.cameras,
                compressed=args.compressed,
                rate=args.rate,
                jpeg_quality=args.jpeg_quality,
                max_frames=args.max_frames,
                progress=not args.no_progress,
            )
            print(
                f"wrote {s['path']}: {s['frames']} frames x {len(s['cameras'])} cameras at {s['rate']:g} Hz"
            )
        elif args.command == "play":
            n = play_bag(
                args.bag,
                rate=args.rate,
                loop=args.loop,
                start_offset=args.start_offset,
                restamp=args.restamp,
                wait_subscribers=args.wait_subscribers,
            )
            print(f"published {n} messages")
        elif args.command == "record":
            counts = record_bag(
                args.out, args.topics, duration=args.duration, discovery_timeout=args.discovery_timeout
            )
            print("recorded " + ", ".join(f"{t}: {n}" for t, n in counts.items()))
        elif args.command == "eval":
            r = evaluate_bag(
                args.bag,
                gt_topic=args.gt_topic,
                topic=args.topic,
                people_topic=args.people_topic,
                gt_people_topic=args.gt_people_topic,
            )
            print(
                f"MPJPE {r['mpjpe_mm']:.2f} mm over {r['matched']} matched skeletons "
                f"({r['predictions']} predictions, {r['ground_truth']} ground truth, {r['joints']} joints)"
            )
            if "people" in r:
                m = r["people"]
                print(
                    f"people: per-person MPJPE {m['mpjpe']:.1f} mm over {m['matched_pairs']} matched, "
                    f"PCP {m['pcp']:.3f}, AP@25/50/100/150 "
                    + "/".join(f"{m[f'ap@{k}']:.2f}" for k in (25, 50, 100, 150))
                    + f", recall@500 {m['recall@500']:.3f}, MOTA {m['mota']:.3f}, IDF1 {m['idf1']:.3f}, "
                    f"id switches {m['id_switches']} ({m['sets_answered']} of {m['num_frames']} sets)"
                )
        elif args.command == "extract":
            from .bag_extract import extract_frames

            s = extract_frames(
                args.bag,
                args.out,
                slop_s=args.slop_ms / 1000.0,
                step=args.step,
                max_frames=args.max_frames,
                force=args.force,
            )
            print(
                f"wrote {s['sets']} sets x {len(s['cameras'])} cameras to {s['out']}"
                + (
                    f" ({s['incomplete_sets']} sets without every camera left out)"
                    if s["incomplete_sets"]
                    else ""
                )
                + "".join(f"\n  {f}" for f in s["files"])
            )
            sources = " ".join(f"{n}={Path(s['out']) / n}" for n in s["cameras"])
            intr = (
                f"--intrinsics {Path(s['out']) / 'intrinsics.toml'} "
                if any("intrinsics" in f for f in s["files"])
                else ""
            )
            print(f"next, e.g.: lt-calibrate extrinsics --method person {intr}--out RIG_DIR {sources}")
    except (BagToolError, ExtractError) as exc:
        print(f"lt-bag: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
