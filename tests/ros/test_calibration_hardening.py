"""Calibrations and image sizes the node must not trust (issue 11): the installed node in its own
process, real DDS, this test process publishing the cameras (test_node's harness) and listening to
the outputs. The fuzzer's cases:

- camera_info with fx = fy = 1e30 was accepted ("calibration ok") and the skeletons carried
  reprojection errors of ~3e28 px: now the camera is bad_calibration, named for its focal length,
  left out, and everything published stays finite and in range;
- NaN in P and R cost a raw (unrectified) camera although neither describes its images: now the
  camera stays ok and used;
- one camera's decompression bomb (a PNG of a few hundred kB that decodes to 144 MB) or an
  image header far larger than its camera slowed every set: now such an image is not decoded,
  the camera is bad_calibration, the others go on.

Timeouts are upper bounds for failure only.
"""

from __future__ import annotations

import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from sensor_msgs.msg import CompressedImage, Image
from std_msgs.msg import Header

from learnable_triangulation.conversions import camera_to_camera_info, numpy_to_image

from .test_conversions import png_bomb
from .test_node import (
    BAD_CALIBRATION,
    OK,
    START_TIMEOUT,
    _info_with,
    assert_alive,
    base_params,
    camera_states,
    render,
    ring_cameras,
    start_node,
    values,
)

# Bounds of what the node may publish for this rig (cameras 3 m from the origin, 256 x 256 images):
# the core caps reprojection figures at the image diagonal (362 px); positions are in metres.
MAX_REPROJECTION_PX = 1e4
MAX_DISTANCE_M = 6.0
BOMB_SIDE = 12_000  # 144 megapixels, 144 MB decoded as grey


def _check_published(skeletons) -> None:
    """Every camera contribution and joint of every skeleton finite and in range (NaN where unused
    or where no joint is valid); some skeletons with valid joints."""
    assert any(any(s.valid) for s in skeletons), "random weights on a visible figure gave no valid joint"
    for s in skeletons:
        for c in s.cameras:
            error = c.mean_reprojection_error
            if c.used and any(s.valid):  # a mean over the valid joints
                assert math.isfinite(error) and 0.0 <= error < MAX_REPROJECTION_PX, (c.name, error)
            else:
                assert math.isnan(error), (c.name, c.used, error)
        for p, ok in zip(s.positions, s.valid):
            xyz = np.array([p.x, p.y, p.z])
            if ok:
                assert np.all(np.isfinite(xyz)) and np.linalg.norm(xyz) < MAX_DISTANCE_M, xyz
            else:
                assert np.all(np.isnan(xyz))
        assert all(math.isfinite(c) and 0.0 <= c <= 1.0 for c in s.confidences)


def _oversize_header(camera):
    """Raw images whose header says 12000 x 12000 (rgb8) while their data is one camera frame."""
    data = bytes(numpy_to_image(render(camera), "rgb8").data)

    def make(header: Header) -> Image:
        msg = Image(header=header, width=BOMB_SIDE, height=BOMB_SIDE, encoding="rgb8", step=3 * BOMB_SIDE)
        msg.data = data
        return msg

    return make


def test_implausible_intrinsics_unused_nan_fields_and_an_oversize_image(
    tmp_path, spawn_ros_process, harness_factory
):
    names = ["good0", "good1", "implausible", "nan_pr", "oversize"]
    cams = ring_cameras(names)
    by_name = {c.name: c for c in cams}
    proc = start_node(spawn_ros_process, tmp_path, base_params(tmp_path, cams))
    h = harness_factory(cams)
    # The fuzzer's camera: fx = fy = 1e30 in K, and in P to match.
    info = camera_to_camera_info(by_name["implausible"])
    k, p = list(info.k), list(info.p)
    k[0] = k[4] = p[0] = p[5] = 1e30
    h.info["implausible"] = _info_with(by_name["implausible"], k=k, p=p)
    # A raw camera (rectified: false) with garbage where only rectified images would look.
    h.info["nan_pr"] = _info_with(by_name["nan_pr"], p=[math.nan] * 12, r=[math.nan] * 9)
    h.make_image["oversize"] = _oversize_header(by_name["oversize"])

    expected = {**dict.fromkeys(names, OK), "implausible": BAD_CALIBRATION, "oversize": BAD_CALIBRATION}
    skeletons = h.wait_outputs(3, timeout=START_TIMEOUT, pred=lambda s: camera_states(s) == expected)
    for s in skeletons:
        assert {c.name: c.used for c in s.cameras} == {n: expected[n] == OK for n in names}

    st = h.wait_status("camera implausible", lambda st: values(st)["state"] == "bad_calibration")
    assert st.level == DiagnosticStatus.ERROR
    assert "info['k']: fx = 1e+30 px is implausible for a 256x256 image" in st.message, st.message
    st = h.wait_status("camera oversize", lambda st: values(st)["state"] == "bad_calibration")
    assert st.level == DiagnosticStatus.ERROR
    assert "image is 12000x12000 but camera_info says 256x256 (not decoded)" in st.message, st.message
    st = h.status("camera nan_pr")
    assert values(st)["state"] == "ok" and st.level == DiagnosticStatus.OK, st.message

    # The others keep going.
    n = h.count(h.skeletons)
    h.wait_outputs(3, after=n, pred=lambda s: camera_states(s) == expected)
    _check_published(h.snapshot(h.skeletons))
    assert int(values(h.status("pipeline"))["frame_errors"]) == 0
    log = proc.read_output()
    assert "camera implausible: bad calibration, camera excluded: invalid camera_info: info['k']: fx" in log
    assert "camera nan_pr: calibration ok" in log and "camera nan_pr: bad calibration" not in log
    assert "camera oversize: image is 12000x12000 but camera_info says 256x256 (not decoded)" in log
    assert_alive(proc)


def test_decompression_bomb_is_not_decoded(tmp_path, spawn_ros_process, harness_factory):
    names = ["good0", "good1", "good2", "bomb"]
    cams = ring_cameras(names)
    params = base_params(tmp_path, cams, image_transport="compressed")
    proc = start_node(spawn_ros_process, tmp_path, params)
    h = harness_factory(cams, transport="compressed")
    bomb = png_bomb(BOMB_SIDE, BOMB_SIDE)
    assert len(bomb) < 200_000  # for 144 MB of pixels

    def make_bomb(header: Header) -> CompressedImage:
        return CompressedImage(header=header, format="png", data=bomb)

    h.make_image["bomb"] = make_bomb
    expected = {"good0": OK, "good1": OK, "good2": OK, "bomb": BAD_CALIBRATION}
    skeletons = h.wait_outputs(3, timeout=START_TIMEOUT, pred=lambda s: camera_states(s) == expected)
    assert all([c.used for c in s.cameras] == [True, True, True, False] for s in skeletons)
    st = h.wait_status("camera bomb", lambda st: values(st)["state"] == "bad_calibration")
    assert st.level == DiagnosticStatus.ERROR
    assert "image is 12000x12000 but camera_info says 256x256 (not decoded)" in st.message, st.message
    assert int(values(st)["images_received"]) >= 1

    n = h.count(h.skeletons)
    h.wait_outputs(5, after=n, pred=lambda s: camera_states(s) == expected)
    _check_published(h.snapshot(h.skeletons))
    assert int(values(h.status("pipeline"))["frame_errors"]) == 0
    log = proc.read_output()
    warned = log.count("camera bomb: image is 12000x12000 but camera_info says 256x256 (not decoded)")
    received = int(values(h.status("camera bomb"))["images_received"])
    assert 1 <= warned <= 1 + received // 10, (warned, received)  # throttled, not once per image
    assert_alive(proc)
