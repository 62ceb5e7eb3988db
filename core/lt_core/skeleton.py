"""The 17-joint Human3.6M skeleton used throughout (order of the published implementation)."""

from __future__ import annotations

JOINT_NAMES: tuple[str, ...] = (
    "right_ankle",
    "right_knee",
    "right_hip",
    "left_hip",
    "left_knee",
    "left_ankle",
    "pelvis",
    "spine",
    "thorax",
    "head_top",
    "right_wrist",
    "right_elbow",
    "right_shoulder",
    "left_shoulder",
    "left_elbow",
    "left_wrist",
    "nose",
)
NUM_JOINTS = len(JOINT_NAMES)
PELVIS = JOINT_NAMES.index("pelvis")

# Parent-child pairs for drawing; every joint is reached from the pelvis.
BONES: tuple[tuple[int, int], ...] = (
    (0, 1),
    (1, 2),
    (2, 6),
    (5, 4),
    (4, 3),
    (3, 6),
    (6, 7),
    (7, 8),
    (8, 16),
    (9, 16),
    (8, 12),
    (11, 12),
    (10, 11),
    (8, 13),
    (13, 14),
    (14, 15),
)

# Left/right mirror of each joint index (for flips and for side-aware colouring).
MIRROR: tuple[int, ...] = (5, 4, 3, 2, 1, 0, 6, 7, 8, 9, 15, 14, 13, 12, 11, 10, 16)


def side_of(joint: int) -> str:
    """'left', 'right' or 'centre' for a joint index."""
    name = JOINT_NAMES[joint]
    return "left" if name.startswith("left") else "right" if name.startswith("right") else "centre"
