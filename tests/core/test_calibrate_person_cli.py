"""lt-calibrate extrinsics --method person through its real path: the vendored lab footage read by
the project's 2D stage, the files written, and the refusals (a person in one view, a person
standing still, no intrinsics, board options, images of another size, unsynchronised sources,
outputs that exist)."""

import json

import cv2
import numpy as np
import pytest

from lt_core.calibration.rig import relative_rotation_errors
from lt_core.camera import load_rig, save_toml_rig
from lt_core.datasets.pose2sim import demo_trial
from lt_core.datasets.video import VideoReader
from lt_core.tools.calibrate import main

TRIAL = demo_trial("balancing")
NAMES = list(TRIAL.camera_names)
LAB = {c.name: c for c in load_rig(TRIAL.calibration_toml, unit="m")}


def _videos(trial=TRIAL):
    return [f"{n}={trial.videos[n]}" for n in NAMES]


def _person(out, *extra):
    # --out last: --intrinsics takes several files, the sources would follow them.
    return ["extrinsics", "--method", "person", *extra, "--out", str(out)]


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    out = tmp_path_factory.mktemp("person") / "rig"
    argv = _person(
        out, "--intrinsics", str(TRIAL.calibration_toml), "--stature", "1.72", "--max-frames", "50"
    )
    rc = main(argv + _videos())
    return out, rc


def test_lab_footage_calibrated_from_the_person(calibrated):
    out, rc = calibrated
    assert rc == 0  # ok or warn
    rig = {c.name: c for c in load_rig(out / "rig.toml", unit="m")}
    rel = relative_rotation_errors([rig[n] for n in NAMES], [LAB[n] for n in NAMES])
    assert np.median(list(rel.values())) < 3.0  # 50 of the 100 frames (the README has all 100)
    report = json.loads((out / "extrinsics_report.json").read_text())
    assert report["method"] == "person" and report["stature_m"] == 1.72
    assert report["thresholds"]["rms_px"] == [10.0, 20.0]
    assert {c["name"] for c in report["cameras"]} == set(NAMES)
    for name in NAMES:
        assert (out / f"{name}.yaml").is_file()
    assert (out / "rig.png").stat().st_size > 10_000


def test_outputs_not_overwritten_without_force(calibrated, capsys):
    out, _ = calibrated
    before = (out / "rig.toml").read_bytes()
    rc = main(_person(out, "--intrinsics", str(TRIAL.calibration_toml)) + _videos())
    assert rc == 2
    assert "would overwrite" in capsys.readouterr().err
    assert (out / "rig.toml").read_bytes() == before


def test_refine_starts_from_a_rig_and_keeps_its_frame(calibrated, tmp_path):
    out, _ = calibrated
    rc = main(
        _person(tmp_path / "again", "--refine", str(TRIAL.calibration_toml), "--max-frames", "40") + _videos()
    )
    assert rc == 0
    refined = {c.name: c for c in load_rig(tmp_path / "again" / "rig.toml", unit="m")}
    for n in NAMES:  # the lab's frame kept: every camera within a few cm of the lab's
        assert np.linalg.norm(refined[n].center - LAB[n].center) < 0.15


def test_person_standing_still_refused(tmp_path, capsys):
    static = demo_trial("static")
    rc = main(_person(tmp_path / "o", "--intrinsics", str(TRIAL.calibration_toml)) + _videos(static))
    assert rc == 2
    err = capsys.readouterr().err
    assert "hardly moves" in err and "walking through the whole capture volume" in err
    assert not (tmp_path / "o" / "rig.toml").exists()


def _frames(video, n):
    with VideoReader(video) as reader:
        return [reader.read() for _ in range(n)]


def test_person_seen_by_one_camera_refused(tmp_path, capsys):
    """Real frames in one camera, the empty room (black) in the others: nobody to calibrate on."""
    sources = []
    for k, name in enumerate(NAMES):
        folder = tmp_path / name
        folder.mkdir()
        for f, frame in enumerate(_frames(TRIAL.videos[name], 12)):
            cv2.imwrite(str(folder / f"f{f:02d}.jpg"), frame if k == 0 else np.zeros_like(frame))
        sources.append(f"{name}={folder}")
    rc = main(_person(tmp_path / "o", "--intrinsics", str(TRIAL.calibration_toml)) + sources)
    assert rc == 2
    assert "seen by fewer than 2 cameras" in capsys.readouterr().err


def test_unsynchronised_sources_refused(tmp_path, capsys):
    sources = []
    for k, name in enumerate(NAMES[:2]):
        folder = tmp_path / name
        folder.mkdir()
        for f, frame in enumerate(_frames(TRIAL.videos[name], 6 + k)):
            cv2.imwrite(str(folder / f"f{f:02d}.jpg"), frame)
        sources.append(f"{name}={folder}")
    rc = main(_person(tmp_path / "o", "--intrinsics", str(TRIAL.calibration_toml)) + sources)
    assert rc == 2
    assert "unsynchronised sources: different numbers of images" in capsys.readouterr().err


def test_intrinsics_of_another_image_size_refused(tmp_path, capsys):
    half = [c.resized(c.width // 2, c.height // 2) for c in LAB.values()]
    save_toml_rig(half, tmp_path / "half.toml")
    rc = main(_person(tmp_path / "o", "--intrinsics", str(tmp_path / "half.toml")) + _videos())
    assert rc == 2
    assert "but its intrinsics are for 544x960" in capsys.readouterr().err


def test_no_intrinsics_and_board_options_refused(tmp_path, capsys):
    assert main(_person(tmp_path / "o") + _videos()) == 2
    assert "--method person needs the cameras' intrinsics" in capsys.readouterr().err
    argv = _person(tmp_path / "o", "--intrinsics", str(TRIAL.calibration_toml), "--square", "0.06", "--floor")
    assert main(argv + _videos()) == 2
    assert "--square, --floor: board options, not for --method person" in capsys.readouterr().err
    argv = ["extrinsics", "--out", str(tmp_path / "o"), "--stature", "1.7", *_videos()]
    assert main(argv) == 2  # the board method
    assert "a board calibration needs --board-size and --square" in capsys.readouterr().err


def test_a_second_person_in_view_is_warned_about(tmp_path, capsys):
    """Frames of the lab trial with a second participant composited in (lt_core.datasets.composite,
    late in the trial where the two stand apart in the images): lt-calibrate says so, and the
    plain trial gives no such warning."""
    from lt_core.calibration.person_views import read_person
    from lt_core.calibration.sources import parse_sources
    from lt_core.datasets import composite as comp
    from lt_core.tools.reference3d import reference_for_trial

    frames = (80, 81)
    cameras = [LAB[n] for n in NAMES]
    compositor = comp.Compositor(cameras, reference_for_trial(comp.SOURCE_TRIAL)["points"])
    sources = []
    for v, name in enumerate(NAMES):
        with VideoReader(TRIAL.videos[name]) as video:
            read = [video.read() for _ in range(100)]
        folder = tmp_path / name
        folder.mkdir()
        for f in frames:
            image, _ = compositor.compose(v, f, read[f], read[int(compositor.sources[f])])
            cv2.imwrite(str(folder / f"f{f:03d}.png"), image)
        sources.append(f"{name}={folder}")
    main(_person(tmp_path / "o", "--intrinsics", str(TRIAL.calibration_toml)) + sources)
    assert "more than one person in view" in capsys.readouterr().err
    warnings = []
    bare = [c.with_pose(np.eye(3), np.zeros(3)) for c in cameras]
    read_person(parse_sources(_videos()), bare, list(range(0, 100, 2)), warn=warnings.append)  # 5 searches
    assert warnings == []
