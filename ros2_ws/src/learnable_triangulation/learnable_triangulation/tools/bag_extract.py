"""``lt-bag extract``: a bag's synchronised camera images as one image folder per camera.

What ``lt-calibrate`` (board or person) and any image tool read, from a recording of the node's
input topics::

    lt-bag extract --bag walk_bag --out walk
    lt-calibrate extrinsics --method person --intrinsics walk/intrinsics.toml --out rig \\
        cam_01=walk/cam_01 cam_02=walk/cam_02 ...

Image topics are ``sensor_msgs/Image`` or ``CompressedImage``; a camera is named after its
topic's first part (``/cam_01/image_raw/compressed`` -> ``cam_01``, the node's convention). The
sets: every stamp of the first camera with, in each other camera, the image nearest in stamp
within ``slop_s`` (the node's synchroniser pairs them so too); sets missing a camera are left
out. Set k becomes ``<out>/<camera>/<k:06d>.jpg`` (a JPEG message's bytes as they are) or
``.png`` (PNG messages as they are, raw images losslessly). Also written, where the bag has
them: ``intrinsics.toml`` from each camera's first ``camera_info`` (or the rig's) and
``rig.toml`` from ``/camera_rig`` (a start for ``lt-calibrate ... --refine``).
"""

from __future__ import annotations

import bisect
from pathlib import Path

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")


class ExtractError(RuntimeError):
    """Bad input to ``lt-bag extract`` (the message says what)."""


def _camera_of(topic: str) -> str:
    return topic.strip("/").split("/")[0]


def extract_frames(
    bag,
    out,
    *,
    slop_s: float = 0.005,
    step: int = 1,
    max_frames: int | None = None,
    force: bool = False,
) -> dict:
    """Write the bag's synchronised image sets into ``out`` (see the module docstring).

    Returns a summary: cameras, sets written, sets without every camera, files.
    Raises:
        ExtractError: no bag, no image topics, two topics of one camera, no complete set, or
            ``out`` holding files already (without ``force``).
    """
    import cv2
    from rclpy.serialization import deserialize_message
    from rosbags.rosbag2 import Reader
    from sensor_msgs.msg import CameraInfo, CompressedImage, Image

    from lt_core.camera import save_toml_rig

    from ..conversions import camera_from_camera_info, image_to_numpy, rig_to_cameras
    from .bag_tools import RIG_TOPIC, _stamp_of, rclpy_type

    bag, out = Path(bag), Path(out)
    if not bag.exists():
        raise ExtractError(f"no bag at {bag}")
    if step < 1 or (max_frames is not None and max_frames < 1):
        raise ExtractError("--step and --max-frames must be at least 1")
    if out.exists() and any(out.iterdir()) and not force:
        raise ExtractError(f"{out} is not empty: pass --force to write into it, or choose another --out")
    with Reader(bag) as reader:
        images = [c for c in reader.connections if c.msgtype in IMAGE_TYPES]
        if not images:
            raise ExtractError(f"{bag} has no image topics ({', '.join(IMAGE_TYPES)})")
        names: dict[str, object] = {}
        for conn in images:
            name = _camera_of(conn.topic)
            if name in names:
                raise ExtractError(
                    f"two image topics of camera {name!r}: {names[name].topic} and {conn.topic}"
                )
            names[name] = conn
        cameras = sorted(names)
        # Pass 1: the stamps, per camera.
        stamps: dict[str, list[int]] = {n: [] for n in cameras}
        infos: dict[str, object] = {}
        rig = None
        info_topics = {f"/{n}/camera_info": n for n in cameras}
        for conn, _t, raw in reader.messages(connections=reader.connections):
            if conn.msgtype in IMAGE_TYPES:
                stamps[_camera_of(conn.topic)].append(_stamp_of(raw))
            elif conn.topic in info_topics and info_topics[conn.topic] not in infos:
                infos[info_topics[conn.topic]] = deserialize_message(raw, CameraInfo)
            elif conn.topic == RIG_TOPIC and rig is None:
                rig = deserialize_message(raw, rclpy_type(conn.msgtype))
        # The sets: each stamp of the first camera with the nearest of every other camera.
        slop = int(round(slop_s * 1e9))
        ordered = {n: sorted(stamps[n]) for n in cameras}
        first, others = cameras[0], cameras[1:]
        sets, incomplete = [], 0
        for stamp in ordered[first]:
            chosen = {first: stamp}
            for n in others:
                seq = ordered[n]
                k = bisect.bisect_left(seq, stamp)
                near = [seq[j] for j in (k - 1, k) if 0 <= j < len(seq)]
                best = min(near, key=lambda s: abs(s - stamp), default=None)
                if best is None or abs(best - stamp) > slop:
                    break
                chosen[n] = best
            if len(chosen) == len(cameras):
                sets.append(chosen)
            else:
                incomplete += 1
        sets = sets[::step]
        if max_frames is not None and len(sets) > max_frames:
            keep = sorted({round(i * (len(sets) - 1) / (max_frames - 1)) for i in range(max_frames)})
            sets = [sets[i] for i in keep] if max_frames > 1 else sets[:1]
        if not sets:
            raise ExtractError(
                f"no set has an image of every camera ({', '.join(cameras)}) within {slop_s * 1000:g} ms "
                "of each other: the cameras are not synchronised (raise --slop-ms?)"
            )
        index = {n: {s[n]: k for k, s in enumerate(sets)} for n in cameras}
        # Pass 2: write the chosen images.
        for n in cameras:
            (out / n).mkdir(parents=True, exist_ok=True)
        written = 0
        for conn, _t, raw in reader.messages(connections=images):
            n = _camera_of(conn.topic)
            k = index[n].pop(_stamp_of(raw), None)  # the first image of a stamp
            if k is None:
                continue
            if conn.msgtype.endswith("CompressedImage"):
                msg = deserialize_message(raw, CompressedImage)
                suffix = ".png" if "png" in msg.format.lower() else ".jpg"
                (out / n / f"{k:06d}{suffix}").write_bytes(bytes(msg.data))
            else:
                image, order = image_to_numpy(deserialize_message(raw, Image))
                if order == "rgb":
                    image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
                cv2.imwrite(str(out / n / f"{k:06d}.png"), image)
            written += 1
    files = []
    if rig is not None:
        by_name = rig_to_cameras(rig, unit="m")
        save_toml_rig([by_name[n] for n in cameras if n in by_name], out / "rig.toml", overwrite=force)
        files.append(out / "rig.toml")
    intrinsics = []
    for n in cameras:
        if n in infos:
            intrinsics.append(camera_from_camera_info(infos[n], name=n, unit="m"))
        elif rig is not None and n in by_name:
            intrinsics.append(by_name[n])
    if intrinsics:
        save_toml_rig(intrinsics, out / "intrinsics.toml", overwrite=force)
        files.append(out / "intrinsics.toml")
    return {
        "cameras": cameras,
        "sets": len(sets),
        "images": written,
        "incomplete_sets": incomplete,
        "files": [str(f) for f in files],
        "out": str(out),
    }
