"""Random backdrops behind the person: a colour gradient, noise textures and flat shapes.

The ranges below are drawn per camera and sequence (the backdrop is static in a sequence).
Integer ranges are numpy's ``integers(lo, hi)``: ``hi`` exclusive.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = [
    "GRADIENT_COLOUR_RANGE",
    "NOISE_LAYERS",
    "ELLIPSE_ASPECT_RANGE",
    "SHAPE_COUNT_RANGE",
    "SHAPE_SIZE_RANGE",
    "random_background",
]

GRADIENT_COLOUR_RANGE = (0.05, 0.95)  # RGB of the two ends of the gradient
# Low-frequency noise textures, (cells per side, amplitude): blotches (walls, curtains) and grain.
NOISE_LAYERS = (((3, 12), (0.05, 0.25)), ((20, 80), (0.0, 0.1)))
SHAPE_COUNT_RANGE = (3, 16)  # rectangles, ellipses and quadrilaterals painted over the texture
SHAPE_SIZE_RANGE = (0.03, 0.3)  # a shape's size, as a share of the shorter image side
ELLIPSE_ASPECT_RANGE = (0.3, 1.0)  # minor / major axis


def random_background(height: int, width: int, rng: np.random.Generator) -> np.ndarray:
    """(H, W, 3) float32 RGB backdrop: a gradient, low-frequency noise texture and random shapes."""
    c0, c1 = rng.uniform(*GRADIENT_COLOUR_RANGE, 3), rng.uniform(*GRADIENT_COLOUR_RANGE, 3)
    angle = rng.uniform(0, 2 * np.pi)
    v, u = np.mgrid[0:height, 0:width].astype(np.float32)
    ramp = u * np.cos(angle) + v * np.sin(angle)
    ramp = (ramp - ramp.min()) / max(float(np.ptp(ramp)), 1.0)
    img = (c0 + (c1 - c0) * ramp[..., None]).astype(np.float32)
    # Every layer's size and amplitude are drawn before any layer's noise (the seed's meaning).
    layers = [(rng.integers(*cells), rng.uniform(*amplitude)) for cells, amplitude in NOISE_LAYERS]
    for cells, amp in layers:
        small = rng.uniform(-1, 1, (int(cells), int(cells), 3)).astype(np.float32)
        img += amp * cv2.resize(small, (width, height), interpolation=cv2.INTER_CUBIC)
    canvas = np.ascontiguousarray(img)
    scale = min(height, width)
    for _ in range(int(rng.integers(*SHAPE_COUNT_RANGE))):
        colour = tuple(float(c) for c in rng.uniform(0, 1, 3))
        kind = rng.integers(0, 3)
        cx, cy = int(rng.integers(0, width)), int(rng.integers(0, height))
        size = int(rng.uniform(*SHAPE_SIZE_RANGE) * scale) + 1
        if kind == 0:
            cv2.rectangle(canvas, (cx - size, cy - size // 2), (cx + size, cy + size), colour, -1)
        elif kind == 1:
            axes = (size, int(size * rng.uniform(*ELLIPSE_ASPECT_RANGE)) + 1)
            cv2.ellipse(canvas, (cx, cy), axes, float(rng.uniform(0, 180)), 0, 360, colour, -1)
        else:
            pts = np.stack([rng.integers(0, width, 4), rng.integers(0, height, 4)], -1).astype(np.int32)
            cv2.fillPoly(canvas, [pts], colour)
    return np.clip(canvas, 0, 1)
