"""lt-bag extract: a bag of the node's image topics -> image folders + intrinsics + rig, and the
person calibration made from them (the real lab footage written to a bag by lt-bag from-video)."""

from __future__ import annotations

import numpy as np
import pytest

from learnable_triangulation.tools import bag_tools
from lt_core.calibration.rig import relative_rotation_errors
from lt_core.camera import load_rig
from lt_core.datasets.pose2sim import demo_trial
from lt_core.tools.calibrate import main as calibrate

TRIAL = demo_trial("balancing")
NAMES = list(TRIAL.camera_names)
# Raw rgb8 frames are 6 MB each: a few of them; JPEG: the whole trial.
FRAMES = {False: 6, True: 100}


@pytest.fixture(scope="module", params=[False, True], ids=["raw", "compressed"])
def lab_bag(request, tmp_path_factory):
    out = tmp_path_factory.mktemp("bag") / "lab"
    bag_tools.write_video_bag(
        [TRIAL.videos[n] for n in NAMES],
        TRIAL.calibration_toml,
        out,
        camera_names=NAMES,
        compressed=request.param,
        max_frames=FRAMES[request.param],
        progress=False,
    )
    return out, request.param


def test_extract_then_calibrate_from_the_person(lab_bag, tmp_path, capsys):
    bag, compressed = lab_bag
    out = tmp_path / "frames"
    assert bag_tools.main(["extract", "--bag", str(bag), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    frames = FRAMES[compressed]
    assert f"wrote {frames} sets x 4 cameras" in text and "lt-calibrate extrinsics --method person" in text
    suffix = ".jpg" if compressed else ".png"
    for n in NAMES:
        files = sorted((out / n).iterdir())
        assert len(files) == frames and all(f.suffix == suffix for f in files)
    if not compressed:  # the raw images decoded losslessly: the video's frame exactly
        import cv2

        from lt_core.datasets.video import VideoReader

        with VideoReader(TRIAL.videos[NAMES[2]]) as video:
            first = video.read()
        assert np.array_equal(cv2.imread(str(out / NAMES[2] / "000000.png")), first)
    lab = {c.name: c for c in load_rig(TRIAL.calibration_toml, unit="m")}
    intrinsics = {c.name: c for c in load_rig(out / "intrinsics.toml", unit="m")}
    rig = {c.name: c for c in load_rig(out / "rig.toml", unit="m")}
    for n in NAMES:  # camera_info and /camera_rig carried the lab's calibration through the bag
        assert np.allclose(intrinsics[n].K, lab[n].K) and np.allclose(rig[n].center, lab[n].center, atol=1e-6)
    if not compressed:
        return  # one calibration run is enough: the images are the same
    argv = ["extrinsics", "--method", "person", "--intrinsics", str(out / "intrinsics.toml")]
    argv += ["--stature", "1.72", "--max-frames", "50", "--out", str(tmp_path / "rig")]
    rc = calibrate(argv + [f"{n}={out / n}" for n in NAMES])
    assert rc == 0
    mine = {c.name: c for c in load_rig(tmp_path / "rig" / "rig.toml", unit="m")}
    rel = relative_rotation_errors([mine[n] for n in NAMES], [lab[n] for n in NAMES])
    assert np.median(list(rel.values())) < 3.0  # 50 frames through JPEG (all 100 from the videos: README)


def test_extract_refuses_bad_input(lab_bag, tmp_path, capsys):
    bag, compressed = lab_bag
    assert bag_tools.main(["extract", "--bag", str(tmp_path / "none"), "--out", str(tmp_path / "o")]) == 2
    assert "no bag at" in capsys.readouterr().err
    full = tmp_path / "full"
    full.mkdir()
    (full / "keep.txt").write_text("mine")
    assert bag_tools.main(["extract", "--bag", str(bag), "--out", str(full)]) == 2
    assert "is not empty: pass --force" in capsys.readouterr().err
    assert (full / "keep.txt").read_text() == "mine"
    # Every second set, at most 5 of them.
    assert bag_tools.main(["extract", "--bag", str(bag), "--out", str(tmp_path / "few"), "--step", "2",
                           "--max-frames", "5"]) == 0  # fmt: skip
    assert len(list((tmp_path / "few" / NAMES[0]).iterdir())) == min(len(range(0, FRAMES[compressed], 2)), 5)
