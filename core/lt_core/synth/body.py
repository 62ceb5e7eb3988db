"""A person made of shaded volumes, built from the 17 Human3.6M joints of one frame.

Limbs are capsules along the bones (so every limb joint lies on a capsule's axis and projects
onto the body), the trunk is three ellipsoids (hips, abdomen, chest) plus a shoulder capsule,
the head an ellipsoid that reaches just past the head-top joint, with a neck capsule up to joint
16 (nose), spheres for the hands and capsules for the feet.

Proportions (``BodyShape``) and clothing (``Appearance``) are drawn per sequence. Sides are told
apart by a cue that is the same in every sequence, so a network can learn it: **left limbs are
tinted with a warm hue (red to yellow) and carry bands across the limb; right limbs are tinted
with a cool hue (cyan to blue) and are plain**. The head's hair covers its back and top, so a
view also shows which way the face points.
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass

import numpy as np

from .. import skeleton as sk
from .primitives import Capsule, Ellipsoid, Sphere, cross3
from .shading import Item, Material

__all__ = [
    "BODY_SHAPE_RANGES",
    "Appearance",
    "BodyShape",
    "BodyShapeRanges",
    "body_frame",
    "body_items",
    "random_appearance",
    "random_body_shape",
]

J = sk.JOINT_NAMES.index
R_ANKLE, R_KNEE, R_HIP, L_HIP, L_KNEE, L_ANKLE = (J(n) for n in sk.JOINT_NAMES[:6])
PELVIS, SPINE, THORAX, HEAD_TOP = J("pelvis"), J("spine"), J("thorax"), J("head_top")
R_WRIST, R_ELBOW, R_SHOULDER = J("right_wrist"), J("right_elbow"), J("right_shoulder")
L_SHOULDER, L_ELBOW, L_WRIST = J("left_shoulder"), J("left_elbow"), J("left_wrist")
NOSE = J("nose")

# Hue ranges (degrees) of the side tints: the cue must not depend on the sequence.
LEFT_HUES = (-20.0, 50.0)
RIGHT_HUES = (170.0, 250.0)


@dataclass(frozen=True)
class BodyShape:
    """Sizes in mm (radii and semi-axes)."""

    thigh: float = 72.0
    shin: float = 50.0
    upper_arm: float = 44.0
    forearm: float = 36.0
    hand: float = 42.0
    foot: float = 36.0
    foot_length: float = 150.0
    neck: float = 52.0
    shoulder: float = 52.0
    head: tuple = (80.0, 95.0, 112.0)  # lateral, front-back, vertical
    chest: tuple = (150.0, 110.0)  # half width, half depth
    waist: tuple = (135.0, 105.0)
    hips: tuple = (150.0, 110.0)


@dataclass(frozen=True)
class BodyShapeRanges:
    """Uniform (lo, hi) ranges in mm of the ``BodyShape`` fields, from real adult body sizes.

    ``build`` scales the trunk and limb girths together (a slimmer or stockier person); the
    hands, feet and head are drawn without it.
    """

    build: tuple = (0.85, 1.2)
    thigh: tuple = (60.0, 78.0)
    shin: tuple = (42.0, 54.0)
    upper_arm: tuple = (36.0, 48.0)
    forearm: tuple = (29.0, 39.0)
    hand: tuple = (36.0, 46.0)
    foot: tuple = (30.0, 40.0)
    foot_length: tuple = (135.0, 165.0)
    neck: tuple = (42.0, 55.0)
    shoulder: tuple = (44.0, 58.0)
    head: tuple = ((72.0, 86.0), (88.0, 102.0), (104.0, 120.0))
    chest: tuple = ((135.0, 165.0), (95.0, 125.0))
    waist: tuple = ((115.0, 150.0), (90.0, 125.0))
    hips: tuple = ((130.0, 160.0), (95.0, 120.0))


BODY_SHAPE_RANGES = BodyShapeRanges()


def random_body_shape(rng: np.random.Generator, ranges: BodyShapeRanges = BODY_SHAPE_RANGES) -> BodyShape:
    """Proportions of an adult drawn from ``ranges`` (a slimmer or stockier build scales the trunk
    and limb girths together, with independent variation per part)."""
    build = rng.uniform(*ranges.build)

    def girth(lo_hi):
        return float(build * rng.uniform(*lo_hi))

    def size(lo_hi):
        return float(rng.uniform(*lo_hi))

    # Keyword arguments are drawn in the order written: the order is part of what a seed means.
    return BodyShape(
        thigh=girth(ranges.thigh),
        shin=girth(ranges.shin),
        upper_arm=girth(ranges.upper_arm),
        forearm=girth(ranges.forearm),
        hand=size(ranges.hand),
        foot=size(ranges.foot),
        foot_length=size(ranges.foot_length),
        neck=girth(ranges.neck),
        shoulder=girth(ranges.shoulder),
        head=tuple(size(r) for r in ranges.head),
        chest=tuple(girth(r) for r in ranges.chest),
        waist=tuple(girth(r) for r in ranges.waist),
        hips=tuple(girth(r) for r in ranges.hips),
    )


@dataclass(frozen=True)
class Appearance:
    """Colours (RGB in [0, 1]) and patterns of one person."""

    skin: tuple = (0.85, 0.68, 0.56)
    hair: tuple = (0.15, 0.1, 0.07)
    top: tuple = (0.2, 0.35, 0.6)
    bottom: tuple = (0.25, 0.25, 0.3)
    shoes: tuple = (0.1, 0.1, 0.1)
    left_tint: tuple = (0.9, 0.3, 0.1)
    right_tint: tuple = (0.1, 0.45, 0.9)
    tint_weight: float = 0.5
    band_period: float = 70.0
    band_duty: float = 0.4
    short_sleeves: bool = False
    shorts: bool = False
    top_stripes: bool = False
    top_stripe_colour: tuple = (0.9, 0.9, 0.9)
    top_stripe_period: float = 80.0


def _hsv(h_deg, s, v) -> tuple:
    return tuple(colorsys.hsv_to_rgb((h_deg % 360.0) / 360.0, s, v))


# Colours as (hue in degrees, saturation, value): a (lo, hi) pair is drawn uniformly, a number
# is fixed (and draws nothing).
SKIN_TONE_ENDS = ((0.36, 0.23, 0.16), (0.96, 0.8, 0.69))  # RGB of the darkest and lightest skin
SKIN_JITTER = 0.03  # per RGB channel, off the line between the ends
HAIR_COLOURS = (  # (colour, share of people)
    (((15.0, 40.0), (0.3, 0.8), (0.05, 0.35)), 0.7),  # black to brown
    (((35.0, 50.0), (0.4, 0.7), (0.6, 0.85)), 0.15),  # blond
    ((0.0, 0.0, (0.5, 0.8)), 0.15),  # grey
)
CLOTH_COLOUR = ((0.0, 360.0), (0.0, 0.9), (0.12, 0.95))
SHOE_COLOUR = ((0.0, 360.0), (0.0, 0.6), (0.05, 0.6))
LEFT_TINT = (LEFT_HUES, (0.7, 1.0), (0.75, 1.0))
RIGHT_TINT = (RIGHT_HUES, (0.7, 1.0), (0.75, 1.0))
TINT_WEIGHT = (0.45, 0.7)  # share of the side tint in a limb's colour
BAND_PERIOD_MM = (45.0, 90.0)  # of the bands across left limbs
BAND_DUTY = (0.3, 0.5)
SHORT_SLEEVES_SHARE = 0.35
SHORTS_SHARE = 0.2
TOP_STRIPES_SHARE = 0.3
TOP_STRIPE_PERIOD_MM = (40.0, 120.0)


def _random_hsv(rng: np.random.Generator, colour) -> tuple:
    """RGB of a (hue, saturation, value) colour whose ranges are drawn in that order."""
    h, s, v = (c if isinstance(c, (int, float)) else rng.uniform(*c) for c in colour)
    return _hsv(h, s, v)


def random_appearance(rng: np.random.Generator) -> Appearance:
    """Clothing, skin and hair colours, and the side tints within their fixed hue ranges."""
    dark, light = (np.array(end) for end in SKIN_TONE_ENDS)
    skin = dark + (light - dark) * rng.uniform(0, 1) + rng.uniform(-SKIN_JITTER, SKIN_JITTER, 3)
    # Every hair colour is drawn, then one is picked (the seed's meaning).
    hair_options = [_random_hsv(rng, colour) for colour, _ in HAIR_COLOURS]
    hair = hair_options[int(rng.choice(len(HAIR_COLOURS), p=[share for _, share in HAIR_COLOURS]))]

    def cloth():
        return _random_hsv(rng, CLOTH_COLOUR)

    return Appearance(
        skin=tuple(np.clip(skin, 0, 1).tolist()),
        hair=hair,
        top=cloth(),
        bottom=cloth(),
        shoes=_random_hsv(rng, SHOE_COLOUR),
        left_tint=_random_hsv(rng, LEFT_TINT),
        right_tint=_random_hsv(rng, RIGHT_TINT),
        tint_weight=float(rng.uniform(*TINT_WEIGHT)),
        band_period=float(rng.uniform(*BAND_PERIOD_MM)),
        band_duty=float(rng.uniform(*BAND_DUTY)),
        short_sleeves=bool(rng.random() < SHORT_SLEEVES_SHARE),
        shorts=bool(rng.random() < SHORTS_SHARE),
        top_stripes=bool(rng.random() < TOP_STRIPES_SHARE),
        top_stripe_colour=cloth(),
        top_stripe_period=float(rng.uniform(*TOP_STRIPE_PERIOD_MM)),
    )


def _mix(a, b, w) -> tuple:
    return tuple(((1 - w) * np.asarray(a) + w * np.asarray(b)).tolist())


def _normalise(v: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v)
    return v / n if n > 1e-9 else fallback


def body_frame(joints: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit (right, forward, up) of the trunk from one frame's (17, 3) joints, z-up world.

    ``right`` points from the left to the right shoulders and hips, ``up`` from the pelvis to
    the thorax; forward = up x right (facing +y with z up, the right hand is at +x).
    """
    up = _normalise(joints[THORAX] - joints[PELVIS], np.array([0.0, 0.0, 1.0]))
    right = (joints[R_SHOULDER] - joints[L_SHOULDER]) + (joints[R_HIP] - joints[L_HIP])
    right = _normalise(
        right - (right @ up) * up,
        _normalise(cross3(np.array([0.0, 1.0, 0.0]), up), np.array([1.0, 0.0, 0.0])),
    )
    forward = cross3(up, right)
    return right, forward, up


def _trunk_ellipsoid(bottom, top, right, semi_lateral, semi_depth, extra_height, shift=0.0):
    up = _normalise(top - bottom, np.array([0.0, 0.0, 1.0]))
    r = _normalise(right - (right @ up) * up, right)
    forward = cross3(up, r)
    centre = 0.5 * (bottom + top) + shift * up
    half = 0.5 * np.linalg.norm(top - bottom) + extra_height
    return Ellipsoid(centre, np.stack([r, forward, up], axis=1), (semi_lateral, semi_depth, max(half, 40.0)))


def body_items(joints, shape: BodyShape = BodyShape(), look: Appearance = Appearance()) -> list[Item]:
    """The body of one frame as renderable items (world mm).

    Args:
        joints: (17, 3) world positions in mm, ``skeleton.JOINT_NAMES`` order, z up.
        shape, look: proportions and appearance (per sequence).
    """
    j = np.asarray(joints, dtype=np.float64)
    if j.shape != (sk.NUM_JOINTS, 3) or not np.isfinite(j).all():
        raise ValueError(f"joints must be a finite ({sk.NUM_JOINTS}, 3) array, got shape {j.shape}")
    right, forward, up = body_frame(j)
    items: list[Item] = []

    def add(name, prim, material):
        items.append(Item(prim, material, True, name))

    top_mat = Material(
        look.top,
        look.top_stripe_colour,
        "bands" if look.top_stripes else "solid",
        look.top_stripe_period,
        0.5,
    )
    bottom_mat = Material(look.bottom)

    # Trunk: hips, abdomen, chest, shoulders.
    add(
        "hips",
        _trunk_ellipsoid(j[PELVIS] - 60 * up, j[PELVIS] + 60 * up, right, *shape.hips, 40.0),
        bottom_mat,
    )
    add("waist", _trunk_ellipsoid(j[PELVIS], j[SPINE], right, *shape.waist, 50.0), top_mat)
    add("chest", _trunk_ellipsoid(j[SPINE], j[THORAX], right, *shape.chest, 40.0, shift=-10.0), top_mat)
    add("shoulders", Capsule(j[L_SHOULDER], j[R_SHOULDER], shape.shoulder), top_mat)

    # Neck and head: the head reaches 8 mm past the head-top joint (hair), centred slightly in
    # front of the neck axis like a real skull.
    add("neck", Capsule(j[THORAX], j[NOSE], shape.neck), Material(look.skin))
    head_up = _normalise(j[HEAD_TOP] - j[NOSE], up)
    head_fwd = _normalise(forward - (forward @ head_up) * head_up, forward)
    head_right = cross3(head_fwd, head_up)
    lateral, depth, vertical = shape.head
    centre = j[HEAD_TOP] - (vertical - 8.0) * head_up + 12.0 * head_fwd
    add(
        "head",
        Ellipsoid(centre, np.stack([head_right, head_fwd, head_up], axis=1), shape.head),
        Material(look.skin, look.hair, "hair"),
    )

    def limb(name: str, side: str, colour, a, b, radius):
        tint = look.left_tint if side == "left" else look.right_tint
        base = _mix(colour, tint, look.tint_weight)
        if side == "left":
            mat = Material(base, _mix(base, (0.0, 0.0, 0.0), 0.55), "bands", look.band_period, look.band_duty)
        else:
            mat = Material(base)
        add(f"{side}_{name}", Capsule(a, b, radius), mat)

    for side, (sh, el, wr) in (
        ("left", (L_SHOULDER, L_ELBOW, L_WRIST)),
        ("right", (R_SHOULDER, R_ELBOW, R_WRIST)),
    ):
        limb("upper_arm", side, look.top, j[sh], j[el], shape.upper_arm)
        limb("forearm", side, look.skin if look.short_sleeves else look.top, j[el], j[wr], shape.forearm)
        fore = _normalise(j[wr] - j[el], -up)
        hand = Sphere(j[wr] + 0.8 * shape.hand * fore, shape.hand)
        tint = look.left_tint if side == "left" else look.right_tint
        add(f"{side}_hand", hand, Material(_mix(look.skin, tint, 0.5 * look.tint_weight)))

    for side, (hp, kn, an) in (("left", (L_HIP, L_KNEE, L_ANKLE)), ("right", (R_HIP, R_KNEE, R_ANKLE))):
        limb("thigh", side, look.bottom, j[hp], j[kn], shape.thigh)
        limb("shin", side, look.skin if look.shorts else look.bottom, j[kn], j[an], shape.shin)
        # Foot: from the heel under the ankle forward along the body's facing, perpendicular to
        # the shin (the skeleton has no toe joint).
        down = _normalise(j[an] - j[kn], -up)
        toe_dir = _normalise(forward - (forward @ down) * down, forward)
        heel = j[an] + 0.33 * shape.foot_length * down - 0.2 * shape.foot_length * toe_dir
        toe = heel + shape.foot_length * toe_dir + 0.1 * shape.foot_length * down
        tint = look.left_tint if side == "left" else look.right_tint
        add(
            f"{side}_foot",
            Capsule(heel, toe, shape.foot),
            Material(_mix(look.shoes, tint, 0.5 * look.tint_weight)),
        )
    return items
