"""lt-calibrate on bad input: a clear message (exit 2), never a traceback, nothing overwritten."""

import cv2
import numpy as np
import pytest

from lt_core.calibration import Board, CalibrationError, check_synchronised, parse_source
from lt_core.calibration.synthetic import floor_board_poses, render_board
from lt_core.synth.rigs import random_rig
from lt_core.tools.calibrate import main

BOARD_ARGS = ["--board-size", "7x4", "--square", "0.07"]
EXT = ["extrinsics", "--method", "board", *BOARD_ARGS]


def _run(argv, capsys):
    rc = main(argv)
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err + captured.out
    return rc, captured.err


def _noise_images(folder, n=4, size=(320, 240), seed=0):
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    for k in range(n):
        img = cv2.GaussianBlur((rng.random((size[1], size[0])) * 255).astype(np.uint8), (0, 0), 2)
        cv2.imwrite(str(folder / f"img{k:02d}.png"), img)
    return folder


def _sentinel(out):
    """An output the user already has: it must survive every refused run."""
    out.mkdir(parents=True, exist_ok=True)
    keep = out / "cam0.yaml"
    keep.write_text("mine\n")
    return keep


def test_no_board_found(tmp_path, capsys):
    folder = _noise_images(tmp_path / "cam0", n=2)
    out = tmp_path / "out"
    rc, err = _run(["intrinsics", *BOARD_ARGS, "--out", str(out), f"cam0={folder}"], capsys)
    assert rc == 2
    assert "cam0: no board found in any of its 2 frame(s)" in err and "INNER corners" in err
    assert not out.exists()  # nothing written


def test_no_board_found_keeps_existing_files_with_force(tmp_path, capsys):
    folder = _noise_images(tmp_path / "cam0", n=2)
    out = tmp_path / "out"
    keep = _sentinel(out)
    rc, err = _run(
        ["intrinsics", *BOARD_ARGS, "--detector", "classic", "--force", "--out", str(out), f"cam0={folder}"],
        capsys,
    )
    assert rc == 2 and "no board found" in err
    assert keep.read_text() == "mine\n"  # the failure came before any write


def test_existing_output_refused_before_any_work(tmp_path, capsys):
    folder = _noise_images(tmp_path / "cam0")
    out = tmp_path / "out"
    keep = _sentinel(out)
    rc, err = _run(["intrinsics", *BOARD_ARGS, "--out", str(out), f"cam0={folder}"], capsys)
    assert rc == 2 and "would overwrite" in err and str(keep) in err
    assert keep.read_text() == "mine\n"


def _rig_images(tmp_path, blank_cameras=(), lonely=None, n_frames=6):
    rng = np.random.default_rng(5)
    rig = random_rig(
        3,
        rng,
        image_size=(400, 300),
        center=(0, 0, 800),
        distance_mm=(1200, 1500),
        height_mm=(1300, 1600),
        half_view_mm=(450, 550),
    )
    cams = [c.with_unit("m") for c in rig.cameras]
    board = Board("checkerboard", 7, 4, 0.07)
    poses = floor_board_poses(board, n_frames, rng, spread=(0.1, 0.1, 0.05), max_tilt_deg=10)
    sources = []
    for cam in cams:
        folder = tmp_path / "ext" / cam.name
        folder.mkdir(parents=True)
        for k, (R, t) in enumerate(poses):
            show = cam.name not in blank_cameras and (lonely is None or (cam.name == lonely) == (k == 0))
            img = render_board(cam, board, R, t, rng=rng) if show else np.full((300, 400), 140, np.uint8)
            cv2.imwrite(str(folder / f"f{k:03d}.png"), img)
        sources.append(f"{cam.name}={folder}")
    return cams, sources


def test_board_in_one_camera_only(tmp_path, capsys):
    cams, sources = _rig_images(tmp_path, blank_cameras=("cam1", "cam2"))
    out = tmp_path / "rig"
    rc, err = _run([*EXT, "--detector", "classic", "--out", str(out), *sources], capsys)
    assert rc == 2
    assert "not found in any frame of camera(s) cam1, cam2" in err
    assert not (out / "rig.toml").exists()


def test_board_never_seen_together(tmp_path, capsys):
    # cam0 sees the board only in frame 0, the others only in the other frames.
    cams, sources = _rig_images(tmp_path, lonely="cam0")
    intr = str(_intrinsics(tmp_path, cams))
    rc, err = _run(
        [*EXT, "--detector", "classic", "--intrinsics", intr, "--out", str(tmp_path / "rig"), *sources],
        capsys,
    )
    assert rc == 2
    assert "must be seen by two cameras at the same time" in err and "cam0" in err


def _intrinsics(tmp_path, cams):
    from lt_core.camera import save_toml_rig

    path = tmp_path / "intr.toml"
    save_toml_rig([c.with_pose(np.eye(3), np.zeros(3)) for c in cams], path)
    return path


def _video(path, frames, fps, size=(160, 120)):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, size)
    assert writer.isOpened()
    for k in range(frames):
        writer.write(np.full((size[1], size[0], 3), (k * 7) % 255, np.uint8))
    writer.release()
    return path


def test_unsynchronised_videos_frame_counts(tmp_path, capsys):
    a = _video(tmp_path / "cam0.avi", 12, 25)
    b = _video(tmp_path / "cam1.avi", 9, 25)
    out = tmp_path / "rig"
    rc, err = _run([*EXT, "--out", str(out), str(a), str(b)], capsys)
    assert rc == 2
    assert "unsynchronised sources: different numbers of frames (cam0: 12, cam1: 9)" in err
    assert not out.exists()


def test_unsynchronised_videos_frame_rates(tmp_path, capsys):
    a = _video(tmp_path / "cam0.avi", 10, 25)
    b = _video(tmp_path / "cam1.avi", 10, 30)
    rc, err = _run([*EXT, "--out", str(tmp_path / "rig"), str(a), str(b)], capsys)
    assert rc == 2 and "unsynchronised videos: different frame rates (cam0: 25.0 fps, cam1: 30.0 fps)" in err


def test_unsynchronised_image_sets():
    sources = []
    for name, n in (("a", 3), ("b", 4)):
        sources.append(type("S", (), {"name": name, "kind": "images", "frame_count": n, "fps": None})())
    with pytest.raises(CalibrationError, match="different numbers of images"):
        check_synchronised(sources)


def test_mismatched_image_sizes_in_one_camera(tmp_path, capsys):
    folder = _noise_images(tmp_path / "cam0", n=3, size=(320, 240))
    for k in range(2):
        cv2.imwrite(str(folder / f"z_big{k}.png"), np.zeros((480, 640), np.uint8))
    out = tmp_path / "out"
    rc, err = _run(
        ["intrinsics", *BOARD_ARGS, "--detector", "classic", "--out", str(out), f"cam0={folder}"], capsys
    )
    assert rc == 2
    assert "cam0: images of different sizes in one camera: 320x240 (3: img00.png" in err
    assert "640x480 (2: z_big0.png, z_big1.png)" in err
    assert not out.exists()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--board-size", "7by4", "--square", "0.07"], "--board-size must look like COLSxROWS"),
        (["--board-size", "7x4", "--square", "-1"], "--square must be a positive length"),
        (["--board", "charuco", "--board-size", "5x7", "--square", "0.04"], "needs --marker"),
        (
            [
                "--board",
                "charuco",
                "--board-size",
                "5x7",
                "--square",
                "0.04",
                "--marker",
                "0.05",
                "--dictionary",
                "DICT_4X4_50",
            ],
            "--marker between 0 and --square",
        ),
        (
            [
                "--board",
                "charuco",
                "--board-size",
                "5x7",
                "--square",
                "0.04",
                "--marker",
                "0.03",
                "--dictionary",
                "DICT_NOPE",
            ],
            "unknown ArUco --dictionary",
        ),
    ],
)
def test_bad_board_arguments(tmp_path, capsys, argv, message):
    folder = _noise_images(tmp_path / "cam0", n=1)
    rc, err = _run(["intrinsics", *argv, "--out", str(tmp_path / "o"), str(folder)], capsys)
    assert rc == 2 and message in err


def test_bad_sources(tmp_path, capsys):
    rc, err = _run(["intrinsics", *BOARD_ARGS, "--out", str(tmp_path / "o"), str(tmp_path / "nope")], capsys)
    assert rc == 2 and "no such file or folder" in err
    rc, err = _run(
        ["intrinsics", *BOARD_ARGS, "--out", str(tmp_path / "o"), str(tmp_path / "x_*.png")], capsys
    )
    assert rc == 2 and "no files match" in err
    a = _noise_images(tmp_path / "a" / "cam", n=1)
    b = _noise_images(tmp_path / "b" / "cam", n=1)
    rc, err = _run(["intrinsics", *BOARD_ARGS, "--out", str(tmp_path / "o"), str(a), str(b)], capsys)
    assert rc == 2 and "both named 'cam'" in err


def test_intrinsics_that_do_not_fit_the_images(tmp_path, capsys):
    cams, sources = _rig_images(tmp_path)
    bad = [c.replace(width=c.width * 2, height=c.height * 2) for c in cams]
    rc, err = _run(
        [*EXT, "--intrinsics", str(_intrinsics(tmp_path, bad)), "--out", str(tmp_path / "r"), *sources],
        capsys,
    )
    assert rc == 2 and "the images are 400x300 but its intrinsics are for 800x600" in err
    missing = tmp_path / "missing.toml"
    rc, err = _run([*EXT, "--intrinsics", str(missing), "--out", str(tmp_path / "r"), *sources], capsys)
    assert rc == 2 and "file not found" in err


def test_source_names():
    with pytest.raises(CalibrationError, match="may only hold"):
        parse_source("bad name=/tmp")
