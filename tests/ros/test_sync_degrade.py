"""Synchronisation degrades, never stops (issue 11): the installed node in its own process, real
DDS, this test process publishing four cameras (test_node's harness) and listening to the outputs.

- One camera's stamps 60 ms off the others' (three times the 20 ms slop, less than
  camera_timeout): no set could include it, so after the grace it is left out, named stale in the
  diagnostics, and the other three keep producing skeletons; once its stamps fit again it is taken
  back.
- One camera's stamps negative, unnormalised or zero: its images are dropped before
  synchronisation, warned of (throttled) and counted; the others go on.

Timeouts are upper bounds for failure only.
"""

from __future__ import annotations

import itertools

import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus
from std_msgs.msg import Header

from .test_node import (
    MISSING,
    OK,
    STALE,
    START_TIMEOUT,
    Harness,
    assert_alive,
    base_params,
    camera_states,
    ring_cameras,
    start_node,
    values,
)

NAMES = ["cam0", "cam1", "cam2", "cam3"]


@pytest.fixture
def h(ros_node, wait_for):
    """Four cameras published at 10 Hz and the node's outputs recorded (test_node's ``Harness``)."""
    harness = Harness(ros_node, ring_cameras(NAMES), wait_for)
    yield harness
    harness.close()


def _all_used(s) -> bool:
    return all(c.used and c.state == OK for c in s.cameras)


def _without_cam3(state: int):
    def pred(s) -> bool:
        return camera_states(s)["cam3"] == state and [c.used for c in s.cameras] == [True, True, True, False]

    return pred


def test_late_camera_is_left_out_and_taken_back(tmp_path, spawn_ros_process, h):
    proc = start_node(spawn_ros_process, tmp_path, base_params(tmp_path, h.cameras))
    h.wait_outputs(1, timeout=START_TIMEOUT, pred=_all_used)

    # 1. cam3 60 ms late: stale after the grace, the others go on without it.
    h.offset_ns["cam3"] = 60_000_000
    n = h.count(h.skeletons)
    h.wait_outputs(3, after=n, pred=_without_cam3(STALE))
    st = h.wait_status("camera cam3", lambda st: values(st)["state"] == "stale")
    assert st.level == DiagnosticStatus.WARN
    assert "stamps +60 ms off the other cameras' (slop 20 ms): left out of synchronisation" in st.message
    h.wait_status(
        "synchronization",
        lambda st: values(st)["live_cameras"] == "cam0,cam1,cam2" and st.level == DiagnosticStatus.OK,
    )
    for name in NAMES[:3]:
        assert values(h.status(f"camera {name}"))["state"] == "ok"
    assert "synchronising ['cam0', 'cam1', 'cam2']: without cam3 (stale: stamps +60 ms" in proc.read_output()
    n = h.count(h.skeletons)
    h.wait_outputs(3, after=n, pred=_without_cam3(STALE))  # and they keep coming

    # 2. cam3 back in time: taken back, sets of four cameras again.
    h.offset_ns["cam3"] = 0
    n = h.count(h.skeletons)
    h.wait_outputs(2, after=n, pred=_all_used)
    h.wait_status("synchronization", lambda st: values(st)["live_cameras"] == "cam0,cam1,cam2,cam3")
    h.wait_status("camera cam3", lambda st: values(st)["state"] == "ok" and st.level == DiagnosticStatus.OK)
    assert "synchronising ['cam0', 'cam1', 'cam2', 'cam3']: cam3 back" in proc.read_output()
    assert int(values(h.status("pipeline"))["frame_errors"]) == 0
    assert_alive(proc)


def test_bad_stamps_are_dropped_warned_and_counted(tmp_path, spawn_ros_process, h):
    proc = start_node(spawn_ros_process, tmp_path, base_params(tmp_path, h.cameras))
    h.wait_outputs(1, timeout=START_TIMEOUT, pred=_all_used)
    good_image = h.make_image["cam3"]
    # Negative, unnormalised (nanosec >= 10^9) and zero stamps, in turn.
    bad_stamps = itertools.cycle([(-3, 0), (5, 1_500_000_000), (0, 0)])
    frames = itertools.count()
    every_image_bad = [True]  # False: every other image keeps its true stamp

    def bad_image(header: Header):
        if next(frames) % 2 == 0 and not every_image_bad[0]:
            return good_image(header)
        sec, nanosec = next(bad_stamps)
        return good_image(Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=header.frame_id))

    # 1. Every cam3 image has a bad stamp: dropped, cam3 missing, the others go on.
    h.make_image["cam3"] = bad_image
    n = h.count(h.skeletons)
    h.wait_outputs(3, after=n, pred=_without_cam3(MISSING))
    st = h.wait_status(
        "camera cam3", lambda st: values(st)["state"] == "missing" and int(values(st)["bad_stamps"]) >= 10
    )
    assert st.level == DiagnosticStatus.ERROR and "dropped for their stamps" in st.message, st.message
    h.wait_status("synchronization", lambda st: values(st)["live_cameras"] == "cam0,cam1,cam2")
    # Dropped before synchronisation: no time jump, no tracking reset for it, no frame error.
    assert values(h.status("synchronization"))["time_jumps"] == "0"
    assert int(values(h.status("pipeline"))["frame_errors"]) == 0
    log = proc.read_output()
    warned = log.count("camera cam3: image dropped before synchronisation: ")
    assert warned >= 1 and "negative stamp (sec -3)" in log, log[-3000:]
    # Throttled: far fewer warnings than dropped images (10 a second).
    dropped = int(values(h.status("camera cam3"))["bad_stamps"])
    assert warned <= 1 + dropped // 10, (warned, dropped)

    # 2. Every other image bad: cam3 is synchronised (sets at its good frames) and warned of.
    every_image_bad[0] = False
    n = h.count(h.skeletons)
    h.wait_outputs(2, after=n, pred=_all_used)
    st = h.wait_status(
        "camera cam3", lambda st: values(st)["state"] == "ok" and st.level == DiagnosticStatus.WARN
    )
    assert "some images dropped for their stamps" in st.message, st.message

    # 3. Good stamps again: ok without a warning once the last bad one is camera_timeout old.
    h.make_image["cam3"] = good_image
    h.wait_status("camera cam3", lambda st: values(st)["state"] == "ok" and st.level == DiagnosticStatus.OK)
    n = h.count(h.skeletons)
    h.wait_outputs(2, after=n, pred=_all_used)
    assert values(h.status("synchronization"))["time_jumps"] == "0"
    assert_alive(proc)
