"""Qualisys .qca.txt calibration reader, checked against Pose2Sim's TOML conversion (vendored)."""

from __future__ import annotations

import numpy as np
import pytest

from lt_core.camera import CalibrationFileError, load_qualisys_calibration, load_rig, load_toml_rig
from lt_core.datasets.pose2sim import demo_trial

CALIB = demo_trial("static")


def _world_points(n=2000, seed=0):
    # The capture volume around the origin (m): the person stands within about 1 m of it.
    return np.random.default_rng(seed).uniform([-1.5, -1.5, 0.0], [1.5, 1.5, 2.0], (n, 3))


def test_reads_four_cameras_named_by_serial():
    cams = load_qualisys_calibration(CALIB.calibration_qca)
    assert [c.name for c in cams] == ["cam_01", "cam_02", "cam_03", "cam_04"]
    for c in cams:
        assert (c.width, c.height) == (1088, 1920)
        assert c.unit == "mm"
        assert c.distortion_model == "plumb_bob"
    # cam_01: focalLengthU 107599.671875 / 64, centerPointU 34110.316406 / 64, centre in mm.
    assert cams[0].fx == pytest.approx(107599.671875 / 64)
    assert cams[0].cx == pytest.approx(34110.316406 / 64)
    np.testing.assert_allclose(cams[0].center, [1460.2323709212087, -1909.1590482454608, 1896.5058524092062])


@pytest.mark.parametrize("unit", ["m", "mm"])
def test_projection_matches_pose2sim_toml(unit):
    qca = load_qualisys_calibration(CALIB.calibration_qca, unit=unit)
    toml = load_toml_rig(CALIB.calibration_toml, unit="m")
    X = _world_points() * (1000.0 if unit == "mm" else 1.0)
    for a, b in zip(qca, toml, strict=True):
        b = b.with_unit(unit)
        assert a.name == b.name and a.image_size == b.image_size
        uv_b = b.project(X)
        inside = (uv_b >= 0).all(-1) & (uv_b[:, 0] < b.width) & (uv_b[:, 1] < b.height)
        assert inside.sum() > 300  # the comparison covers the image, not a corner of it
        err = np.linalg.norm(a.project(X)[inside] - uv_b[inside], axis=-1)
        assert err.max() < 0.5  # the requirement; measured: ~1e-12 px
        assert err.max() < 1e-6
        np.testing.assert_allclose(a.center, b.center, atol=1e-9 * (1000 if unit == "mm" else 1))


def test_load_rig_dispatches_qca_by_name():
    cams = load_rig(CALIB.calibration_qca, unit="m")
    assert len(cams) == 4 and cams[0].unit == "m"


def test_raw_distortion_option_keeps_coefficients():
    raw = load_qualisys_calibration(CALIB.calibration_qca, pose2sim_distortion=False)
    p2s = load_qualisys_calibration(CALIB.calibration_qca)
    assert raw[0].dist[0] == pytest.approx(-0.046183)
    np.testing.assert_allclose(raw[0].dist, p2s[0].dist * 64)
    np.testing.assert_array_equal(raw[0].K, p2s[0].K)


_CAMERA = """<camera active="1" model="{model}" serial="{serial}" viewrotation="{rot}">
  <fov_video bottom="479" left="{left}" right="639" top="0"/>
  <transform r11="1" r12="0" r13="0" r21="0" r22="1" r23="0" r31="0" r32="0" r33="1" x="0" y="0" z="3000"/>
  <intrinsic centerPointU="20480" centerPointV="15360" focalLengthU="64000" focalLengthV="64000"
    radialDistortion1="0" radialDistortion2="0" radialDistortion3="0" skew="0"
    tangentalDistortion1="0" tangentalDistortion2="0"/>
</camera>"""


def _qca(tmp_path, *cameras, name="rig.qca.txt"):
    path = tmp_path / name
    path.write_text(f"<calibration><cameras>{''.join(cameras)}</cameras></calibration>")
    return path


def _cam(serial="cam_1", model="none", rot="0", left="0"):
    return _CAMERA.format(serial=serial, model=model, rot=rot, left=left)


def test_natural_order_window_offset_and_axes(tmp_path):
    path = _qca(tmp_path, _cam("cam_10"), _cam("cam_2", left="40"), _cam("cam_1", model="Miqus M3"))
    cams = load_qualisys_calibration(path)
    assert [c.name for c in cams] == ["cam_2", "cam_10"]  # natural order; marker camera left out
    assert cams[0].width == 600 and cams[0].cx == pytest.approx(320 - 40)
    assert len(load_qualisys_calibration(path, video_only=False)) == 3
    # Identity transform at z = 3 m: the Qualisys camera looks along -z, so the origin is in front.
    cam = cams[1]
    assert cam.depth(np.zeros(3)) == pytest.approx(3000.0)
    np.testing.assert_allclose(cam.project(np.zeros(3)), [cam.cx, cam.cy])


@pytest.mark.parametrize(
    "content, message",
    [
        ("<calibration><cameras>", "bad XML"),
        ("<other/>", "<calibration>"),
        ("<calibration><cameras></cameras></calibration>", "no <cameras><camera>"),
    ],
)
def test_bad_files(tmp_path, content, message):
    path = tmp_path / "bad.qca.txt"
    path.write_text(content)
    with pytest.raises(CalibrationFileError, match=message):
        load_qualisys_calibration(path)


def test_bad_cameras(tmp_path):
    with pytest.raises(CalibrationFileError, match="viewrotation"):
        load_qualisys_calibration(_qca(tmp_path, _cam(rot="90")))
    with pytest.raises(CalibrationFileError, match="focalLengthU"):
        load_qualisys_calibration(_qca(tmp_path, _cam().replace('focalLengthU="64000"', "")))
    with pytest.raises(CalibrationFileError, match="file not found"):
        load_qualisys_calibration(tmp_path / "missing.qca.txt")
