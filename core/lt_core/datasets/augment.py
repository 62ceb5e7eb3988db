"""Training augmentation for the multi-view datasets: pure functions of an explicit random generator.

Every function takes a ``numpy.random.Generator`` so that a run is reproducible from one seed
and data loader workers never share hidden global state. ``Augmentation`` bundles them with
probabilities; the datasets call it once per sample with a generator derived from
(seed, epoch, sample index).

Boxes are (left, top, right, bottom) in pixels of the pinhole image plane, as in
``lt_core.pipeline.preprocess``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..camera import Camera
from ..pipeline.preprocess import full_image_box

__all__ = [
    "Augmentation",
    "ViewAugmentation",
    "jitter_box",
    "random_cube_rotation",
    "random_view_subset",
    "whole_frame_box",
]


def _check_rng(rng) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise TypeError(
            f"rng must be a numpy.random.Generator (np.random.default_rng(seed)), got {type(rng).__name__}"
        )
    return rng


def random_cube_rotation(rng: np.random.Generator) -> float:
    """A random angle in [0, 2 pi) radians for the volumetric model's ``cube_rotation``.

    The paper rotates the training cube about the vertical axis through the pelvis so that V2V
    does not learn the orientation of the capture room; every heading is equally likely.
    """
    return float(_check_rng(rng).uniform(0.0, 2.0 * math.pi))


def random_view_subset(
    num_views: int, rng: np.random.Generator, min_views: int = 1, max_views: int | None = None
) -> np.ndarray:
    """Sorted distinct indices of a random subset of ``range(num_views)``.

    The count is uniform in ``[min_views, min(max_views, num_views)]`` (the paper trains on
    CMU Panoptic with 2 to 5 random views), then the subset is uniform among those of that size.

    Returns:
        (n,) int64 array, strictly increasing.
    """
    _check_rng(rng)
    for name, value in (("num_views", num_views), ("min_views", min_views)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    if min_views > num_views:
        raise ValueError(f"min_views = {min_views} exceeds the {num_views} views available")
    if max_views is None:
        max_views = num_views
    if isinstance(max_views, bool) or not isinstance(max_views, (int, np.integer)) or max_views < min_views:
        raise ValueError(f"max_views must be an integer >= min_views = {min_views}, got {max_views!r}")
    high = min(int(max_views), int(num_views))
    count = int(rng.integers(min_views, high + 1))
    return np.sort(rng.choice(num_views, size=count, replace=False)).astype(np.int64)


def jitter_box(
    box: Sequence[float],
    rng: np.random.Generator,
    scale_range: tuple[float, float] = (0.8, 1.3),
    shift_fraction: float = 0.15,
) -> np.ndarray:
    """Randomly rescale and shift a box so that a network learns to find a person in a loose box.

    Width and height are scaled by one factor uniform in ``scale_range`` (the aspect ratio is
    kept; the datasets square boxes anyway) and the centre moves by up to ``shift_fraction``
    times the original width / height along each axis. Hence the original box's central region
    of half-size ``(scale_range[0] / 2 - shift_fraction)`` x its size (0.25 with the defaults)
    is always inside the result: the person's torso stays in the crop.

    Returns:
        (4,) float64 box (left, top, right, bottom).
    """
    _check_rng(rng)
    left, top, right, bottom = (float(v) for v in box)
    if not all(np.isfinite([left, top, right, bottom])) or right <= left or bottom <= top:
        raise ValueError(f"box must be finite with right > left and bottom > top, got {tuple(box)}")
    lo, hi = (float(s) for s in scale_range)
    if not (0 < lo <= hi):
        raise ValueError(f"scale_range must be (low, high) with 0 < low <= high, got {scale_range}")
    if not shift_fraction >= 0:
        raise ValueError(f"shift_fraction must be >= 0, got {shift_fraction}")
    w, h = right - left, bottom - top
    scale = rng.uniform(lo, hi)
    dx, dy = rng.uniform(-shift_fraction, shift_fraction, size=2)
    cx, cy = 0.5 * (left + right) + dx * w, 0.5 * (top + bottom) + dy * h
    hw, hh = 0.5 * scale * w, 0.5 * scale * h
    return np.array([cx - hw, cy - hh, cx + hw, cy + hh])


def whole_frame_box(camera: Camera) -> np.ndarray:
    """The square box around the whole image (letterboxed), as the live coarse pass feeds it."""
    return full_image_box(camera)


@dataclass(frozen=True)
class ViewAugmentation:
    """What ``Augmentation.draw`` decided for one sample."""

    views: np.ndarray  # (n,) sorted indices into the sample's views
    whole_frame: np.ndarray  # (n,) bool: replace the box by the whole frame
    jitter: np.ndarray  # (n,) bool: jitter the box
    cube_rotation: float  # radians, 0.0 when rotation is off
    rng: np.random.Generator  # continues the same stream, for the boxes


@dataclass(frozen=True)
class Augmentation:
    """Training augmentation settings used by the datasets (everything off by default).

    Args:
        random_views: train on a random subset of the available views (``random_view_subset``).
        min_views, max_views: bounds of the subset size (``max_views`` None: all available).
        p_jitter: probability, per view, of ``jitter_box`` with ``scale_range`` and
            ``shift_fraction``.
        p_whole_frame: probability, per view, of feeding the whole frame instead of the person
            box (takes precedence over jitter), so that a model also learns the live pipeline's
            coarse pass on whole letterboxed frames.
        cube_rotation: draw a random ``cube_rotation`` for the volumetric model.
    """

    random_views: bool = False
    min_views: int = 1
    max_views: int | None = None
    p_jitter: float = 0.0
    scale_range: tuple[float, float] = (0.8, 1.3)
    shift_fraction: float = 0.15
    p_whole_frame: float = 0.0
    cube_rotation: bool = False

    def __post_init__(self):
        for name in ("p_jitter", "p_whole_frame"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"Augmentation.{name} must be a probability in [0, 1], got {p!r}")
        if isinstance(self.min_views, bool) or not isinstance(self.min_views, int) or self.min_views < 1:
            raise ValueError(f"Augmentation.min_views must be a positive integer, got {self.min_views!r}")
        if self.max_views is not None and (
            not isinstance(self.max_views, int) or self.max_views < self.min_views
        ):
            raise ValueError(
                f"Augmentation.max_views must be None or an integer >= min_views, got {self.max_views!r}"
            )
        lo, hi = self.scale_range
        if not 0 < lo <= hi:
            raise ValueError(
                f"Augmentation.scale_range must be (low, high) with 0 < low <= high, got {self.scale_range}"
            )
        if not self.shift_fraction >= 0:
            raise ValueError(f"Augmentation.shift_fraction must be >= 0, got {self.shift_fraction!r}")
        object.__setattr__(self, "scale_range", (float(lo), float(hi)))

    def draw(self, num_views: int, rng: np.random.Generator) -> ViewAugmentation:
        """Decide views, per-view box treatment and cube rotation for a sample of ``num_views``.

        With ``random_views`` and fewer than ``min_views`` views available, all are kept (the
        sample is still usable; the dataset decides about samples with too few views).
        """
        _check_rng(rng)
        if self.random_views and num_views >= self.min_views:
            views = random_view_subset(num_views, rng, self.min_views, self.max_views)
        else:
            views = np.arange(num_views, dtype=np.int64)
        n = len(views)
        whole = rng.random(n) < self.p_whole_frame
        jitter = ~whole & (rng.random(n) < self.p_jitter)
        angle = random_cube_rotation(rng) if self.cube_rotation else 0.0
        return ViewAugmentation(views=views, whole_frame=whole, jitter=jitter, cube_rotation=angle, rng=rng)

    def box(
        self, box: Sequence[float], camera: Camera, whole_frame: bool, jitter: bool, rng: np.random.Generator
    ) -> np.ndarray:
        """The box to crop for one view after the treatment ``draw`` chose for it."""
        if whole_frame:
            return whole_frame_box(camera)
        if jitter:
            return jitter_box(box, rng, self.scale_range, self.shift_fraction)
        return np.asarray(box, dtype=np.float64)
