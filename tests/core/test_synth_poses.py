"""Pose diversity for training sets: mirrored and limb-perturbed skeletons, and their use by the generator."""

import dataclasses
import json

import numpy as np
import pytest

from lt_core import skeleton as sk
from lt_core.datasets import h36m_format as fmt
from lt_core.datasets import load_cmu_motion
from lt_core.synth.config import SynthConfig
from lt_core.synth.generate import MANIFEST_NAME, generate_dataset
from lt_core.synth.poses import PIVOTS, mirror_pose, perturb_pose, random_rotations

J = {n: i for i, n in enumerate(sk.JOINT_NAMES)}


@pytest.fixture(scope="module")
def poses():
    return load_cmu_motion("01_01", rate_hz=10.0).joints[::7]  # (F, 17, 3) mm, varied frames


def _bone_lengths(p):
    a, b = np.array(sk.BONES).T
    return np.linalg.norm(p[..., a, :] - p[..., b, :], axis=-1)


def test_random_rotations_are_rotations_with_the_asked_angle_spread():
    rot = random_rotations(np.random.default_rng(0), 4000, np.deg2rad(20.0))
    assert np.allclose(rot @ rot.transpose(0, 2, 1), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(rot), 1.0)
    angle = np.degrees(np.arccos(np.clip((np.trace(rot, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    # |N(0, 20)| has mean 20 * sqrt(2 / pi) = 15.96 degrees.
    assert abs(angle.mean() - 15.96) < 0.6


def test_perturbed_poses_keep_bones_and_pelvis_and_move_the_limbs(poses):
    out = perturb_pose(poses, np.random.default_rng(1), 20.0)
    assert out.shape == poses.shape
    assert np.allclose(_bone_lengths(out), _bone_lengths(poses), atol=1e-9)
    # The pelvis moves only up (the lift that keeps the lowest joint above its old height).
    assert np.allclose(out[:, sk.PELVIS, :2], poses[:, sk.PELVIS, :2])
    assert (out[:, sk.PELVIS, 2] >= poses[:, sk.PELVIS, 2] - 1e-9).all()
    assert (out[..., 2].min(axis=1) >= poses[..., 2].min(axis=1) - 1e-9).all()
    # Every limb end moves; the forearm direction turns by about the asked spread.
    for joint in ("right_wrist", "left_wrist", "right_ankle", "left_ankle", "head_top"):
        assert (np.linalg.norm(out[:, J[joint]] - poses[:, J[joint]], axis=-1) > 1.0).mean() > 0.9

    def shin(p):
        d = p[:, J["left_ankle"]] - p[:, J["left_knee"]]
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    # The shin turns with the hip (0.8 sigma) and the knee (1 sigma): about 20-30 degrees.
    turn = np.degrees(np.arccos(np.clip(np.sum(shin(out) * shin(poses), -1), -1, 1)))
    assert 10.0 < np.median(turn) < 45.0


def test_perturbation_raises_arms_the_capture_never_raises(poses):
    def raised(p):
        return (
            (p[:, J["right_wrist"], 2] > p[:, J["head_top"], 2])
            | (p[:, J["left_wrist"], 2] > p[:, J["head_top"], 2])
        ).mean()

    assert raised(poses) == 0.0
    assert 0.05 < raised(perturb_pose(np.repeat(poses, 10, 0), np.random.default_rng(2), 20.0)) < 0.4


def test_perturbation_is_reproducible_and_zero_is_identity(poses):
    a = perturb_pose(poses, np.random.default_rng(5), 15.0)
    b = perturb_pose(poses, np.random.default_rng(5), 15.0)
    c = perturb_pose(poses, np.random.default_rng(6), 15.0)
    assert np.array_equal(a, b) and not np.allclose(a, c)
    assert np.array_equal(perturb_pose(poses, np.random.default_rng(0), 0.0), poses)
    single = perturb_pose(poses[0], np.random.default_rng(5), 15.0)
    assert single.shape == (17, 3)
    with pytest.raises(ValueError, match="sigma_deg"):
        perturb_pose(poses, np.random.default_rng(0), -1.0)
    with pytest.raises(ValueError, match="shape"):
        perturb_pose(poses[:, :16], np.random.default_rng(0), 10.0)


def test_pivots_move_whole_subtrees_parents_first():
    by_pivot = {p: set(m) for p, m, _ in PIVOTS}
    assert by_pivot[J["right_shoulder"]] == {J["right_elbow"], J["right_wrist"]}
    assert by_pivot[J["left_knee"]] == {J["left_ankle"]}
    assert by_pivot[J["thorax"]] == {J["nose"], J["head_top"], *range(10, 16)}
    order = [p for p, _, _ in PIVOTS]
    for p, moved, _ in PIVOTS:  # a pivot inside another's subtree comes after it
        for q in moved:
            if q in order:
                assert order.index(q) > order.index(p)


def test_mirror_swaps_sides_in_the_sagittal_plane(poses):
    m = mirror_pose(poses)
    assert np.allclose(mirror_pose(m), poses, atol=1e-9)
    # Bones keep their lengths and swap sides (a mirror is an isometry).
    assert np.allclose(np.sort(_bone_lengths(m), -1), np.sort(_bone_lengths(poses), -1), atol=1e-9)
    assert np.allclose(
        np.linalg.norm(m[:, J["left_wrist"]] - m[:, J["left_elbow"]], axis=-1),
        np.linalg.norm(poses[:, J["right_wrist"]] - poses[:, J["right_elbow"]], axis=-1),
    )
    assert np.allclose(m[:, sk.PELVIS], poses[:, sk.PELVIS])
    # Heights are kept joint by joint with the labels swapped.
    assert np.allclose(m[..., 2], poses[:, list(sk.MIRROR), 2])
    # The new left wrist is the old right wrist reflected: same distance from the sagittal plane,
    # other side.
    lat = poses[:, J["left_hip"]] - poses[:, J["right_hip"]]
    lat[:, 2] = 0
    lat /= np.linalg.norm(lat, axis=1, keepdims=True)
    side = lambda p, j: np.sum((p[:, J[j]] - poses[:, sk.PELVIS]) * lat, -1)  # noqa: E731
    assert np.allclose(side(m, "left_wrist"), -side(poses, "right_wrist"))
    assert np.allclose(mirror_pose(poses[0]), m[0])


def test_generator_renders_augmented_poses_of_the_same_scenes(tmp_path):
    config = SynthConfig(
        motion="01_01", frames=2, every_nth=10, rig="h36m", num_rigs=1, seed=3, image_size=(96, 96)
    )

    def generate(name, **changes):
        return generate_dataset(tmp_path / name, dataclasses.replace(config, **changes), progress=False)

    plain = fmt.load_labels(generate("plain").labels_path)["table"]
    mirrored = fmt.load_labels(generate("mirror", mirror_prob=1.0).labels_path)["table"]
    jittered = generate("jitter", pose_jitter_deg=20.0)
    jitter_table = fmt.load_labels(jittered.labels_path)["table"]
    # Same scenes: only the pose differs, and it is the mirror / a bone-preserving change of it.
    assert np.array_equal(plain["frame_idx"], mirrored["frame_idx"])
    assert np.allclose(mirrored["keypoints"], mirror_pose(plain["keypoints"]), atol=0.01)
    assert not np.allclose(mirrored["keypoints"], plain["keypoints"], atol=10.0)
    assert np.allclose(_bone_lengths(jitter_table["keypoints"]), _bone_lengths(plain["keypoints"]), atol=0.05)
    assert np.abs(jitter_table["keypoints"] - plain["keypoints"]).max() > 20.0
    # The boxes follow the rendered (changed) body.
    assert not np.array_equal(jitter_table["bbox_by_camera_tlbr"], plain["bbox_by_camera_tlbr"])
    manifest = json.loads((jittered.out_dir / MANIFEST_NAME).read_text())
    assert manifest["pose_jitter_deg"] == 20.0 and manifest["mirror_prob"] == 0.0
    for bad in (dict(mirror_prob=1.5), dict(pose_jitter_deg=-3.0)):
        with pytest.raises(ValueError, match=next(iter(bad))):
            generate("bad", **bad)
