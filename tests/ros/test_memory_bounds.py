"""The node's memory is bounded by design (issue 11): each cache's bound, tested.

- calibrations: one per configured camera; a new camera_info replaces the old Camera and its
  undistortion maps (the largest per-camera cache), which are freed;
- stamp histories, rate and latency windows: fixed-length deques (tests/ros/test_node_state.py);
- synchroniser queues: ``sync_queue_size`` per camera (tests/ros/test_time_sync.py); the
  hand-over to the worker: one set (``LatestSlot``, below);
- freed image buffers: given back to the system after input that changed shape (``heap``): the
  real ``malloc_trim`` on a heap fragmented as varied image sizes fragment it.

The resident-memory figure under a whole fuzz-like run is ``bench_memory``'s (README, Benchmarks).
"""

from __future__ import annotations

import gc
import math
import os
import subprocess
import sys
import textwrap
import weakref
from pathlib import Path

import numpy as np
import pytest

from learnable_triangulation import node_state as ns
from learnable_triangulation.calibration import CalibrationTracker, Extrinsics
from learnable_triangulation.conversions import camera_to_camera_info
from learnable_triangulation.heap import HeapTrimmer

from .test_node import ring_cameras


class _Log:
    """Enough of an rclpy logger for the tracker."""

    def __init__(self):
        self.lines: list[str] = []

    def get_child(self, _name):
        return self

    def info(self, msg, **_kw):
        self.lines.append(msg)

    warning = error = info


def test_a_new_calibration_replaces_the_old_camera_and_frees_its_maps():
    cam = ring_cameras(["a"])[0]
    monitor = ns.CameraMonitor(["a"], timeout=1.0)
    extrinsics = {"a": Extrinsics(np.array(cam.R), np.array(cam.t), "m", "rig_file")}
    tracker = CalibrationTracker(ns.NodeSettings(cameras=("a",)), "mm", monitor, extrinsics, _Log())
    earlier = []
    for k in range(30):  # 30 sizes and distortions, as a fuzzer cycles them
        size = (64 + 32 * k, 48 + 24 * k)
        variant = cam.resized(*size).replace(distortion_model="plumb_bob", dist=[-0.01 * (k % 5), 0, 0, 0, 0])
        tracker.on_camera_info("a", camera_to_camera_info(variant))
        current = monitor.calibration("a")
        assert (current.width, current.height) == size
        current.undistortion_maps()  # built and cached on the Camera
        earlier.append(weakref.ref(current))
    gc.collect()
    assert [r() is not None for r in earlier] == [False] * 29 + [True]  # only the current one lives
    assert len(tracker._infos) == 1 and len(tracker._info_keys) == 1


def test_trimmer_trims_while_input_changes_and_once_after_it_settles():
    calls = []
    trimmer = HeapTrimmer(min_interval_s=1.0, trim=lambda: calls.append(1) or 1)

    def run(start, stop, key_of):
        """Sets every 0.1 s from ``start`` to ``stop``; the times it trimmed."""
        trimmed = []
        for k, t in enumerate(np.arange(start, stop, 0.1)):
            t = round(float(t), 3)
            trimmer.note(key_of(k), now=t)
            if trimmer.maybe_trim(now=t):
                trimmed.append(t)
        return trimmed

    normal = ("ok", (480, 272, 3))
    # The first set is a change: trimmed at once, and once more a second later (steady by then).
    assert run(0.0, 5.0, lambda k: normal) == [0.0, 1.0]
    sizes = [(48, 64, 3), (1088, 1920, 3), (240, 320, 3)]
    changing = run(5.0, 8.0, lambda k: ("ok", sizes[k % 3]))  # every set differs: at most 1 Hz
    assert changing == [5.0, 6.0, 7.0], changing
    # Back to normal at 8.0: one trim at the change's next second, one after a steady second.
    assert run(8.0, 20.0, lambda k: normal) == [8.0, 9.0], trimmer.trims
    assert len(calls) == trimmer.trims == 7


FRAGMENT = textwrap.dedent(
    """
    import json, sys
    from learnable_triangulation.heap import HeapTrimmer

    def rss_mb():
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("RssAnon:"):
                    return int(line.split()[1]) / 1024.0

    trim = sys.argv[1] == "trim"
    start = rss_mb()
    big = b"x" * (24 << 20)  # freed: glibc raises its mmap threshold to 24 MB
    del big
    keep, frames = [], []
    for k in range(60):  # image buffers of many sizes, small long-lived objects between them
        frames.append(b"x" * ((1 + k % 7) << 20))
        keep.append(b"k" * 2000)
    del frames
    held = rss_mb()
    trimmer = HeapTrimmer()
    assert trimmer.available
    trimmer.note("other sizes")
    if trim:
        assert trimmer.maybe_trim(now=0.0)
    print(json.dumps(dict(start=start, held=held, after=rss_mb())))
    """
)


@pytest.mark.skipif(not HeapTrimmer().available, reason="needs glibc's malloc_trim")
def test_malloc_trim_returns_the_freed_image_buffers():
    import json

    def run(mode):
        out = subprocess.run(
            [sys.executable, "-c", FRAGMENT, mode], capture_output=True, text=True, check=True, timeout=120
        )
        return json.loads(out.stdout)

    kept = run("keep")
    trimmed = run("trim")
    # Without trimming part of the freed buffers stays resident (~35 MB of 240: the case exists);
    # trimmed, it goes back.
    assert kept["after"] - kept["start"] > 20.0, kept
    assert trimmed["held"] - trimmed["start"] > 20.0, trimmed
    assert trimmed["after"] - trimmed["start"] < 5.0, trimmed


# -- the benchmark's own checks -------------------------------------------------------------------


def _skeleton(positions, valid, confidences=None, errors=(1.5,)):
    from geometry_msgs.msg import Point

    from lt_msgs.msg import CameraContribution, Skeleton3D

    msg = Skeleton3D()
    msg.positions = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in positions]
    msg.valid = list(valid)
    msg.confidences = [0.5] * len(valid) if confidences is None else list(confidences)
    msg.cameras = [
        CameraContribution(name=f"c{i}", used=True, mean_reprojection_error=e) for i, e in enumerate(errors)
    ]
    return msg


def test_bench_memory_names_every_absurd_figure():
    from learnable_triangulation.tools.bench_memory import absurd_figures, capture_box

    box = capture_box(ring_cameras(["a", "b", "c"]))  # centres within 3 m of the origin, + 10 m
    nan = [math.nan] * 3
    assert absurd_figures(_skeleton([[0, 0, 1], nan], [True, False]), box) == []
    cases = {
        "joint 0 valid at [83.0, 0.0, 1.0] m": _skeleton([[83, 0, 1]], [True]),
        "joint 0 valid at [nan, 0.0, 1.0] m": _skeleton([[math.nan, 0, 1]], [True]),
        "joint 0 invalid but at [0.0, 0.0, 1.0]": _skeleton([[0, 0, 1]], [False]),
        "confidence nan": _skeleton([[0, 0, 1]], [True], confidences=[math.nan]),
        "confidence 1.5": _skeleton([[0, 0, 1]], [True], confidences=[1.5]),
        "camera c0 reprojection error 3e+28": _skeleton([[0, 0, 1]], [True], errors=[3e28]),
        "camera c0 reprojection error nan": _skeleton([[0, 0, 1]], [True], errors=[math.nan]),
    }
    for expected, msg in cases.items():
        assert absurd_figures(msg, box) == [expected]
    # No valid joint: an unused figure may be NaN.
    assert absurd_figures(_skeleton([nan], [False], errors=[math.nan]), box) == []


def test_bench_memory_runs_through_the_node(tmp_path, ros_test_env):
    """A short run of the benchmark (its real path: the node's process, DDS, varied input)."""
    import json

    out = tmp_path / "bench"
    args = ["--out", str(out), "--transport", "compressed", "--warmup", "6", "--cycle", "3", "--settle", "5"]
    args += ["--rounds", "2", "--window", "3", "--domain-id", ros_test_env["ROS_DOMAIN_ID"]]  # its own domain
    result = subprocess.run(
        [sys.executable, "-m", "learnable_triangulation.tools.bench_memory", *args],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    summary = json.loads(next(out.iterdir()).joinpath("summary.json").read_text())
    (run,) = summary["passes"]
    assert run["transport"] == "compressed" and run["images_published"]["cycle"] > 0, run
    assert run["images_published"]["cycle2"] > 0 and len(run["rss_after_each_round_mb"]) == 2, run
    assert run["skeletons"]["settle"] >= 1 and run["skeletons"]["settle2"] >= 1, run  # they resume
    assert run["skeletons_with_absurd_figures"] == 0, run["absurd_examples"]
    assert run["rss_after_mb"] > 100.0 and run["ratio_after_to_warmup"] > 0.5, run
    assert "Traceback" not in Path(run["node_log"]).read_text()
