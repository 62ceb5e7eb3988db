"""Per-joint evidence maps from BlazePose's landmark heatmaps, in ``lt_core.skeleton`` order.

The volumetric model built on the real 2D stage (``lt_core.models.heatmap_volumetric``) unprojects
one 64 x 64 map per Human3.6M joint and view. These maps are the same on real images (from the
landmark model's outputs, :func:`joint_evidence`) and in training (rendered from motion capture by
``lt_core.synth.evidence``), so that a model trained on the simulation reads real evidence.

Evidence of a joint, in [0, 1]:

- **direct joints** (ankles, knees, hips, shoulders, elbows, wrists; one BlazePose landmark each,
  see ``lt_core.pose2d.joints``): the sigmoid of that landmark's heatmap logits, as is (the model
  was trained to put a peak at the landmark; what the sigmoid shows elsewhere, e.g. a second peak
  at the other side's limb, is evidence too).
- **derived joints** (pelvis, spine, thorax, head_top, nose: built from several landmarks, or
  defined differently in Human3.6M, e.g. its nose joint is a head point, not the nose tip): BlazePose
  has no heatmap for them, so an isotropic Gaussian at the derived 2D location
  (``blazepose_to_h36m`` of the landmarks) with amplitude = the derived confidence (the minimum
  visibility of the source landmarks) and standard deviation :data:`DERIVED_SIGMA_HM` heatmap pixels,
  the measured width of the direct joints' heatmap peaks (``docs/results/blazepose_error_model.json``,
  ``heatmap.sigma_hm``).

Pixel grids (checked on the real frames, ``lt_core.tools.evaluate_real error-model``, entry
``grid`` of ``docs/results/blazepose_error_model.json``): the heatmap covers the 256 x 256 crop as a
64 x 64 grid, and the landmark model's normalised ``x`` is on the crop's edge-based scale (0 = left
edge, 1 = right edge), so with pixel centres at integer coordinates (OpenCV, ``rotated_crop_camera``)
the crop pixel of a landmark is ``u_c = 256 x - 0.5``. Where the heatmap puts a landmark was
measured: the local centre of mass of each direct joint's sigmoid peak against the regressed
landmark gives ``u_h = 64 x - 0.13`` (x) / ``- 0.15`` (y), slope 1.00, over 528 peaks. An exact
resize grid (heatmap pixel k centred on crop pixels 4k .. 4k + 3) would give ``64 x - 0.5``;
``u_h = u_c / 4 = 64 x - 0.125`` fits within 0.03 heatmap pixel. So heatmap pixel = crop pixel / 4,
with no offset (:data:`CROP_TO_HEATMAP`, :func:`crop_to_heatmap_matrix`): ``CROP_TO_HEATMAP @
crop_camera.projection_matrix`` projects into the heatmap grid, for ``unproject_features(...,
sampling="exact")``. (MediaPipe's ``RefineLandmarksFromHeatmapCalculator`` reads cell ``col`` as
``col / 64``, 0.125 cell from this; the evidence maps use the heatmaps themselves and the regressed,
unrefined landmarks.)
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from .. import skeleton
from .joints import BLAZEPOSE_TO_H36M, blazepose_to_h36m
from .landmarks import NUM_BODY_LANDMARKS
from .roi import LANDMARK_INPUT_SIZE

__all__ = [
    "CROP_TO_HEATMAP",
    "DERIVED_JOINTS",
    "DERIVED_SIGMA_HM",
    "DIRECT_JOINTS",
    "DIRECT_LANDMARK",
    "HEATMAP_SIZE",
    "crop_to_heatmap_matrix",
    "gaussian_maps",
    "joint_evidence",
    "normalized_to_crop_pixels",
    "normalized_to_heatmap_pixels",
]

HEATMAP_SIZE = 64  # the landmark model's heatmap side (output 3 is (1, 64, 64, 39))

# Measured on the static trial (docs/results/blazepose_error_model.json, heatmap.sigma_hm): the
# median second-moment width of the direct joints' sigmoid peaks, in heatmap pixels.
DERIVED_SIGMA_HM = 1.19


def _direct() -> tuple[np.ndarray, np.ndarray]:
    one_hot = (BLAZEPOSE_TO_H36M == 1.0).sum(1) == 1
    direct = np.array(
        [j for j in range(skeleton.NUM_JOINTS) if one_hot[j] and skeleton.JOINT_NAMES[j] != "nose"]
    )
    return direct, BLAZEPOSE_TO_H36M[direct].argmax(1)


# Direct joints (lt_core.skeleton indices) and the BlazePose landmark each one reads.
DIRECT_JOINTS, DIRECT_LANDMARK = _direct()
DIRECT_JOINTS.setflags(write=False)
DIRECT_LANDMARK.setflags(write=False)
DERIVED_JOINTS: np.ndarray = np.setdiff1d(np.arange(skeleton.NUM_JOINTS), DIRECT_JOINTS)
DERIVED_JOINTS.setflags(write=False)


def crop_to_heatmap_matrix(
    crop_size: int = LANDMARK_INPUT_SIZE, heatmap_size: int = HEATMAP_SIZE, dtype=torch.float64
) -> Tensor:
    """(3, 3) map from crop pixels to heatmap pixels (both with pixel centres at integers) as
    BlazePose's heatmaps place landmarks (measured, see the module docstring): ``u_h = u_c s``,
    s = heatmap_size / crop_size. ``M @ crop_camera.projection_matrix`` projects into the heatmap."""
    s = heatmap_size / crop_size
    return torch.tensor([[s, 0.0, 0.0], [0.0, s, 0.0], [0.0, 0.0, 1.0]], dtype=dtype)


CROP_TO_HEATMAP: Tensor = crop_to_heatmap_matrix()


def normalized_to_crop_pixels(xy: Tensor, crop_size: int = LANDMARK_INPUT_SIZE) -> Tensor:
    """(..., 2) crop-normalised landmarks (edge-based [0, 1]) -> crop pixels (centres at integers)."""
    return xy * crop_size - 0.5


def normalized_to_heatmap_pixels(
    xy: Tensor, heatmap_size: int = HEATMAP_SIZE, crop_size: int = LANDMARK_INPUT_SIZE
) -> Tensor:
    """(..., 2) crop-normalised landmarks -> heatmap pixels: (256 x - 0.5) / 4 = 64 x - 0.125."""
    return normalized_to_crop_pixels(xy, crop_size) * (heatmap_size / crop_size)


def gaussian_maps(centres: Tensor, sigma: Tensor | float, amplitude: Tensor, size: int) -> Tensor:
    """Isotropic Gaussians ``amplitude * exp(-d^2 / (2 sigma^2))`` on a size x size pixel grid.

    Args:
        centres: (..., 2) (x, y) in pixels (centres at integers); NaN centres give all-zero maps.
        sigma: float or (...,) standard deviations in pixels.
        amplitude: (...,) peak values.
    Returns:
        (..., size, size).
    """
    grid = torch.arange(size, dtype=centres.dtype, device=centres.device)
    sigma = torch.as_tensor(sigma, dtype=centres.dtype, device=centres.device)
    inv = 0.5 / (sigma * sigma)[..., None]
    # Separable: the outer product of two 1D profiles, size^2 multiply-adds per map.
    gx = torch.exp(-((grid - centres[..., 0:1]) ** 2) * inv)  # (..., W)
    gy = torch.exp(-((grid - centres[..., 1:2]) ** 2) * inv)  # (..., H)
    maps = gy[..., :, None] * gx[..., None, :] * amplitude[..., None, None]
    return torch.nan_to_num(maps, nan=0.0)


def joint_evidence(
    heatmap_logits: Tensor,
    landmarks: Tensor,
    visibility: Tensor,
    *,
    derived_sigma: float = DERIVED_SIGMA_HM,
    layout: str = "chw",
) -> Tensor:
    """The 17 evidence maps of each BlazePose crop (see the module docstring).

    Args:
        heatmap_logits: (B, 39, 64, 64) the landmark model's heatmap logits (``layout="hwc"``:
            (B, 64, 64, 39), the TFLite output as is).
        landmarks: (B, >= 33, 2) crop-normalised landmarks (the regressed ones, not refined).
        visibility: (B, >= 33) BlazePose visibilities in [0, 1].
        derived_sigma: width of the derived joints' Gaussians in heatmap pixels.

    Returns:
        (B, 17, 64, 64) in [0, 1], ``lt_core.skeleton`` order.
    """
    hm = heatmap_logits.permute(0, 3, 1, 2) if layout == "hwc" else heatmap_logits
    if hm.ndim != 4 or hm.shape[1] < NUM_BODY_LANDMARKS:
        raise ValueError(f"heatmap_logits must be (B, 39, H, W), got {tuple(heatmap_logits.shape)}")
    b, _, h, w = hm.shape
    if h != w:
        raise ValueError(f"heatmaps must be square, got {h} x {w}")
    lms = landmarks[:, :NUM_BODY_LANDMARKS, :2].to(torch.float32)
    vis = visibility[:, :NUM_BODY_LANDMARKS].to(torch.float32)
    out = torch.empty(b, skeleton.NUM_JOINTS, h, w, dtype=torch.float32, device=hm.device)
    direct = torch.tensor(DIRECT_JOINTS, device=hm.device)
    out[:, direct] = torch.sigmoid(hm[:, torch.tensor(DIRECT_LANDMARK, device=hm.device)].float())
    derived = torch.tensor(DERIVED_JOINTS, device=hm.device)
    joints, conf = blazepose_to_h36m(lms, vis)  # (B, 17, 2), (B, 17)
    centres = normalized_to_heatmap_pixels(joints[:, derived], h)
    out[:, derived] = gaussian_maps(centres, derived_sigma, conf[:, derived], h)
    return out
