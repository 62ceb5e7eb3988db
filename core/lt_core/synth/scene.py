"""The random parts of a scene around the person: light, floor, occluding objects, camera effects
and a dataset's pool of lenses. Each draws from the generator it is given, in a fixed order (the
order is part of what a seed means: changing it changes every dataset).

Ranges are uniform ``(lo, hi)``; lengths in mm, colours RGB in [0, 1].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import skeleton as sk
from .primitives import Box, Cylinder
from .rigs import CAMERA_DISTANCE_MM, HALF_VIEW_MM, IMAGE_SIZES, random_lens
from .shading import Floor, Item, Light, Material

__all__ = [
    "CameraEffects",
    "random_camera_effects",
    "random_floor",
    "random_lens_pool",
    "random_light",
    "random_occluder_count",
    "random_occluders",
]

# Light: a sun-like directional light, its ambient, diffuse and fill (at the camera) shares.
LIGHT_ELEVATION_DEG = (30.0, 80.0)
LIGHT_AMBIENT = (0.25, 0.5)
LIGHT_DIFFUSE = (0.5, 0.8)
LIGHT_FILL = (0.05, 0.2)

# Floor: a checker of two related colours, the second darker and slightly shifted in hue.
FLOOR_COLOUR = (0.15, 0.85)
FLOOR_SECOND_COLOUR_FACTOR = (0.6, 0.9)
FLOOR_SECOND_COLOUR_SHIFT = 0.05
FLOOR_TILE_MM = (300.0, 1000.0)
FLOOR_TEXTURE_AMPLITUDE = (0.0, 0.12)
FLOOR_EXTENT_MM = (3000.0, 9000.0)  # half side of the floor square around the rig's centre

# Occluders: boxes or cylinders standing on the floor between a camera and the person.
OCCLUDER_COUNT = (1, 2)  # objects in a frame that has occluders (inclusive)
OCCLUDER_TRIES = 20  # draws per object before it is skipped
OCCLUDER_HEIGHT_MM = (400.0, 1800.0)
OCCLUDER_BOX_HALF_MM = (150.0, 450.0)  # horizontal half sizes of a box
OCCLUDER_CYLINDER_RADIUS_MM = (100.0, 300.0)
OCCLUDER_BOX_SHARE = 0.5  # boxes vs cylinders
OCCLUDER_MIN_PERSON_DISTANCE_MM = 900.0  # along the camera-person line, from the person
OCCLUDER_MIN_CAMERA_DISTANCE_MM = 1200.0  # along that line, from the camera
# A camera nearer the person than this (horizontally) leaves no room for an object in between.
OCCLUDER_MIN_LINE_MM = 2200.0
OCCLUDER_SIDE_OFFSET_MM = 300.0  # largest offset across that line
OCCLUDER_BODY_GAP_MM = 250.0  # clearance between the object and every joint (horizontally)
OCCLUDER_CAMERA_GAP_MM = 600.0  # clearance between the object and every camera (horizontally)
OCCLUDER_COLOUR = (0.05, 0.95)
OCCLUDER_CHECKER_SHARE = 0.5  # objects with a checker pattern instead of a solid colour
OCCLUDER_CHECKER_MM = (80.0, 300.0)

# Camera effects per view and frame (postprocess.finish_image).
BLUR_SHARE = 0.5  # views with a Gaussian blur
BLUR_SIGMA_PX = (0.3, 1.5)
NOISE_SIGMA = (0.0, 0.025)  # share of the full range
GAIN = (0.85, 1.15)


def random_light(rng: np.random.Generator) -> Light:
    """A light from a random azimuth and elevation, with random shares of ambient, diffuse and fill."""
    elevation = rng.uniform(math.radians(LIGHT_ELEVATION_DEG[0]), math.radians(LIGHT_ELEVATION_DEG[1]))
    azimuth = rng.uniform(0, 2 * np.pi)
    direction = (
        math.cos(elevation) * math.cos(azimuth),
        math.cos(elevation) * math.sin(azimuth),
        math.sin(elevation),
    )
    return Light(
        direction,
        ambient=rng.uniform(*LIGHT_AMBIENT),
        diffuse=rng.uniform(*LIGHT_DIFFUSE),
        fill=rng.uniform(*LIGHT_FILL),
    )


def random_floor(rng: np.random.Generator, center_xy) -> Floor:
    """A checkered floor square around ``center_xy`` (world mm)."""
    base = rng.uniform(*FLOOR_COLOUR, 3)
    shift = FLOOR_SECOND_COLOUR_SHIFT
    other = np.clip(base * rng.uniform(*FLOOR_SECOND_COLOUR_FACTOR) + rng.uniform(-shift, shift, 3), 0, 1)
    return Floor(
        tuple(base),
        tuple(other),
        tile=float(rng.uniform(*FLOOR_TILE_MM)),
        texture_amplitude=float(rng.uniform(*FLOOR_TEXTURE_AMPLITUDE)),
        extent=float(rng.uniform(*FLOOR_EXTENT_MM)),
        center_xy=tuple(float(v) for v in center_xy),
        texture_seed=int(rng.integers(2**31)),
    )


def _random_occluder_shape(rng: np.random.Generator, xy: np.ndarray) -> tuple[object, float]:
    """A box or a cylinder standing on the floor at ``xy``, and its horizontal reach from ``xy``."""
    height = rng.uniform(*OCCLUDER_HEIGHT_MM)
    if rng.random() < OCCLUDER_BOX_SHARE:
        half = np.array([rng.uniform(*OCCLUDER_BOX_HALF_MM), rng.uniform(*OCCLUDER_BOX_HALF_MM), height / 2])
        yaw = rng.uniform(0, np.pi)
        axes = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
        return Box(np.array([xy[0], xy[1], height / 2]), axes, half), float(np.hypot(half[0], half[1]))
    radius = rng.uniform(*OCCLUDER_CYLINDER_RADIUS_MM)
    return Cylinder(np.array([xy[0], xy[1], 0.0]), np.array([xy[0], xy[1], height]), radius), radius


def _random_occluder_material(rng: np.random.Generator) -> Material:
    colour = rng.uniform(*OCCLUDER_COLOUR, 3)
    if rng.random() < OCCLUDER_CHECKER_SHARE:
        colour2 = rng.uniform(*OCCLUDER_COLOUR, 3)
        return Material(colour, colour2, "checker", rng.uniform(*OCCLUDER_CHECKER_MM))
    return Material(colour)


def random_occluders(rng: np.random.Generator, joints: np.ndarray, cameras, *, count: int = 1) -> list[Item]:
    """Boxes or cylinders standing on the floor between a random camera and the person.

    Each object is put on the line from a camera to the pelvis, at least 0.9 m from the person
    and 1.2 m from the camera (horizontally), and kept away from every camera of the rig so that
    all views see it from the outside; draws that fit nowhere are skipped. With several people
    each draw picks the person at random, and the object keeps clear of everyone's joints.

    Args:
        joints: (17, 3) world mm of the frame's person, or (P, 17, 3) of its people.
    """
    items = []
    people = np.asarray(joints).reshape(-1, sk.NUM_JOINTS, 3)
    everyone = people.reshape(-1, 3)
    pelvis = people[0, sk.PELVIS]
    centres = np.array([c.center for c in cameras])
    for _ in range(count):
        for _attempt in range(OCCLUDER_TRIES):
            if len(people) > 1:  # one person draws nothing here: its datasets stay as they were
                pelvis = people[int(rng.integers(len(people))), sk.PELVIS]
            cam = cameras[int(rng.integers(len(cameras)))]
            to_cam = cam.center[:2] - pelvis[:2]
            dist = np.linalg.norm(to_cam)
            if dist < OCCLUDER_MIN_LINE_MM:
                break
            along = rng.uniform(OCCLUDER_MIN_PERSON_DISTANCE_MM, dist - OCCLUDER_MIN_CAMERA_DISTANCE_MM)
            side = np.array([-to_cam[1], to_cam[0]]) / dist
            offset = rng.uniform(-OCCLUDER_SIDE_OFFSET_MM, OCCLUDER_SIDE_OFFSET_MM)
            xy = pelvis[:2] + to_cam / dist * along + side * offset
            prim, reach = _random_occluder_shape(rng, xy)
            body_gap = np.linalg.norm(everyone[:, :2] - xy, axis=1).min() - reach
            cam_gap = np.linalg.norm(centres[:, :2] - xy, axis=1).min() - reach
            if body_gap < OCCLUDER_BODY_GAP_MM or cam_gap < OCCLUDER_CAMERA_GAP_MM:
                continue
            items.append(Item(prim, _random_occluder_material(rng), is_body=False))
            break
    return items


def random_occluder_count(rng: np.random.Generator) -> int:
    """How many occluders a frame that has them gets."""
    return int(rng.integers(OCCLUDER_COUNT[0], OCCLUDER_COUNT[1] + 1))


@dataclass(frozen=True)
class CameraEffects:
    """Arguments of ``postprocess.finish_image`` for one view."""

    noise_sigma: float
    blur_sigma: float
    gain: float


def random_camera_effects(rng: np.random.Generator) -> CameraEffects:
    """Blur in a share of the views, sensor noise and a gain in all of them."""
    blur = rng.uniform(*BLUR_SIGMA_PX) if rng.random() < BLUR_SHARE else 0.0
    noise_sigma = rng.uniform(*NOISE_SIGMA)
    return CameraEffects(noise_sigma=noise_sigma, blur_sigma=blur, gain=rng.uniform(*GAIN))


def random_lens_pool(rng: np.random.Generator, count: int, image_size) -> list:
    """``count`` random lenses (``rigs.random_lens``) that frame the shorter image side's half
    view (``rigs.HALF_VIEW_MM``) from the distances of random rigs' cameras.

    Args:
        image_size: (width, height) of every lens, or None: one of ``rigs.IMAGE_SIZES`` per lens.
    """
    lenses = []
    for _ in range(count):
        size = image_size or IMAGE_SIZES[int(rng.integers(len(IMAGE_SIZES)))]
        focal = 0.5 * min(size) * rng.uniform(*CAMERA_DISTANCE_MM) / rng.uniform(*HALF_VIEW_MM)
        lenses.append(random_lens(rng, size, focal))
    return lenses
