"""Camera effects applied to a rendered view: Gaussian blur, gain and sensor noise (uint8 RGB).

Images are uint8 **RGB** (H, W, 3). OpenCV writes BGR: convert with
``cv2.cvtColor(img, cv2.COLOR_RGB2BGR)`` before ``cv2.imwrite`` (the dataset writer does).
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["NoiseField", "finish_image"]


class NoiseField:
    """Gaussian sensor noise for one image size, drawn once and sampled at random offsets.

    Drawing 3 million normal numbers per 1000x1000 image costs as much as rendering it; a field
    64 pixels larger than the image, read at a random offset per frame, gives
    noise that is independent between neighbouring pixels and different in every frame. Stored
    as uint8 ``128 + 32 N(0, 1)`` (clipped at 4 sigma) for one fused saturating add in OpenCV.
    """

    PAD = 64
    SCALE = 32.0

    def __init__(self, height: int, width: int, rng: np.random.Generator):
        self.height, self.width = int(height), int(width)
        n = rng.standard_normal((self.height + self.PAD, self.width + self.PAD, 3), dtype=np.float32)
        self.field = np.clip(np.rint(128.0 + self.SCALE * n), 0, 255).astype(np.uint8)

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        """(H, W, 3) uint8 window at a random offset (a view, no copy)."""
        dy, dx = (int(v) for v in rng.integers(0, self.PAD + 1, 2))
        return self.field[dy : dy + self.height, dx : dx + self.width]


def finish_image(
    rgb: np.ndarray,
    rng: np.random.Generator,
    *,
    noise_sigma: float = 0.0,
    blur_sigma: float = 0.0,
    gain: float = 1.0,
    noise: NoiseField | None = None,
) -> np.ndarray:
    """Camera effects on a uint8 RGB image: Gaussian blur, then gain and Gaussian noise -> uint8 RGB.

    Args:
        rgb: (H, W, 3) uint8 (or float in [0, 1]) RGB.
        noise_sigma: noise standard deviation as a share of the full range (0.02 = 5 grey levels).
        blur_sigma: Gaussian blur in pixels (below 0.05: none).
        gain: brightness factor.
        noise: a ``NoiseField`` of the image's size (made here from ``rng`` when None).
    """
    img = np.asarray(rgb)
    if img.dtype != np.uint8:
        img = np.clip(np.rint(img * 255.0), 0, 255).astype(np.uint8)
    img = np.ascontiguousarray(img)
    if blur_sigma > 0.05:
        img = cv2.GaussianBlur(img, (0, 0), float(blur_sigma))
    if noise_sigma <= 0:
        return img if gain == 1.0 else cv2.convertScaleAbs(img, alpha=float(gain))
    if noise is None:
        noise = NoiseField(img.shape[0], img.shape[1], rng)
    if (noise.height, noise.width) != img.shape[:2]:
        raise ValueError(f"noise field is {noise.width}x{noise.height}, image {img.shape[1]}x{img.shape[0]}")
    beta = noise_sigma * 255.0 / NoiseField.SCALE
    # gain * img + beta * (field - 128), saturated to uint8, in one pass.
    return cv2.addWeighted(img, float(gain), noise.sample(rng), beta, -128.0 * beta, dtype=cv2.CV_8U)
