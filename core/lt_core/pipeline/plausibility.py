"""Geometric plausibility of a triangulated skeleton: which joints a robot may trust.

A joint that agrees with its views can still be absurd. Two cameras facing each other see each
other's centre near the middle of their images: a wrong 2D detection near that epipole meets
its partner's ray far away along the baseline, and the point reprojects perfectly into both
views (a wrist 50 m behind the rig, confidence 0.99, from two of the Human3.6M cameras). So the
multi-view agreement of the pipeline is not enough; a joint stays valid only if

1. it lies inside the **capture volume** (given, or the box around all the rig's camera centres
   enlarged by a margin): nothing the rig films is a hundred metres away;
2. at least ``min(2, views used)`` views **support** it: the point is in front of that camera
   (positive depth: a point behind it projects onto the image too, mirrored) and reprojects
   within a bound of that view's 2D joint (a fraction of the person's box, so it scales with the
   person's size in the image);
3. its **bones** are human: the lengths of the bones between valid joints, divided by an adult's
   (``REFERENCE_BONE_LENGTHS_MM``), give the person's scale (their median). No two joints may be
   further apart than the bones between them allow (the triangle inequality on the skeleton
   tree, times the scale and a tolerance, plus a slack for the 2D noise), and the two ends of a
   bone not much closer than its length; while a pair breaks that, the joint in the most broken
   pairs is made invalid (a wrist 3 m from the body, not its good elbow), one at a time. A
   scale outside ``HUMAN_SCALE`` (a "person" ten times an adult's size) rejects the skeleton.

Pure numpy functions on one frame's arrays; the shapes are in the docstrings. Lengths are in the
cameras' unit (``unit``), the limits in metres where they are lengths, converted here.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..camera import Camera
from ..skeleton import BONES, NUM_JOINTS
from ..units import unit_scale

# Why a joint was made invalid (the keys of PlausibilityResult.rejected and of the node's counters).
OUTSIDE_VOLUME = "outside_volume"
UNSUPPORTED = "unsupported"  # fewer than min(2, views) views in front of it and agreeing with it
BONE_LENGTH = "bone_length"
IMPLAUSIBLE_SKELETON = "implausible_skeleton"  # the whole skeleton's size is not human
REJECTION_REASONS = (OUTSIDE_VOLUME, UNSUPPORTED, BONE_LENGTH, IMPLAUSIBLE_SKELETON)

# An adult's bone lengths, mm, in BONES order: medians of the vendored CMU capture 01_01 mapped to
# the 17 joints (lt_core.datasets.mocap; tests/core/test_plausibility.py recomputes them). Only
# their ratios matter: the scale of the person is estimated per frame.
REFERENCE_BONE_LENGTHS_MM = np.array(
    [424, 420, 75, 423, 404, 75, 163, 173, 149, 150, 195, 296, 194, 202, 281, 197], dtype=np.float64
)
# The person's scale relative to that adult (its median bone ratio): a small child to a giant.
HUMAN_SCALE = (0.4, 1.6)
_BONE_A = np.array([a for a, _ in BONES])
_BONE_B = np.array([b for _, b in BONES])
_MIN_BONES_FOR_SCALE = 3  # fewer valid bones say nothing about the person's scale


@dataclass(frozen=True)
class PlausibilityLimits:
    """The plausibility rules' settings (``PipelineConfig`` holds them under the same names)."""

    capture_volume_m: tuple[float, ...] | None = None  # (xmin, ymin, zmin, xmax, ymax, zmax), world, m
    # Around the camera centres' box, when capture_volume_m is None: cameras on one wall look
    # into the room, so the box must reach as far as a person can usefully be seen (a 1 m tall
    # person 10 m away is ~100 px high on a 1000 px-focal camera).
    capture_margin_m: float = 10.0
    max_reprojection: float = 0.25  # a view supports a joint within this fraction of its box side
    bone_tolerance: float = 1.6  # a bone may be this factor longer or shorter than the person's scale
    bone_slack_m: float = 0.08  # ... plus this much (the 2D noise on short bones)

    def validate(self) -> None:
        volume = self.capture_volume_m
        if volume is not None:
            v = np.asarray(volume, dtype=np.float64)
            if v.shape != (6,) or not np.isfinite(v).all() or not (v[:3] < v[3:]).all():
                raise ValueError(
                    "capture_volume_m must be 6 finite numbers (xmin, ymin, zmin, xmax, ymax, zmax) with "
                    f"each min below its max, got {volume!r}"
                )
        if not (np.isfinite(self.capture_margin_m) and self.capture_margin_m >= 0.0):
            raise ValueError(f"capture_margin_m must be >= 0, got {self.capture_margin_m}")
        if not (np.isfinite(self.max_reprojection) and self.max_reprojection > 0.0):
            raise ValueError(f"max_reprojection must be > 0, got {self.max_reprojection}")
        if not (np.isfinite(self.bone_tolerance) and self.bone_tolerance > 1.0):
            raise ValueError(f"bone_tolerance must be > 1, got {self.bone_tolerance}")
        if not (np.isfinite(self.bone_slack_m) and self.bone_slack_m >= 0.0):
            raise ValueError(f"bone_slack_m must be >= 0, got {self.bone_slack_m}")


@dataclass
class PlausibilityResult:
    """What the rules kept. ``valid`` (J,) bool; ``rejected``: reason -> joints it removed;
    ``scale``: the person's size relative to an adult (NaN when too few bones to tell)."""

    valid: np.ndarray
    rejected: dict[str, int] = field(default_factory=dict)
    scale: float = float("nan")
    reason: str = ""  # why the whole skeleton was rejected, if it was


def capture_volume(cameras: Sequence[Camera], limits: PlausibilityLimits, unit: str) -> np.ndarray:
    """(2, 3) lower and upper corner of the capture volume in ``unit``: the configured box, else
    the box around the camera centres enlarged by the margin on every side."""
    to_unit = unit_scale("m", unit)
    if limits.capture_volume_m is not None:
        return np.asarray(limits.capture_volume_m, dtype=np.float64).reshape(2, 3) * to_unit
    centres = np.stack([c.center for c in cameras])
    margin = limits.capture_margin_m * to_unit
    return np.stack([centres.min(axis=0) - margin, centres.max(axis=0) + margin])


def inside_volume(points: np.ndarray, volume: np.ndarray) -> np.ndarray:
    """(J,) bool: the (J, 3) points inside the (2, 3) box (NaN points are not)."""
    with np.errstate(invalid="ignore"):
        return ((points >= volume[0]) & (points <= volume[1])).all(axis=-1)


def depths(points: np.ndarray, cameras: Sequence[Camera]) -> np.ndarray:
    """(V, J) depth of the (J, 3) world points in each camera's frame (> 0: in front of it)."""
    R = np.stack([c.R for c in cameras])  # (V, 3, 3)
    t = np.stack([c.t for c in cameras])  # (V, 3)
    return np.einsum("vk,jk->vj", R[:, 2], points) + t[:, 2:3]


def view_support(
    points: np.ndarray,
    errors_px: np.ndarray,
    cameras: Sequence[Camera],
    box_sides_px: np.ndarray,
    max_reprojection: float,
) -> np.ndarray:
    """(V, J) bool: view v supports joint j (in front of camera v, and the reprojection error
    ``errors_px`` (V, J) within ``max_reprojection`` x that view's box side ``box_sides_px`` (V,))."""
    with np.errstate(invalid="ignore"):
        close = errors_px <= max_reprojection * np.asarray(box_sides_px, dtype=np.float64)[:, None]
        return close & (depths(points, cameras) > 0.0)


def bone_lengths(points: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """((B,) lengths of the skeleton's bones, (B,) bool both ends valid), BONES order."""
    lengths = np.linalg.norm(points[_BONE_A] - points[_BONE_B], axis=-1)
    return lengths, valid[_BONE_A] & valid[_BONE_B]


def person_scale(points: np.ndarray, valid: np.ndarray, unit: str) -> float:
    """The person's size relative to the reference adult: the median bone-length ratio over
    valid bones (NaN with fewer than three)."""
    lengths, measured = bone_lengths(points, valid)
    if measured.sum() < _MIN_BONES_FOR_SCALE:
        return float("nan")
    reference = REFERENCE_BONE_LENGTHS_MM * unit_scale("mm", unit)
    return float(np.median(lengths[measured] / reference[measured]))


def _path_lengths(bone_lengths_: np.ndarray) -> np.ndarray:
    """(J, J) length of the skeleton-tree path between every two joints for (B,) bone lengths
    in BONES order (Floyd-Warshall on 17 joints: once, at import)."""
    path = np.full((NUM_JOINTS, NUM_JOINTS), np.inf)
    np.fill_diagonal(path, 0.0)
    path[_BONE_A, _BONE_B] = path[_BONE_B, _BONE_A] = bone_lengths_
    for k in range(NUM_JOINTS):
        path = np.minimum(path, path[:, k : k + 1] + path[k : k + 1, :])
    return path


# The triangle inequality's bound: two joints are never further apart than the bones between them.
REFERENCE_PATH_LENGTHS_MM = _path_lengths(REFERENCE_BONE_LENGTHS_MM)
_IS_BONE = np.zeros((NUM_JOINTS, NUM_JOINTS), dtype=bool)
_IS_BONE[_BONE_A, _BONE_B] = _IS_BONE[_BONE_B, _BONE_A] = True


def bad_pairs(points: np.ndarray, valid: np.ndarray, scale: float, limits: PlausibilityLimits, unit: str):
    """(J, J) bool, symmetric: pairs of valid joints no human body connects.

    Every pair is too far apart if its distance exceeds ``high`` x its reference path length x
    ``bone_tolerance`` + ``bone_slack_m`` (a wrist 3 m from its shoulder, whatever happened to the
    elbow in between); the two joints of a bone are also too close below ``low`` x its length /
    ``bone_tolerance`` - slack. ``low`` = ``high`` = ``scale``, or the ends of ``HUMAN_SCALE``
    when the scale is unknown (NaN: too few bones to tell).
    """
    distance = np.linalg.norm(points[:, None] - points[None, :], axis=-1)
    reference = REFERENCE_PATH_LENGTHS_MM * unit_scale("mm", unit)
    low, high = (scale, scale) if np.isfinite(scale) else HUMAN_SCALE
    slack = limits.bone_slack_m * unit_scale("m", unit)
    tol = limits.bone_tolerance
    with np.errstate(invalid="ignore"):
        too_far = distance > high * reference * tol + slack
        too_close = _IS_BONE & (distance < low * reference / tol - slack)
    return (too_far | too_close) & valid[:, None] & valid[None, :]


def reject_bone_outliers(
    points: np.ndarray, valid: np.ndarray, limits: PlausibilityLimits, unit: str
) -> tuple[np.ndarray, float]:
    """((J,) bool valid after removing joints no human body could connect to the others, the
    person's scale).

    Greedy: while a pair is bad (``bad_pairs``), the valid joint in the most bad pairs goes (a
    wrong wrist is in a bad pair with most joints, its good elbow only with the wrist); the scale
    is re-estimated after each removal. At most J rounds of vectorised work on (J, J) arrays.
    """
    valid = valid.copy()
    scale = person_scale(points, valid, unit)
    for _ in range(NUM_JOINTS):
        bad = bad_pairs(points, valid, scale, limits, unit)
        if not bad.any():
            break
        # Lexicographic: the most bad pairs, then the furthest from the others' median (of the
        # two ends of a bone that is only too short, the one off the body).
        spread = np.linalg.norm(points - np.median(points[valid], axis=0), axis=-1)
        spread = np.where(valid, spread, 0.0)
        score = np.where(valid, bad.sum(axis=1) + 0.5 * spread / (spread.max() + 1e-12), -np.inf)
        valid[int(np.argmax(score))] = False
        scale = person_scale(points, valid, unit)
    return valid, scale


def check_plausibility(
    points: np.ndarray,
    valid: np.ndarray,
    support: np.ndarray,
    volume: np.ndarray,
    limits: PlausibilityLimits,
    unit: str,
) -> PlausibilityResult:
    """The rules of the module docstring on one skeleton.

    Args:
        points: (J, 3) triangulated joints in ``unit`` (NaN allowed where invalid).
        valid: (J,) bool, what the model and the agreement gate called valid.
        support: (V, J) bool ``view_support`` of the V views used.
        volume: (2, 3) ``capture_volume``.
    """
    valid = np.asarray(valid, dtype=bool)
    rejected = dict.fromkeys(REJECTION_REASONS, 0)
    keep = valid & inside_volume(points, volume)
    rejected[OUTSIDE_VOLUME] = int((valid & ~keep).sum())
    needed = min(2, support.shape[0])
    supported = keep & (support.sum(axis=0) >= needed)
    rejected[UNSUPPORTED] = int((keep & ~supported).sum())
    after_bones, scale = reject_bone_outliers(points, supported, limits, unit)
    rejected[BONE_LENGTH] = int((supported & ~after_bones).sum())
    reason = ""
    if np.isfinite(scale) and not HUMAN_SCALE[0] <= scale <= HUMAN_SCALE[1]:
        rejected[IMPLAUSIBLE_SKELETON] = int(after_bones.sum())
        reason = (
            f"implausible skeleton: its bones are {scale:.2g} times an adult's "
            f"(human: {HUMAN_SCALE[0]:g} to {HUMAN_SCALE[1]:g})"
        )
        for factor, other in ((1e-3, "m"), (1e3, "mm")):
            if other != unit and factor / 3.0 <= scale <= factor * 3.0:
                # A thousand times off: the cameras' numbers are in the other unit.
                reason += f"; are the cameras in {other}, not {unit}? (e.g. load_rig(path, unit='{other}'))"
        after_bones = np.zeros_like(after_bones)
    return PlausibilityResult(after_bones, rejected, scale, reason)
