"""BVH reading and forward kinematics, checked on hand-made files whose answers are worked out by hand."""

import gzip
import re
from pathlib import Path

import numpy as np
import pytest

import lt_core
from lt_core.datasets.bvh import (
    BvhError,
    BvhFileNotFoundError,
    forward_kinematics,
    load_bvh,
    local_rotations,
)

CMU_DIR = Path(lt_core.__file__).parent / "data" / "cmu_mocap"

# A base with a shoulder one unit up and a two-bone arm along +x. The root lists its positions in
# Z X Y order; the shoulder rotates in Z Y X order, the elbow in X Y Z order.
ARM = """HIERARCHY
ROOT Base
{
\tOFFSET 0 0 0
\tCHANNELS 6 Zposition Xposition Yposition Zrotation Yrotation Xrotation
\tJOINT Shoulder
\t{
\t\tOFFSET 0 1 0
\t\tCHANNELS 3 Zrotation Yrotation Xrotation
\t\tJOINT Elbow
\t\t{
\t\t\tOFFSET 1 0 0
\t\t\tCHANNELS 3 Xrotation Yrotation Zrotation
\t\t\tEnd Site
\t\t\t{
\t\t\t\tOFFSET 1 0 0
\t\t\t}
\t\t}
\t}
}
MOTION
Frames: 4
Frame Time: 0.04
0 0 0 0 0 0  0 0 0  0 0 0
0 0 0 0 0 0  90 0 0  0 0 0
30 10 20 0 0 0  0 0 0  90 90 0
0 0 0 90 0 90  0 0 0  0 0 0
"""
ARM_MOTION_LINE = ARM.splitlines().index("MOTION") + 1  # 1-based line number of "MOTION"

# Positions of Base, Shoulder, Elbow, Elbow_End per frame, worked out by hand:
EXPECTED = np.array(
    [
        # rest pose
        [[0, 0, 0], [0, 1, 0], [1, 1, 0], [2, 1, 0]],
        # shoulder Rz(90) turns the arm from +x to +y
        [[0, 0, 0], [0, 1, 0], [0, 2, 0], [0, 3, 0]],
        # base moved to (10, 20, 30); elbow Rx(90) @ Ry(90): (1,0,0) -Ry-> (0,0,-1) -Rx-> (0,1,0)
        # (the reversed product Ry @ Rx would send the forearm to (0,0,-1))
        [[10, 20, 30], [10, 21, 30], [11, 21, 30], [11, 22, 30]],
        # base Rz(90) @ Rx(90): (0,1,0) -> (0,0,1) -> (0,0,1); (1,0,0) -> (1,0,0) -> (0,1,0)
        [[0, 0, 0], [0, 0, 1], [0, 1, 1], [0, 2, 1]],
    ],
    dtype=float,
)


def write(tmp_path: Path, text: str, name: str = "arm.bvh") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_hierarchy_is_parsed(tmp_path):
    m = load_bvh(write(tmp_path, ARM))
    assert m.joint_names == ("Base", "Shoulder", "Elbow", "Elbow_End")
    np.testing.assert_array_equal(m.parents, [-1, 0, 1, 2])
    np.testing.assert_array_equal(m.offsets, [[0, 0, 0], [0, 1, 0], [1, 0, 0], [1, 0, 0]])
    assert m.channels[0] == ("Zposition", "Xposition", "Yposition", "Zrotation", "Yrotation", "Xrotation")
    assert m.channels[2] == ("Xrotation", "Yrotation", "Zrotation")
    assert m.channels[3] == ()
    np.testing.assert_array_equal(m.channel_starts, [0, 6, 9, -1])
    np.testing.assert_array_equal(m.is_end_site, [False, False, False, True])
    assert m.frame_time == 0.04 and m.rate_hz == pytest.approx(25.0)
    assert m.motion.shape == (4, 12) and m.num_frames == 4 and m.num_channels == 12
    assert m.motion[2, 0] == 30 and m.motion[3, 3] == 90
    assert m.joint_index("Elbow") == 2


def test_forward_kinematics_by_hand(tmp_path):
    m = load_bvh(write(tmp_path, ARM))
    positions = forward_kinematics(m)
    assert positions.shape == (4, 4, 3) and positions.dtype == np.float64
    np.testing.assert_allclose(positions, EXPECTED, atol=1e-12)


def test_frame_selection(tmp_path):
    m = load_bvh(write(tmp_path, ARM))
    np.testing.assert_allclose(forward_kinematics(m, slice(1, 3)), EXPECTED[1:3], atol=1e-12)
    np.testing.assert_allclose(forward_kinematics(m, [3, 0]), EXPECTED[[3, 0]], atol=1e-12)
    np.testing.assert_allclose(forward_kinematics(m, 2), EXPECTED[[2]], atol=1e-12)
    with pytest.raises(ValueError, match="frames"):
        forward_kinematics(m, [4])
    with pytest.raises(ValueError, match="frames"):
        forward_kinematics(m, [0.5])


def test_local_rotation_order(tmp_path):
    m = load_bvh(write(tmp_path, ARM))
    rot = local_rotations(m)
    # Elbow at frame 2: Rx(90) @ Ry(90) has columns (0,1,0), (1,0,0), (0,0,-1).
    np.testing.assert_allclose(rot[2, 2], [[0, 0, 1], [1, 0, 0], [0, 1, 0]], atol=1e-12)
    np.testing.assert_allclose(rot[:, 3], np.broadcast_to(np.eye(3), (4, 3, 3)))


def test_gzip_reads_the_same(tmp_path):
    plain = load_bvh(write(tmp_path, ARM))
    packed = tmp_path / "arm.bvh.gz"
    packed.write_bytes(gzip.compress(ARM.encode()))
    zipped = load_bvh(packed)
    assert zipped.joint_names == plain.joint_names
    np.testing.assert_array_equal(zipped.motion, plain.motion)
    assert zipped.source == str(packed)


def test_cmu_capture_is_rigid():
    m = load_bvh(CMU_DIR / "01_01.bvh.gz")
    assert (m.num_frames, m.num_channels) == (2752, 96)
    assert m.num_joints == 31 + 7 and int(m.is_end_site.sum()) == 7
    frames = slice(0, None, 50)
    positions = forward_kinematics(m, frames)
    child = np.arange(m.num_joints)[m.parents >= 0]
    lengths = np.linalg.norm(positions[:, child] - positions[:, m.parents[child]], axis=-1)
    np.testing.assert_allclose(
        lengths, np.broadcast_to(np.linalg.norm(m.offsets[child], axis=-1), lengths.shape), atol=1e-9
    )
    rot = local_rotations(m, frames)
    np.testing.assert_allclose(
        rot @ np.swapaxes(rot, -1, -2), np.broadcast_to(np.eye(3), rot.shape), atol=1e-12
    )
    # The root channels are the root position, so forward kinematics must reproduce them.
    np.testing.assert_allclose(positions[:, 0], m.motion[frames, :3])


def replace_motion(text: str, old: str, new: str) -> str:
    assert old in text
    return text.replace(old, new, 1)


def test_missing_file(tmp_path):
    path = tmp_path / "absent.bvh"
    with pytest.raises(BvhFileNotFoundError, match=re.escape(str(path)) + ".*not found") as info:
        load_bvh(path)
    assert isinstance(info.value, ValueError) and isinstance(info.value, FileNotFoundError)


def test_truncated_motion(tmp_path):
    path = write(tmp_path, ARM.rsplit("0 0 0 90", 1)[0])
    with pytest.raises(BvhError, match=r"arm\.bvh: truncated motion: the header says 4 frames, found 3"):
        load_bvh(path)


def test_truncated_hierarchy(tmp_path):
    path = write(tmp_path, ARM[: ARM.index("End Site")])
    with pytest.raises(BvhError, match=r"arm\.bvh: no MOTION section"):
        load_bvh(path)
    path = write(tmp_path, ARM.replace("\t\t}\n\t}\n}\nMOTION", "\t\t}\nMOTION"))
    with pytest.raises(BvhError, match=r"arm\.bvh: line \d+: file ends in the HIERARCHY section"):
        load_bvh(path)


def test_channel_count_mismatch(tmp_path):
    path = write(tmp_path, replace_motion(ARM, "0 0 0 0 0 0  90 0 0  0 0 0", "0 0 0 0 0 0  90 0 0  0 0"))
    line = ARM_MOTION_LINE + 4
    with pytest.raises(
        BvhError, match=rf"arm\.bvh: line {line}: channel count mismatch: 11 values, .* 12 channels"
    ):
        load_bvh(path)


@pytest.mark.parametrize("token", ["abc", "nan", "1e999", "1,5"])
def test_bad_numbers(tmp_path, token):
    path = write(tmp_path, replace_motion(ARM, "30 10 20", f"30 {token} 20"))
    line = ARM_MOTION_LINE + 5
    with pytest.raises(
        BvhError, match=rf"arm\.bvh: line {line}: value 2 is not a finite number: '{re.escape(token)}'"
    ):
        load_bvh(path)


def test_bad_offset(tmp_path):
    path = write(tmp_path, ARM.replace("OFFSET 0 1 0", "OFFSET 0 one 0"))
    with pytest.raises(BvhError, match=r"arm\.bvh: line 8: OFFSET y must be a number, found 'one'"):
        load_bvh(path)


def test_bad_channels(tmp_path):
    with pytest.raises(BvhError, match=r"arm\.bvh: line \d+: joint 'Elbow' has unknown channel 'Wrotation'"):
        load_bvh(
            write(tmp_path, ARM.replace("3 Xrotation Yrotation Zrotation", "3 Xrotation Wrotation Zrotation"))
        )
    with pytest.raises(BvhError, match=r"joint 'Elbow' lists a channel twice"):
        load_bvh(
            write(tmp_path, ARM.replace("3 Xrotation Yrotation Zrotation", "3 Xrotation Xrotation Zrotation"))
        )


def test_bad_header(tmp_path):
    with pytest.raises(
        BvhError, match=r"arm\.bvh: line \d+: Frame Time must be a positive number, found '0'"
    ):
        load_bvh(write(tmp_path, ARM.replace("Frame Time: 0.04", "Frame Time: 0")))
    with pytest.raises(
        BvhError, match=r"arm\.bvh: line \d+: Frames must be a non-negative integer, found 'four'"
    ):
        load_bvh(write(tmp_path, ARM.replace("Frames: 4", "Frames: four")))
    with pytest.raises(BvhError, match=r"arm\.bvh: line \d+: 1 frame lines beyond the 3 frames"):
        load_bvh(write(tmp_path, ARM.replace("Frames: 4", "Frames: 3")))


def test_corrupt_gzip(tmp_path):
    path = tmp_path / "arm.bvh.gz"
    path.write_bytes(gzip.compress(ARM.encode())[:-20])
    with pytest.raises(BvhError, match=r"arm\.bvh\.gz: corrupt gzip data"):
        load_bvh(path)
