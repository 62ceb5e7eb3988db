"""Vendored Pose2Sim demo data: OpenPose readers, BODY_25B mapping, videos, TRC / npz, reference 3D."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lt_core.datasets.markers import (
    MarkerFileError,
    load_reference_npz,
    load_trc,
    save_reference_npz,
    save_trc,
    to_h36m,
)
from lt_core.datasets.pose2sim import (
    BODY_25B_NAMES,
    OpenPoseFormatError,
    demo_trial,
    load_openpose_folder,
    load_openpose_json,
    openpose_to_h36m,
)
from lt_core.datasets.video import VideoFileError, VideoReader, video_info
from lt_core.metrics import LIMB_JOINT_NAMES, LIMB_JOINTS, evaluate_against_reference
from lt_core.skeleton import JOINT_NAMES

B = {n: i for i, n in enumerate(BODY_25B_NAMES)}
H = {n: i for i, n in enumerate(JOINT_NAMES)}


def test_demo_trials_are_vendored_with_licence():
    for name, frames in (("balancing", 100), ("static", 12)):
        trial = demo_trial(name)
        assert trial.camera_names == ("cam_01", "cam_02", "cam_03", "cam_04")
        for cam in trial.camera_names:
            assert trial.videos[cam].is_file()
            assert len(list(trial.openpose[cam].glob("*.json"))) == frames
        assert trial.calibration_qca.is_file() and trial.calibration_toml.is_file()
        assert (trial.root.parent / "LICENSE-pose2sim.txt").is_file()
        assert "BSD 3-Clause" in (trial.root.parent / "SOURCE.md").read_text()
    with pytest.raises(ValueError, match="unknown trial"):
        demo_trial("walking")


def test_openpose_json_all_people():
    trial = demo_trial("balancing")
    frames = load_openpose_folder(trial.openpose["cam_01"])
    assert len(frames) == 100
    assert frames[0].shape == (2, 25, 3)  # the subject and a bystander
    assert frames[37].shape == (3, 25, 3)
    raw = json.loads(sorted(trial.openpose["cam_01"].glob("*.json"))[0].read_text())
    np.testing.assert_array_equal(frames[0][1].reshape(-1), raw["people"][1]["pose_keypoints_2d"])


def test_openpose_errors(tmp_path):
    with pytest.raises(OpenPoseFormatError, match="not found"):
        load_openpose_json(tmp_path / "none.json")
    (tmp_path / "a.json").write_text("{")
    with pytest.raises(OpenPoseFormatError, match="bad JSON"):
        load_openpose_json(tmp_path / "a.json")
    (tmp_path / "b.json").write_text(json.dumps({"people": [{"pose_keypoints_2d": [1, 2, 3]}]}))
    with pytest.raises(OpenPoseFormatError, match="expected 25 x 3"):
        load_openpose_json(tmp_path / "b.json")
    (tmp_path / "c.json").write_text(json.dumps({"people": []}))
    assert load_openpose_json(tmp_path / "c.json").shape == (0, 25, 3)


def test_body25b_to_h36m_mapping():
    kp = np.zeros((25, 3))
    kp[:, 0] = np.arange(25) * 10.0
    kp[:, 1] = 1000 - np.arange(25)
    kp[:, 2] = np.linspace(0.5, 0.9, 25)
    kp[B["left_small_toe"]] = 0  # undetected, unused by the 17 joints
    xy, conf = openpose_to_h36m(kp)
    assert xy.shape == (17, 2) and conf.shape == (17,)
    for name in ("right_ankle", "left_knee", "right_wrist", "left_shoulder", "head_top", "nose"):
        np.testing.assert_array_equal(xy[H[name]], kp[B[name], :2])
        assert conf[H[name]] == kp[B[name], 2]
    np.testing.assert_allclose(xy[H["pelvis"]], kp[[B["left_hip"], B["right_hip"]], :2].mean(0))
    np.testing.assert_allclose(xy[H["thorax"]], kp[[B["left_shoulder"], B["right_shoulder"]], :2].mean(0))
    np.testing.assert_allclose(xy[H["spine"]], (xy[H["pelvis"]] + xy[H["thorax"]]) / 2)
    assert conf[H["pelvis"]] == min(kp[B["left_hip"], 2], kp[B["right_hip"], 2])
    # A derived joint with a missing source is missing; batched over people.
    kp2 = np.stack([kp, kp])
    kp2[1, B["right_hip"]] = 0
    xy2, conf2 = openpose_to_h36m(kp2)
    assert np.isnan(xy2[1, H["pelvis"]]).all() and conf2[1, H["pelvis"]] == 0
    assert np.isnan(xy2[1, H["right_hip"]]).all() and np.isfinite(xy2[0]).all()


def test_body25b_head_top_is_above_the_face():
    """Keypoint 18 is the head top: above the nose and both eyes wherever they are detected."""
    trial = demo_trial("balancing")
    above = total = 0
    for cam in trial.camera_names:
        for people in load_openpose_folder(trial.openpose[cam]):
            for p in people:
                used = [B["head_top"], B["nose"], B["left_eye"], B["right_eye"]]
                if (p[used, 2] > 0.1).all():
                    total += 1
                    above += p[B["head_top"], 1] < p[[B["nose"], B["left_eye"], B["right_eye"]], 1].min()
    assert total >= 100 and above == total


def test_video_reader():
    trial = demo_trial("static")
    with VideoReader(trial.videos["cam_03"]) as reader:
        assert (reader.width, reader.height, reader.fps, reader.frame_count) == (1080, 1920, 60.0, 11)
        frames = reader.read_all()
    assert frames.shape == (11, 1920, 1080, 3) and frames.dtype == np.uint8
    assert video_info(trial.videos["cam_01"])["width"] == 1088


def test_video_reader_errors(tmp_path):
    with pytest.raises(VideoFileError, match="not found"):
        VideoReader(tmp_path / "none.mp4")
    with pytest.raises(VideoFileError, match="not a file"):
        VideoReader(tmp_path)
    (tmp_path / "junk.mp4").write_bytes(b"not a video at all" * 10)
    with pytest.raises(VideoFileError, match="cannot open"):
        VideoReader(tmp_path / "junk.mp4")


def test_trc_round_trip_with_missing_markers(tmp_path):
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(5, 17, 3))
    pts[2, 4] = np.nan
    save_trc(tmp_path / "a.trc", pts, JOINT_NAMES, fps=60.0, unit="m")
    track = load_trc(tmp_path / "a.trc")
    assert track.names == JOINT_NAMES and track.unit == "m" and track.fps == 60.0
    np.testing.assert_allclose(track.points, pts, atol=1e-6)
    assert np.isnan(track.points[2, 4]).all()
    np.testing.assert_allclose(track.in_unit("mm"), pts * 1000, atol=1e-3)
    np.testing.assert_array_equal(track.frames, np.arange(1, 6))
    np.testing.assert_allclose(track.times, np.arange(5) / 60.0, atol=1e-6)
    np.testing.assert_allclose(to_h36m(track.names, track.points), track.points, equal_nan=True)
    with pytest.raises(FileExistsError):
        save_trc(tmp_path / "a.trc", pts, fps=60.0)


def test_trc_pose2sim_names_map_to_h36m(tmp_path):
    names = ["RHip", "RKnee", "RAnkle", "LHip", "LKnee", "LAnkle", "Neck", "Head", "Nose"]
    names += ["RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist"]
    pts = np.random.default_rng(1).normal(size=(3, len(names), 3)) * 100
    save_trc(tmp_path / "p.trc", pts, names, fps=30.0, unit="mm")
    track = load_trc(tmp_path / "p.trc")
    joints = to_h36m(track.names, track.points)
    idx = {n: i for i, n in enumerate(names)}
    np.testing.assert_allclose(joints[:, H["left_wrist"]], pts[:, idx["LWrist"]], atol=1e-5)
    np.testing.assert_allclose(joints[:, H["head_top"]], pts[:, idx["Head"]], atol=1e-5)
    np.testing.assert_allclose(
        joints[:, H["pelvis"]], (pts[:, idx["LHip"]] + pts[:, idx["RHip"]]) / 2, atol=1e-5
    )
    with pytest.raises(MarkerFileError, match="cannot map"):
        to_h36m(names[:-1], pts[:, :-1])


def test_trc_errors(tmp_path):
    with pytest.raises(MarkerFileError, match="not found"):
        load_trc(tmp_path / "x.trc")
    (tmp_path / "bad.trc").write_text("hello\n1\n2\n3\n4\n")
    with pytest.raises(MarkerFileError, match="not a TRC"):
        load_trc(tmp_path / "bad.trc")


def test_npz_round_trip(tmp_path):
    pts = np.random.default_rng(2).normal(size=(4, 17, 3))
    save_reference_npz(tmp_path / "r.npz", pts, unit="m", fps=60.0, chosen=np.zeros((4, 4), int))
    data = load_reference_npz(tmp_path / "r.npz")
    np.testing.assert_array_equal(data["points"], pts)
    assert data["unit"] == "m" and data["fps"] == 60.0 and data["joint_names"] == JOINT_NAMES
    assert data["chosen"].shape == (4, 4)
    with pytest.raises(MarkerFileError, match="not found"):
        load_reference_npz(tmp_path / "none.npz")


def test_evaluate_against_reference():
    assert [JOINT_NAMES[j] for j in LIMB_JOINTS] == list(LIMB_JOINT_NAMES) and len(LIMB_JOINTS) == 10
    ref = np.zeros((3, 17, 3))
    pred = ref.copy()
    pred[..., 0] = np.arange(17) * 1.0  # joint j is off by j
    pred[0, H["left_wrist"]] = np.nan  # a failure
    ref[1, H["right_knee"]] = np.nan  # no reference
    r = evaluate_against_reference(pred, ref)
    limb_offsets = np.array([j for j in LIMB_JOINTS])
    assert r["count"] == 3 * 10 - 2 and r["failures"] == 1 and r["frames"] == 3
    per = r["per_joint"]
    assert set(per) == set(LIMB_JOINT_NAMES)
    assert per["left_wrist"] == {"median": 15.0, "mean": 15.0, "count": 2, "failures": 1}
    assert per["right_knee"]["count"] == 2
    assert r["mean"] == pytest.approx(
        (3 * limb_offsets.sum() - H["left_wrist"] - H["right_knee"]) / r["count"]
    )
    all_joints = evaluate_against_reference(pred, ref, joints=range(17))
    assert len(all_joints["per_joint"]) == 17
    with pytest.raises(ValueError, match="joints must index"):
        evaluate_against_reference(pred, ref, joints=[17])


def test_reference3d_static_trial(tmp_path):
    from lt_core.tools.reference3d import main

    assert main(["--trial", "static", "--out", str(tmp_path)]) == 0
    data = load_reference_npz(tmp_path / "reference_static.npz")
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert data["points"].shape == (11, 17, 3) and data["unit"] == "m"
    assert summary["frames_with_reference"] == 11
    assert (data["chosen"] == 0).all()  # one person per view in this trial
    # Standing person, z-up world in metres: head top highest, ankles near the floor.
    pts = data["points"]
    assert (pts[:, H["head_top"], 2] > pts[:, H["nose"], 2]).all()
    assert (pts[:, H["head_top"], 2] - pts[:, H["right_ankle"], 2] > 1.4).all()
    assert summary["reprojection_px"]["median"] < 20
    trc = load_trc(tmp_path / "reference_static.trc")
    np.testing.assert_allclose(trc.points, pts, atol=1e-5)
