"""Real human motion from the CMU motion capture database, as 17-joint Human3.6M skeletons.

Two captures of CMU subject 1 are vendored in ``lt_core/data/cmu_mocap`` (see ``SOURCE.md``
there for attribution): ``01_01`` is the training motion and ``01_03`` is held out for testing
(``MOTIONS``, :func:`motion_split`). They are BVH files (the cgspeed conversion), 120 fps, y-up,
in CMU's length unit.

What :func:`load_cmu_motion` does, and why:

- **Unit.** CMU's ASF skeletons store lengths in inches scaled by 0.45 (``:units length 0.45``),
  which the BVH conversion keeps: one unit is 2.54 cm / 0.45 = 5.644 cm (``CMU_UNIT_M``). The
  subject is not rescaled to a nominal stature: with this factor the limb lengths are already
  human (thighs 0.40/0.42 m, shins 0.42 m, upper arms 0.28/0.30 m), whereas stretching this
  skeleton to a 1.75 m stature would make the thighs 0.46/0.48 m. Measured in the T-pose frame,
  head top to the BVH floor is 1.54 m and to the lowest toe 1.50 m: the CMU skeleton's trunk,
  neck and forearms are short for its legs.
- **Axes.** BVH is y-up; the world here is z-up, as in Human3.6M. The change is the proper rotation
  of +90 degrees about x (``BVH_TO_WORLD``: (x, y, z) -> (x, -z, y)), so handedness and the
  subject's left and right are kept (a reflection would mirror the person).
- **Joints** (``CMU_TO_H36M``; a Human3.6M joint is the mean of the listed BVH joints):
  ankles = ``*Foot``, knees = ``*Leg``, hips = ``*UpLeg`` (the femoral heads); pelvis = midpoint of
  the two hips, as in Human3.6M (the BVH root ``Hips`` lies about 10 cm above that, near the lower
  back, so it is not used); spine = midpoint of ``LowerBack`` and ``Spine`` (halfway up the lowest
  back bone: 0.48 of the pelvis-thorax distance, Human3.6M's spine sits at about 0.48 too, and
  using spine joints keeps the bending of the back); thorax = ``Neck`` (the base of the neck, level
  with the shoulders); joint 16 (``nose``) = midpoint of ``Neck1`` and ``Head`` (Human3.6M puts it
  about halfway between thorax and head top; ``Head`` alone, the base of the skull, would be at
  two thirds); head top = the ``Head`` end site (the top of the CMU head bone, 10 cm above the base
  of the skull, so it is not extended); shoulders = ``*Arm``, elbows = ``*ForeArm``, wrists =
  ``*Hand``.
- **First frame.** The cgspeed conversion starts every file with a reference T-pose that is not
  part of the capture; it is dropped by default (``drop_first_frame``).
- **Rate.** The source rate is the file's ``Frame Time`` snapped to a whole number of frames per
  second when it is one up to print rounding (``.0083333`` s -> 120 fps). Joint positions (not
  angles) are resampled to ``rate_hz`` at times ``k / rate_hz``
  from the first kept frame, by linear interpolation between the two neighbouring source frames
  (default) or by taking the nearest one. At 120 fps source frames are 8.3 ms apart, so linear
  interpolation of positions changes bone lengths by well under a millimetre; ``"nearest"`` keeps
  them exact. ``MotionClip.source_frames`` gives the (fractional) BVH frame each output frame came from.
- **Placement.** The floor is the lowest point of the feet (ankles, toe bases and toe ends) over all
  kept source frames, moved to z = 0; the clip is then shifted horizontally so that the pelvis of
  its first frame is at x = y = 0. Use :func:`place_motion` to put it elsewhere with another heading.
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import numbers
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import skeleton
from ..units import MM_PER_M, check_unit
from .bvh import BvhError, BvhFileNotFoundError, BvhMotion, forward_kinematics, load_bvh

__all__ = [
    "BVH_TO_WORLD",
    "CMU_TO_H36M",
    "CMU_UNIT_M",
    "MOTIONS",
    "MotionClip",
    "cmu_to_h36m",
    "load_cmu_motion",
    "motion_split",
    "place_motion",
]

CMU_UNIT_M = 0.0254 / 0.45
"""Metres per CMU BVH length unit."""

BVH_TO_WORLD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
"""Rotation (det +1) taking y-up BVH coordinates to the z-up world: world = BVH_TO_WORLD @ bvh."""

MOTIONS: dict[str, str] = {"train": "01_01", "test": "01_03"}
"""The vendored captures by split; never train on the ``"test"`` motion."""

CMU_TO_H36M: dict[str, tuple[str, ...]] = {
    "right_ankle": ("RightFoot",),
    "right_knee": ("RightLeg",),
    "right_hip": ("RightUpLeg",),
    "left_hip": ("LeftUpLeg",),
    "left_knee": ("LeftLeg",),
    "left_ankle": ("LeftFoot",),
    "pelvis": ("LeftUpLeg", "RightUpLeg"),
    "spine": ("LowerBack", "Spine"),
    "thorax": ("Neck",),
    "head_top": ("Head_End",),
    "right_wrist": ("RightHand",),
    "right_elbow": ("RightForeArm",),
    "right_shoulder": ("RightArm",),
    "left_shoulder": ("LeftArm",),
    "left_elbow": ("LeftForeArm",),
    "left_wrist": ("LeftHand",),
    "nose": ("Neck1", "Head"),
}
"""For each Human3.6M joint, the CMU BVH joints whose mean position it is."""

# Points that can touch the floor; end sites are named "<parent>_End" by the BVH reader.
_FOOT_POINTS = ("LeftFoot", "RightFoot", "LeftToeBase", "RightToeBase", "LeftToeBase_End", "RightToeBase_End")
_RESAMPLING = ("linear", "nearest")
_DATA_DIR = ("data", "cmu_mocap")


@dataclass(frozen=True)
class MotionClip:
    """A motion of the 17-joint Human3.6M skeleton (``skeleton.JOINT_NAMES`` order), z-up world.

    Attributes:
        joints: (F, 17, 3) float64 world positions in ``unit``.
        rate_hz: frames per second.
        unit: ``"mm"`` or ``"m"``.
        name: the capture's name (``"01_01"``, or the file name for other files).
        source_frames: (F,) float64 BVH frame (counting the file's first frame as 0) that each
            frame was taken or interpolated from.
    """

    joints: np.ndarray
    rate_hz: float
    unit: str
    name: str
    source_frames: np.ndarray

    def __post_init__(self):
        joints = np.asarray(self.joints)
        if joints.ndim != 3 or joints.shape[1:] != (skeleton.NUM_JOINTS, 3):
            raise ValueError(f"joints must have shape (F, {skeleton.NUM_JOINTS}, 3), got {joints.shape}")
        if np.asarray(self.source_frames).shape != (joints.shape[0],):
            raise ValueError(
                f"source_frames must have shape ({joints.shape[0]},), "
                f"got {np.asarray(self.source_frames).shape}"
            )
        if not (np.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError(f"rate_hz must be a positive number, got {self.rate_hz!r}")
        check_unit(self.unit)

    @property
    def num_frames(self) -> int:
        return int(self.joints.shape[0])

    @property
    def duration_s(self) -> float:
        """Time from the first to the last frame."""
        return (self.num_frames - 1) / self.rate_hz


def _mapping_matrix(bvh: BvhMotion) -> np.ndarray:
    """(17, J) weights such that h36m = weights @ bvh_positions."""
    weights = np.zeros((skeleton.NUM_JOINTS, bvh.num_joints))
    for row, name in enumerate(skeleton.JOINT_NAMES):
        sources = CMU_TO_H36M[name]
        for source in sources:
            weights[row, bvh.joint_index(source)] += 1.0 / len(sources)
    return weights


def _scale(unit: str) -> float:
    return CMU_UNIT_M * (MM_PER_M if check_unit(unit) == "mm" else 1.0)


def cmu_to_h36m(bvh: BvhMotion, frames=None, unit: str = "mm") -> np.ndarray:
    """Human3.6M joints of CMU BVH frames, scaled to ``unit`` and rotated to z-up.

    No resampling, grounding or centring: world coordinates are the capture's own floor-level
    frame (the BVH origin), converted with ``CMU_UNIT_M`` and ``BVH_TO_WORLD``.

    Returns:
        (F, 17, 3) float64 in ``skeleton.JOINT_NAMES`` order.
    """
    return np.einsum("jk,fkd->fjd", _mapping_matrix(bvh), _world_positions(bvh, frames, unit))


def _world_positions(bvh: BvhMotion, frames, unit: str) -> np.ndarray:
    """(F, J, 3) all BVH joints in the z-up world, in ``unit``."""
    return np.einsum("ab,fjb->fja", BVH_TO_WORLD * _scale(unit), forward_kinematics(bvh, frames))


def _source_frame_time(bvh: BvhMotion) -> float:
    """The file's frame time, snapped to a whole frame rate when it is one up to print rounding.

    Files store 1/120 s as ``.0083333``; taken literally the rate would be 120.0005 Hz and the
    resampled frames would drift against the capture by one frame every 35 minutes.
    """
    rate = bvh.rate_hz
    return 1.0 / round(rate) if round(rate) > 0 and abs(rate - round(rate)) < 1e-4 * rate else bvh.frame_time


def _resample_times(num_frames: int, frame_time: float, rate_hz: float) -> np.ndarray:
    """Fractional source frame positions (0 = first kept frame) of the output frames."""
    duration = (num_frames - 1) * frame_time
    # The small tolerance keeps a last frame that lands on the end up to rounding of frame_time.
    count = int(np.floor(duration * rate_hz + 1e-6)) + 1
    return np.minimum(np.arange(count) / rate_hz / frame_time, num_frames - 1)


def _interpolate(positions: np.ndarray, where: np.ndarray, method: str) -> np.ndarray:
    if method == "nearest":
        return positions[np.rint(where).astype(np.int64)]
    lower = np.minimum(np.floor(where).astype(np.int64), positions.shape[0] - 1)
    upper = np.minimum(lower + 1, positions.shape[0] - 1)
    alpha = (where - lower)[:, None, None]
    return (1.0 - alpha) * positions[lower] + alpha * positions[upper]


def _resolve(name) -> tuple[str, Path | None]:
    """(clip name, path) for a vendored capture name or a file path; path None means vendored."""
    if isinstance(name, str) and name in MOTIONS.values():
        return name, None
    if not isinstance(name, (str, Path)):
        raise ValueError(
            f"name must be a capture name {sorted(MOTIONS.values())} or a path, got {type(name).__name__}"
        )
    path = Path(name)
    if not path.is_file():
        raise BvhFileNotFoundError(
            f"{path}: not a vendored CMU capture ({sorted(MOTIONS.values())}) and no such BVH file"
        )
    stem = path.name
    for suffix in (".gz", ".bvh"):
        stem = stem[: -len(suffix)] if stem.lower().endswith(suffix) else stem
    return stem, path


def _load(name: str, path: Path | None) -> BvhMotion:
    if path is not None:
        return load_bvh(path)
    resource = importlib.resources.files("lt_core").joinpath(*_DATA_DIR, f"{name}.bvh.gz")
    with importlib.resources.as_file(resource) as real_path:
        return load_bvh(real_path)


def load_cmu_motion(
    name="01_01",
    *,
    rate_hz: float | None = 50.0,
    unit: str = "mm",
    resample: str = "linear",
    drop_first_frame: bool = True,
) -> MotionClip:
    """Load a CMU capture as a grounded, centred 17-joint Human3.6M motion (see the module notes).

    Args:
        name: ``"01_01"`` (training) or ``"01_03"`` (testing), the vendored captures, or the path of
            another CMU BVH file (``.bvh`` or ``.bvh.gz``) with the same joint names.
        rate_hz: output frame rate; ``None`` keeps the file's frames (120 fps for CMU).
        unit: ``"mm"`` (default, like the cameras) or ``"m"``.
        resample: ``"linear"`` or ``"nearest"`` interpolation of joint positions.
        drop_first_frame: skip the file's first frame (the cgspeed conversion's reference T-pose).
    Returns:
        MotionClip with joints (F, 17, 3): feet's lowest point over the clip at z = 0, pelvis of
        the first frame at x = y = 0.
    """
    check_unit(unit)
    if resample not in _RESAMPLING:
        raise ValueError(f"resample must be one of {_RESAMPLING}, got {resample!r}")
    if rate_hz is not None:
        valid = isinstance(rate_hz, numbers.Real) and not isinstance(rate_hz, bool)
        if not (valid and np.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz must be a positive number or None, got {rate_hz!r}")
    clip_name, path = _resolve(name)
    bvh = _load(clip_name, path)
    first = 1 if drop_first_frame else 0
    if bvh.num_frames - first < 1:
        raise BvhError(f"{bvh.source}: no motion frames left after dropping the first frame")

    world = _world_positions(bvh, slice(first, None), unit)
    joints = np.einsum("jk,fkd->fjd", _mapping_matrix(bvh), world)
    feet = [bvh.joint_index(n) for n in _FOOT_POINTS]

    frame_time = _source_frame_time(bvh)
    if rate_hz is None:
        where = np.arange(joints.shape[0], dtype=np.float64)
        out_rate = 1.0 / frame_time
    else:
        where = _resample_times(joints.shape[0], frame_time, float(rate_hz))
        joints = _interpolate(joints, where, resample)
        out_rate = float(rate_hz)

    offset = np.zeros(3)
    offset[2] = -world[:, feet, 2].min()
    offset[:2] = -joints[0, skeleton.PELVIS, :2]
    return MotionClip(
        joints=joints + offset,
        rate_hz=out_rate,
        unit=unit,
        name=clip_name,
        source_frames=where + first,
    )


def motion_split(name) -> str:
    """``"train"`` or ``"test"`` for a vendored capture name (or a ``MotionClip`` of one).

    Raises ``ValueError`` for any other name, so a data pipeline cannot silently use a capture of
    unknown split.
    """
    key = name.name if isinstance(name, MotionClip) else name
    for split, capture in MOTIONS.items():
        if key == capture:
            return split
    raise ValueError(f"motion {key!r} belongs to no split; known motions: {MOTIONS}")


def place_motion(clip: MotionClip, translation_xy, heading_rad: float) -> MotionClip:
    """Rotate a clip by ``heading_rad`` about the vertical world axis, then shift it horizontally.

    The rotation is about the z axis through the world origin (where :func:`load_cmu_motion` puts
    the first frame's pelvis), counter-clockwise seen from above; heights are unchanged.

    Args:
        clip: the motion.
        translation_xy: (2,) horizontal shift in ``clip.unit``.
        heading_rad: rotation angle in radians.
    Returns:
        A new MotionClip with the same rate, unit, name and source frames.
    """
    shift = np.asarray(translation_xy, dtype=np.float64)
    if shift.shape != (2,) or not np.isfinite(shift).all():
        raise ValueError(f"translation_xy must be 2 finite numbers, got {translation_xy!r}")
    heading = np.asarray(heading_rad, dtype=np.float64)
    if heading.shape != () or not np.isfinite(heading):
        raise ValueError(f"heading_rad must be a finite scalar, got {heading_rad!r}")
    c, s = np.cos(heading), np.sin(heading)
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    joints = clip.joints @ rotation.T + np.array([shift[0], shift[1], 0.0])
    return dataclasses.replace(clip, joints=joints)
