"""triangulation_node end to end: the installed console script (the ``ros2 run`` path) in its own
process, real DDS, this test process publishing the cameras and listening to the outputs.

The model is a ``tiny_*`` preset with random weights, so accuracy is not tested here (the
pipeline tests in tests/core do that with an oracle): these tests check structure, units, frames,
stamps, camera states, diagnostics and that the node survives bad input. Timeouts are upper
bounds for failure only.
"""

from __future__ import annotations

import math
import os
import py_compile
import signal
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from std_msgs.msg import Header
from visualization_msgs.msg import Marker, MarkerArray

from learnable_triangulation.conversions import (
    camera_to_camera_info,
    ns_to_stamp,
    numpy_to_compressed,
    numpy_to_image,
    stamp_to_ns,
)
from lt_core.camera import Camera, save_toml_rig
from lt_core.precision import resolve_precision
from lt_core.skeleton import BONES, JOINT_NAMES
from lt_msgs.msg import CameraContribution, People, Skeleton3D

REPO_ROOT = Path(__file__).resolve().parents[2]
PKG = REPO_ROOT / "ros2_ws" / "src" / "learnable_triangulation"
NODE_EXE = (
    REPO_ROOT
    / "ros2_ws"
    / "install"
    / "learnable_triangulation"
    / "lib"
    / "learnable_triangulation"
    / "triangulation_node"
)
DEFAULT_PARAMS = REPO_ROOT / "config" / "triangulation_node.yaml"
NODE = "/triangulation_node"
SIZE = 256
# Failure bounds: generous, the machine may be shared (never assert on elapsed time).
START_TIMEOUT = 90.0
STEP_TIMEOUT = 60.0

OK = CameraContribution.STATE_OK
MISSING = CameraContribution.STATE_MISSING
STALE = CameraContribution.STATE_STALE
BAD_CALIBRATION = CameraContribution.STATE_BAD_CALIBRATION
BAD_IMAGE = CameraContribution.STATE_BAD_IMAGE


# -- a synthetic rig around the origin -------------------------------------------------------------


def look_at(centre, target=(0.0, 0.0, 1.0)) -> tuple[np.ndarray, np.ndarray]:
    """World-to-camera R, t of a camera at ``centre`` looking at ``target`` (world z up)."""
    centre = np.asarray(centre, dtype=float)
    z = np.asarray(target, dtype=float) - centre
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ centre


def ring_cameras(names, radius=3.0, height=1.5) -> list[Camera]:
    cams = []
    for i, name in enumerate(names):
        a = 2.0 * math.pi * i / len(names)
        R, t = look_at([radius * math.cos(a), radius * math.sin(a), height])
        K = [[220.0, 0.0, (SIZE - 1) / 2.0], [0.0, 220.0, (SIZE - 1) / 2.0], [0.0, 0.0, 1.0]]
        cams.append(Camera(name=name, K=K, R=R, t=t, width=SIZE, height=SIZE, unit="m"))
    return cams


# A stick figure standing at the origin (metres), drawn into each view as the "person".
_FIGURE = np.array(
    [
        [0.15, 0.0, 0.0],
        [-0.15, 0.0, 0.0],
        [0.1, 0.0, 0.9],
        [-0.1, 0.0, 0.9],
        [0.0, 0.0, 1.0],
        [0.0, 0.0, 1.45],
        [0.0, 0.0, 1.7],
        [0.45, 0.0, 1.2],
        [-0.45, 0.0, 1.2],
    ]
)
_FIGURE_LINES = [(0, 2), (1, 3), (2, 4), (3, 4), (4, 5), (5, 6), (5, 7), (5, 8)]


def render(camera: Camera) -> np.ndarray:
    """(H, W, 3) uint8 RGB view of the stick figure on a grey floor gradient."""
    img = np.empty((camera.height, camera.width, 3), np.uint8)
    img[:] = np.linspace(60, 140, camera.height, dtype=np.uint8)[:, None, None]
    uv = camera.project(_FIGURE)
    for a, b in _FIGURE_LINES:
        cv2.line(img, tuple(int(v) for v in uv[a]), tuple(int(v) for v in uv[b]), (230, 180, 120), 6)
    cv2.circle(img, tuple(int(v) for v in uv[6]), 12, (240, 200, 170), -1)
    return img


def write_params(path: Path, **params) -> Path:
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": params}}))
    return path


def node_args(tmp_path: Path, params: dict, *, defaults: bool = False) -> list[str]:
    files = ([str(DEFAULT_PARAMS)] if defaults else []) + [
        str(write_params(tmp_path / "node_params.yaml", **params))
    ]
    args = [str(NODE_EXE), "--ros-args"]
    for f in files:
        args += ["--params-file", f]
    return args


def base_params(tmp_path: Path, cameras: list[Camera], **extra) -> dict:
    rig = tmp_path / "rig.toml"
    save_toml_rig(cameras, rig, overwrite=True)
    # The plumbing tests run random weights, whose joints fall anywhere: the plausibility rules
    # would reject every skeleton (tests/ros/test_plausibility_node.py runs them on).
    plumbing = tmp_path / "plumbing_pipeline.yaml"
    plumbing.write_text("plausibility: false\n")
    params = dict(
        cameras=[c.name for c in cameras],
        rig_file=str(rig),
        rig_topic="",
        pipeline_config=str(plumbing),
        model="tiny_vol_softmax",
        camera_timeout=0.6,
        sync_slop=0.02,
    )
    params.update(extra)
    return params


NODE_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


# -- the test process's side: camera publisher and output listener -------------------------------


class Harness:
    """Publishes N cameras at ``rate_hz`` and records the node's outputs, spun in a thread.

    Per-camera knobs (thread-safe enough for tests: plain attribute writes):
      enabled[name]      False: the camera publishes nothing (it "stops")
      offset_ns[name]    added to that camera's stamps (unsynchronised cameras)
      info[name]         the CameraInfo to publish, None for none
      make_image[name]   header -> message, to publish broken images
      shift_ns           added to every stamp (a bag loop: a jump back in time)
    """

    def __init__(self, node, cameras: list[Camera], wait_for, rate_hz: float = 10.0, transport: str = "raw"):
        self.node = node
        self.wait_for = wait_for  # conftest's: spin_node=None polls, this harness spins its own thread
        self.cameras = cameras
        self.transport = transport
        self.enabled = {c.name: True for c in cameras}
        self.offset_ns = {c.name: 0 for c in cameras}
        self.info = {c.name: camera_to_camera_info(c) for c in cameras}
        self.images = {c.name: render(c) for c in cameras}
        self.make_image = {c.name: self._default_image(c.name) for c in cameras}
        self.shift_ns = 0
        self.published: list[int] = []  # base stamps (before per-camera offsets) of every tick
        self._lock = threading.Lock()
        self.skeletons: list[Skeleton3D] = []
        self.people: list[People] = []
        self.poses: list[PoseArray] = []
        self.markers: list[MarkerArray] = []
        self.diagnostics: list[DiagnosticArray] = []

        image_type = CompressedImage if transport == "compressed" else Image
        suffix = "/compressed" if transport == "compressed" else ""
        # Publishers reliable (as many drivers are): compatible with the node's best-effort readers.
        self._image_pubs = {
            c.name: node.create_publisher(image_type, f"/{c.name}/image_raw{suffix}", 5) for c in cameras
        }
        self._info_pubs = {
            c.name: node.create_publisher(CameraInfo, f"/{c.name}/camera_info", 5) for c in cameras
        }
        out_qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        node.create_subscription(Skeleton3D, f"{NODE}/skeleton", self._keep(self.skeletons), out_qos)
        node.create_subscription(People, f"{NODE}/people", self._keep(self.people), out_qos)
        node.create_subscription(PoseArray, f"{NODE}/poses", self._keep(self.poses), out_qos)
        node.create_subscription(MarkerArray, f"{NODE}/markers", self._keep(self.markers), out_qos)
        node.create_subscription(DiagnosticArray, "/diagnostics", self._keep(self.diagnostics), out_qos)
        node.create_timer(1.0 / rate_hz, self._tick)
        self._executor = SingleThreadedExecutor(context=node.context)
        self._executor.add_node(node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        try:
            self._executor.spin()
        except Exception:  # context shut down at teardown
            pass

    def close(self):
        self._executor.shutdown(timeout_sec=2.0)
        self._thread.join(timeout=5.0)

    def _keep(self, store: list):
        def cb(msg):
            with self._lock:
                store.append(msg)

        return cb

    def _default_image(self, name: str):
        def make(header: Header):
            img = self.images[name]
            if self.transport == "compressed":
                return numpy_to_compressed(img[..., ::-1], "jpeg", 90, header)
            return numpy_to_image(img, "rgb8", header)

        return make

    def _tick(self):
        base = time.time_ns() + self.shift_ns
        with self._lock:
            self.published.append(base)
        for cam in self.cameras:
            name = cam.name
            if not self.enabled[name]:
                continue
            header = Header(stamp=ns_to_stamp(base + self.offset_ns[name]), frame_id=f"{name}_optical_frame")
            info = self.info[name]
            if info is not None:
                info.header = header
                self._info_pubs[name].publish(info)
            self._image_pubs[name].publish(self.make_image[name](header))

    # -- reading the outputs --
    def snapshot(self, store: list) -> list:
        with self._lock:
            return list(store)

    def count(self, store: list) -> int:
        with self._lock:
            return len(store)

    def wait_outputs(
        self, n: int, timeout: float = STEP_TIMEOUT, after: int = 0, pred=None
    ) -> list[Skeleton3D]:
        """Wait for ``n`` skeletons received after index ``after`` (satisfying ``pred``)."""

        def ready():
            got = self.snapshot(self.skeletons)[after:]
            return len([s for s in got if pred is None or pred(s)]) >= n

        assert self.wait_for(ready, timeout=timeout), self._why(f"{n} skeleton(s) after #{after}")
        return [s for s in self.snapshot(self.skeletons)[after:] if pred is None or pred(s)]

    def status(self, suffix: str) -> DiagnosticStatus | None:
        """The latest diagnostic status whose name ends with ``suffix``."""
        for arr in reversed(self.snapshot(self.diagnostics)):
            for st in arr.status:
                if st.name.endswith(suffix):
                    return st
        return None

    def wait_status(self, suffix: str, pred, timeout: float = STEP_TIMEOUT) -> DiagnosticStatus:
        def ready():
            st = self.status(suffix)
            return st is not None and pred(st)

        assert self.wait_for(ready, timeout=timeout), self._why(
            f"diagnostic {suffix!r} condition; last: {self.status(suffix)}"
        )
        return self.status(suffix)

    def _why(self, what: str) -> str:
        return (
            f"timed out waiting for {what}: {self.count(self.skeletons)} skeletons, "
            f"{self.count(self.diagnostics)} diagnostics received"
        )


def values(status: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def camera_states(skeleton: Skeleton3D) -> dict[str, int]:
    return {c.name: c.state for c in skeleton.cameras}


def start_node(spawn_ros_process, tmp_path, params, **kwargs):
    proc = spawn_ros_process(node_args(tmp_path, params, **kwargs), name="triangulation_node", env=NODE_ENV)
    return proc


def _process_gone(pid: int) -> bool:
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return True
    return "\nState:\tZ" in status  # exited, not yet reaped


def assert_alive(proc):
    assert proc.poll() is None, f"node exited with {proc.returncode}:\n{proc.read_output()[-5000:]}"


# -- main path --------------------------------------------------------------------------------------


def test_main_path_three_cameras(tmp_path, spawn_ros_process, harness_factory, wait_for):
    cams = ring_cameras(["cam0", "cam1", "cam2"])
    # The shipped defaults file first, the test's settings over it: both load as --params-file.
    proc = start_node(spawn_ros_process, tmp_path, base_params(tmp_path, cams, num_threads=1), defaults=True)
    h = harness_factory(cams)
    skeletons = h.wait_outputs(3, timeout=START_TIMEOUT, pred=lambda s: all(c.used for c in s.cameras))
    assert_alive(proc)
    published = set(h.snapshot(h.published))
    for s in skeletons:
        assert s.header.frame_id == "world"
        assert stamp_to_ns(s.header.stamp) in published  # the input stamp, exactly
        assert list(s.joint_names) == list(JOINT_NAMES) and len(s.positions) == 17
        assert len(s.confidences) == 17 and len(s.valid) == 17
        assert s.model == "tiny_vol_softmax" and s.method == "volumetric"
        assert [c.name for c in s.cameras] == ["cam0", "cam1", "cam2"]
        assert all(c.state == OK for c in s.cameras)
        assert all(math.isfinite(c.mean_reprojection_error) for c in s.cameras)
        latency = s.latency.sec + s.latency.nanosec * 1e-9
        assert 0.0 < latency < START_TIMEOUT  # processing took time, and less than the whole wait
        for p, ok in zip(s.positions, s.valid):
            xyz = np.array([p.x, p.y, p.z])
            if ok:
                # Metres around the rig (cameras 3 m from the origin); millimetres would be ~1000x.
                assert np.all(np.isfinite(xyz)) and np.linalg.norm(xyz) < 6.0
            else:
                assert np.all(np.isnan(xyz))
        assert all(0.0 <= c <= 1.0 for c in s.confidences)
    assert any(any(s.valid) for s in skeletons), (
        "random weights on a visible figure gave no valid joint at all"
    )

    # PoseArray and markers: same stamps, frame and positions as the skeleton.
    h.wait_outputs(1)
    by_stamp = {stamp_to_ns(s.header.stamp): s for s in h.snapshot(h.skeletons)}
    assert wait_for(lambda: h.count(h.poses) >= 3 and h.count(h.markers) >= 3, timeout=STEP_TIMEOUT)
    for pa in h.snapshot(h.poses):
        assert pa.header.frame_id == "world"
        s = by_stamp.get(stamp_to_ns(pa.header.stamp))
        if s is None:
            continue
        assert len(pa.poses) == 17
        for pose, p in zip(pa.poses, s.positions):
            np.testing.assert_equal([pose.position.x, pose.position.y, pose.position.z], [p.x, p.y, p.z])

    # ~/people: every processed set, the one person of the scene once its track is confirmed
    # (track_birth_frames sets), with the same joints as ~/skeleton (its primary person).
    def confirmed_with_skeleton():
        stamps = {stamp_to_ns(s.header.stamp) for s in h.snapshot(h.skeletons)}
        return any(m.people and stamp_to_ns(m.header.stamp) in stamps for m in h.snapshot(h.people))

    assert h.wait_for(confirmed_with_skeleton, timeout=STEP_TIMEOUT), f"{h.count(h.people)} People messages"
    by_stamp = {stamp_to_ns(s.header.stamp): s for s in h.snapshot(h.skeletons)}
    people = h.snapshot(h.people)
    assert all(len(m.people) <= 1 and m.header.frame_id == "world" for m in people)
    confirmed = [m for m in people if m.people and stamp_to_ns(m.header.stamp) in by_stamp]
    assert confirmed, f"no confirmed person in {len(people)} People messages"
    for m in confirmed:
        (person,) = m.people
        assert person.track_id >= 1 and person.body_id == f"b{person.track_id}"
        assert person.skeleton.header == m.header and any(person.skeleton.valid)
        s = by_stamp[stamp_to_ns(m.header.stamp)]
        assert list(person.skeleton.valid) == list(s.valid)
        np.testing.assert_equal(
            [[p.x, p.y, p.z] for p in person.skeleton.positions], [[p.x, p.y, p.z] for p in s.positions]
        )
        assert [c.used for c in person.skeleton.cameras] == [c.used for c in s.cameras]
    people_by_stamp = {stamp_to_ns(m.header.stamp): m for m in people}
    for ma in h.snapshot(h.markers):
        for m in ma.markers:
            assert m.header.frame_id == "world" and stamp_to_ns(m.header.stamp) in published
        m = people_by_stamp.get(stamp_to_ns(ma.markers[0].header.stamp))
        if m is None:
            continue
        if not m.people:  # nobody confirmed yet (or nobody seen): everything deleted
            assert [mk.action for mk in ma.markers] == [Marker.DELETEALL]
            continue
        (person,) = m.people
        s = person.skeleton
        body = [mk for mk in ma.markers if mk.ns == f"body_{person.track_id}"]
        spheres = next(mk for mk in body if mk.type == Marker.SPHERE_LIST)
        assert spheres.action == Marker.ADD and spheres.id == 1
        expected = [[p.x, p.y, p.z] for p, ok in zip(s.positions, s.valid) if ok]
        np.testing.assert_allclose([[p.x, p.y, p.z] for p in spheres.points], expected)
        lines = next(mk for mk in body if mk.type == Marker.LINE_LIST)
        assert len(lines.points) == 2 * sum(s.valid[a] and s.valid[b] for a, b in BONES)
        label = next(mk for mk in body if mk.type == Marker.TEXT_VIEW_FACING)
        assert label.text == str(person.track_id) and label.action == Marker.ADD

    # Diagnostics: per camera, pipeline (random weights -> WARN), synchronisation.
    for name in ("cam0", "cam1", "cam2"):
        # Diagnostics go out on their own timer: the one latest received may predate the first set.
        st = h.wait_status(
            f"camera {name}",
            lambda st: st.level == DiagnosticStatus.OK and int(values(st)["images_in_sets"]) > 0,
        )
        v = values(st)
        assert v["state"] == "ok" and float(v["input_rate_hz"]) > 0.0
        assert st.hardware_id == name
    pipe = h.wait_status("pipeline", lambda st: int(values(st)["sets_processed"]) >= 3)
    v = values(pipe)
    assert pipe.level == DiagnosticStatus.WARN and "random weights" in pipe.message
    assert v["model"] == "tiny_vol_softmax" and v["device"] == "cpu" and v["method"] == "volumetric"
    assert v["threads"] == "1"  # num_threads reached torch
    # precision auto (the defaults file): bf16 only where this CPU computes it natively.
    resolved = resolve_precision("auto", "cpu")
    assert v["precision_requested"] == "auto" and v["precision"] == resolved
    assert f"precision {resolved} (requested auto)" in proc.read_output()
    assert v["decode_threads"] == "1"  # decoding in the worker (the default)
    assert v["model_process"].startswith("pid ") and v["model_process_restarts"] == "0"  # the default
    assert float(v["output_rate_hz"]) > 0.0
    assert 0.0 < float(v["latency_mean_ms"]) <= float(v["latency_p95_ms"]) + 1e-6 < 1000.0 * START_TIMEOUT
    # Nothing is processed or dropped that was not sent.
    sent = len(h.snapshot(h.published))
    assert int(v["sets_processed"]) + int(v["sets_dropped"]) <= sent and int(v["frame_errors"]) == 0
    # Several people: the one of the scene, its track born, the whole-frame search run.
    pv = values(h.wait_status("pipeline", lambda st: int(values(st)["tracks_born"]) >= 1))
    assert int(pv["people"]) <= int(pv["people_max"]) == 1 and int(pv["detector_runs"]) >= 1
    assert int(pv["id_conflicts"]) == 0 and int(pv["tracks_ended"]) == 0  # one person, always in view
    sync = h.wait_status(
        "synchronization",
        lambda st: st.level == DiagnosticStatus.OK and int(values(st)["sets_received"]) >= 3,
    )
    sv = values(sync)
    assert sv["live_cameras"] == "cam0,cam1,cam2"
    # The worker keeps one set at most: whatever arrives while it is busy replaces it (dropped).
    assert int(sv["sets_received"]) >= int(v["sets_processed"]) + int(v["sets_dropped"]) - 1
    assert_alive(proc)

    # Both processes froze their long-lived objects out of the garbage collector.
    log = proc.read_output()
    assert f"model process ({v['model_process']}) ready: " in log and "node process: " in log
    assert log.count("long-lived objects frozen out of the garbage collector") == 2

    # Ctrl-C: the node stops its model process (which ignores the SIGINT the whole group gets) and
    # exits cleanly.
    model_pid = int(v["model_process"].split()[1])
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=STEP_TIMEOUT) == 0, proc.read_output()[-3000:]
    assert wait_for(lambda: _process_gone(model_pid), timeout=STEP_TIMEOUT)


# -- robustness -------------------------------------------------------------------------------------
# One node process per group of cases (a start costs seconds of imports): the phases of a test run
# one after the other on the same node, each with its own assertions.


def _filtered_node(tmp_path, spawn_ros_process, harness_factory):
    """A node on three cameras with the One-Euro filter on (it must restart cleanly when views
    change and time jumps), publishing with every camera used."""
    cams = ring_cameras(["cam0", "cam1", "cam2"])
    proc = start_node(spawn_ros_process, tmp_path, base_params(tmp_path, cams, temporal_filter=True))
    h = harness_factory(cams)
    h.wait_outputs(1, timeout=START_TIMEOUT, pred=lambda s: all(c.used for c in s.cameras))
    return proc, h


def test_a_stopped_camera_is_left_out_and_taken_back(tmp_path, spawn_ros_process, harness_factory):
    proc, h = _filtered_node(tmp_path, spawn_ros_process, harness_factory)
    # cam2 stops: output continues with two views, cam2 reported missing.
    h.enabled["cam2"] = False
    n = h.count(h.skeletons)
    without = h.wait_outputs(2, after=n, pred=lambda s: camera_states(s)["cam2"] == MISSING)
    for s in without:
        assert {c.name: c.used for c in s.cameras} == {"cam0": True, "cam1": True, "cam2": False}
        assert math.isnan(s.cameras[2].mean_reprojection_error)
    st = h.wait_status("camera cam2", lambda st: values(st)["state"] == "missing")
    assert st.level == DiagnosticStatus.ERROR
    sync = h.wait_status("synchronization", lambda st: values(st)["live_cameras"] == "cam0,cam1")
    assert int(values(sync)["rebuilds"]) >= 1
    assert values(h.status("camera cam0"))["state"] == "ok"
    # cam2 comes back: taken into the sets again.
    h.enabled["cam2"] = True
    n = h.count(h.skeletons)
    h.wait_outputs(1, after=n, pred=lambda s: all(c.used and c.state == OK for c in s.cameras))
    h.wait_status("camera cam2", lambda st: values(st)["state"] == "ok" and st.level == DiagnosticStatus.OK)
    assert_alive(proc)


def test_a_camera_whose_clock_is_behind_is_stale(tmp_path, spawn_ros_process, harness_factory):
    proc, h = _filtered_node(tmp_path, spawn_ros_process, harness_factory)
    # cam2's clock 5 s behind (more than camera_timeout): stale, left out; the others carry on.
    h.offset_ns["cam2"] = -5_000_000_000
    n = h.count(h.skeletons)
    stale = h.wait_outputs(1, after=n, pred=lambda s: camera_states(s)["cam2"] == STALE)
    assert [c.used for c in stale[0].cameras] == [True, True, False]
    st = h.wait_status("camera cam2", lambda st: values(st)["state"] == "stale")
    assert st.level == DiagnosticStatus.WARN
    h.offset_ns["cam2"] = 0
    n = h.count(h.skeletons)
    h.wait_outputs(1, after=n, pred=lambda s: all(c.used and c.state == OK for c in s.cameras))
    assert_alive(proc)


def test_unsynchronised_cameras_form_no_set(tmp_path, spawn_ros_process, harness_factory):
    proc, h = _filtered_node(tmp_path, spawn_ros_process, harness_factory)
    # Stamps 35 and 70 ms off with a 20 ms slop at 10 Hz, nothing can be matched (no two cameras
    # within 30 ms of each other, even across frames: 70 ms is 30 ms before the next frame, far from
    # the slop whatever the timer's jitter).
    h.offset_ns.update(cam1=35_000_000, cam2=70_000_000)
    sync = h.wait_status("synchronization", lambda st: st.level == DiagnosticStatus.WARN)
    assert "no synchronised set" in sync.message
    sets_before = int(values(sync)["sets_received"])
    unmatched_before = int(values(sync)["images_unmatched"])
    n = h.count(h.skeletons)  # + at most the set in the worker and the one waiting in its slot
    later = h.wait_status(
        "synchronization", lambda st: int(values(st)["images_unmatched"]) >= unmatched_before + 20
    )
    assert int(values(later)["sets_received"]) == sets_before  # counted, and no set formed
    assert later.level == DiagnosticStatus.WARN
    for name in ("cam0", "cam1", "cam2"):  # they publish: neither missing nor stale
        assert values(h.status(f"camera {name}"))["state"] == "ok"
    assert h.count(h.skeletons) <= n + 2
    # Back in sync: sets again.
    h.offset_ns.update(cam1=0, cam2=0)
    n = h.count(h.skeletons)
    h.wait_outputs(1, after=n, pred=lambda s: all(c.used for c in s.cameras))
    assert_alive(proc)


def test_a_bag_loop_keeps_the_node_publishing(tmp_path, spawn_ros_process, harness_factory):
    proc, h = _filtered_node(tmp_path, spawn_ros_process, harness_factory)
    # Every stamp jumps 30 s back: the node resets its tracks and keeps publishing.
    n = h.count(h.skeletons)
    first = h.wait_outputs(1, after=n, pred=lambda s: all(c.used for c in s.cameras))
    newest_before = max(stamp_to_ns(s.header.stamp) for s in first)
    n = h.count(h.skeletons)
    h.shift_ns = -30_000_000_000
    looped = h.wait_outputs(
        2,
        after=n,
        pred=lambda s: (
            stamp_to_ns(s.header.stamp) < newest_before - 20_000_000_000 and all(c.used for c in s.cameras)
        ),
    )
    published = set(h.snapshot(h.published))
    assert all(stamp_to_ns(s.header.stamp) in published for s in looped)
    h.wait_status("synchronization", lambda st: int(values(st)["time_jumps"]) >= 1)
    pipe = values(h.wait_status("pipeline", lambda st: int(values(st)["tracking_resets"]) >= 1))
    assert int(pipe["frame_errors"]) == 0
    assert_alive(proc)


def _info_with(camera: Camera, **changes) -> CameraInfo:
    info = camera_to_camera_info(camera)
    for key, value in changes.items():
        setattr(info, key, value)
    return info


def _truncated(camera: Camera):
    full = numpy_to_image(render(camera), "rgb8")
    data = bytes(full.data)[: len(full.data) // 2]

    def make(header: Header) -> Image:
        msg = numpy_to_image(render(camera), "rgb8", header)
        msg.data = data
        return msg

    return make


def _unknown_encoding(camera: Camera):
    data = bytes(camera.width * camera.height * 4)

    def make(header: Header) -> Image:
        msg = Image(
            header=header, width=camera.width, height=camera.height, encoding="32FC1", step=camera.width * 4
        )
        msg.data = data  # a float image, which the node does not decode
        return msg

    return make


def test_bad_camera_info_and_bad_images(tmp_path, spawn_ros_process, harness_factory):
    names = ["good0", "good1", "nan_k", "zero_f", "size", "no_info", "encoding", "truncated"]
    cams = ring_cameras(names)
    by_name = {c.name: c for c in cams}
    # The model in the node's own threads: the other path of the same model side (set_runner).
    proc = start_node(spawn_ros_process, tmp_path, base_params(tmp_path, cams, model_process=False))
    h = harness_factory(cams)
    nan_k = list(camera_to_camera_info(by_name["nan_k"]).k)
    nan_k[0] = float("nan")
    h.info["nan_k"] = _info_with(by_name["nan_k"], k=nan_k)
    zero_k = list(camera_to_camera_info(by_name["zero_f"]).k)
    zero_k[0] = zero_k[4] = 0.0
    h.info["zero_f"] = _info_with(by_name["zero_f"], k=zero_k)
    h.info["size"] = _info_with(by_name["size"], width=320, height=240)  # images are 256x256
    h.info["no_info"] = None
    h.make_image["encoding"] = _unknown_encoding(by_name["encoding"])
    h.make_image["truncated"] = _truncated(by_name["truncated"])

    expected = {
        "good0": OK,
        "good1": OK,
        "nan_k": BAD_CALIBRATION,
        "zero_f": BAD_CALIBRATION,
        "size": BAD_CALIBRATION,
        "no_info": BAD_CALIBRATION,
        "encoding": BAD_IMAGE,
        "truncated": BAD_IMAGE,
    }
    skeletons = h.wait_outputs(2, timeout=START_TIMEOUT, pred=lambda s: camera_states(s) == expected)
    for s in skeletons:
        assert {c.name: c.used for c in s.cameras} == {n: n.startswith("good") for n in names}
    for name, state, level, needle in (
        ("nan_k", "bad_calibration", DiagnosticStatus.ERROR, "nan"),
        ("zero_f", "bad_calibration", DiagnosticStatus.ERROR, "zero focal"),
        ("size", "bad_calibration", DiagnosticStatus.ERROR, "256x256"),
        ("no_info", "bad_calibration", DiagnosticStatus.ERROR, "no camera_info"),
        ("encoding", "bad_image", DiagnosticStatus.WARN, "32fc1"),
        ("truncated", "bad_image", DiagnosticStatus.WARN, "truncated"),
    ):
        st = h.wait_status(f"camera {name}", lambda st, state=state: values(st)["state"] == state)
        assert st.level == level
        assert needle in st.message.lower(), st.message
    assert values(h.status("camera good0"))["state"] == "ok"
    assert int(values(h.status("pipeline"))["frame_errors"]) == 0  # handled per camera, not as errors
    assert values(h.status("pipeline"))["model_process"] == "(in the node)"

    # A corrected camera_info brings the camera back.
    h.info["nan_k"] = camera_to_camera_info(by_name["nan_k"])
    n = h.count(h.skeletons)
    h.wait_outputs(1, after=n, pred=lambda s: camera_states(s)["nan_k"] == OK and s.cameras[2].used)
    log = proc.read_output()
    # Warned, and throttled: not once per frame.
    assert 1 <= log.count("camera nan_k: bad calibration") <= 3
    assert 1 <= log.count("camera truncated: bad image") <= 3
    assert_alive(proc)


def test_compressed_images_rig_topic_and_corrupt_data(tmp_path, spawn_ros_process, harness_factory, ros_node):
    from rclpy.qos import DurabilityPolicy

    from learnable_triangulation.conversions import cameras_to_rig
    from lt_msgs.msg import CameraRig

    names = ["good0", "good1", "corrupt", "unrigged"]
    cams = ring_cameras(names)
    # Extrinsics from a latched lt_msgs/CameraRig published before the node exists; it lacks one
    # camera, whose camera_info and images still arrive.
    qos = QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
    )
    rig_pub = ros_node.create_publisher(CameraRig, "/test_rig", qos)
    rig_pub.publish(cameras_to_rig(cams[:3], Header(frame_id="world")))
    # rectified: intrinsics from P (here P = [K | 0] and R = I, so the same cameras).
    # decode_threads: the views are decoded side by side, the corrupt one among them.
    params = base_params(
        tmp_path,
        cams,
        image_transport="compressed",
        rig_file="",
        rig_topic="/test_rig",
        rectified=True,
        decode_threads=3,
    )
    proc = start_node(spawn_ros_process, tmp_path, params)
    h = harness_factory(cams, transport="compressed")
    rng = np.random.default_rng(0)
    jpeg = bytearray(numpy_to_compressed(render(cams[2])[..., ::-1], "jpeg", 90).data)
    jpeg[:64] = rng.integers(0, 256, 64, dtype=np.uint8).tobytes()  # the JPEG header is gone

    def corrupt(header):
        return CompressedImage(header=header, format="jpeg", data=bytes(jpeg))

    h.make_image["corrupt"] = corrupt
    expected = {"good0": OK, "good1": OK, "corrupt": BAD_IMAGE, "unrigged": BAD_CALIBRATION}
    skeletons = h.wait_outputs(2, timeout=START_TIMEOUT, pred=lambda s: camera_states(s) == expected)
    assert all([c.used for c in s.cameras] == [True, True, False, False] for s in skeletons)
    st = h.wait_status("camera corrupt", lambda st: values(st)["state"] == "bad_image")
    assert "decode" in st.message
    assert values(h.status("pipeline"))["decode_threads"] == "3"
    st = h.wait_status("camera unrigged", lambda st: values(st)["state"] == "bad_calibration")
    assert "no extrinsics" in st.message
    out = proc.read_output()
    assert "rig received on /test_rig" in out and "extrinsics from rig_topic" in out
    assert "not in the rig: ['unrigged']" in out
    # Waiting for a latched rig is normal for a few seconds; a camera that still has none is warned of.
    deadline = time.monotonic() + 30.0
    while "excluded: no extrinsics for them" not in out and time.monotonic() < deadline:
        time.sleep(0.5)
        out = proc.read_output()
    assert "cameras ['unrigged'] excluded: no extrinsics for them" in out, out[-3000:]
    assert "bad calibration, camera excluded: no extrinsics" not in out
    assert_alive(proc)


def test_no_person_gives_invalid_skeleton_and_method_rule(tmp_path, spawn_ros_process, harness_factory):
    cams = ring_cameras(["cam0", "cam1", "cam2"])
    # A confidence threshold no joint can reach: every frame is "nobody seen" (the no-person path).
    cfg = tmp_path / "pipeline.yaml"
    cfg.write_text("min_joint_confidence: 2.0\ncoarse_pass: true\nplausibility: false\n")
    params = base_params(tmp_path, cams, pipeline_config=str(cfg), method="ransac", publish_markers=True)
    proc = start_node(spawn_ros_process, tmp_path, params)
    h = harness_factory(cams)
    skeletons = h.wait_outputs(2, timeout=START_TIMEOUT, pred=lambda s: all(c.used for c in s.cameras))
    for s in skeletons:
        assert s.model == "tiny_ransac" and s.method == "ransac"  # tiny_vol_softmax + method ransac
        assert not any(s.valid) and len(s.positions) == 17
        assert all(math.isnan(p.x) and math.isnan(p.y) and math.isnan(p.z) for p in s.positions)
        assert all(0.0 <= c <= 1.0 for c in s.confidences)  # agreement is reported, below the threshold
        assert all(c.state == OK for c in s.cameras)
    # PoseArray: one NaN pose per joint; markers: one DELETEALL (nothing to draw); ~/people: an
    # empty list for every set.
    assert h.wait_for(lambda: h.count(h.poses) >= 1, timeout=STEP_TIMEOUT)
    assert all(math.isnan(p.position.x) for p in h.snapshot(h.poses)[-1].poses)
    assert h.wait_for(
        lambda: any([m.action for m in ma.markers] == [Marker.DELETEALL] for ma in h.snapshot(h.markers)),
        timeout=STEP_TIMEOUT,
    )
    assert h.wait_for(lambda: h.count(h.people) >= 2, timeout=STEP_TIMEOUT)
    assert all(list(m.people) == [] and m.header.frame_id == "world" for m in h.snapshot(h.people))
    # One People message per set published: those of the skeletons above arrive too.
    wanted = {stamp_to_ns(s.header.stamp) for s in skeletons}
    assert h.wait_for(
        lambda: wanted <= {stamp_to_ns(m.header.stamp) for m in h.snapshot(h.people)}, timeout=STEP_TIMEOUT
    )
    pipe = h.wait_status("pipeline", lambda st: int(values(st)["sets_processed"]) >= 2)
    assert "agreement" in values(pipe)["last_invalid_reason"] and int(values(pipe)["valid_outputs"]) == 0
    assert values(pipe)["model"] == "tiny_ransac" and values(pipe)["method"] == "ransac"
    assert "override pipeline_config" in proc.read_output()

    # Run-time parameters: the tunable ones can be set, read-only ones and out-of-range values not.
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    client = AsyncParameterClient(h.node, NODE.strip("/"))
    assert client.wait_for_services(timeout_sec=STEP_TIMEOUT)

    def set_params(*params):
        future = client.set_parameters(list(params))
        assert h.wait_for(future.done, timeout=STEP_TIMEOUT)
        return [r.successful for r in future.result().results]

    assert set_params(
        Parameter("max_rate", value=2.0),
        Parameter("temporal_filter", value=True),
        Parameter("filter_beta", value=0.5),
    ) == [True, True, True]
    assert set_params(Parameter("model", value="tiny_alg")) == [False]  # read only
    assert set_params(Parameter("min_views", value=0)) == [False]  # out of range
    assert set_params(Parameter("min_views", value=5)) == [False]  # more than the 3 cameras
    n = h.count(h.skeletons)
    h.wait_outputs(1, after=n)  # still publishing after the changes
    assert_alive(proc)


# -- start-up errors: exit status != 0 and one clear message, before subscribing ----------------------


def _mismatched_weights(path: Path) -> Path:
    from lt_core.models import build_model, save_weights

    save_weights(build_model("tiny_alg"), path)  # an algebraic net's weights for a volumetric preset
    return path


def test_model_process_dies_restarts_and_never_outlives_the_node(
    tmp_path, spawn_ros_process, harness_factory, wait_for
):
    cams = ring_cameras(["cam0", "cam1"])
    proc = start_node(spawn_ros_process, tmp_path, base_params(tmp_path, cams, num_threads=1))
    h = harness_factory(cams)
    h.wait_outputs(2, timeout=START_TIMEOUT)
    first = values(h.wait_status("pipeline", lambda st: values(st)["model_process"].startswith("pid ")))
    pid = int(first["model_process"].split()[1])
    assert f"PPid:\t{proc.pid}\n" in Path(f"/proc/{pid}/status").read_text()  # the node's child

    # Killed (out of memory, a crash in a native library): the node says so, reports it, starts a
    # new one, and its skeletons come back.
    os.kill(pid, signal.SIGKILL)
    restarted = h.wait_status(
        "pipeline",
        lambda st: (
            values(st)["model_process_restarts"] == "1" and values(st)["model_process"] != f"pid {pid}"
        ),
        timeout=START_TIMEOUT,
    )
    n = h.count(h.skeletons)
    h.wait_outputs(2, after=n, timeout=START_TIMEOUT)
    assert_alive(proc)
    log = proc.read_output()
    assert f"model process (pid {pid}) exited with status -9: starting a new one" in log
    assert "model process started again" in log
    new_pid = int(values(restarted)["model_process"].split()[1])
    # While it was down, the pipeline status said so (ERROR); once back, it no longer does.
    down = [
        st
        for arr in h.snapshot(h.diagnostics)
        for st in arr.status
        if st.name.endswith("pipeline") and st.level == DiagnosticStatus.ERROR
    ]
    assert any(f"model process (pid {pid}) exited" in st.message for st in down), [st.message for st in down]
    h.wait_status("pipeline", lambda st: "model process" not in st.message)

    # The node killed outright: its model process sees the socket close and exits on its own.
    proc.kill()
    proc.wait(timeout=10)
    gone = wait_for(lambda: _process_gone(new_pid), timeout=STEP_TIMEOUT)
    assert gone, f"model process {new_pid} outlived the node"


def test_startup_errors(tmp_path, spawn_ros_process):
    cams = ring_cameras(["cam0", "cam1"])
    good = base_params(tmp_path, cams)
    no_cameras = {k: v for k, v in good.items() if k != "cameras"}
    # Every problem of declaration (types, ranges, required) and values is reported at once; the rig
    # file and the weights are checked once the values are valid.
    cases = {
        "parameters": (
            {
                **no_cameras,
                "sync_slop": 1,
                "min_views": 0,
                "image_transport": "theora",
                "model": "huge_vol",
                "weights": str(tmp_path / "nope.pt"),
                "num_threads": -1,
            },
            [
                "cameras is required",
                "sync_slop: wrong type",
                "(write e.g. 1.0, not 1)",
                "min_views:",
                "num_threads:",
                "out of range",
                "image_transport must be one of",
                "unknown preset 'huge_vol'",
                "weights file not found",
            ],
        ),
        "rig_lacks_camera": ({**good, "cameras": ["cam0", "cam9"]}, ["has no camera(s) ['cam9']"]),
        "weights_mismatch": (
            {**good, "weights": str(_mismatched_weights(tmp_path / "alg.pt"))},
            ["do not match the model", "preset 'tiny_vol_softmax'", "saved from preset 'tiny_alg'"],
        ),
    }
    procs = {}
    for key, (params, _) in cases.items():
        d = tmp_path / key
        d.mkdir()
        procs[key] = spawn_ros_process(node_args(d, params), name=f"node_{key}", env=NODE_ENV)
    for key, proc in procs.items():
        rc = proc.wait(timeout=180)
        out = proc.read_output()
        assert rc == 2, f"{key}: exit status {rc}\n{out[-3000:]}"
        for needle in cases[key][1]:
            assert needle in out, f"{key}: {needle!r} missing from the output\n{out[-3000:]}"
        # Nothing was started: no synchroniser, no calibration, no traceback.
        assert "not started" in out and "synchronising" not in out and "calibration ok" not in out
        assert "Traceback" not in out


# -- files shipped with the package -------------------------------------------------------------------


def test_default_params_file_matches_declared_parameters():
    from rclpy.parameter import Parameter

    from learnable_triangulation.node import PARAMETERS

    doc = yaml.safe_load(DEFAULT_PARAMS.read_text())
    params = doc["/**"]["ros__parameters"]
    declared = {p.name: p for p in PARAMETERS}
    assert set(params) == set(declared)
    for name, value in params.items():
        default = declared[name].default
        if isinstance(default, Parameter.Type):
            assert isinstance(value, list) and all(isinstance(v, str) for v in value)
        else:
            assert type(value) is type(default), name
            if name != "cameras":
                assert value == default, f"{name}: file {value!r} vs declared default {default!r}"


def test_launch_file_compiles_and_names_the_node(tmp_path):
    launch = PKG / "launch" / "triangulation.launch.py"
    py_compile.compile(str(launch), cfile=str(tmp_path / "launch.pyc"), doraise=True)
    text = launch.read_text()
    assert "def generate_launch_description" in text
    assert 'executable="triangulation_node"' in text and 'package="learnable_triangulation"' in text
    assert "triangulation_node.yaml" in text and "rviz2" in text


def test_rviz_config_shows_markers_and_poses_in_world():
    doc = yaml.safe_load((PKG / "rviz" / "triangulation.rviz").read_text())
    manager = doc["Visualization Manager"]
    assert manager["Global Options"]["Fixed Frame"] == "world"
    displays = {d["Class"]: d for d in manager["Displays"]}
    assert displays["rviz_default_plugins/MarkerArray"]["Topic"]["Value"] == f"{NODE}/markers"
    assert displays["rviz_default_plugins/PoseArray"]["Topic"]["Value"] == f"{NODE}/poses"
    assert all(d.get("Enabled", True) for d in displays.values())
