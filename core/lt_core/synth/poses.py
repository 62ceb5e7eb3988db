"""Pose diversity for rendered training data: mirrored skeletons and perturbed limb angles.

The vendored training capture (CMU 01_01) is one motion of one person, so a network trained on
its poses alone meets unseen limb configurations in the held-out motion (01_03). These functions
make new, anatomically connected poses from captured ones before they are rendered:

- :func:`mirror_pose` reflects a pose through the body's own sagittal plane and swaps the left and
  right joints: the left arm then does what the right arm did, a pose the capture never had.
- :func:`perturb_pose` turns each limb segment (and the upper body and head) about its proximal
  joint by a random rotation, children following their parents, so bone lengths are kept exactly.

Both work on (F, 17, 3) batches in the ``lt_core.skeleton`` order and any length unit; world z is
up. They are used by :func:`lt_core.synth.generate_dataset` (``mirror_prob``, ``pose_jitter_deg``)
for training sets only: the held-out motion is rendered as captured.
"""

from __future__ import annotations

import numpy as np

from .. import skeleton

__all__ = ["PIVOTS", "mirror_pose", "perturb_pose", "random_rotations"]

_J = {name: i for i, name in enumerate(skeleton.JOINT_NAMES)}


def _subtree(root: str) -> tuple[int, ...]:
    """Indices of the joints below ``root`` in the pelvis-rooted skeleton (``root`` excluded)."""
    children: dict[int, list[int]] = {}
    # BONES lists (a, b) pairs in drawing order; orient them away from the pelvis first.
    seen, frontier = {skeleton.PELVIS}, [skeleton.PELVIS]
    while frontier:
        parent = frontier.pop()
        for a, b in skeleton.BONES:
            child = b if a == parent else a if b == parent else None
            if child is not None and child not in seen:
                seen.add(child)
                children.setdefault(parent, []).append(child)
                frontier.append(child)
    out, stack = [], list(children.get(_J[root], []))
    while stack:
        j = stack.pop()
        out.append(j)
        stack.extend(children.get(j, []))
    return tuple(sorted(out))


# (pivot joint, joints it moves, share of the angle's standard deviation), parents before children
# so that a child's rotation acts about where its parent's rotation put it. The spine and neck
# bend less than the limbs; the shoulders far more: the training capture never lifts a wrist
# above the head (0 % of its frames; 24 % in the held-out climbing motion), and only turns of
# 90-180 degrees about the shoulder make such arms from its hanging ones (with sigma_deg = 20:
# 15 % of the frames then have a wrist above the head, 41 % one above its shoulder).
PIVOTS: tuple[tuple[int, tuple[int, ...], float], ...] = tuple(
    (_J[pivot], _subtree(pivot), share)
    for pivot, share in (
        ("spine", 0.5),
        ("thorax", 0.6),
        ("right_shoulder", 5.0),
        ("left_shoulder", 5.0),
        ("right_elbow", 1.5),
        ("left_elbow", 1.5),
        ("right_hip", 0.8),
        ("left_hip", 0.8),
        ("right_knee", 1.0),
        ("left_knee", 1.0),
    )
)


def random_rotations(rng: np.random.Generator, count: int, sigma_rad) -> np.ndarray:
    """Random rotations about uniformly distributed axes by normally distributed angles.

    Args:
        rng: the random generator.
        count: number of rotations.
        sigma_rad: standard deviation of the angle (radians), a scalar or (count,).
    Returns:
        (count, 3, 3) rotation matrices (Rodrigues' formula).
    """
    axis = rng.normal(size=(count, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True) + 1e-12
    angle = rng.normal(size=count) * np.asarray(sigma_rad, dtype=np.float64)
    x, y, z = axis.T
    k = np.zeros((count, 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -z, y, -x
    k[:, 1, 0], k[:, 2, 0], k[:, 2, 1] = z, -y, x
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


def perturb_pose(joints, rng: np.random.Generator, sigma_deg: float) -> np.ndarray:
    """Turn every limb segment of each pose about its proximal joint by a random rotation.

    Rotations (random axis, angle ~ N(0, (share * sigma_deg)^2), see ``PIVOTS``) are applied from
    the pelvis outwards, each to the pivot's whole subtree, so bone lengths and the pelvis are kept.
    The pose is then lifted where needed so that its lowest joint is no lower than before (a bent
    leg does not sink into the floor).

    Args:
        joints: (F, 17, 3) or (17, 3) positions, z up.
        rng: the random generator.
        sigma_deg: standard deviation of a limb's rotation angle in degrees (0: unchanged copy).
    Returns:
        Array of the input's shape, float64.
    """
    pose = np.array(joints, dtype=np.float64)
    single = pose.ndim == 2
    pose = pose[None] if single else pose
    if pose.ndim != 3 or pose.shape[1:] != (skeleton.NUM_JOINTS, 3):
        raise ValueError(
            f"joints must have shape (F, {skeleton.NUM_JOINTS}, 3) or ({skeleton.NUM_JOINTS}, 3), "
            f"got {np.shape(joints)}"
        )
    if not (np.isfinite(sigma_deg) and sigma_deg >= 0):
        raise ValueError(f"sigma_deg must be a non-negative number, got {sigma_deg!r}")
    if sigma_deg == 0:
        return pose[0] if single else pose
    lowest = pose[..., 2].min(axis=1)
    num = pose.shape[0]
    for pivot, moved, share in PIVOTS:
        rot = random_rotations(rng, num, np.deg2rad(sigma_deg * share))
        centre = pose[:, pivot : pivot + 1]
        pose[:, moved] = np.einsum("fab,fjb->fja", rot, pose[:, moved] - centre) + centre
    pose[..., 2] += np.maximum(0.0, lowest - pose[..., 2].min(axis=1))[:, None]
    return pose[0] if single else pose


def mirror_pose(joints) -> np.ndarray:
    """Reflect each pose through its sagittal plane and swap left and right joint labels.

    The plane is vertical, through the pelvis, with the horizontal direction from the right to the
    left hip as its normal, so the mirrored body stands where it stood and faces the same way.

    Args:
        joints: (F, 17, 3) or (17, 3) positions, z up.
    Returns:
        Array of the input's shape, float64; applying it twice gives the input back.
    """
    pose = np.asarray(joints, dtype=np.float64)
    if pose.shape[-2:] != (skeleton.NUM_JOINTS, 3) or pose.ndim not in (2, 3):
        raise ValueError(
            f"joints must have shape (F, {skeleton.NUM_JOINTS}, 3) or ({skeleton.NUM_JOINTS}, 3), "
            f"got {pose.shape}"
        )
    lateral = pose[..., _J["left_hip"], :] - pose[..., _J["right_hip"], :]
    lateral[..., 2] = 0.0
    norm = np.linalg.norm(lateral, axis=-1, keepdims=True)
    # A degenerate hip axis (hips above each other) falls back to the world x axis.
    normal = np.where(norm > 1e-9, lateral / np.maximum(norm, 1e-12), np.array([1.0, 0.0, 0.0]))[..., None, :]
    offset = pose - pose[..., skeleton.PELVIS : skeleton.PELVIS + 1, :]
    reflected = pose - 2.0 * np.sum(offset * normal, axis=-1, keepdims=True) * normal
    return reflected[..., list(skeleton.MIRROR), :]
