"""Settings of a synthetic dataset (``SynthConfig``): what ``lt-synth`` flags and the manifest hold.

Where the dataset goes (``out_dir``), whether an earlier one may be replaced and the progress
bar are arguments of ``generate_dataset``, not settings: they do not change what is rendered.
The random ranges of the scenes live beside the code that draws them (``scene``, ``body``,
``backdrop``, ``rigs``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..datasets.mocap import MOTIONS, motion_split

__all__ = [
    "MAX_PEOPLE",
    "MAX_SEQUENCES",
    "PATHS",
    "RANDOM_RIG_IMAGE_SIZE",
    "RIGS",
    "SynthConfig",
    "camera_range",
    "check_motions",
    "image_size_wh",
    "people_range",
]

RIGS = ("h36m", "random")
PATHS = ("static", "crossing")  # how the people of a scene move (see SynthConfig.paths)
MAX_PEOPLE = 4  # people per scene
H36M_NUM_CAMERAS = 4
RANDOM_RIG_CAMERAS = (2, 8)  # the camera counts random rigs may have
RANDOM_RIG_IMAGE_SIZE = (1000, 1000)  # (width, height) of random rigs' cameras given no image_size
MAX_SEQUENCES = 128  # subject indices are int8 in the labels file
MIN_IMAGE_SIDE = 16
MAX_POSE_JITTER_DEG = 90.0


def check_motions(motion) -> str:
    """The one motion name of a dataset; ``ValueError`` if ``motion`` mixes splits or is unknown.

    ``motion`` is a capture name or a sequence of them; all must be the same capture (only
    ``MOTIONS`` are allowed: their split is known).
    """
    names = [motion] if isinstance(motion, str) else list(motion)
    if not names:
        raise ValueError("motion must name a capture, got an empty list")
    splits = {}
    for name in names:
        if not isinstance(name, str):
            raise ValueError(f"motion must be capture names, got {name!r}")
        splits[name] = motion_split(name)  # raises for captures of unknown split
    if len(set(splits.values())) > 1:
        raise ValueError(
            f"motion mixes the training and the held-out test captures {splits}: a dataset holds one "
            f"split ({MOTIONS}); generate them into separate folders"
        )
    if len(splits) > 1:
        raise ValueError(f"motion names several captures {sorted(splits)}; give one")
    return names[0]


def _is_integer(value) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def _is_number(value) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


def _check_integer(config, name: str, lowest: int, what: str) -> None:
    value = getattr(config, name)
    if not _is_integer(value) or value < lowest:
        raise ValueError(f"{name} must be a {what} integer, got {value!r}")


def _check_number(config, name: str, lo: float, hi: float) -> None:
    value = getattr(config, name)
    if not (_is_number(value) and math.isfinite(value) and lo <= value <= hi):
        raise ValueError(f"{name} must be a number in [{lo:g}, {hi:g}], got {value!r}")


@dataclass(frozen=True)
class SynthConfig:
    """What to render (see ``lt_core.synth.generate`` for the layout and the decisions).

    Build one, then ``validate()`` (``generate_dataset`` does); the ``camera_range``,
    ``image_size_wh`` and ``motion_name`` properties read a valid config.
    """

    # "01_01" (training) or "01_03" (held-out test); a list naming both raises.
    motion: str = "01_01"
    frames: int | None = None  # frames per sequence (a random window of the motion); None: all
    rate_hz: float = 50.0  # rate the motion is resampled to
    every_nth: int = 1  # stride between rendered frames of the resampled motion
    # "h36m": sequence k uses Human3.6M subject S<k>'s real calibration (S1..S11, cycled);
    # "random": a new random_rig per sequence.
    rig: str = "h36m"
    num_rigs: int = 1  # sequences (subjects S1 .. S<num_rigs>), at most MAX_SEQUENCES
    # Random rigs: cameras per rig (2..8; None: 4) or (lo, hi): the file has hi cameras and each
    # sequence uses a random lo..hi of them. The Human3.6M rig: None or 4.
    num_cameras: int | tuple[int, int] | None = None
    seed: int = 0  # the seed of everything random
    # (width, height). Random rigs: their image size (None: RANDOM_RIG_IMAGE_SIZE; "random": one
    # of rigs.IMAGE_SIZES per rig). Human3.6M rig: the real cameras rescaled (None: real sizes).
    image_size: tuple[int, int] | str | None = None
    occluder_prob: float = 0.3  # share of frames with occluding objects (1 or 2)
    floor_prob: float = 0.7  # share of sequences with a checkered floor
    # Random rigs: their cameras pick from this many random lenses drawn once per dataset, so
    # each lens's pixel rays are computed once (seconds per lens at 1000x1000); None: a new lens
    # for every camera.
    lens_pool: int | None = 8
    jpeg_quality: int = 92  # 1..100
    undistorted_copies: bool = False  # also write imageSequence-undistorted (same K)
    # Share of frames whose pose is mirrored, left and right swapped (poses.mirror_pose).
    mirror_prob: float = 0.0
    # Std. dev. of random limb rotations of every frame's pose (poses.perturb_pose); 0: as captured.
    pose_jitter_deg: float = 0.0
    # People per scene (1..MAX_PEOPLE), or (lo, hi): a random lo..hi per sequence. Each has its own
    # body, clothing, placement and window of the motion (windows do not overlap). Anything but
    # the integer 1 adds the people file (people_file.PEOPLE_FILENAME; (1, 1): one person with
    # it); 1 writes what it always did.
    num_people: int | tuple[int, int] = 1
    # "static": people move as captured, each at its own place and heading; "crossing": each root
    # also walks a straight line (people.WALK_SPEED_MM_S) and the ground paths of persons 1 and 2
    # (and 3 and 4) cross in the volume; needs num_people of at least 2.
    paths: str = "static"

    def validate(self) -> None:
        """``ValueError`` naming the first setting that is out of range (and its value)."""
        check_motions(self.motion)
        if self.rig not in RIGS:
            raise ValueError(f"rig must be one of {RIGS}, got {self.rig!r}")
        _check_integer(self, "num_rigs", 1, "positive")
        if self.num_rigs > MAX_SEQUENCES:
            raise ValueError(
                f"num_rigs must be at most {MAX_SEQUENCES} (subject indices are int8), got {self.num_rigs}"
            )
        _check_integer(self, "every_nth", 1, "positive")
        if not (_is_number(self.rate_hz) and math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError(f"rate_hz must be a positive number, got {self.rate_hz!r}")
        if self.lens_pool is not None:
            _check_integer(self, "lens_pool", 1, "positive")
        if self.frames is not None:
            _check_integer(self, "frames", 1, "positive")
        _check_integer(self, "seed", 0, "non-negative")
        camera_range(self.rig, self.num_cameras)
        for name in ("occluder_prob", "floor_prob", "mirror_prob"):
            _check_number(self, name, 0.0, 1.0)
        _check_number(self, "pose_jitter_deg", 0.0, MAX_POSE_JITTER_DEG)
        if not _is_integer(self.jpeg_quality) or not 1 <= self.jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be an integer in 1..100, got {self.jpeg_quality!r}")
        if not isinstance(self.undistorted_copies, (bool, np.bool_)):
            raise ValueError(f"undistorted_copies must be True or False, got {self.undistorted_copies!r}")
        image_size_wh(self.rig, self.image_size)
        lo_people, _ = people_range(self.num_people)
        if self.paths not in PATHS:
            raise ValueError(f"paths must be one of {PATHS}, got {self.paths!r}")
        if self.paths == "crossing" and lo_people < 2:
            raise ValueError(
                f"paths='crossing' needs at least 2 people per scene, got num_people={self.num_people!r}"
            )

    @property
    def motion_name(self) -> str:
        return check_motions(self.motion)

    @property
    def camera_range(self) -> tuple[int, int]:
        """(lo, hi) used cameras per sequence; the labels file has hi cameras."""
        return camera_range(self.rig, self.num_cameras)

    @property
    def image_size_wh(self) -> tuple[int, int] | str | None:
        """``image_size`` as (width, height) ints, "random" or None."""
        return image_size_wh(self.rig, self.image_size)

    @property
    def people_range(self) -> tuple[int, int]:
        """(lo, hi) people per scene; the people file has hi people per frame."""
        return people_range(self.num_people)

    @property
    def multi_person(self) -> bool:
        """Whether the dataset has the people file: ``num_people`` is not the integer 1 (a range,
        ``(1, 1)`` included, or more people)."""
        return not (_is_integer(self.num_people) and self.num_people == 1)


def camera_range(rig: str, num_cameras) -> tuple[int, int]:
    """(lo, hi) used cameras per sequence of ``rig`` for a ``num_cameras`` setting (see SynthConfig)."""
    if rig == "h36m":
        if num_cameras not in (None, H36M_NUM_CAMERAS):
            raise ValueError(
                f"num_cameras: the Human3.6M rig has {H36M_NUM_CAMERAS} cameras, got {num_cameras!r}"
            )
        return H36M_NUM_CAMERAS, H36M_NUM_CAMERAS
    if num_cameras is None:
        return H36M_NUM_CAMERAS, H36M_NUM_CAMERAS
    if _is_integer(num_cameras):
        lo = hi = int(num_cameras)
    else:
        try:
            lo, hi = (int(v) for v in num_cameras)
        except (TypeError, ValueError):
            raise ValueError(f"num_cameras must be an integer or (lo, hi), got {num_cameras!r}") from None
    fewest, most = RANDOM_RIG_CAMERAS
    if not fewest <= lo <= hi <= most:
        raise ValueError(f"num_cameras must lie in {fewest}..{most} with lo <= hi, got {num_cameras!r}")
    return lo, hi


def image_size_wh(rig: str, image_size) -> tuple[int, int] | str | None:
    """An ``image_size`` setting of ``rig`` as (width, height) ints, "random" or None (see SynthConfig)."""
    if isinstance(image_size, str):
        if image_size != "random":
            raise ValueError(f"image_size must be (width, height), None or 'random', got {image_size!r}")
        if rig == "h36m":
            raise ValueError("image_size='random' applies to random rigs only")
        return image_size
    if image_size is None:
        return None
    try:
        size = tuple(int(v) for v in image_size)
    except (TypeError, ValueError):
        raise ValueError(f"image_size must be (width, height), got {image_size!r}") from None
    if len(size) != 2 or min(size) < MIN_IMAGE_SIDE:
        raise ValueError(
            f"image_size must be (width, height) of at least {MIN_IMAGE_SIDE}x{MIN_IMAGE_SIDE}, "
            f"got {image_size!r}"
        )
    return size


def people_range(num_people) -> tuple[int, int]:
    """(lo, hi) people per scene of a ``num_people`` setting (see SynthConfig): 1..MAX_PEOPLE."""
    if _is_integer(num_people):
        lo = hi = int(num_people)
    elif isinstance(num_people, (tuple, list)) and len(num_people) == 2 and all(map(_is_integer, num_people)):
        lo, hi = (int(v) for v in num_people)
    else:
        raise ValueError(f"num_people must be an integer or (lo, hi) integers, got {num_people!r}")
    if not 1 <= lo <= hi <= MAX_PEOPLE:
        raise ValueError(f"num_people must lie in 1..{MAX_PEOPLE} with lo <= hi, got {num_people!r}")
    return lo, hi
