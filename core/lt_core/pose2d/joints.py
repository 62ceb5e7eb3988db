"""The 33 BlazePose landmarks as the project's 17 Human3.6M joints (``lt_core.skeleton`` order).

BlazePose landmarks (``PoseLandmark`` in ``mediapipe/python/solutions/pose.py``; left / right are the
person's): 0 nose, 1-3 left eye inner / centre / outer, 4-6 right eye inner / centre / outer,
7 / 8 left / right ear, 9 / 10 mouth left / right, 11 / 12 shoulders, 13 / 14 elbows, 15 / 16 wrists,
17-22 pinkies, index fingers, thumbs, 23 / 24 hips, 25 / 26 knees, 27 / 28 ankles, 29 / 30 heels,
31 / 32 foot index (left first in each pair).

Every joint is a fixed linear combination of landmarks (``BLAZEPOSE_TO_H36M``, a 17 x 33 matrix),
so the mapping applies to (x, y), (x, y, z) or world coordinates alike:

- ankles, knees, hips, shoulders, elbows, wrists: the landmark of the same name and side.
- pelvis: the midpoint of the two hips, as Human3.6M defines it.
- thorax: the midpoint of the two shoulders. Human3.6M's thorax is the base of the neck, level with
  the shoulder joints, so the midpoint matches it well in front and side views.
- spine: pelvis + 0.48 (thorax - pelvis). Human3.6M's spine joint lies on the trunk about halfway
  up; in the vendored CMU captures mapped to this skeleton (``lt_core.datasets.mocap``) the
  projection of the spine joint on the pelvis-thorax segment is at 0.482 (01_01) and 0.476 (01_03)
  of its length, about 0.48 as in Human3.6M. BlazePose has no trunk landmark, so the spine is on the
  straight pelvis-thorax line: a bent back is not seen.
- head_top: ear midpoint + 1.9 (eye midpoint - mouth midpoint). The eye-to-mouth vector runs along
  the head's vertical axis, and the crown is above the ear canals, about 1.9 eye-to-mouth distances
  higher (adult anthropometry: ear canal to crown about 13 cm, eye line to mouth line about 7 cm).
  Because it is built from a vector fixed to the head, the point stays on the skull when the head
  tilts or is foreshortened, and being a fixed point of the head it triangulates consistently across
  views. The ratio is anthropometric, not fitted to Human3.6M annotations.
- nose: BlazePose's nose (the nose tip). Human3.6M's joint 16 is a head point about halfway between
  thorax and head top (lower and further back than the nose tip, roughly at mouth / chin level in
  front views): the two differ by a few centimetres.

Other definitional differences: BlazePose's hips are annotated on the body's outline around the hip
joints, wider and somewhat higher than Human3.6M's hip joint centres (the femoral heads); the pelvis,
their midpoint, is less affected. BlazePose's shoulders sit on the outer shoulder rather than at the
glenohumeral joint centre, so shoulder width is larger than in Human3.6M.

Confidence of each joint: the minimum visibility of the landmarks it is built from (for a direct joint,
its own). A derived point is no more reliable than its least visible source; the product would
penalise joints with many sources (head_top has six) for the number of sources rather than for their
reliability, and is not comparable between direct and derived joints.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from .. import skeleton

BLAZEPOSE_LANDMARK_NAMES: tuple[str, ...] = (
    "nose",
    "left_eye_inner",
    "left_eye",
    "left_eye_outer",
    "right_eye_inner",
    "right_eye",
    "right_eye_outer",
    "left_ear",
    "right_ear",
    "mouth_left",
    "mouth_right",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_pinky",
    "right_pinky",
    "left_index",
    "right_index",
    "left_thumb",
    "right_thumb",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
    "left_heel",
    "right_heel",
    "left_foot_index",
    "right_foot_index",
)
NUM_BLAZEPOSE_LANDMARKS = len(BLAZEPOSE_LANDMARK_NAMES)

SPINE_FRACTION = 0.48  # of the pelvis -> thorax segment (see the module docstring)
HEAD_TOP_FACE_RATIO = 1.9  # ear midpoint + this x (eye midpoint - mouth midpoint)

__all__ = [
    "BLAZEPOSE_LANDMARK_NAMES",
    "BLAZEPOSE_TO_H36M",
    "BLAZEPOSE_TO_H36M_SOURCES",
    "HEAD_TOP_FACE_RATIO",
    "NUM_BLAZEPOSE_LANDMARKS",
    "SPINE_FRACTION",
    "blazepose_to_h36m",
]


def _mapping() -> np.ndarray:
    """(17, 33) weights: joint j = sum_l W[j, l] * landmark l."""
    bp = {name: i for i, name in enumerate(BLAZEPOSE_LANDMARK_NAMES)}
    w = np.zeros((skeleton.NUM_JOINTS, NUM_BLAZEPOSE_LANDMARKS))

    def mid(a: str, b: str) -> np.ndarray:
        v = np.zeros(NUM_BLAZEPOSE_LANDMARKS)
        v[bp[a]] += 0.5
        v[bp[b]] += 0.5
        return v

    pelvis, thorax = mid("left_hip", "right_hip"), mid("left_shoulder", "right_shoulder")
    derived = {
        "pelvis": pelvis,
        "thorax": thorax,
        "spine": pelvis + SPINE_FRACTION * (thorax - pelvis),
        "head_top": mid("left_ear", "right_ear")
        + HEAD_TOP_FACE_RATIO * (mid("left_eye", "right_eye") - mid("mouth_left", "mouth_right")),
    }
    for j, name in enumerate(skeleton.JOINT_NAMES):
        if name in derived:
            w[j] = derived[name]
        else:
            w[j, bp[name]] = 1.0  # same names in both skeletons (left/right = the person's)
    return w


def _mirror() -> tuple[int, ...]:
    """Each landmark's left/right counterpart (itself on the midline)."""
    names = list(BLAZEPOSE_LANDMARK_NAMES)
    swap = {"left": "right", "right": "left"}

    def other(name: str) -> str:
        for side, opposite in swap.items():
            if side in name:
                return name.replace(side, opposite)
        return name

    return tuple(names.index(other(n)) for n in names)


# Left <-> right of BlazePose's landmarks (what skeleton.MIRROR is for the 17 joints).
BLAZEPOSE_MIRROR: tuple[int, ...] = _mirror()
BLAZEPOSE_TO_H36M: np.ndarray = _mapping()
BLAZEPOSE_TO_H36M.setflags(write=False)
# Which landmarks each joint is built from (its confidence is their minimum visibility).
BLAZEPOSE_TO_H36M_SOURCES: np.ndarray = BLAZEPOSE_TO_H36M != 0
BLAZEPOSE_TO_H36M_SOURCES.setflags(write=False)


def blazepose_to_h36m(landmarks: Tensor, visibility: Tensor) -> tuple[Tensor, Tensor]:
    """Map BlazePose's 33 landmarks to the 17 Human3.6M joints of ``lt_core.skeleton``.

    Args:
        landmarks: (..., 33, C) landmarks (any coordinates: pixels, normalised, world).
        visibility: (..., 33) per-landmark confidences (BlazePose's visibility, in [0, 1]).

    Returns:
        joints (..., 17, C) in ``skeleton.JOINT_NAMES`` order, and confidences (..., 17): the
        minimum visibility over each joint's source landmarks.
    """
    if landmarks.shape[-2] != NUM_BLAZEPOSE_LANDMARKS:
        raise ValueError(f"expected (..., 33, C) landmarks, got shape {tuple(landmarks.shape)}")
    w = torch.tensor(BLAZEPOSE_TO_H36M, dtype=landmarks.dtype, device=landmarks.device)
    joints = torch.einsum("jl,...lc->...jc", w, landmarks)
    sources = torch.tensor(BLAZEPOSE_TO_H36M_SOURCES, device=visibility.device)
    inf = torch.tensor(float("inf"), dtype=visibility.dtype, device=visibility.device)
    conf = torch.where(sources, visibility[..., None, :], inf).amin(-1)
    return joints, conf
