"""The node's resident memory under varied bad input: bounded, and back once valid input returns.

    python -m learnable_triangulation.tools.bench_memory --out out/bench_memory
        [--transport raw compressed] [--warmup 20] [--cycle 45] [--settle 25] [--rounds 1] [--rate 10]
        [--node-env NAME=VALUE ...]

For each transport (``raw`` sensor_msgs/Image, ``compressed`` CompressedImage) it starts
``triangulation_node`` as its own process with its defaults (``config/triangulation_node.yaml``:
the real-image pipeline ``blazepose_vol_softmax``, 4 cameras) and the vendored Pose2Sim footage's rig
(``rig_file``), and publishes from this process, at ``--rate`` sets per second:

1. warm-up (``--warmup`` s): valid synchronised sets, the real footage (a person) at a quarter of
   its resolution (272x480) with matching ``camera_info``;
2. cycle (``--cycle`` s): every camera independently, every set, one of many variants: 20 image
   sizes from 64x48 to 1920x1088 in every supported encoding (raw: rgb8, bgr8, rgba8, bgra8,
   mono8, the four YUV 4:2:2 orders; compressed: colour and grey JPEG and PNG) with a matching
   camera_info of several distortion models, sizes that differ from the camera_info (larger:
   not decoded; a few pixels smaller: padded), unknown encodings, zero and huge declared sizes,
   truncated data, invalid camera_info, corrupt / truncated / random / oversized compressed
   data, and bursts of several images of one camera;
3. settle (``--settle`` s): valid sets again, as in the warm-up;
   ``--rounds N`` repeats 2 and 3 N times (RSS after each round: a plateau or a leak).

Every skeleton the node publishes is checked for absurd figures (``absurd_figures``). It samples
the node's ``/proc/<pid>/status`` (VmRSS, RssAnon, RssFile, RssShmem, threads) twice a
second, takes ``/proc/<pid>/smaps`` at the end of each phase (resident memory by mapping: the
main heap, anonymous mappings, Fast DDS shared-memory segments, files), and counts the node's
skeletons. RSS "after warm-up" and "after" are the means of each phase's last
``--window`` seconds; the ratio after / warm-up is the figure (the goal: within 1.15).
Writes ``<out>/<time>/summary.json`` and ``report.md`` and prints the report.

``--node-env NAME=VALUE`` sets variables of the node process only (e.g. ``MALLOC_ARENA_MAX=2`` to
compare allocator settings). The default run (both transports) takes about 3.5 minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from . import demo


def phase_plan(warmup: float, cycle: float, settle: float, rounds: int = 1) -> list[tuple[str, float]]:
    """(name, seconds) of every phase: the warm-up, then ``rounds`` x (variants, valid again);
    the first round's phases are named "cycle" and "settle", later ones "cycle2", "settle2", ..."""
    plan = [("warmup", warmup)]
    for r in range(rounds):
        suffix = "" if r == 0 else str(r + 1)
        plan += [(f"cycle{suffix}", cycle), (f"settle{suffix}", settle)]
    return plan


DEFAULT_DOMAIN_ID = 74  # the demo's is 73: both may run at once
CAMERAS = ("cam0", "cam1", "cam2", "cam3")
VALID_SIZE = (272, 480)  # (width, height): a quarter of the footage's 1088x1920
# 20 sizes (width, height), all even (YUV 4:2:2 needs it), both orientations, up to 1920x1088.
VARIANT_SIZES = (
    (64, 48),
    (160, 120),
    (200, 360),
    (256, 256),
    (320, 240),
    (272, 480),
    (400, 300),
    (480, 640),
    (512, 512),
    (544, 960),
    (640, 360),
    (640, 480),
    (720, 1280),
    (800, 600),
    (960, 540),
    (1024, 768),
    (1088, 1920),
    (1280, 720),
    (1600, 900),
    (1920, 1088),
)
RAW_ENCODINGS = ("rgb8", "bgr8", "rgba8", "bgra8", "mono8", "uyvy", "yuv422", "yuyv", "yuv422_yuy2")
BAD_ENCODINGS = ("16UC1", "32FC1", "bayer_rggb8", "nonsense", "")
BURST = 5  # images of one camera published back to back in a burst
WARMUP_FRAMES = 30  # footage frames looped in the valid phases
# Variant messages this process keeps for reuse: every compressed one (small), recent raw ones.
MESSAGES_KEPT = {"raw": 150, "compressed": 400}


# --- the footage -----------------------------------------------------------------------------------


@dataclass
class Footage:
    """Per camera: RGB frames at the valid size, one full-resolution frame (the variants'
    source) and the calibration in metres at full resolution, named ``CAMERAS``."""

    frames: list[list[np.ndarray]]  # [camera][frame] (H, W, 3) RGB at VALID_SIZE
    full: list[np.ndarray]  # [camera] (1920, 1088, 3) RGB
    cameras: list  # lt_core Camera, full resolution, metres


def load_footage(frames: int = WARMUP_FRAMES) -> Footage:
    from lt_core.camera import load_rig, pad_to_camera
    from lt_core.datasets.pose2sim import demo_trial
    from lt_core.datasets.video import VideoReader

    info = demo_trial("balancing")
    names = list(info.camera_names)
    by_name = {c.name: c for c in load_rig(info.calibration_toml, unit="m")}
    cameras = [by_name[n].replace(name=ros) for n, ros in zip(names, CAMERAS)]
    out_frames, full = [], []
    for n, cam in zip(names, cameras):
        with VideoReader(info.videos[n]) as reader:
            views = []
            for _ in range(frames):
                bgr = reader.read()
                if bgr is None:
                    break
                rgb = cv2.cvtColor(pad_to_camera(bgr, cam), cv2.COLOR_BGR2RGB)
                if not views:
                    full.append(rgb)
                views.append(cv2.resize(rgb, VALID_SIZE, interpolation=cv2.INTER_AREA))
        out_frames.append(views)
    return Footage(out_frames, full, cameras)


# --- what is published -----------------------------------------------------------------------------


class Inputs:
    """The messages of each phase: ``valid(tick)`` and ``variant(rng, camera)`` give, per camera,
    a list of (image message, camera_info message) to publish (the info may be None)."""

    def __init__(self, footage: Footage, transport: str):
        from learnable_triangulation import conversions

        self.conv = conversions
        self.footage = footage
        self.transport = transport
        self._resized: dict = {}
        self._messages: dict = {}  # the variants' (recent ones)
        self._valid: dict = {}
        self.valid_infos = [
            conversions.camera_to_camera_info(c.resized(*VALID_SIZE)) for c in footage.cameras
        ]

    # -- valid sets ----------------------------------------------------------------------------------
    def valid(self, tick: int) -> list[list[tuple]]:
        out = []
        for i, frames in enumerate(self.footage.frames):
            key = ("valid", i, tick % len(frames))
            msg = self._valid.get(key)
            if msg is None:
                msg = self._encode(frames[tick % len(frames)], "rgb8" if self.transport == "raw" else "jpeg")
                self._valid[key] = msg
            out.append([(msg, self.valid_infos[i])])
        return out

    # -- variants ------------------------------------------------------------------------------------
    def _image(self, camera: int, size: tuple[int, int]) -> np.ndarray:
        key = (camera, size)
        if key not in self._resized:
            self._resized[key] = cv2.resize(self.footage.full[camera], size, interpolation=cv2.INTER_AREA)
        return self._resized[key]

    def _encode(self, rgb: np.ndarray, encoding: str):
        conv = self.conv
        if encoding in ("jpeg", "png", "jpeg_mono", "png_mono"):
            fmt = encoding.split("_")[0]
            src = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY if encoding.endswith("mono") else cv2.COLOR_RGB2BGR)
            return conv.numpy_to_compressed(src, fmt, quality=85)
        if encoding == "mono8":
            return conv.numpy_to_image(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), encoding)
        if encoding in ("rgba8", "bgra8"):
            order = cv2.COLOR_RGB2RGBA if encoding == "rgba8" else cv2.COLOR_RGB2BGRA
            return conv.numpy_to_image(cv2.cvtColor(rgb, order), encoding)
        if encoding == "bgr8":
            return conv.numpy_to_image(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), encoding)
        return conv.numpy_to_image(rgb, encoding)  # rgb8 and the YUV orders (converted from RGB)

    def _sized_message(self, camera: int, size: tuple[int, int], encoding: str):
        # The recent messages are kept (this process's memory stays modest with raw images).
        key = ("sized", camera, size, encoding)
        msg = self._messages.pop(key, None)
        if msg is None:
            msg = self._encode(self._image(camera, size), encoding)
        self._messages[key] = msg
        while len(self._messages) > MESSAGES_KEPT[self.transport]:
            del self._messages[next(iter(self._messages))]
        return msg

    def _info(self, camera: int, size: tuple[int, int], distortion: int = 0, invalid: str = ""):
        cam = self.footage.cameras[camera].resized(*size)
        if distortion == 1:
            rational = [0.01, -0.02, 0.0, 0.0, 0.001, 0.0, 0.0, 0.0]
            cam = cam.replace(distortion_model="rational_polynomial", dist=rational)
        elif distortion == 2:
            cam = cam.replace(distortion_model="equidistant", dist=[0.02, -0.01, 0.001, 0.0])
        elif distortion == 3:
            cam = cam.replace(distortion_model="none", dist=[])
        elif distortion == 4:
            cam = cam.replace(dist=[-0.2, 0.05, 0.001, -0.001, 0.0])
        info = self.conv.camera_to_camera_info(cam)
        if invalid == "zero_k":
            info.k = [0.0] * 9
        elif invalid == "negative_f":
            k = list(info.k)
            k[0] = -k[0]
            info.k = k
        elif invalid == "nan":
            info.k = [float("nan")] * 9
        elif invalid == "zero_size":
            info.width = info.height = 0
        elif invalid == "bad_model":
            info.distortion_model = "unknown_model"
            info.d = [0.1, 0.0, 0.0, 0.0, 0.0]
        return info

    def _raw(self, width: int, height: int, encoding: str, step: int, data: bytes):
        msg = self.conv.Image()
        msg.width, msg.height, msg.encoding, msg.step, msg.data = width, height, encoding, step, data
        return msg

    def _compressed(self, data: bytes, fmt: str = "jpeg"):
        msg = self.conv.CompressedImage()
        msg.format, msg.data = fmt, data
        return msg

    def variant(self, rng: np.random.Generator, camera: int) -> list[tuple]:
        """One camera's messages for one set of the cycle phase."""
        size = VARIANT_SIZES[rng.integers(len(VARIANT_SIZES))]
        other = VARIANT_SIZES[rng.integers(len(VARIANT_SIZES))]
        distortion = int(rng.integers(5))
        compressed = self.transport == "compressed"
        encodings = ("jpeg", "png", "jpeg_mono", "png_mono") if compressed else RAW_ENCODINGS
        encoding = encodings[rng.integers(len(encodings))]
        kind = rng.choice(
            ["valid", "valid", "valid", "mismatch", "smaller", "bad_info", "broken", "broken", "burst"]
        )
        if kind == "valid":  # a new size, encoding and calibration, all consistent
            return [(self._sized_message(camera, size, encoding), self._info(camera, size, distortion))]
        if kind == "mismatch":  # image size != camera_info (larger ones are not decoded)
            return [(self._sized_message(camera, size, encoding), self._info(camera, other, distortion))]
        if kind == "smaller":  # a few pixels short of the camera_info: padded back (encoder crops)
            w, h = size
            dw, dh = 2 * int(rng.integers(1, 5)), 2 * int(rng.integers(0, 5))
            small = (max(2, w - dw), max(2, h - dh))
            return [(self._sized_message(camera, small, encoding), self._info(camera, size, distortion))]
        if kind == "bad_info":
            invalid = rng.choice(["zero_k", "negative_f", "nan", "zero_size", "bad_model"])
            return [(self._sized_message(camera, size, encoding), self._info(camera, size, 0, invalid))]
        if kind == "burst":  # several images of one camera back to back, then the set's
            msgs = [self._sized_message(camera, size, encoding) for _ in range(BURST)]
            return [(m, self._info(camera, size, distortion)) for m in msgs]
        return [(self._broken(rng, camera, size), self._info(camera, size, distortion))]

    def _broken(self, rng: np.random.Generator, camera: int, size: tuple[int, int]):
        w, h = size
        if self.transport == "compressed":
            jpeg = bytes(self._sized_message(camera, size, "jpeg").data)
            how = rng.choice(["corrupt", "truncated", "random", "empty", "huge_header", "png_truncated"])
            if how == "corrupt":  # scan bytes overwritten: libjpeg decodes garbage or fails
                buf = bytearray(jpeg)
                start = len(buf) // 3
                noise = rng.integers(0, 256, min(2000, len(buf) - start), np.uint8)
                buf[start : start + len(noise)] = noise.tobytes()
                return self._compressed(bytes(buf))
            if how == "truncated":
                return self._compressed(jpeg[: len(jpeg) // 2])
            if how == "random":
                return self._compressed(rng.integers(0, 256, 50_000, np.uint8).tobytes())
            if how == "empty":
                return self._compressed(b"")
            if how == "huge_header":  # a frame header saying 60000x60000: rejected before decoding
                buf = bytearray(jpeg)
                sof = next(i for i in range(2, len(buf) - 9) if buf[i] == 0xFF and buf[i + 1] in (0xC0, 0xC2))
                buf[sof + 5 : sof + 9] = (60000).to_bytes(2, "big") + (60000).to_bytes(2, "big")
                return self._compressed(bytes(buf))
            png = bytes(self._sized_message(camera, size, "png").data)
            return self._compressed(png[: len(png) // 2], "png")
        how = rng.choice(["bad_encoding", "zero", "huge", "truncated", "bad_step", "odd_yuv"])
        if how == "bad_encoding":
            encoding = BAD_ENCODINGS[rng.integers(len(BAD_ENCODINGS))]
            return self._raw(w, h, encoding, 2 * w, bytes(2 * w * h))
        if how == "zero":
            return self._raw(0 if rng.integers(2) else w, 0, "rgb8", 3 * w, b"")
        if how == "huge":  # declares 100000x100000: rejected without reading the data
            return self._raw(100_000, 100_000, "rgb8", 300_000, bytes(3 * w * h))
        if how == "truncated":
            return self._raw(w, h, "rgb8", 3 * w, bytes(3 * w * h // 2))
        if how == "bad_step":
            return self._raw(w, h, "rgb8", 3 * w - 1, bytes((3 * w - 1) * h))
        return self._raw(w + 1, h, "yuv422", 2 * (w + 1), bytes(2 * (w + 1) * h))


# --- the run ---------------------------------------------------------------------------------------


def smaps_breakdown(pid: int) -> dict[str, float]:
    """Resident MB by kind of mapping: heap (the main malloc arena), anonymous (thread arenas,
    large malloc blocks, stacks, torch), shm (Fast DDS segments), file (libraries, models)."""
    sums = {"heap": 0.0, "anonymous": 0.0, "shm": 0.0, "file": 0.0, "anonymous_mappings": 0}
    kind = None
    try:
        text = Path(f"/proc/{pid}/smaps").read_text()
    except OSError:
        return {}
    for line in text.splitlines():
        first = line.split(None, 1)[0]
        if "-" in first and not first.endswith(":"):  # a mapping's header line
            parts = line.split(None, 5)
            path = parts[5].strip() if len(parts) > 5 else ""
            if path == "[heap]":
                kind = "heap"
            elif path.startswith("/dev/shm") or "fastrtps" in path or "fast_datasharing" in path:
                kind = "shm"
            elif path.startswith("/"):
                kind = "file"
            else:
                kind = "anonymous"
                sums["anonymous_mappings"] += 1
        elif first == "Rss:" and kind is not None:
            sums[kind] += int(line.split()[1]) / 1024.0
    return {k: round(v, 1) for k, v in sums.items()}


@dataclass
class PassResult:
    transport: str
    samples: list[dict] = field(default_factory=list)  # t, phase, VmRSS, RssAnon, ...
    smaps: dict[str, dict] = field(default_factory=dict)  # phase -> breakdown at its end
    skeletons: dict[str, int] = field(default_factory=dict)  # phase -> skeletons received
    published: dict[str, int] = field(default_factory=dict)  # phase -> image messages published
    absurd: dict[str, int] = field(default_factory=dict)  # phase -> skeletons with absurd figures
    absurd_examples: list[str] = field(default_factory=list)  # the first few, what was wrong
    node_log: str = ""


MAX_REPROJECTION_PX = 1e4  # the bound for a published reprojection error
VOLUME_MARGIN_M = 10.0  # the pipeline's default capture margin around the camera centres


def capture_box(cameras, margin_m: float = VOLUME_MARGIN_M) -> np.ndarray:
    """(2, 3) the camera centres' box enlarged by ``margin_m`` (cameras in metres)."""
    centres = np.array([c.center for c in cameras], dtype=np.float64)
    return np.stack([centres.min(0) - margin_m, centres.max(0) + margin_m])


def absurd_figures(msg, box: np.ndarray) -> list[str]:
    """What is absurd in one published Skeleton3D: a valid joint non-finite or outside ``box``
    (metres), an invalid joint not NaN, a confidence non-finite or outside [0, 1], a used
    camera's reprojection error non-finite (while joints are valid), negative or over 1e4 px."""
    problems = []
    any_valid = any(msg.valid)
    for j, (p, ok) in enumerate(zip(msg.positions, msg.valid)):
        xyz = np.array([p.x, p.y, p.z])
        if ok and not (np.all(np.isfinite(xyz)) and np.all(xyz >= box[0]) and np.all(xyz <= box[1])):
            problems.append(f"joint {j} valid at {np.round(xyz, 2).tolist()} m")
        elif not ok and not np.all(np.isnan(xyz)):
            problems.append(f"joint {j} invalid but at {xyz.tolist()}")
    problems += [f"confidence {c}" for c in msg.confidences if not (math.isfinite(c) and 0.0 <= c <= 1.0)]
    for cam in msg.cameras:
        e = cam.mean_reprojection_error
        if cam.used and any_valid and not (math.isfinite(e) and 0.0 <= e <= MAX_REPROJECTION_PX):
            problems.append(f"camera {cam.name} reprojection error {e}")
    return problems


def write_rig(path: Path, footage: Footage) -> Path:
    from lt_core.camera import save_toml_rig

    save_toml_rig([c.resized(*VALID_SIZE) for c in footage.cameras], path, overwrite=True)
    return path


def run_pass(args, footage: Footage, transport: str, run_dir: Path) -> PassResult:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import CameraInfo, CompressedImage, Image

    from lt_msgs.msg import Skeleton3D

    pass_dir = run_dir / transport
    pass_dir.mkdir(parents=True, exist_ok=True)
    env = demo.ros_env(pass_dir, args.domain_id)
    node_env = dict(env)
    node_env.update(dict(kv.split("=", 1) for kv in args.node_env))
    import yaml

    params = {
        "cameras": list(CAMERAS),
        "rig_file": str(write_rig(pass_dir / "rig.toml", footage)),
        "rig_topic": "",
        "image_transport": transport,
    }
    params_file = pass_dir / "node_params.yaml"
    params_file.write_text(yaml.safe_dump({"/**": {"ros__parameters": params}}, sort_keys=False))
    result = PassResult(transport)
    # This process publishes on the node's domain: its own rclpy context there.
    for key in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "FASTRTPS_DEFAULT_PROFILES_FILE"):
        os.environ[key] = env[key]
    if "RMW_FASTRTPS_USE_QOS_FROM_XML" in env:
        os.environ["RMW_FASTRTPS_USE_QOS_FROM_XML"] = env["RMW_FASTRTPS_USE_QOS_FROM_XML"]
    context = rclpy.context.Context()
    rclpy.init(context=context)
    node = proc = executor = spinner = None
    plan = phase_plan(args.warmup, args.cycle, args.settle, args.rounds)
    counts = {name: 0 for name, _ in plan}
    phase = ["start"]
    try:
        proc = demo.ManagedProcess(
            "node",
            [
                sys.executable,
                "-m",
                f"{demo.PACKAGE}.node",
                "--ros-args",
                "--params-file",
                str(demo.config_file("triangulation_node.yaml")),
                "--params-file",
                str(params_file),
            ],
            pass_dir / "node.log",
            node_env,
        )
        result.node_log = str(proc.log_path)
        node = rclpy.create_node("bench_memory_publisher", context=context)
        image_type = CompressedImage if transport == "compressed" else Image
        suffix = "/compressed" if transport == "compressed" else ""
        # Reliable, depth 5 (as many drivers): compatible with the node's best-effort readers.
        image_pubs = [node.create_publisher(image_type, f"/{c}/image_raw{suffix}", 5) for c in CAMERAS]
        info_pubs = [node.create_publisher(CameraInfo, f"/{c}/camera_info", 5) for c in CAMERAS]

        box = capture_box(footage.cameras)

        def on_skeleton(msg):
            if phase[0] in counts:
                counts[phase[0]] += 1
            problems = absurd_figures(msg, box)
            if problems:
                result.absurd[phase[0]] = result.absurd.get(phase[0], 0) + 1
                if len(result.absurd_examples) < 5:
                    result.absurd_examples.append(f"{phase[0]}: {'; '.join(problems[:3])}")

        node.create_subscription(
            Skeleton3D,
            "/triangulation_node/skeleton",
            on_skeleton,
            QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE),
        )
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        spinner = threading.Thread(target=executor.spin, daemon=True)
        spinner.start()

        deadline = time.monotonic() + args.start_timeout
        while any(p.get_subscription_count() == 0 for p in image_pubs + info_pubs):
            if not proc.running():
                raise demo.DemoError(f"the node exited with code {proc.proc.returncode}:\n{proc.tail()}")
            if time.monotonic() > deadline:
                raise demo.DemoError(f"the node did not subscribe within {args.start_timeout:g} s")
            time.sleep(0.2)
        print(f"[bench_memory] {transport}: node up (pid {proc.pid}), RSS {demo.rss_mb(proc.pid):.0f} MB")

        inputs = Inputs(footage, transport)
        rng = np.random.default_rng(args.seed)
        t0 = time.monotonic()
        tick = 0
        next_sample = t0
        for name, seconds in plan:
            phase[0] = name
            end = time.monotonic() + seconds
            published = 0
            next_tick = time.monotonic()
            while time.monotonic() < end:
                if not proc.running():
                    raise demo.DemoError(f"the node exited with code {proc.proc.returncode}:\n{proc.tail()}")
                now = time.monotonic()
                if now >= next_sample:
                    sample = demo.proc_status(proc.pid)
                    result.samples.append({"t": round(now - t0, 2), "phase": name, **sample})
                    next_sample = now + args.sample_period
                if now < next_tick:
                    time.sleep(min(next_tick - now, max(0.0, next_sample - now), 0.05))
                    continue
                next_tick += 1.0 / args.rate
                if next_tick < now:  # publishing fell behind: do not catch up in a burst
                    next_tick = now + 1.0 / args.rate
                stamp_ns = time.time_ns()
                per_camera = (
                    [inputs.variant(rng, i) for i in range(len(CAMERAS))]
                    if name.startswith("cycle")
                    else inputs.valid(tick)
                )
                for i, msgs in enumerate(per_camera):
                    for k, (image, info) in enumerate(msgs):
                        # A burst's earlier images a little before the set's stamp.
                        s = stamp_ns - (len(msgs) - 1 - k) * 1_000_000
                        stamp = demo_stamp(s)
                        if info is not None:
                            info.header.stamp = stamp
                            info.header.frame_id = CAMERAS[i]
                            info_pubs[i].publish(info)
                        image.header.stamp = stamp
                        image.header.frame_id = CAMERAS[i]
                        image_pubs[i].publish(image)
                        published += 1
                tick += 1
            result.smaps[name] = smaps_breakdown(proc.pid)
            result.skeletons[name] = counts[name]
            result.published[name] = published
            last = result.samples[-1] if result.samples else {}
            print(
                f"[bench_memory] {transport}: {name} done: RSS {last.get('VmRSS', float('nan')):.0f} MB, "
                f"{counts[name]} skeletons, {published} images published"
            )
        code = proc.stop()
        if code not in (0, -2):
            raise demo.DemoError(f"the node exited with code {code}:\n{proc.tail()}")
    finally:
        if proc is not None and proc.running():
            proc.stop()
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
        if spinner is not None:
            spinner.join(timeout=5.0)
    return result


def demo_stamp(ns: int):
    from builtin_interfaces.msg import Time

    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


# --- the figures -----------------------------------------------------------------------------------


def summarize(result: PassResult, window: float) -> dict:
    def phase(name):
        return [s for s in result.samples if s["phase"] == name and "VmRSS" in s]

    def tail_mean(samples, key="VmRSS"):
        if not samples:
            return float("nan")
        end = samples[-1]["t"]
        values = [s[key] for s in samples if s["t"] >= end - window and key in s]
        return round(float(np.mean(values)), 1)

    settles = {s["phase"] for s in result.samples if s["phase"].startswith("settle")}
    settles = sorted(settles, key=lambda name: int(name[len("settle") :] or 1))
    warm, cycle, settle = phase("warmup"), phase("cycle"), phase(settles[-1] if settles else "settle")
    out = {
        "transport": result.transport,
        "rss_after_warmup_mb": tail_mean(warm),
        "rss_peak_during_cycle_mb": round(max((s["VmRSS"] for s in cycle), default=float("nan")), 1),
        "rss_after_mb": tail_mean(settle),  # after the last round
        "rss_after_each_round_mb": [tail_mean(phase(name)) for name in settles],
        "by_kind_after_warmup_mb": {k: tail_mean(warm, k) for k in ("RssAnon", "RssFile", "RssShmem")},
        "by_kind_after_mb": {k: tail_mean(settle, k) for k in ("RssAnon", "RssFile", "RssShmem")},
        "threads": max((s.get("Threads", 0) for s in result.samples), default=0),
        "smaps_mb": result.smaps,
        "skeletons": result.skeletons,
        "skeletons_with_absurd_figures": sum(result.absurd.values()),
        "absurd_examples": result.absurd_examples,
        "images_published": result.published,
        "node_log": result.node_log,
    }
    out["ratio_after_to_warmup"] = round(out["rss_after_mb"] / out["rss_after_warmup_mb"], 3)
    out["ratio_peak_to_warmup"] = round(out["rss_peak_during_cycle_mb"] / out["rss_after_warmup_mb"], 3)
    return out


def report(summaries: list[dict], settings: dict) -> str:
    lines = [
        "# Node memory under varied input (bench_memory)",
        "",
        f"Settings: {json.dumps(settings)}",
        "",
        "| transport | RSS after warm-up | peak during cycle | RSS after | after / warm-up | "
        "anon / file / shm after warm-up | anon / file / shm after | skeletons warm-up / cycle / settle | "
        "with absurd figures |",
        "|---|---:|---:|---:|---:|---|---|---|---:|",
    ]
    for s in summaries:
        a, b = s["by_kind_after_warmup_mb"], s["by_kind_after_mb"]
        k = s["skeletons"]
        lines.append(
            f"| {s['transport']} | {s['rss_after_warmup_mb']:.0f} MB | "
            f"{s['rss_peak_during_cycle_mb']:.0f} MB | "
            f"{s['rss_after_mb']:.0f} MB | {s['ratio_after_to_warmup']:.2f} | "
            f"{a['RssAnon']:.0f} / {a['RssFile']:.0f} / {a['RssShmem']:.0f} | "
            f"{b['RssAnon']:.0f} / {b['RssFile']:.0f} / {b['RssShmem']:.0f} | "
            f"{k.get('warmup', 0)} / {k.get('cycle', 0)} / {k.get('settle', 0)} | "
            f"{s['skeletons_with_absurd_figures']} |"
        )
    for s in summaries:
        rounds = " / ".join(f"{m:.0f}" for m in s["rss_after_each_round_mb"])
        lines += [f"- {s['transport']}: RSS after each round {rounds} MB"]
        lines += [f"- {s['transport']}, absurd: {example}" for example in s["absurd_examples"]]
    lines += ["", "Resident MB by mapping at the end of each phase (/proc/<pid>/smaps):", ""]
    lines += ["| transport | phase | heap | anonymous (mappings) | shm | file |"]
    lines += ["|---|---|---:|---:|---:|---:|"]
    for s in summaries:
        for name, m in s["smaps_mb"].items():
            if m:
                lines.append(
                    f"| {s['transport']} | {name} | {m['heap']:.0f} | {m['anonymous']:.0f} "
                    f"({m['anonymous_mappings']:.0f}) | {m['shm']:.0f} | {m['file']:.0f} |"
                )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="bench_memory", description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path("out/bench_memory"))
    ap.add_argument("--transport", nargs="+", choices=("raw", "compressed"), default=["raw", "compressed"])
    ap.add_argument("--warmup", type=float, default=20.0, help="seconds of valid sets first (default 20)")
    ap.add_argument("--cycle", type=float, default=45.0, help="seconds of varied input (default 45)")
    ap.add_argument("--settle", type=float, default=25.0, help="seconds of valid sets after (default 25)")
    ap.add_argument("--rounds", type=int, default=1, help="variants + valid rounds (default 1)")
    ap.add_argument("--window", type=float, default=8.0, help="seconds averaged at each phase's end")
    ap.add_argument("--rate", type=float, default=10.0, help="sets published per second (default 10)")
    ap.add_argument("--sample-period", type=float, default=0.5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--start-timeout", type=float, default=180.0)
    ap.add_argument("--node-env", nargs="*", default=[], metavar="NAME=VALUE")
    ap.add_argument(
        "--domain-id", type=int, default=int(os.environ.get("LT_BENCH_DOMAIN_ID", DEFAULT_DOMAIN_ID))
    )
    args = ap.parse_args(argv)
    if args.rounds < 1:
        ap.error("--rounds must be at least 1")
    if min(args.warmup, args.cycle, args.settle, args.window, args.rate) <= 0:
        ap.error("--warmup, --cycle, --settle, --window and --rate must be positive")
    if any("=" not in kv for kv in args.node_env):
        ap.error("--node-env takes NAME=VALUE")
    run_dir = args.out / time.strftime("%Y%m%d-%H%M%S")
    while run_dir.exists():
        run_dir = run_dir.with_name(run_dir.name + "-1")
    run_dir.mkdir(parents=True)
    settings = {
        k: getattr(args, k)
        for k in ("transport", "warmup", "cycle", "settle", "rounds", "window", "rate", "seed")
    }
    settings.update(node_env=args.node_env, cameras=len(CAMERAS), valid_size=VALID_SIZE)
    try:
        footage = load_footage()
        summaries = []
        for transport in args.transport:
            result = run_pass(args, footage, transport, run_dir)
            summaries.append(summarize(result, args.window))
            (run_dir / f"samples_{transport}.json").write_text(json.dumps(result.samples) + "\n")
    except (demo.DemoError, FileNotFoundError, ValueError) as exc:
        print(f"bench_memory: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("bench_memory: interrupted", file=sys.stderr)
        return 130
    text = report(summaries, settings)
    (run_dir / "report.md").write_text(text)
    summary = {"settings": settings, "passes": summaries}
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(text)
    print(f"[bench_memory] {run_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
