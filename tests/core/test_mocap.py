"""The vendored CMU captures as 17-joint Human3.6M motions: sizes, anatomy, world frame, splits."""

from pathlib import Path

import numpy as np
import pytest

import lt_core
from lt_core import skeleton as sk
from lt_core.datasets import (
    BVH_TO_WORLD,
    CMU_UNIT_M,
    MOTIONS,
    BvhError,
    BvhFileNotFoundError,
    MotionClip,
    cmu_to_h36m,
    forward_kinematics,
    load_bvh,
    load_cmu_motion,
    motion_split,
    place_motion,
)

CMU_DIR = Path(lt_core.__file__).parent / "data" / "cmu_mocap"
J = sk.JOINT_NAMES.index
# Source frames (the first, a T-pose, is dropped) and the resulting 50 Hz frame counts.
KEPT = {"01_01": 2751, "01_03": 4510}
AT_50HZ = {name: int(np.floor((kept - 1) / 120 * 50)) + 1 for name, kept in KEPT.items()}


@pytest.fixture(scope="module")
def bvhs():
    return {name: load_bvh(CMU_DIR / f"{name}.bvh.gz") for name in KEPT}


@pytest.fixture(scope="module")
def clips():
    return {name: load_cmu_motion(name) for name in KEPT}


@pytest.fixture(scope="module")
def clips_120():
    return {name: load_cmu_motion(name, rate_hz=None) for name in KEPT}


def bone_lengths(joints, a, b):
    return np.linalg.norm(joints[:, J(a)] - joints[:, J(b)], axis=-1)


@pytest.mark.parametrize("name", list(KEPT))
def test_sizes_and_metadata(clips, clips_120, name):
    clip, full = clips[name], clips_120[name]
    assert clip.joints.shape == (AT_50HZ[name], 17, 3) and clip.joints.dtype == np.float64
    assert (clip.rate_hz, clip.unit, clip.name) == (50.0, "mm", name)
    assert full.joints.shape == (KEPT[name], 17, 3) and full.rate_hz == 120.0
    # 50 Hz frames fall every 2.4 source frames, counted from the first kept frame (file frame 1).
    np.testing.assert_allclose(clip.source_frames[:3], [1.0, 3.4, 5.8])
    np.testing.assert_array_equal(full.source_frames, np.arange(1, KEPT[name] + 1))
    assert clip.duration_s == pytest.approx((AT_50HZ[name] - 1) / 50)
    assert np.isfinite(clip.joints).all()


@pytest.mark.parametrize("name", list(KEPT))
def test_bone_lengths_are_human(clips, name):
    joints = clips[name].joints / 1000.0
    for side in ("left", "right"):
        for a, b, low, high in (
            ("hip", "knee", 0.40, 0.45),
            ("knee", "ankle", 0.40, 0.45),
            ("shoulder", "elbow", 0.25, 0.33),
            ("elbow", "wrist", 0.17, 0.30),
        ):
            lengths = bone_lengths(joints, f"{side}_{a}", f"{side}_{b}")
            assert low <= lengths.mean() <= high, (side, a, b, lengths.mean())
            # Rigid limbs stay rigid through interpolation at 120 -> 50 Hz.
            assert lengths.std() < 0.001
    hip_width = bone_lengths(joints, "left_hip", "right_hip").mean()
    assert 0.10 < hip_width < 0.30


def test_stature_in_t_pose(bvhs):
    # The file's first frame is a T-pose standing on the capture floor (BVH y = 0, world z = 0).
    pose = cmu_to_h36m(bvhs["01_01"], frames=slice(0, 1), unit="m")[0]
    stature = pose[J("head_top"), 2]
    assert 1.45 < stature < 1.65
    np.testing.assert_allclose(pose[[J("left_ankle"), J("right_ankle")], 2], 0.07, atol=0.03)
    # Standing straight: the midline joints are on one vertical, seen from the front (x); from the
    # side (y) the hip joints sit a few centimetres in front of the spine.
    centre = pose[[J("pelvis"), J("spine"), J("thorax"), J("nose"), J("head_top")], :2]
    spread = np.abs(centre - centre.mean(0)).max(0)
    assert spread[0] < 0.01 and spread[1] < 0.06
    order = [J(n) for n in ("left_ankle", "left_knee", "left_hip", "spine", "thorax", "nose", "head_top")]
    assert (np.diff(pose[order, 2]) > 0).all()
    assert pose[J("pelvis"), 2] == pytest.approx(0.5 * (pose[J("left_hip"), 2] + pose[J("right_hip"), 2]))


def test_unit_is_the_cmu_factor(bvhs):
    bvh = bvhs["01_01"]
    thigh_units = np.linalg.norm(bvh.offsets[bvh.joint_index("LeftLeg")])
    pose = cmu_to_h36m(bvh, frames=slice(0, 1), unit="mm")[0]
    assert np.linalg.norm(pose[J("left_knee")] - pose[J("left_hip")]) == pytest.approx(
        thigh_units * CMU_UNIT_M * 1000
    )
    assert CMU_UNIT_M == pytest.approx(0.0564, abs=1e-4)


def test_metres_and_millimetres_agree(clips):
    metres = load_cmu_motion("01_01", unit="m")
    assert metres.unit == "m"
    np.testing.assert_allclose(metres.joints * 1000.0, clips["01_01"].joints, atol=1e-9)


def test_world_rotation_is_proper():
    np.testing.assert_allclose(BVH_TO_WORLD @ BVH_TO_WORLD.T, np.eye(3), atol=1e-15)
    assert np.linalg.det(BVH_TO_WORLD) == pytest.approx(1.0)
    np.testing.assert_array_equal(BVH_TO_WORLD @ [0, 1, 0], [0, 0, 1])  # BVH up -> world up


@pytest.mark.parametrize("name", list(KEPT))
def test_ground_and_centre(clips, clips_120, bvhs, name):
    clip, full, bvh = clips[name], clips_120[name], bvhs[name]
    np.testing.assert_allclose(clip.joints[0, sk.PELVIS, :2], [0.0, 0.0], atol=1e-9)
    # Grounding and centring move the whole clip rigidly, without turning it.
    raw = cmu_to_h36m(bvh, frames=slice(1, None))
    shift = full.joints - raw
    np.testing.assert_allclose(shift, np.broadcast_to(shift[0, 0], shift.shape), atol=1e-9)
    # The lowest foot point (a toe end) over the clip is on the floor.
    feet = [bvh.joint_index(n) for n in ("LeftToeBase_End", "RightToeBase_End", "LeftFoot", "RightFoot")]
    lowest = (
        (forward_kinematics(bvh, slice(1, None))[:, feet] @ BVH_TO_WORLD.T)[..., 2].min() * CMU_UNIT_M * 1000
    )
    assert lowest + shift[0, 0, 2] == pytest.approx(0.0, abs=1e-6)
    ankles = clip.joints[:, [J("left_ankle"), J("right_ankle")], 2]
    assert 0.0 < ankles.min() < 150.0
    # Some foot is near the floor most of the time (01_01 has jumps, 01_03 climbs and hangs).
    assert np.mean(ankles.min(1) < 200.0) > (0.75 if name == "01_01" else 0.5)
    assert (clip.joints[:, J("head_top"), 2] > clip.joints[:, sk.PELVIS, 2] + 100.0).all()


@pytest.mark.parametrize("name", list(KEPT))
def test_left_is_on_the_subjects_left(bvhs, name):
    bvh = bvhs[name]
    frames = slice(1, None, 10)
    raw = forward_kinematics(bvh, frames) @ BVH_TO_WORLD.T
    joints = cmu_to_h36m(bvh, frames)
    # Facing direction from the feet (ankle -> toe tip), which the 17 joints do not contain.
    toes = [bvh.joint_index(n) for n in ("LeftToeBase_End", "RightToeBase_End")]
    ankles = [bvh.joint_index(n) for n in ("LeftFoot", "RightFoot")]
    forward = (raw[:, toes] - raw[:, ankles]).sum(1)
    forward[:, 2] = 0.0
    left = np.cross([0.0, 0.0, 1.0], forward)
    hips = joints[:, J("left_hip")] - joints[:, J("right_hip")]
    shoulders = joints[:, J("left_shoulder")] - joints[:, J("right_shoulder")]
    assert np.mean(np.einsum("fd,fd->f", left, hips) > 0) > 0.95
    assert np.mean(np.einsum("fd,fd->f", left, shoulders) > 0) > 0.9


def test_resampling(clips_120):
    full = clips_120["01_01"]
    nearest = load_cmu_motion("01_01", resample="nearest")
    np.testing.assert_allclose(
        nearest.joints, full.joints[np.rint(nearest.source_frames - 1).astype(int)], atol=1e-9
    )
    linear = load_cmu_motion("01_01", rate_hz=50.0)
    # Output frame 1 is 2.4 source frames in: 40 % of the way from kept frame 2 to kept frame 3.
    np.testing.assert_allclose(linear.joints[1], 0.6 * full.joints[2] + 0.4 * full.joints[3], atol=1e-9)
    np.testing.assert_allclose(linear.joints[0], full.joints[0], atol=1e-9)
    same = load_cmu_motion("01_01", rate_hz=120.0)
    np.testing.assert_allclose(same.joints, full.joints, atol=1e-6)
    double = load_cmu_motion("01_01", rate_hz=240.0)
    assert double.num_frames == 2 * full.num_frames - 1
    np.testing.assert_allclose(double.joints[1], 0.5 * (full.joints[0] + full.joints[1]), atol=1e-9)


def test_first_frame_can_be_kept(clips_120, bvhs):
    kept = load_cmu_motion("01_01", rate_hz=None, drop_first_frame=False)
    assert kept.num_frames == KEPT["01_01"] + 1 and kept.source_frames[0] == 0.0
    t_pose = cmu_to_h36m(bvhs["01_01"], frames=slice(0, 1))[0]
    np.testing.assert_allclose(
        kept.joints[0] - kept.joints[0, sk.PELVIS], t_pose - t_pose[sk.PELVIS], atol=1e-9
    )


def test_load_from_path(clips, tmp_path):
    clip = load_cmu_motion(CMU_DIR / "01_01.bvh.gz")
    assert clip.name == "01_01"
    np.testing.assert_array_equal(clip.joints, clips["01_01"].joints)
    with pytest.raises(
        BvhFileNotFoundError,
        match=r"02_01: not a vendored CMU capture \(\['01_01', '01_03'\]\) and no such BVH file",
    ):
        load_cmu_motion("02_01")
    other = tmp_path / "arm.bvh"
    other.write_text(
        "HIERARCHY\nROOT Base\n{\nOFFSET 0 0 0\nCHANNELS 3 Xposition Yposition Zposition\n"
        "End Site\n{\nOFFSET 0 1 0\n}\n}\nMOTION\nFrames: 2\nFrame Time: 0.1\n0 0 0\n1 1 1\n"
    )
    with pytest.raises(BvhError, match=r"arm\.bvh: no joint named 'RightFoot'"):
        load_cmu_motion(other)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"unit": "cm"}, "unit must be one of"),
        ({"rate_hz": 0.0}, "rate_hz must be a positive number"),
        ({"rate_hz": float("nan")}, "rate_hz must be a positive number"),
        ({"rate_hz": "50"}, "rate_hz must be a positive number"),
        ({"resample": "cubic"}, "resample must be one of"),
    ],
)
def test_bad_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        load_cmu_motion("01_01", **kwargs)


def test_splits_never_mix(clips):
    assert MOTIONS == {"train": "01_01", "test": "01_03"}
    assert motion_split("01_01") == "train" and motion_split("01_03") == "test"
    assert motion_split(clips["01_03"]) == "test"
    for unknown in ("02_01", "train", "", None):
        with pytest.raises(ValueError, match="belongs to no split"):
            motion_split(unknown)


def test_place_motion(clips):
    clip = clips["01_01"]
    placed = place_motion(clip, (1000.0, -500.0), np.pi / 2)
    x, y, z = np.moveaxis(clip.joints, -1, 0)
    # A quarter turn counter-clockwise seen from above: (x, y) -> (-y, x), then the shift.
    np.testing.assert_allclose(placed.joints, np.stack([-y + 1000.0, x - 500.0, z], axis=-1), atol=1e-9)
    np.testing.assert_allclose(placed.joints[0, sk.PELVIS, :2], [1000.0, -500.0], atol=1e-9)
    assert (placed.rate_hz, placed.unit, placed.name) == (clip.rate_hz, clip.unit, clip.name)
    assert placed.joints is not clip.joints and clip.joints[0, sk.PELVIS, 0] == pytest.approx(0.0, abs=1e-9)
    for a, b in sk.BONES:
        np.testing.assert_allclose(
            bone_lengths(placed.joints, sk.JOINT_NAMES[a], sk.JOINT_NAMES[b]),
            bone_lengths(clip.joints, sk.JOINT_NAMES[a], sk.JOINT_NAMES[b]),
            atol=1e-9,
        )

    # A proper rotation keeps which side is left: the hip-shoulder-up triple keeps its orientation.
    def handedness(j):
        hips = j[:, J("left_hip")] - j[:, J("right_hip")]
        up = j[:, J("thorax")] - j[:, sk.PELVIS]
        return np.sign(np.einsum("fd,fd->f", np.cross(hips, up), j[:, J("nose")] - j[:, J("thorax")]))

    placed_any = place_motion(clip, (3.0, 4.0), 2.0)
    np.testing.assert_array_equal(handedness(placed_any.joints), handedness(clip.joints))
    np.testing.assert_allclose(place_motion(clip, (0.0, 0.0), 0.0).joints, clip.joints)
    with pytest.raises(ValueError, match="translation_xy must be 2 finite numbers"):
        place_motion(clip, (1.0, 2.0, 3.0), 0.0)
    with pytest.raises(ValueError, match="heading_rad must be a finite scalar"):
        place_motion(clip, (1.0, 2.0), float("inf"))


def test_motion_clip_checks_shapes():
    with pytest.raises(ValueError, match=r"joints must have shape \(F, 17, 3\)"):
        MotionClip(np.zeros((4, 16, 3)), 50.0, "mm", "x", np.zeros(4))
    with pytest.raises(ValueError, match="source_frames must have shape"):
        MotionClip(np.zeros((4, 17, 3)), 50.0, "mm", "x", np.zeros(3))
    with pytest.raises(ValueError, match="unit must be one of"):
        MotionClip(np.zeros((4, 17, 3)), 50.0, "inch", "x", np.zeros(4))
