"""Several people in one scene: their windows of the motion, their places and walks, kept apart.

Every person of a scene plays their own window of the dataset's one motion (windows never
overlap, so no two people move alike), turned to their own heading and put at their own place in
the rig's capture volume. Each person stays inside at least two used cameras in every frame
(``visible_views``), as a lone person does.

Paths (``SynthConfig.paths``):

- ``"static"``: people move as captured (the capture's own steps only); every two pelvises stay
  ``MIN_PERSON_DISTANCE_MM`` apart in every frame, so the bodies do not interpenetrate, while
  they may hide each other in a view.
- ``"crossing"``: each root also walks a straight line at ``WALK_SPEED_MM_S`` (the person turned
  to face it on average). Persons 1 and 2 (and 3 and 4) are a crossing pair: both ground paths
  pass through one point of the volume, at frames far enough apart that the pelvises come no
  closer than ``CROSSING_CLOSEST_MM[0]`` in 3D and, for a close pass, do come closer than
  ``CROSSING_CLOSEST_MM[1]`` on the ground. Persons of different pairs (and a third person alone) stay
  ``MIN_PERSON_DISTANCE_MM`` apart.

Distances are those of the pelvises, in 3D, at the rendered frames. Lengths in mm, times in s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import skeleton as sk
from ..datasets.mocap import place_motion
from .body import body_frame

__all__ = [
    "CROSSING_ANGLE_DEG",
    "CROSSING_CLOSEST_MM",
    "MIN_PERSON_DISTANCE_MM",
    "WALK_SPEED_MM_S",
    "Placement",
    "disjoint_windows",
    "pelvis_distances",
    "place_people",
    "visible_views",
]

MIN_PERSON_DISTANCE_MM = 600.0  # between the pelvises of two people, in every frame
# A crossing pair's pelvises: at least lo apart in 3D in every frame, closer than hi on the
# ground (horizontally) in one (a close pass).
CROSSING_CLOSEST_MM = (300.0, 600.0)
WALK_SPEED_MM_S = (500.0, 1200.0)  # speed of the straight walk of "crossing" paths
CROSSING_ANGLE_DEG = (45.0, 135.0)  # angle between the two walks of a crossing pair
# Trajectory centres (static) and crossing points lie this far from the rig's centre at most:
# a base radius and more room per extra person.
SPREAD_MM = (800.0, 350.0)
CROSSING_POINT_MM = 600.0
GROUP_TRIES = 60  # draws of one person (or crossing pair) before the scene starts over
SCENE_TRIES = 40
_VISIBILITY_MARGIN_MM = 150.0  # body surface beyond the joints (hands, feet, hair)


def visible_views(joints: np.ndarray, cameras, margin_mm: float = _VISIBILITY_MARGIN_MM) -> np.ndarray:
    """(F, V) bool: every joint of the frame is in front of the camera and inside its image,
    ``margin_mm`` (projected at the joint's depth) away from the border.

    Args:
        joints: (F, J, 3) world mm.
    """
    f, j, _ = joints.shape
    out = np.zeros((f, len(cameras)), dtype=bool)
    pts = joints.reshape(-1, 3)
    for v, cam in enumerate(cameras):
        depth = cam.depth(pts)
        uv = cam.project(pts)
        with np.errstate(invalid="ignore", divide="ignore"):
            margin = cam.fx * margin_mm / depth
        inside = (
            (depth > margin_mm)
            & (uv[:, 0] >= margin)
            & (uv[:, 0] <= cam.width - 1 - margin)
            & (uv[:, 1] >= margin)
            & (uv[:, 1] <= cam.height - 1 - margin)
        )
        out[:, v] = inside.reshape(f, j).all(axis=1)
    return out


@dataclass(frozen=True)
class Placement:
    """Where one person of a scene is: ``place_motion(window, translation_xy, heading_rad)`` plus
    the walk ``velocity_xy * (t - t0)``, ``t0`` the time of window frame ``walk_origin_frame``.

    Attributes:
        translation_xy: (2,) mm.
        heading_rad: turn about the vertical axis (before the shift).
        velocity_xy: (2,) mm/s of the straight walk; zeros for static paths.
        walk_origin_frame: window frame where the walk adds nothing (a crossing pair's crossing).
        joints: (F, 17, 3) the placed window, world mm.
    """

    translation_xy: np.ndarray
    heading_rad: float
    velocity_xy: np.ndarray
    walk_origin_frame: int
    joints: np.ndarray

    def to_json(self) -> dict:
        """The placement's numbers (not the joints) for a manifest."""
        return {
            "translation_xy_mm": [float(v) for v in self.translation_xy],
            "heading_rad": float(self.heading_rad),
            "walk_velocity_mm_s": [float(v) for v in self.velocity_xy],
            "walk_origin_frame": int(self.walk_origin_frame),
        }


def disjoint_windows(num_frames: int, count: int, people: int, rng: np.random.Generator) -> np.ndarray:
    """(people,) random start frames of ``count``-frame windows that do not overlap.

    The windows lie in ``0 .. num_frames - 1`` in a random order of the people. Raises
    ``ValueError`` when they do not fit (``people * count > num_frames``).
    """
    slack = num_frames - people * count
    if slack < 0:
        raise ValueError(
            f"{people} people need {people} windows of {count} frames that do not overlap: the motion "
            f"has {num_frames} at this rate and stride; use fewer frames or fewer people"
        )
    offsets = np.sort(rng.integers(0, slack + 1, size=people))
    return (offsets + np.arange(people) * count)[rng.permutation(people)]


def pelvis_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(F,) 3D distances between the pelvises of two people's (F, 17, 3) joints."""
    return np.linalg.norm(a[:, sk.PELVIS] - b[:, sk.PELVIS], axis=-1)


def _rotation(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def _facing_rad(joints: np.ndarray) -> float:
    """The mean facing (angle of the trunk's forward direction, from +x) of (F, 17, 3) joints."""
    forward = np.array([body_frame(pose)[1][:2] for pose in joints]).sum(axis=0)
    return math.atan2(forward[1], forward[0])


def _walked(window, shift, heading: float, velocity, origin: int) -> Placement:
    """The ``Placement`` of ``window`` turned, shifted and walking (see ``Placement``)."""
    shift, velocity = np.asarray(shift, dtype=np.float64), np.asarray(velocity, dtype=np.float64)
    joints = place_motion(window, shift, heading).joints
    t = (np.arange(window.num_frames) - origin) / window.rate_hz
    walk = np.zeros((window.num_frames, 1, 3))
    walk[:, 0, :2] = t[:, None] * velocity
    return Placement(shift, float(heading), velocity, int(origin), joints + walk)


def _random_xy(rng: np.random.Generator, center_xy, radius: float) -> np.ndarray:
    """A point uniform in the disc of ``radius`` around ``center_xy``."""
    r = radius * math.sqrt(rng.uniform())
    angle = rng.uniform(0, 2 * np.pi)
    return np.asarray(center_xy) + r * np.array([math.cos(angle), math.sin(angle)])


def _static(window, center_xy, spread: float, rng) -> list[Placement]:
    """A random heading and a trajectory centre within ``spread`` of the volume's centre."""
    heading = rng.uniform(-np.pi, np.pi)
    rotated = window.joints[:, sk.PELVIS, :2] @ _rotation(heading).T
    mid = 0.5 * (rotated.min(axis=0) + rotated.max(axis=0))
    shift = _random_xy(rng, center_xy, spread) - mid
    return [_walked(window, shift, heading, np.zeros(2), 0)]


def _walker(window, facing: float, point_xy, direction: float, speed: float, origin: int) -> Placement:
    """A walk in ``direction`` at ``speed`` that passes ``point_xy`` at window frame ``origin``,
    the person (whose mean facing is ``facing``) turned to face it."""
    heading = direction - facing
    pelvis = window.joints[origin, sk.PELVIS, :2] @ _rotation(heading).T
    velocity = speed * np.array([math.cos(direction), math.sin(direction)])
    return _walked(window, point_xy - pelvis, heading, velocity, origin)


def _middle_frame(rng, num_frames: int) -> int:
    """A random frame of the window's middle half."""
    return int(rng.integers(num_frames // 4, num_frames - num_frames // 4))


def _lone_walker(window, facing: float, center_xy, spread: float, rng) -> list[Placement]:
    """A walk in a random direction through a random point within ``spread`` of the centre."""
    direction = rng.uniform(-np.pi, np.pi)
    point = _random_xy(rng, center_xy, spread)
    speed = rng.uniform(*WALK_SPEED_MM_S)
    return [_walker(window, facing, point, direction, speed, _middle_frame(rng, window.num_frames))]


def _crossing_frames(first: Placement, second, heading: float, velocity, point_xy):
    """(F,) closest 3D and (F,) closest ground distances between the pelvises of ``first`` and of
    the second walk, for each crossing frame of the second walk.

    The second person walks with ``velocity`` from ``place_motion(second, 0, heading)`` shifted
    so that its pelvis is at ``point_xy`` at the crossing frame.
    """
    pelvis = place_motion(second, np.zeros(2), heading).joints[:, sk.PELVIS]
    frames = np.arange(second.num_frames)
    closest, ground = np.empty(second.num_frames), np.empty(second.num_frames)
    for origin in frames:
        moved = pelvis.copy()
        walk = ((frames - origin) / second.rate_hz)[:, None] * velocity
        moved[:, :2] += point_xy - pelvis[origin, :2] + walk
        gap = moved - first.joints[:, sk.PELVIS]
        closest[origin] = np.linalg.norm(gap, axis=-1).min()
        ground[origin] = np.linalg.norm(gap[:, :2], axis=-1).min()
    return closest, ground


def _crossing_pair(windows, facings, center_xy, rng) -> list[Placement] | None:
    """Two walks through one crossing point, the second crossing at a frame that makes a close
    but not too close pass (``CROSSING_CLOSEST_MM``); None when no frame does.

    The first crosses at a random inner frame of its window (not the first or the last: the paths
    cross, they do not end on each other), the second at an inner frame drawn from those that
    keep the pelvises ``CROSSING_CLOSEST_MM[0]`` apart in 3D and bring them closer than
    ``CROSSING_CLOSEST_MM[1]`` on the ground (a crouching person passes under that in 3D).
    """
    first, second = windows
    point = _random_xy(rng, center_xy, CROSSING_POINT_MM)
    direction = rng.uniform(-np.pi, np.pi)
    speed = rng.uniform(*WALK_SPEED_MM_S)
    a = _walker(first, facings[0], point, direction, speed, int(rng.integers(1, first.num_frames - 1)))
    turn = rng.uniform(*np.radians(CROSSING_ANGLE_DEG)) * (1 if rng.random() < 0.5 else -1)
    direction_b, speed_b = direction + turn, rng.uniform(*WALK_SPEED_MM_S)
    velocity_b = speed_b * np.array([math.cos(direction_b), math.sin(direction_b)])
    closest, ground = _crossing_frames(a, second, direction_b - facings[1], velocity_b, point)
    lo, hi = CROSSING_CLOSEST_MM
    fit = (closest >= lo) & (ground < hi)
    fit[[0, -1]] = False  # a crossing at a window's end would only touch the other path
    origins = np.flatnonzero(fit)
    if not len(origins):
        return None
    origin = int(origins[rng.integers(len(origins))])
    return [a, _walker(second, facings[1], point, direction_b, speed_b, origin)]


def _groups(people: int, paths: str) -> list[tuple[int, ...]]:
    """The people drawn together: crossing pairs (0, 1), (2, 3), or one by one."""
    if paths == "crossing":
        return [tuple(range(i, min(i + 2, people))) for i in range(0, people, 2)]
    return [(p,) for p in range(people)]


def _fits(candidate: list[Placement], placed: list[Placement], cams, min_views: int) -> bool:
    """Every new person inside ``min_views`` cameras in every frame and clear of those placed."""
    for person in candidate:
        if visible_views(person.joints, cams).sum(axis=1).min() < min_views:
            return False
        for other in placed:
            if pelvis_distances(person.joints, other.joints).min() < MIN_PERSON_DISTANCE_MM:
                return False
    return True


def place_people(
    windows,
    rig,
    active,
    rng: np.random.Generator,
    *,
    paths: str = "static",
    min_views: int = 2,
) -> list[Placement]:
    """Places of a scene's people (see the module notes), one per window, in order.

    People are drawn one by one (crossing pairs together), each kept if it fits beside those
    before it; a person that fits nowhere in ``GROUP_TRIES`` draws starts the scene over.

    Args:
        windows: the people's ``MotionClip`` windows (same frame count and rate).
        rig: the ``Rig``; ``active``: (C,) bool, its used cameras.
        paths: "static" or "crossing".
    Raises:
        ValueError: no placement in ``SCENE_TRIES`` scenes (windows too long for the volume).
    """
    if paths == "crossing" and windows[0].num_frames < 3:
        raise ValueError(f"crossing paths need windows of 3 frames or more, got {windows[0].num_frames}")
    cams = [c for c, on in zip(rig.cameras, active) if on]
    center = np.asarray(rig.center[:2], dtype=np.float64)
    spread = SPREAD_MM[0] + SPREAD_MM[1] * (len(windows) - 1)
    facings = [_facing_rad(w.joints) for w in windows] if paths == "crossing" else None
    for _scene in range(SCENE_TRIES):
        placed: list[Placement] = []
        for group in _groups(len(windows), paths):
            for _attempt in range(GROUP_TRIES):
                if len(group) == 2:
                    pair = [windows[p] for p in group]
                    candidate = _crossing_pair(pair, [facings[p] for p in group], center, rng)
                elif paths == "crossing":
                    candidate = _lone_walker(windows[group[0]], facings[group[0]], center, spread, rng)
                else:
                    candidate = _static(windows[group[0]], center, spread, rng)
                if candidate is not None and _fits(candidate, placed, cams, min_views):
                    placed += candidate
                    break
            else:
                break
        if len(placed) == len(windows):
            return placed
    window = windows[0]
    raise ValueError(
        f"could not place {len(windows)} people ({paths} paths) with {window.num_frames} frames of motion "
        f"{window.name!r} each inside {min_views} cameras of rig {rig.name!r}, apart from each other: use "
        f"fewer frames (or a larger every_nth), fewer people or more cameras"
        + (
            f" (crossing walks go {WALK_SPEED_MM_S[0] / 1000:g}-{WALK_SPEED_MM_S[1] / 1000:g} m/s for the "
            f"window's {window.num_frames / window.rate_hz:.1f} s)"
            if paths == "crossing"
            else ""
        )
    )
