"""lt_core.calibration on rendered boards in known cameras: intrinsics, outliers, coverage, rigs."""

import numpy as np
import pytest

from lt_core.calibration import Board, CalibrationError, calibrate_board_extrinsics, calibrate_intrinsics
from lt_core.calibration.bundle import FREE_DISTORTION
from lt_core.calibration.extrinsics import FLOOR_FROM_BOARD
from lt_core.calibration.rig import rotation_angle_deg, stable_rotation
from lt_core.calibration.sources import CameraDetections
from lt_core.calibration.synthetic import (
    floor_board_poses,
    intrinsic_board_poses,
    render_board,
    rig_errors,
    rig_views,
    simulate_views,
)
from lt_core.camera import Camera
from lt_core.synth.rigs import random_lens, random_rig

CHECKER = Board("checkerboard", 9, 6, 0.03)
CHARUCO = Board("charuco", 8, 6, 0.03, 0.0225, "DICT_4X4_50")


def _lens(seed, size=(640, 480)):
    rng = np.random.default_rng(seed)
    return random_lens(rng, size, focal_px=0.85 * size[0], name=f"lens{seed}").replace(unit="m"), rng


@pytest.mark.parametrize("board", [CHECKER, CHARUCO], ids=["checkerboard", "charuco"])
def test_intrinsics_recover_a_distorted_lens(board):
    cam, rng = _lens(3)
    assert np.abs(cam.dist[:2]).max() > 0.02  # a real lens distortion to recover
    det = simulate_views(cam, board, intrinsic_board_poses(cam, board, 12, rng), rng)
    result = calibrate_intrinsics(det, board)
    got = result.camera
    assert abs(got.fx / cam.fx - 1) < 0.005 and abs(got.fy / cam.fy - 1) < 0.005
    assert abs(got.cx - cam.cx) < 3.0 and abs(got.cy - cam.cy) < 3.0
    assert result.rms_px < 0.3 and result.verdict.level in ("ok", "warn")
    assert not result.dropped and len(result.views) == 12


def test_a_bad_view_is_dropped_and_named():
    cam, rng = _lens(4)
    det = simulate_views(cam, CHECKER, intrinsic_board_poses(cam, CHECKER, 10, rng), rng)
    bad = det.detections[5]
    shaken = bad.points + np.random.default_rng(1).normal(0, 3.0, bad.points.shape)
    det.detections[5] = type(bad)(ids=bad.ids, points=shaken)
    result = calibrate_intrinsics(det, CHECKER)
    assert [d.label for d in result.dropped] == [det.labels[5]]
    assert result.dropped[0].rms_px > result.dropped[0].threshold_px >= 1.0
    assert det.labels[5] not in [v.label for v in result.views]
    assert abs(result.camera.fx / cam.fx - 1) < 0.005


def test_coverage_warning_names_the_regions_never_covered():
    cam, rng = _lens(5)
    poses = intrinsic_board_poses(cam, CHECKER, 40, rng)
    # Keep only views whose board stays in the middle of the image.
    central = []
    for R, t in poses:
        uv = cam.project(CHECKER.object_points() @ R.T + t)
        if uv[:, 0].min() > 0.25 * cam.width and uv[:, 0].max() < 0.75 * cam.width:
            central.append((R, t))
    assert len(central) >= 3
    det = simulate_views(cam, CHECKER, central[:6], rng)
    result = calibrate_intrinsics(det, CHECKER, model="k1k2")
    missed = result.coverage.uncovered
    assert {"top-left corner", "top-right corner", "bottom-left corner", "bottom-right corner"} <= set(missed)
    assert "centre" not in missed
    assert result.verdict.level != "ok"
    assert any(
        "never covered the image corners" in r and "top-left corner" in r for r in result.verdict.reasons
    )


def test_distortion_models_fix_the_terms_they_leave_out():
    cam, rng = _lens(6)
    det = simulate_views(cam, CHECKER, intrinsic_board_poses(cam, CHECKER, 8, rng), rng)
    k1k2 = calibrate_intrinsics(det, CHECKER, model="k1k2").camera
    assert k1k2.distortion_model == "plumb_bob" and np.all(k1k2.dist[2:] == 0)
    pinhole = calibrate_intrinsics(det, CHECKER, model="none").camera
    assert pinhole.distortion_model == "none"
    assert set(FREE_DISTORTION) >= {"plumb_bob", "k1k2p1p2", "k1k2", "k1", "none"}


def test_stable_rotation_reads_back_from_rodrigues():
    import cv2

    rng = np.random.default_rng(0)
    exact = 0
    for _ in range(200):
        R = cv2.Rodrigues(rng.normal(size=3))[0]
        S = stable_rotation(R)
        back = cv2.Rodrigues(cv2.Rodrigues(S)[0])[0]
        assert np.abs(S - R).max() < 1e-13 and np.abs(back - S).max() < 1e-14
        exact += np.array_equal(back, S)
    assert exact > 100


def _rig(n, seed, size=(800, 600)):
    rng = np.random.default_rng(seed)
    rig = random_rig(
        n,
        rng,
        image_size=size,
        center=(0, 0, 800),
        distance_mm=(1800, 2600),
        height_mm=(1600, 2400),
        half_view_mm=(900, 1200),
    )
    return [c.with_unit("m") for c in rig.cameras], rng


def test_board_rig_of_three_cameras_rendered(tmp_path):
    cams, rng = _rig(3, 11)
    board = Board("checkerboard", 9, 6, 0.08)
    poses = floor_board_poses(board, 12, rng)
    dets = rig_views(cams, board, poses, rng)
    result = calibrate_board_extrinsics(dets, board, cams)
    errs = rig_errors(cams, result, poses)
    assert errs["rot_deg"] < 0.1 and errs["centre_mm"] < 5.0
    assert all(r.rms_px < 0.5 and r.verdict.level == "ok" for r in result.reports)
    assert all(0.01 < r.rms_mrad < 1.0 for r in result.reports)
    # Given intrinsics are kept exactly.
    for got, true in zip(result.cameras, cams):
        assert np.array_equal(got.K, true.K) and np.array_equal(got.dist, true.dist)
    # The rig TOML reads back to these cameras: all exact but the rotations (stored as Rodrigues
    # vectors), which are within round-off.
    from lt_core.camera import load_toml_rig, save_toml_rig

    save_toml_rig(result.cameras, tmp_path / "rig.toml")
    for back, cam in zip(load_toml_rig(tmp_path / "rig.toml"), result.cameras):
        assert back.replace(R=cam.R) == cam and np.abs(back.R - cam.R).max() < 1e-14


def test_board_rig_charuco_partial_views():
    cams, rng = _rig(4, 12)
    board = Board("charuco", 7, 5, 0.12, 0.09, "DICT_4X4_50")
    poses = floor_board_poses(board, 12, rng, spread=(0.6, 0.6, 0.3))
    dets = rig_views(cams, board, poses, rng, min_share=0.4)
    result = calibrate_board_extrinsics(dets, board, cams)
    errs = rig_errors(cams, result, poses)
    assert errs["rot_deg"] < 0.3 and errs["centre_mm"] < 10.0


def _point_rig_detections(cams, board, poses, rng, noise_px):
    """Detections straight from projection plus Gaussian noise (no rendering): fast, exact truth."""
    from lt_core.calibration.boards import Detection
    from lt_core.calibration.synthetic import corners_in_view, faces

    out = []
    for cam in cams:
        dets = []
        for R, t in poses:
            if faces(cam, R, t, 75) and corners_in_view(cam, board, R, t).all():
                uv = cam.project(board.object_points() @ R.T + t)
                dets.append(Detection(np.arange(len(uv)), uv + rng.normal(0, noise_px, uv.shape)))
            else:
                dets.append(None)
        labels = [f"frame{k:03d}" for k in range(len(poses))]
        out.append(CameraDetections(cam.name, (cam.width, cam.height), list(range(len(poses))), labels, dets))
    return out


@pytest.mark.parametrize("n", [3, 8])
def test_board_rig_of_three_to_eight_cameras(n):
    cams, rng = _rig(n, 20 + n, size=(1024, 768))
    board = Board("checkerboard", 9, 6, 0.08)
    poses = floor_board_poses(board, 20, rng)
    dets = _point_rig_detections(cams, board, poses, rng, noise_px=0.1)
    result = calibrate_board_extrinsics(dets, board, cams)
    errs = rig_errors(cams, result, poses)
    assert errs["rot_deg"] < 0.1 and errs["centre_mm"] < 5.0
    assert errs["rel_rot_deg"] < 0.1 and errs["rel_centre_mm"] < 5.0


def test_floor_world_is_z_up_on_the_board():
    cams, rng = _rig(3, 31, size=(1024, 768))
    board = Board("checkerboard", 9, 6, 0.08)
    poses = floor_board_poses(board, 15, rng, max_tilt_deg=20)
    dets = _point_rig_detections(cams, board, poses, rng, noise_px=0.05)
    result = calibrate_board_extrinsics(dets, board, cams, floor=True)
    f0 = int(result.origin.removeprefix("frame"))
    R_b, t_b = poses[f0]
    for true, got in zip(cams, result.cameras):
        # world = F^T board, board -> old world (R_b, t_b): x_cam = R R_b F X + (R t_b + t).
        R_expected = true.R @ R_b @ FLOOR_FROM_BOARD
        t_expected = true.R @ t_b + true.t
        assert rotation_angle_deg(R_expected, got.R) < 0.05
        assert np.linalg.norm(got.t - t_expected) < 3e-3
        assert got.center[2] > 0.3  # above the floor the board lay on
    assert "floor" in result.world and not result.verdict.reasons


def test_intrinsics_estimated_with_the_rig():
    cams, rng = _rig(3, 41, size=(800, 600))
    board = Board("checkerboard", 9, 6, 0.08)
    # Close boards, so that the frames constrain the lenses.
    poses = floor_board_poses(board, 25, rng, centre=(0, 0, 1.1), spread=(0.5, 0.5, 0.3), max_tilt_deg=40)
    dets = _point_rig_detections(cams, board, poses, rng, noise_px=0.1)
    result = calibrate_board_extrinsics(dets, board, None, model="k1k2")
    for true, got in zip(cams, result.cameras):
        assert abs(got.fx / true.fx - 1) < 0.03
    assert "estimated" in result.intrinsics_source


def test_ambiguous_checkerboard_refused_for_extrinsics():
    cams, rng = _rig(2, 50)
    board = Board("checkerboard", 8, 6, 0.08)  # 8 + 6 even: looks the same turned by 180 degrees
    assert board.orientation_ambiguous
    dets = _point_rig_detections(cams, board, floor_board_poses(board, 4, rng), rng, 0.1)
    with pytest.raises(CalibrationError, match="180 degrees"):
        calibrate_board_extrinsics(dets, board, cams)


def test_checkerboard_corner_order_is_the_same_in_every_view():
    """Corner 0 is the same physical corner whatever the camera's roll (up to 180 degrees)."""
    cam = Camera(name="c", K=[[700, 0, 319.5], [0, 700, 239.5], [0, 0, 1]], width=640, height=480, unit="m")
    board = Board("checkerboard", 7, 4, 0.04)
    import cv2

    rng = np.random.default_rng(0)
    centre = board.outline.mean(axis=0)
    for roll in (0, 60, 120, 179, 200, 300):
        R = cv2.Rodrigues(np.array([0.2, -0.1, np.radians(roll)]))[0]
        t = np.array([0, 0, 0.8]) - R @ centre
        det = board.detect(render_board(cam, board, R, t, rng=rng))
        truth = cam.project(board.object_points() @ R.T + t)
        assert det is not None
        assert np.abs(det.points - truth).max() < 0.5, roll
