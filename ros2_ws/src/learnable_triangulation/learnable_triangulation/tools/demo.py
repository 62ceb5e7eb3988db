"""``lt-demo`` (``make demo``, ``make demo-renders``): the whole ROS path on built-in data, in minutes.

1. Plays the data as a rosbag2 MCAP bag: ``make demo`` (``--footage balancing``) REAL footage, the
   vendored Pose2Sim trial's four 1088x1920 videos (``lt-bag from-video``, two of them
   encoder-cropped to 1080 wide and padded back) with its reference 3D of the subject
   (``lt_core.tools.reference3d``) on the ground-truth topic; ``make demo-renders`` (no
   ``--footage``, the CLI's default) a short clip of the held-out CMU motion (01_03, never trained
   on) rendered in the real Human3.6M rig (four 1000x1000 cameras with their lens distortion),
   25 Hz (``lt_core.synth``, ``lt-bag from-synthetic``): images, camera_info, the rig on
   ``/camera_rig`` and the ground truth skeleton.
2. Starts, as separate processes on a ROS domain of its own (localhost discovery, the project's
   Fast DDS profile): ``triangulation_node`` (the footage: its default real-image pipeline,
   ``blazepose_vol_softmax``, played at 0.1x by default so that the 2-core pipeline sees a good
   part of the frames, a live camera would simply drop the others; the renders: the
   renderer-trained ``live_alg`` with its shipped weights), a recorder of the node's outputs
   (``~/people``, every person with its track id, which the pictures and the people figures use;
   ``~/skeleton``, the primary person, which gives rate and latency), the ground truth and
   ``/diagnostics`` (``lt-bag record``), and the player (``lt-bag play --restamp``: stamps on the
   live clock, so latency is measured as on a robot).
3. Stops everything (SIGINT, then SIGTERM / SIGKILL), reads the recorded bag and reports the
   error of the subject (per set, the person of ``~/people`` closest to the ground truth /
   reference, and which track ids that was; the primary person's error beside it), people per
   set, track ids, births and ends, output rate, latency (image stamp to published skeleton),
   sets received / processed / dropped, and the outputs lost (processed sets without a skeleton).
4. Writes pictures: every person reprojected on the four camera images in its track's colour with
   its id above its head, over the ground truth / reference, beside a 3D view (PNG), and an
   animated GIF of the clip; ``report.md`` and ``summary.json``.

``--duration S`` loops the bag for S seconds (the performance benchmark of the README: 4 cameras
at 1000x1000 and 25 Hz) and also samples the node's resident memory to show it stays flat.

Generated data and bags are kept under ``--out`` and reused by later runs with the same settings;
each run writes its recording and report to a new ``runs/<time>`` folder there (nothing is
overwritten).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import bag_tools

PACKAGE = "learnable_triangulation"
SKELETON_TOPIC = bag_tools.PRED_TOPIC
PEOPLE_TOPIC = bag_tools.PEOPLE_TOPIC
DIAGNOSTICS_TOPIC = "/diagnostics"
DEFAULT_DOMAIN_ID = 73  # not 0: the demo must not talk to a robot's cameras on the default domain
DEFAULT_TRANSPORT = (
    "compressed"  # JPEG: 10x fewer bytes through DDS; the node decodes only the sets it processes
)
DEFAULT_THREADS = 1  # the node's torch threads in the demo: the player and DDS need the other core
DEFAULT_DECODE_THREADS = 1  # the decoding thread alone (see the README benchmarks)


# --- files the demo needs (repository checkout or installed package) -----------------------


def config_file(name: str) -> Path:
    """``config/<name>`` of the repository (source or --symlink-install), else the package share."""
    here = Path(__file__).resolve()
    for parent in here.parents:
        candidate = parent / "config" / name
        if candidate.is_file() and (parent / "ros2_ws").is_dir():
            return candidate
    try:
        from ament_index_python.packages import get_package_share_directory

        candidate = Path(get_package_share_directory(PACKAGE)) / "config" / name
        if candidate.is_file():
            return candidate
    except Exception:  # noqa: BLE001 - not installed with ament: fall through to the error
        pass
    raise FileNotFoundError(f"cannot find config/{name} (repository checkout or share/{PACKAGE}/config)")


# --- processes ------------------------------------------------------------------------------


class ManagedProcess:
    """A child process in its own session, output to a log file, stopped like Ctrl-C would."""

    def __init__(self, name: str, args: list[str], log_path: Path, env: dict):
        self.name, self.log_path = name, log_path
        self._log = open(log_path, "wb")
        self.proc = subprocess.Popen(
            args,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            env=env,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )

    @property
    def pid(self) -> int:
        return self.proc.pid

    def running(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout: float = 10.0) -> int:
        """SIGINT (rclpy shuts down cleanly), then SIGTERM, then SIGKILL, to the whole group."""
        for sig, wait in ((signal.SIGINT, timeout), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
            if self.proc.poll() is not None:
                break
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                break
            try:
                self.proc.wait(timeout=wait)
            except subprocess.TimeoutExpired:
                continue
        self._log.close()
        return self.proc.wait()

    def tail(self, lines: int = 25) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""


def process_tree(pid: int) -> list[int]:
    """``pid`` and its descendants (the node and its model process), from Linux /proc."""
    pids, todo = [], [pid]
    while todo:
        p = todo.pop()
        pids.append(p)
        try:
            for task in Path(f"/proc/{p}/task").iterdir():
                todo += [int(c) for c in (task / "children").read_text().split()]
        except OSError:
            pass
    return pids


def proc_status(pid: int) -> dict[str, float]:
    """VmRSS, VmHWM, RssAnon, RssFile, RssShmem (MB) and Threads of a process and its children
    (the node and its model process), summed (Linux /proc); {} once it is gone. Summed VmRSS counts
    the libraries both processes map twice; RssAnon (their own heaps) adds up exactly."""
    out: dict[str, float] = {}
    for p in process_tree(pid):
        try:
            lines = Path(f"/proc/{p}/status").read_text().splitlines()
        except OSError:
            continue
        for line in lines:
            key, _, value = line.partition(":")
            if key in ("VmRSS", "RssAnon", "RssFile", "RssShmem", "VmHWM"):
                out[key] = out.get(key, 0.0) + int(value.split()[0]) / 1024.0
            elif key == "Threads":
                out[key] = out.get(key, 0) + int(value)
    return out


def cpu_seconds(pid: int) -> float:
    """User + system CPU time a process has used so far (Linux /proc), NaN once it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return float("nan")
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime


def rss_mb(pid: int) -> float:
    """Resident memory of a process and its children (Linux /proc), NaN where unavailable."""
    return proc_status(pid).get("VmRSS", float("nan"))


class DemoError(RuntimeError):
    """A step of the demo failed; the message says which and where its log is."""


# --- data -----------------------------------------------------------------------------------


def prepare_data(out: Path, frames: int, seed: int, progress: bool = True) -> Path:
    """The rendered held-out clip (reused when a previous run made the same one)."""
    from lt_core.synth.generate import MANIFEST_NAME, generate_dataset

    root = out / f"data-01_03-{frames}f-seed{seed}"
    manifest = root / MANIFEST_NAME
    if manifest.is_file():
        return root
    print(f"[demo] rendering {frames} frames of the held-out motion 01_03 in the Human3.6M rig -> {root}")
    generate_dataset(
        root,
        motion="01_03",
        frames=frames,
        every_nth=2,
        rig="h36m",
        num_rigs=1,
        seed=seed,
        overwrite=root.exists(),
        progress=progress,
    )
    return root


def prepare_bag(root: Path, progress: bool = True, transport: str = "raw") -> tuple[Path, list[str]]:
    """The clip as a bag (reused when present); returns the bag and the ROS camera names.

    ``transport``: "raw" (sensor_msgs/Image rgb8) or "compressed" (CompressedImage JPEG)."""
    from lt_core.datasets import h36m_format as fmt

    labels = fmt.load_labels(root / fmt.LABELS_FILENAME)
    cameras = [bag_tools.ros_camera_name(c) for c in labels["camera_names"]]
    bag = root.parent / (root.name + ("-jpeg" if transport == "compressed" else "") + ".bag")
    if not (bag / "metadata.yaml").is_file():
        if bag.exists():  # an interrupted conversion of ours: only its own folder is replaced
            import shutil

            shutil.rmtree(bag)
        print(f"[demo] writing the bag {bag}")
        bag_tools.write_h36m_bag(
            root,
            labels["subject_names"][0],
            labels["action_names"][0],
            bag,
            rate=50.0,
            compressed=transport == "compressed",
            progress=progress,
        )
    return bag, cameras


@dataclass
class DemoClip:
    """What a demo run plays and how its frames are shown.

    ``truth_mm`` (F, J, 3): the ground truth (rendered clip) or the reference (real footage) of
    each frame, mm, NaN where unknown; ``images(indices)`` -> {frame: per camera RGB image at the
    calibrated size}; ``calibration``: the cameras (mm) in ``cameras`` (ROS names) order.
    """

    bag: Path
    cameras: list[str]
    calibration: list
    truth_mm: np.ndarray
    images: Callable[[Sequence[int]], dict]
    title: str


def rendered_clip(out: Path, frames: int, seed: int, transport: str, progress: bool = True) -> DemoClip:
    """The rendered held-out clip and its bag (both reused when present)."""
    import cv2

    from lt_core.camera import cameras_from_h36m_labels
    from lt_core.datasets import h36m_format as fmt

    root = prepare_data(out, frames, seed, progress=progress)
    bag, ros_names = prepare_bag(root, progress=progress, transport=transport)
    labels = fmt.load_labels(root / fmt.LABELS_FILENAME)
    subject, action = labels["subject_names"][0], labels["action_names"][0]
    cams = cameras_from_h36m_labels(labels)[subject]
    names = list(labels["camera_names"])
    table = labels["table"]
    rows = table[(table["subject_idx"] == 0) & (table["action_idx"] == 0)]

    def images(indices):
        out_images = {}
        for r in indices:
            views = []
            for c in names:
                path = fmt.image_path(root, subject, action, c, int(rows["frame_idx"][r]))
                img = cv2.imread(str(path))
                if img is None:
                    raise DemoError(f"cannot read the image of camera {c}, frame {int(rows['frame_idx'][r])}")
                views.append(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
            out_images[r] = views
        return out_images

    truth = rows["keypoints"].reshape(len(rows), -1, 3).astype(np.float64)
    return DemoClip(bag, ros_names, [cams[c] for c in names], truth, images, "the held-out motion 01_03")


def footage_clip(
    out: Path, trial: str, transport: str, frames: int | None, progress: bool = True
) -> DemoClip:
    """Real footage (the vendored Pose2Sim trial) as a bag with its reference 3D on the ground
    truth topic (``lt_core.tools.reference3d``: OpenPose's 2D of the same videos, triangulated).
    ``balancing_two``: the balancing trial with a second participant composited into every view
    (``lt_core.datasets.composite``, made under ``out/composite`` once); the ground truth topic
    carries the subject's reference, person 1 of the two."""
    import cv2

    from lt_core.camera import load_rig, pad_to_camera
    from lt_core.datasets.pose2sim import demo_trial
    from lt_core.datasets.video import VideoReader
    from lt_core.tools.reference3d import reference_for_trial

    if trial == "balancing_two":
        from lt_core.datasets.composite import composite_demo_trial, load_composite_reference

        info = composite_demo_trial(out / "composite")
        reference_m = load_composite_reference(out / "composite")["points"][:, 0]
    else:
        info = demo_trial(trial)
        reference_m = reference_for_trial(trial)["points"]
    names = list(info.camera_names)
    by_name = {c.name: c.with_unit("mm") for c in load_rig(info.calibration_toml, unit="m")}
    cameras = [by_name[n] for n in names]
    count = len(reference_m) if frames is None else min(frames, len(reference_m))
    bag = out / f"footage-{trial}-{count}f{'-jpeg' if transport == 'compressed' else ''}.bag"
    if not (bag / "metadata.yaml").is_file():
        if bag.exists():  # an interrupted conversion of ours
            import shutil

            shutil.rmtree(bag)
        print(f"[demo] writing the bag {bag} from the {trial} trial's videos and its reference 3D")
        bag_tools.write_video_bag(
            [info.videos[n] for n in names],
            info.calibration_toml,
            bag,
            camera_names=names,
            compressed=transport == "compressed",
            max_frames=count,
            reference_m=reference_m[:count],
            progress=progress,
        )

    def images(indices):
        wanted, got = set(indices), {}
        readers = [VideoReader(info.videos[n]) for n in names]
        try:
            for f in range(max(wanted) + 1 if wanted else 0):
                frame = [r.read() for r in readers]
                if f in wanted:
                    views = []
                    for bgr, cam in zip(frame, cameras):
                        fitted = pad_to_camera(bgr, cam)
                        if fitted is None:
                            size = f"{bgr.shape[1]}x{bgr.shape[0]}"
                            raise DemoError(f"{cam.name}: a {size} frame does not fit its calibration")
                        views.append(cv2.cvtColor(fitted, cv2.COLOR_BGR2RGB))
                    got[f] = views
        finally:
            for r in readers:
                r.close()
        return got

    ros_names = [bag_tools.ros_camera_name(n) for n in names]
    title = f"real footage (Pose2Sim {trial} trial)"
    return DemoClip(bag, ros_names, cameras, reference_m[:count] * 1000.0, images, title)


# --- the ROS session ------------------------------------------------------------------------


@dataclass
class Session:
    run_dir: Path
    recorded: Path
    rss_mb: list[tuple[float, float]] = field(default_factory=list)  # (seconds since play start, MB)
    # (seconds since play start, {process: CPU seconds used so far}): node, model process, player,
    # recorder.
    cpu_s: list[tuple[float, dict[str, float]]] = field(default_factory=list)
    node_log: Path | None = None
    played_s: float = 0.0
    duration: float | None = None  # looped for this long (performance run), None: played once


def ros_env(run_dir: Path, domain_id: int) -> dict:
    env = dict(os.environ)
    env.update(
        {
            "ROS_DOMAIN_ID": str(domain_id),
            "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
            "ROS_LOG_DIR": str(run_dir / "ros_log"),
            "RCUTILS_COLORIZED_OUTPUT": "0",
            "PYTHONUNBUFFERED": "1",
        }
    )
    env.pop("ROS_STATIC_PEERS", None)
    env.pop("ROS_LOCALHOST_ONLY", None)
    if "FASTRTPS_DEFAULT_PROFILES_FILE" not in env:
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(config_file("fastdds_profile.xml"))
        env["RMW_FASTRTPS_USE_QOS_FROM_XML"] = "1"  # its reader memory policy (see the file)
    return env


def write_node_params(
    path: Path,
    cameras: list[str],
    model: str,
    precision: str,
    weights: str,
    num_threads: int = 0,
    transport: str = "raw",
    decode_threads: int = 1,
    model_process: bool = True,
) -> Path:
    import yaml

    params = {
        "cameras": cameras,
        "model": model,
        "precision": precision,
        "weights": weights,
        "num_threads": num_threads,
        "decode_threads": decode_threads,
        "model_process": model_process,
        "image_transport": transport,
        "rig_topic": bag_tools.RIG_TOPIC,
        "rig_file": "",
    }
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": params}}, sort_keys=False))
    return path


def process_cpu(node_pid: int, procs: dict) -> dict[str, float]:
    """CPU seconds used so far by the node, its model process (its children) and the others."""
    out = {name: cpu_seconds(p.proc.pid) for name, p in procs.items() if name != "node"}
    out["node"] = cpu_seconds(node_pid)
    out["model process"] = sum(cpu_seconds(p) for p in process_tree(node_pid)[1:])
    return out


def run_session(
    bag: Path,
    cameras: list[str],
    run_dir: Path,
    *,
    model: str,
    precision: str,
    weights: str,
    domain_id: int,
    duration: float | None,
    rate: float = 1.0,
    num_threads: int = 0,
    transport: str = "raw",
    decode_threads: int = 1,
    model_process: bool = True,
) -> Session:
    """Node + recorder + player as separate processes; every process is stopped on the way out."""
    env = ros_env(run_dir, domain_id)
    py = sys.executable
    params = write_node_params(
        run_dir / "node_params.yaml",
        cameras,
        model,
        precision,
        weights,
        num_threads,
        transport,
        decode_threads,
        model_process,
    )
    session = Session(run_dir=run_dir, recorded=run_dir / "recorded", duration=duration)
    procs: dict[str, ManagedProcess] = {}

    def start(name, args):
        procs[name] = ManagedProcess(name, [py, *args], run_dir / f"{name}.log", env)
        return procs[name]

    def check_alive(*names):
        for name in names:
            p = procs[name]
            if not p.running():
                raise DemoError(
                    f"{name} exited with code {p.proc.returncode}; its log ({p.log_path}) ends with:\n"
                    f"{p.tail()}"
                )

    try:
        node = start(
            "node",
            [
                "-m",
                f"{PACKAGE}.node",
                "--ros-args",
                "--params-file",
                str(config_file("triangulation_node.yaml")),
                "--params-file",
                str(params),
            ],
        )
        session.node_log = node.log_path
        start(
            "recorder",
            [
                "-m",
                f"{PACKAGE}.tools.bag_tools",
                "record",
                "--out",
                str(session.recorded),
                "--discovery-timeout",
                "120",
                "--topics",
                SKELETON_TOPIC,
                PEOPLE_TOPIC,
                bag_tools.GT_TOPIC,
                DIAGNOSTICS_TOPIC,
            ],
        )
        player = start(
            "player",
            [
                "-m",
                f"{PACKAGE}.tools.bag_tools",
                "play",
                "--bag",
                str(bag),
                "--restamp",
                "--rate",
                str(rate),
                "--wait-subscribers",
                "120",
                *(["--loop"] if duration else []),
            ],
        )
        print(f"[demo] node, recorder and player started (ROS_DOMAIN_ID={domain_id}); logs in {run_dir}")
        t0 = time.monotonic()
        next_sample = t0
        while player.running():
            check_alive("node", "recorder")
            now = time.monotonic()
            if now >= next_sample:
                session.rss_mb.append((now - t0, rss_mb(node.pid)))
                session.cpu_s.append((now - t0, process_cpu(node.pid, procs)))
                next_sample = now + 2.0
            if duration and now - t0 >= duration + 2.0:  # + the player's discovery wait, roughly
                player.stop()
                break
            time.sleep(0.1)
        session.played_s = time.monotonic() - t0
        if player.proc.returncode not in (0, None, -signal.SIGINT):
            raise DemoError(f"player exited with code {player.proc.returncode}:\n{player.tail()}")
        # The last set in the model, then a diagnostics period, before the recorder stops.
        time.sleep(2.5)
        check_alive("node", "recorder")
        session.rss_mb.append((time.monotonic() - t0, rss_mb(node.pid)))
        procs["recorder"].stop()
        code = node.stop()
        if code not in (0, -signal.SIGINT):
            raise DemoError(f"the node exited with code {code}:\n{node.tail()}")
    finally:
        for p in procs.values():
            if p.running():
                p.stop()
    return session


# --- results --------------------------------------------------------------------------------


def read_recording(path: Path) -> dict:
    """The recorded skeletons (``~/skeleton``, the primary person), people (``~/people``), the
    ground truth (by stamp) and the node's last pipeline counters."""
    from rosbags.rosbag2 import Reader

    ts = bag_tools.make_typestore()
    pipeline = {}
    with Reader(path) as reader:
        skeletons = bag_tools.read_skeletons(reader, ts, SKELETON_TOPIC)
        people = bag_tools.read_people(reader, ts, PEOPLE_TOPIC)
        truth = {s.stamp_ns: s for s in bag_tools.read_skeletons(reader, ts, bag_tools.GT_TOPIC)}
        diagnostics = [c for c in reader.connections if c.topic == DIAGNOSTICS_TOPIC]
        for conn, _t, raw in reader.messages(connections=diagnostics) if diagnostics else ():
            for status in ts.deserialize_cdr(raw, conn.msgtype).status:
                if status.name.endswith((": pipeline", ": synchronization")):  # the latest counters win
                    pipeline.update({kv.key: kv.value for kv in status.values})
    return {"skeletons": skeletons, "people": people, "truth": truth, "pipeline": pipeline}


def closest_person(people: bag_tools.RecordedPeople, truth) -> tuple[int, bag_tools.RecordedSkeleton] | None:
    """The (track_id, skeleton) of ``people`` closest to ``truth`` (a RecordedSkeleton of the same
    stamp): the smallest mean distance over the joints valid in both, below the subject gate of
    ``lt_core.tools.evaluate_footage`` (300 mm); None when nobody is that close (the node missed
    the subject in this set: counted apart, not scored as whoever else it found, who may be a
    metre away)."""
    from lt_core.tools.evaluate_footage import SUBJECT_GATE_MM

    best = None
    for track_id, s in people.people:
        if len(s.positions_m) != len(truth.positions_m):
            continue
        ok = s.valid & truth.valid
        if not ok.any():
            continue
        d = float(np.linalg.norm(s.positions_m[ok] - truth.positions_m[ok], axis=1).mean())
        if d * 1000.0 < SUBJECT_GATE_MM and (best is None or d < best[0]):
            best = (d, track_id, s)
    return None if best is None else (best[1], best[2])


def people_figures(people: list[bag_tools.RecordedPeople], truth: dict, pipeline: dict) -> dict:
    """People per set, track ids, births and ends (from ``~/people``, and the node's counters), the
    subject's error (the person closest to the reference of each set) and its track ids."""
    counts = np.array([len(p.people) for p in people], dtype=np.float64)
    ids = sorted({t for p in people for t, _ in p.people})
    ended = sorted({t for p in people for t in p.ended_track_ids})
    subject, subject_ids, with_truth = [], {}, 0
    for p in people:
        g = truth.get(p.stamp_ns)
        with_truth += g is not None
        match = closest_person(p, g) if g is not None else None
        if match is not None:
            subject.append(match[1])
            subject_ids[match[0]] = subject_ids.get(match[0], 0) + 1
    errors, _, scored = bag_tools.joint_errors_mm(subject, truth.values())
    return {
        "people": {
            "sets": len(people),
            "sets_with_people": int((counts > 0).sum()),
            "mean": float(counts.mean()) if len(counts) else float("nan"),
            "max": int(counts.max()) if len(counts) else 0,
            "track_ids": ids,
            "distinct_tracks": len(ids),
            "tracks_born": len(ids),  # an id is born once and never reused
            "tracks_ended": len(ended),
            "ended_track_ids": ended,
            "node_tracks_born": _number(pipeline.get("tracks_born")),
            "node_tracks_ended": _number(pipeline.get("tracks_ended")),
            "node_people_max": _number(pipeline.get("people_max")),
            "node_id_conflicts": _number(pipeline.get("id_conflicts")),
        },
        "subject": {
            "mpjpe_mm": float(np.mean(errors)) if errors.size else float("nan"),
            "sets_scored": scored,
            "sets_with_reference": with_truth,  # the subject found in sets_scored of these
            "track_ids": {str(t): n for t, n in sorted(subject_ids.items())},  # sets matched, per id
        },
    }


def _number(value: str) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return float("nan")


def lost_outputs(skeletons: list, pipeline: dict) -> float:
    """Skeletons the node published that the recorder lacks: the node's last diagnostics count
    what it published up to an input stamp, so only the recorded skeletons up to that stamp are
    compared (a diagnostics message older than the last skeletons cannot make the count negative).
    NaN without those counters."""
    published = _number(pipeline.get("outputs_published"))
    last_stamp = _number(pipeline.get("last_output_stamp_ns"))
    if not np.isfinite(published):
        return float("nan")
    if not np.isfinite(last_stamp):
        return published  # no stamp: nothing was published when the counters were sent
    recorded = sum(1 for s in skeletons if s.stamp_ns <= int(pipeline["last_output_stamp_ns"]))
    return published - recorded


def summarize(recording: dict, session: Session, warmup_s: float = 0.0) -> dict:
    """Accuracy over every skeleton; rate and latency over those stamped ``warmup_s`` or more after
    the first image (the first frames pay one-time costs: undistortion maps, allocator warm-up)."""
    everything = recording["skeletons"]
    pipe = recording["pipeline"]
    first_image = min(recording["truth"]) if recording["truth"] else 0
    sk = [s for s in everything if s.stamp_ns - first_image >= warmup_s * 1e9]
    primary_errors, _, primary_valid = bag_tools.joint_errors_mm(everything, recording["truth"].values())
    people = people_figures(recording.get("people", []), recording["truth"], pipe)
    received = np.array([s.received_ns for s in sk], dtype=np.float64) * 1e-9
    latency = np.array([s.latency_s for s in sk]) * 1000.0
    span = float(received[-1] - received[0]) if len(received) > 1 else float("nan")
    rss = [(t, m) for t, m in session.rss_mb if t >= warmup_s and np.isfinite(m)] if session.duration else []
    processed = _number(pipe.get("sets_processed"))
    out = {
        "skeletons": len(everything),
        "steady_state_after_s": warmup_s,
        "first_output_latency_ms": everything[0].latency_s * 1000.0 if everything else float("nan"),
        # The subject: per set, the person of ~/people closest to the ground truth / reference.
        "matched_with_truth": people["subject"]["sets_scored"],
        "sets_with_reference": people["subject"]["sets_with_reference"],
        "mpjpe_mm": people["subject"]["mpjpe_mm"],
        "subject_track_ids": people["subject"]["track_ids"],
        # ~/skeleton (the node's primary person), for comparison.
        "primary_matched_with_truth": primary_valid,
        "primary_mpjpe_mm": float(np.mean(primary_errors)) if primary_errors.size else float("nan"),
        "people": people["people"],
        "output_rate_hz": (len(sk) - 1) / span if span and span > 0 else float("nan"),
        "latency_ms": {
            "mean": float(np.mean(latency)) if len(latency) else float("nan"),
            "p50": float(np.percentile(latency, 50)) if len(latency) else float("nan"),
            "p95": float(np.percentile(latency, 95)) if len(latency) else float("nan"),
            "max": float(np.max(latency)) if len(latency) else float("nan"),
        },
        "sets_received": _number(pipe.get("sets_received")),
        "sets_processed": processed,
        "sets_dropped": _number(pipe.get("sets_dropped")),
        "views_decoded_reduced": _number(pipe.get("views_decoded_reduced")),
        "skeletons_rejected": _number(pipe.get("skeletons_rejected")),  # implausible: not published
        "lost_outputs": lost_outputs(everything, pipe),
        "played_s": round(session.played_s, 1),
        "node_threads": _number(pipe.get("threads")),
        "model_process": pipe.get("model_process", ""),  # "pid N", or "(in the node)"
        "model_process_restarts": _number(pipe.get("model_process_restarts")),
    }
    if rss:
        t = np.array([a for a, _ in rss])
        m = np.array([b for _, b in rss])
        slope = float(np.polyfit(t, m, 1)[0] * 60.0) if len(rss) > 2 and np.ptp(t) > 0 else float("nan")
        out["node_rss_mb"] = {
            "first": float(m[0]),
            "last": float(m[-1]),
            "max": float(m.max()),
            "slope_mb_per_min": slope,
            "samples": len(rss),
            "after_s": warmup_s,
        }
    cpu = [(t, c) for t, c in session.cpu_s if t >= warmup_s] if session.duration else []
    if len(cpu) >= 2:
        (t_a, a), (t_b, b) = cpu[0], cpu[-1]
        # Percent of one core, over the steady state (what each process costs the machine).
        out["cpu_percent"] = {name: 100.0 * (b[name] - a[name]) / (t_b - t_a) for name in b if name in a}
    return out


def draw(recording: dict, clip: DemoClip, run_dir: Path, gif_frames: int = 40) -> list[Path]:
    """PNG (views + 3D) and GIF (the clip) of every recorded person of ``~/people``, each in its
    track's colour with its id above its head, over the ground truth / reference (white). The PNG
    shows the set with the most people, the nearest to the middle of the clip among those."""
    from lt_core.tools.visualize import overlay_people, save_gif, save_people_figure
    from lt_core.units import from_metres

    truth_rows = clip.truth_mm
    truth = recording["truth"]
    sets = [p for p in recording.get("people", []) if p.stamp_ns in truth]
    if not any(p.people for p in sets):
        return []

    def mm(skeleton):  # the clip's unit
        return from_metres(skeleton.positions_m, "mm")

    def frame_of(stamp_ns):  # the clip's frame whose ground truth is the recorded one (restamped)
        gt = mm(truth[stamp_ns])
        return int(np.argmin(np.nansum((truth_rows - gt[None]) ** 2, axis=(1, 2))))

    def persons(p):
        return [(t, mm(s), s.valid) for t, s in p.people]

    step = max(1, len(sets) // gif_frames)
    middle = len(sets) // 2
    shown = max(
        (k for k, p in enumerate(sets) if p.people), key=lambda k: (len(sets[k].people), -abs(k - middle))
    )
    chosen = sets[shown]
    animated = sets[::step][:gif_frames]
    frames = clip.images(sorted({frame_of(p.stamp_ns) for p in [chosen, *animated]}))

    def views(p, width):
        r = frame_of(p.stamp_ns)
        tiled = overlay_people(
            frames[r], clip.calibration, persons(p), truth_rows[r], tile_width=width, labels=clip.cameras
        )
        return tiled, r

    tiled, r = views(chosen, 480)
    truth_name = "truth" if "held-out" in clip.title else "reference"
    match = closest_person(chosen, truth[chosen.stamp_ns])
    subject = ""
    if match is not None:
        s = match[1]
        both = s.valid & np.isfinite(truth_rows[r]).all(axis=1)
        err = np.linalg.norm(mm(s) - truth_rows[r], axis=1)[both].mean()
        subject = f"; closest to the {truth_name}: id {match[0]}, {err:.0f} mm"
    ids = ", ".join(str(t) for t, _ in chosen.people)
    count = len(chosen.people)
    title = (
        f"triangulation_node on {clip.title}, frame {r}\n{count} {'person' if count == 1 else 'people'} "
        f"(id {ids}; a colour per id), {truth_name} white/grey{subject}"
    )
    paths = [
        save_people_figure(
            run_dir / "demo.png", tiled, persons(chosen), truth_rows[r], title=title, truth_name=truth_name
        ),
        save_gif([views(p, 240)[0] for p in animated], run_dir / "demo.gif", fps=8),
    ]
    return paths


def report(summary: dict, run_dir: Path, settings: dict, pictures: list[Path]) -> str:
    lat = summary["latency_ms"]
    people = summary["people"]
    subject_ids = ", ".join(f"{t} ({n})" for t, n in summary["subject_track_ids"].items()) or "-"
    lines = [
        f"# lt-demo: triangulation_node on {settings.get('clip', 'the held-out motion')}",
        "",
        f"Settings: {json.dumps(settings)}",
        "",
        "| metric | value |",
        "|---|---|",
        f"| MPJPE vs ground truth / reference (valid joints), per set the person closest to it "
        f"(within 300 mm) | {summary['mpjpe_mm']:.1f} mm over {summary['matched_with_truth']} of "
        f"{summary['sets_with_reference']} sets with a reference |",
        f"| ... that person's track ids (sets) | {subject_ids} |",
        f"| ... MPJPE of `~/skeleton` (the primary person) | {summary['primary_mpjpe_mm']:.1f} mm "
        f"over {summary['primary_matched_with_truth']} skeletons |",
        f"| people per set: mean / max (sets with anyone) | {people['mean']:.2f} / {people['max']} "
        f"({people['sets_with_people']} of {people['sets']} sets) |",
        f"| track ids seen | {', '.join(map(str, people['track_ids'])) or '-'} |",
        f"| tracks born / ended (recorded `~/people`; the node's counters) | {people['tracks_born']} / "
        f"{people['tracks_ended']} ({people['node_tracks_born']:.0f} / {people['node_tracks_ended']:.0f}) |",
        f"| output rate (after the first {summary['steady_state_after_s']:g} s) | "
        f"{summary['output_rate_hz']:.1f} Hz |",
        f"| latency, image stamp to publication (after the first {summary['steady_state_after_s']:g} s): "
        f"mean / p50 / p95 / max | {lat['mean']:.0f} / {lat['p50']:.0f} / {lat['p95']:.0f} / "
        f"{lat['max']:.0f} ms |",
        f"| latency of the first output (one-time costs) | {summary['first_output_latency_ms']:.0f} ms |",
        f"| sets received / processed / dropped (newest set wins) | {summary['sets_received']:.0f} / "
        f"{summary['sets_processed']:.0f} / {summary['sets_dropped']:.0f} |",
        f"| skeletons published / rejected as implausible / lost (published, not recorded) | "
        f"{summary['skeletons']} / {summary['skeletons_rejected']:.0f} / {summary['lost_outputs']:.0f} |",
        f"| played | {summary['played_s']:.0f} s |",
    ]
    if "node_rss_mb" in summary:
        m = summary["node_rss_mb"]
        lines.append(
            f"| node RSS (node + model process) after {m['after_s']:.0f} s: first / last / max, slope | "
            f"{m['first']:.0f} / {m['last']:.0f} / "
            f"{m['max']:.0f} MB, {m['slope_mb_per_min']:+.2f} MB/min ({m['samples']} samples) |"
        )
    if "cpu_percent" in summary:
        cpu = summary["cpu_percent"]
        parts = ", ".join(f"{name} {value:.0f}" for name, value in cpu.items() if np.isfinite(value))
        lines.append(
            f"| CPU after {summary['steady_state_after_s']:.0f} s, % of one core ({os.cpu_count()} cores) | "
            f"{parts} |"
        )
    lines += ["", *[f"![{p.name}]({p.name})" for p in pictures if p.suffix in (".png", ".gif")]]
    text = "\n".join(lines) + "\n"
    (run_dir / "report.md").write_text(text)
    (run_dir / "summary.json").write_text(json.dumps({"settings": settings, **summary}, indent=2) + "\n")
    return text


def node_precision(requested: str, model: str) -> str:
    """The precision the node runs ``model`` in for ``requested`` ("auto", "fp32", "bf16"), as its
    pipeline resolves it: "auto" is bf16 only where it is native AND accurate for the model
    (not BlazePose's). Raises ``ValueError`` for an unknown model."""
    from lt_core.models import get_config
    from lt_core.precision import resolve_precision

    return resolve_precision(requested, bf16_accurate=get_config(model).bf16_accurate)


def main(argv=None) -> int:
    from lt_core.precision import PRECISIONS

    ap = argparse.ArgumentParser(prog="lt-demo", description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path("out/demo"), help="working folder (default out/demo)")
    ap.add_argument(
        "--frames",
        type=int,
        help="frames of the rendered clip at 25 Hz (default 150: 6 s), or of the footage",
    )
    ap.add_argument(
        "--footage",
        choices=("balancing", "static", "balancing_two"),
        help="play the vendored REAL footage (Pose2Sim trial, 4 cameras 1088x1920) instead of a rendered "
        "clip, scored against its reference 3D; the node then runs blazepose_vol_softmax by default; "
        "balancing_two: the balancing trial with a second participant composited into every view",
    )
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument(
        "--model",
        help="node model preset (default live_alg for the rendered clip, which the renderer-trained "
        "presets know; blazepose_vol_softmax, the node's default, for --footage)",
    )
    ap.add_argument(
        "--precision",
        default="auto",
        choices=PRECISIONS,
        help="node precision (default auto: bf16 where the CPU has bf16 units, else fp32)",
    )
    ap.add_argument(
        "--weights", default="shipped", help="node weights: shipped (the default), random or a file"
    )
    ap.add_argument(
        "--threads",
        type=int,
        default=DEFAULT_THREADS,
        help=f"the node's torch threads (num_threads; default {DEFAULT_THREADS}: "
        "the player shares the cores)",
    )
    ap.add_argument(
        "--decode-threads",
        type=int,
        default=DEFAULT_DECODE_THREADS,
        help=f"the node's image decoding threads (decode_threads; default {DEFAULT_DECODE_THREADS})",
    )
    ap.add_argument(
        "--model-process",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="the node's model in its own process (model_process; default on)",
    )
    ap.add_argument(
        "--transport",
        choices=("raw", "compressed"),
        default=DEFAULT_TRANSPORT,
        help=f"images in the bag: raw rgb8 Image or JPEG CompressedImage (default {DEFAULT_TRANSPORT})",
    )
    ap.add_argument(
        "--rate",
        type=float,
        help="playback speed factor (default 1; 0.1 for --footage: 60 fps of 4 1088x1920 cameras are "
        "6 sets/s at that speed, below what the node processes on 2 cores: nearly every frame is scored)",
    )
    ap.add_argument("--duration", type=float, help="loop the bag this many seconds (performance run)")
    ap.add_argument(
        "--warmup",
        type=float,
        help="rate, latency and memory trend after this many seconds (default 1; 30 with --duration)",
    )
    ap.add_argument(
        "--domain-id", type=int, default=int(os.environ.get("LT_DEMO_DOMAIN_ID", DEFAULT_DOMAIN_ID))
    )
    ap.add_argument("--no-pictures", action="store_true")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    if args.model is None:
        args.model = "blazepose_vol_softmax" if args.footage else "live_alg"
    if args.rate is None:
        args.rate = 0.1 if args.footage else 1.0
    if args.frames is None and not args.footage:
        args.frames = 150
    if args.frames is not None and args.frames < 10:
        ap.error("--frames must be at least 10")
    if args.threads < 0:
        ap.error("--threads must be 0 (torch's default) or positive")
    if args.decode_threads < 1:
        ap.error("--decode-threads must be positive")
    # Resolved here: the node and the report get the precision that actually runs.
    try:
        args.precision = node_precision(args.precision, args.model)
    except ValueError as exc:
        ap.error(f"--model {args.model}: {exc}")
    if not 0 <= args.domain_id <= 232:
        ap.error("--domain-id must be 0..232")
    try:
        args.out.mkdir(parents=True, exist_ok=True)
        if args.footage:
            clip = footage_clip(args.out, args.footage, args.transport, args.frames, not args.no_progress)
        else:
            clip = rendered_clip(args.out, args.frames, args.seed, args.transport, not args.no_progress)
        bag, cameras = clip.bag, clip.cameras
        run_dir = args.out / "runs" / time.strftime("%Y%m%d-%H%M%S")
        while run_dir.exists():
            run_dir = run_dir.with_name(run_dir.name + "-1")
        run_dir.mkdir(parents=True)
        settings = {
            "clip": clip.title,
            "model": args.model,
            "precision": args.precision,
            "weights": args.weights,
            "num_threads": args.threads,
            "decode_threads": args.decode_threads,
            "model_process": args.model_process,
            "transport": args.transport,
            "cameras": len(cameras),
            "bag": str(bag),
            "rate": args.rate,
            "duration_s": args.duration,
        }
        session = run_session(
            bag,
            cameras,
            run_dir,
            model=args.model,
            precision=args.precision,
            weights=args.weights,
            domain_id=args.domain_id,
            duration=args.duration,
            rate=args.rate,
            num_threads=args.threads,
            transport=args.transport,
            decode_threads=args.decode_threads,
            model_process=args.model_process,
        )
        recording = read_recording(session.recorded)
        warmup = args.warmup if args.warmup is not None else (30.0 if args.duration else 1.0)
        summary = summarize(recording, session, warmup_s=warmup)
        pictures = [] if args.no_pictures else draw(recording, clip, run_dir)
        print(report(summary, run_dir, settings, pictures))
        print(f"[demo] report, pictures and the recorded bag: {run_dir}")
    except (DemoError, bag_tools.BagToolError, FileNotFoundError, ValueError) as exc:
        print(f"lt-demo: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("lt-demo: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
