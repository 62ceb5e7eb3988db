"""lt-calibrate end to end on tiny rendered image sets: intrinsics, extrinsics, --force, bad input."""

import json

import cv2
import numpy as np
import pytest

from lt_core.calibration import Board
from lt_core.calibration.synthetic import floor_board_poses, intrinsic_board_poses, render_board
from lt_core.camera import load_opencv_yaml, load_rig, load_toml_rig, save_toml_rig
from lt_core.synth.rigs import random_lens, random_rig
from lt_core.tools.calibrate import main

BOARD = Board("checkerboard", 7, 4, 0.04)
BOARD_ARGS = ["--board-size", "7x4", "--square", "0.04"]


def _write_intrinsic_views(folder, cam, rng, n=8):
    folder.mkdir(parents=True, exist_ok=True)
    for k, (R, t) in enumerate(intrinsic_board_poses(cam, BOARD, n, rng)):
        cv2.imwrite(str(folder / f"view{k:02d}.png"), render_board(cam, BOARD, R, t, rng=rng))
    return folder


@pytest.fixture(scope="module")
def lenses():
    rng = np.random.default_rng(7)
    return [
        random_lens(rng, (320, 240), focal_px=280.0, name=f"cam{i}").replace(unit="m") for i in range(2)
    ], rng


def test_intrinsics_end_to_end_and_read_back(tmp_path, lenses, capsys):
    cams, rng = lenses
    sources = [f"{c.name}={_write_intrinsic_views(tmp_path / 'img' / c.name, c, rng)}" for c in cams]
    out = tmp_path / "out"
    rc = main(["intrinsics", *BOARD_ARGS, "--out", str(out), *sources])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "view00.png" in text and "RMS px" in text and "verdict:" in text
    rig = load_toml_rig(out / "intrinsics.toml")
    report = json.loads((out / "intrinsics_report.json").read_text())
    for cam, from_toml, entry in zip(cams, rig, report["cameras"]):
        from_yaml = load_opencv_yaml(out / f"{cam.name}.yaml", unit="m")
        assert from_yaml == from_toml  # both readers give the very same camera
        assert from_toml.name == cam.name and (from_toml.width, from_toml.height) == (320, 240)
        assert abs(from_toml.fx / cam.fx - 1) < 0.03  # tiny images: plumbing, not accuracy
        assert entry["fx"] == from_toml.fx and entry["verdict"]["level"] in ("ok", "warn")
    # The ROS YAML has the camera_calibration fields.
    import yaml

    doc = yaml.safe_load((out / "cam0.yaml").read_text())
    assert list(doc) == [
        "image_width",
        "image_height",
        "camera_name",
        "camera_matrix",
        "distortion_model",
        "distortion_coefficients",
        "rectification_matrix",
        "projection_matrix",
    ]

    # Nothing is overwritten without --force, and a refusal changes nothing.
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    rc = main(["intrinsics", *BOARD_ARGS, "--model", "k1k2", "--out", str(out), *sources])
    err = capsys.readouterr().err
    assert rc == 2 and "would overwrite" in err and "--force" in err and "Traceback" not in err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    rc = main(["intrinsics", *BOARD_ARGS, "--model", "k1k2", "--force", "--out", str(out), *sources])
    assert rc == 0
    assert load_toml_rig(out / "intrinsics.toml")[0].dist[2:].tolist() == [0.0, 0.0, 0.0]


def _rig_frames(tmp_path, n_cams=3, n_frames=8, seed=3):
    rng = np.random.default_rng(seed)
    rig = random_rig(
        n_cams,
        rng,
        image_size=(480, 360),
        center=(0, 0, 800),
        distance_mm=(1200, 1600),
        height_mm=(1300, 1700),
        half_view_mm=(500, 600),
    )
    cams = [c.with_unit("m") for c in rig.cameras]
    board = Board("checkerboard", 7, 4, 0.07)
    poses = floor_board_poses(board, n_frames, rng, spread=(0.15, 0.15, 0.1), max_tilt_deg=15)
    folders = []
    for cam in cams:
        folder = tmp_path / "ext" / cam.name
        folder.mkdir(parents=True)
        for k, (R, t) in enumerate(poses):
            cv2.imwrite(str(folder / f"f{k:03d}.png"), render_board(cam, board, R, t, rng=rng))
        folders.append(folder)
    return cams, board, poses, folders


def test_extrinsics_end_to_end(tmp_path, capsys):
    cams, board, poses, folders = _rig_frames(tmp_path)
    intr = tmp_path / "intrinsics.toml"
    save_toml_rig([c.with_pose(np.eye(3), np.zeros(3)) for c in cams], intr)
    out = tmp_path / "rig"
    sources = [f"{c.name}={f}" for c, f in zip(cams, folders)]
    args = ["extrinsics", "--method", "board", "--board-size", "7x4", "--square", "0.07"]
    rc = main([*args, "--intrinsics", str(intr), "--floor", "--out", str(out), *sources])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "mrad" in text and "world: board in frame" in text
    rig = load_rig(out / "rig.toml")
    assert [c.name for c in rig] == [c.name for c in cams] and rig[0].unit == "m"
    report = json.loads((out / "extrinsics_report.json").read_text())
    assert report["verdict"] in ("ok", "warn") and len(report["cameras"]) == 3
    for cam, got, entry in zip(cams, rig, report["cameras"]):
        assert np.array_equal(got.K, cam.K)  # the given intrinsics, kept
        assert load_opencv_yaml(out / f"{cam.name}.yaml", unit="m") == got.with_pose(np.eye(3), np.zeros(3))
        assert entry["rms_px"] < 0.5 and entry["rms_mrad"] < 1.5
        assert got.center[2] > 0.5  # --floor: Z up, the cameras above the board
    # What lt-bag from-video reads: the TOML as metres.
    assert load_rig(out / "rig.toml", unit="m") == rig
    png = out / "rig.png"
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"


def test_console_entry_point_is_declared():
    import tomllib
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    scripts = tomllib.loads((root / "core" / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts["lt-calibrate"] == "lt_core.tools.calibrate:main"
    setup = (root / "ros2_ws" / "src" / "learnable_triangulation" / "setup.py").read_text()
    assert "lt-calibrate = lt_core.tools.calibrate:main" in setup


def test_intrinsics_from_a_video(tmp_path, lenses, capsys):
    cams, rng = lenses
    cam = cams[0]
    path = tmp_path / "cam0.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (cam.width, cam.height))
    for R, t in intrinsic_board_poses(cam, BOARD, 8, rng):
        img = render_board(cam, BOARD, R, t, rng=rng)
        for _ in range(2):  # two frames per pose: --max-frames 8 takes every other one
            writer.write(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
    writer.release()
    out = tmp_path / "out"
    rc = main(["intrinsics", *BOARD_ARGS, "--max-frames", "8", "--out", str(out), str(path)])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "8 frame(s) of cam0.avi" in text and "cam0.avi#0" in text
    got = load_toml_rig(out / "intrinsics.toml")[0]
    assert got.name == "cam0" and abs(got.fx / cam.fx - 1) < 0.03
