"""BlazePose landmark model: decoding, heatmap refinement and projection back to the image.

The graph is ``mediapipe/modules/pose_landmark/tensors_to_pose_landmarks_and_segmentation.pbtxt``
and ``pose_landmarks_and_segmentation_inverse_projection.pbtxt``:

- output 0, 39 x 5 values per landmark (x, y, z, visibility, presence), x / y / z in the 256 x 256
  crop's pixels; ``TensorsToLandmarksCalculator`` with ``num_landmarks: 39``,
  ``input_image_width/height: 256``, ``visibility_activation: SIGMOID``,
  ``presence_activation: SIGMOID``: x / 256, y / 256, z / 256 / normalize_z (1.0 there; the Tasks
  ``PoseLandmarksDetectorGraph`` uses 0.4), sigmoid of the last two (:func:`decode_landmarks`).
  Landmarks 0-32 are the body, 33-34 the auxiliary alignment points (hip centre, body-circle point)
  used for the next frame's ROI, 35-38 unused by MediaPipe (``SplitNormalizedLandmarkListCalculator``
  ranges 0..33 and 33..35).
- output 1, the pose presence flag: ``ThresholdingCalculator`` with ``threshold: 0.5`` on the raw
  value, which is already a probability (no activation is applied to it).
- output 3, the (1, 64, 64, 39) heatmap logits: ``RefineLandmarksFromHeatmapCalculator`` with
  ``kernel_size: 7`` (``min_confidence_to_refine`` keeps its default 0.5,
  ``refine_presence/visibility`` their default false) (:func:`refine_landmarks_from_heatmap`).
- ``LandmarkLetterboxRemovalCalculator`` is the identity for the square person ROI (no padding);
  ``LandmarkProjectionCalculator`` turns crop-normalised landmarks into image coordinates with the
  ROI's rotation, size and centre (:func:`project_landmarks`).
"""

from __future__ import annotations

import torch
from torch import Tensor

from .roi import LANDMARK_INPUT_SIZE

NUM_LANDMARKS = 39  # TensorsToLandmarksCalculatorOptions.num_landmarks
NUM_BODY_LANDMARKS = 33
HEATMAP_KERNEL_SIZE = 7  # RefineLandmarksFromHeatmapCalculatorOptions.kernel_size
HEATMAP_MIN_CONFIDENCE = 0.5  # min_confidence_to_refine (proto default)
POSE_PRESENCE_THRESHOLD = 0.5  # ThresholdingCalculatorOptions.threshold on the pose flag

__all__ = [
    "HEATMAP_KERNEL_SIZE",
    "HEATMAP_MIN_CONFIDENCE",
    "NUM_BODY_LANDMARKS",
    "NUM_LANDMARKS",
    "POSE_PRESENCE_THRESHOLD",
    "decode_landmarks",
    "project_landmarks",
    "refine_landmarks_from_heatmap",
]


def decode_landmarks(
    raw: Tensor,
    num_landmarks: int = NUM_LANDMARKS,
    input_size: int | tuple[int, int] = LANDMARK_INPUT_SIZE,
    normalize_z: float = 1.0,
):
    """``TensorsToLandmarksCalculator`` for the landmark model's first output.

    Args:
        raw: (B, num_landmarks * 5) or (B, num_landmarks, 5) values in crop pixels (+ two logits).
        input_size: the crop's size, an int or (width, height).

    Returns:
        landmarks (B, L, 3) as (x, y, z) crop-normalised (x, y in [0, 1] inside the crop; z on x's
        scale, divided by ``normalize_z``), visibility (B, L), presence (B, L) (sigmoids).
    """
    w, h = (input_size, input_size) if isinstance(input_size, int) else input_size
    raw = raw.reshape(raw.shape[0], num_landmarks, -1)
    xyz = raw[..., :3] / raw.new_tensor([w, h, w * normalize_z])
    return xyz, torch.sigmoid(raw[..., 3]), torch.sigmoid(raw[..., 4])


def _heatmap_chw(heatmaps: Tensor, num_landmarks: int, layout: str | None) -> Tensor:
    """(B, H, W, L) or (B, L, H, W) -> (B, L, H, W)."""
    if layout is None:
        hwc, chw = heatmaps.shape[-1] == num_landmarks, heatmaps.shape[1] == num_landmarks
        if hwc == chw:
            raise ValueError(
                f"cannot tell the heatmap layout of shape {tuple(heatmaps.shape)} for {num_landmarks} "
                "landmarks: pass layout='hwc' or 'chw'"
            )
        layout = "hwc" if hwc else "chw"
    if layout == "hwc":
        return heatmaps.permute(0, 3, 1, 2)
    if layout == "chw":
        return heatmaps
    raise ValueError(f"layout must be 'hwc', 'chw' or None, got {layout!r}")


def refine_landmarks_from_heatmap(
    landmarks: Tensor,
    heatmaps: Tensor,
    kernel_size: int = HEATMAP_KERNEL_SIZE,
    min_confidence: float = HEATMAP_MIN_CONFIDENCE,
    layout: str | None = None,
) -> Tensor:
    """``RefineLandmarksFromHeatmapCalculator``, batched.

    For each landmark, the heatmap cell (col, row) = (int(x * W), int(y * H)) (C++ truncation toward
    zero) is the centre of a kernel_size x kernel_size window, cut at the heatmap's edges. With
    c = sigmoid(logit) over the window (the calculator hardcodes the sigmoid), if max c >=
    ``min_confidence`` the landmark moves to x = sum(col * c) / sum(c) / W, y = sum(row * c) / sum(c)
    / H (MediaPipe's formula: a cell index over W, without a half-cell offset). Landmarks whose cell
    is outside the heatmap are left as they are.

    Args:
        landmarks: (B, L, C >= 2) crop-normalised; only x and y change.
        heatmaps: (B, H, W, L) (the TFLite layout) or (B, L, H, W) logits.
        layout: "hwc" / "chw", or None to infer it from which axis has L entries.

    Returns:
        (B, L, C) refined landmarks.
    """
    lms = landmarks
    num = lms.shape[-2]
    hm = _heatmap_chw(heatmaps, num, layout).to(lms.dtype)
    hm_h, hm_w = hm.shape[-2:]
    col = torch.trunc(lms[..., 0] * hm_w).long()  # (B, L)
    row = torch.trunc(lms[..., 1] * hm_h).long()
    inside = (col >= 0) & (col < hm_w) & (row >= 0) & (row < hm_h)

    offset = (kernel_size - 1) // 2
    d = torch.arange(-offset, offset + 1, device=lms.device)
    rows = row[..., None, None] + d[:, None]  # (B, L, k, 1)
    cols = col[..., None, None] + d[None, :]  # (B, L, 1, k)
    valid = (rows >= 0) & (rows < hm_h) & (cols >= 0) & (cols < hm_w)  # (B, L, k, k)
    flat = rows.clamp(0, hm_h - 1) * hm_w + cols.clamp(0, hm_w - 1)
    conf = torch.sigmoid(torch.gather(hm.flatten(2), 2, flat.flatten(2))).view(flat.shape) * valid
    total = conf.sum((-2, -1))
    peak = conf.amax((-2, -1))
    mean_col = (conf * cols.to(conf.dtype)).sum((-2, -1)) / total.clamp(min=torch.finfo(conf.dtype).tiny)
    mean_row = (conf * rows.to(conf.dtype)).sum((-2, -1)) / total.clamp(min=torch.finfo(conf.dtype).tiny)
    refine = inside & (peak >= min_confidence) & (total > 0)
    x = torch.where(refine, mean_col / hm_w, lms[..., 0])
    y = torch.where(refine, mean_row / hm_h, lms[..., 1])
    return torch.cat([x[..., None], y[..., None], lms[..., 2:]], -1)


def project_landmarks(landmarks: Tensor, roi: Tensor) -> Tensor:
    """``LandmarkProjectionCalculator``: crop-normalised landmarks -> image pixels.

    (x, y) -> centre + R(rotation) @ ((x - 0.5) * width, (y - 0.5) * height); z -> z * width
    (MediaPipe scales z like x). The same map as ``roi_affine(roi, 1)[1]``, i.e. the inverse of the
    crop. (MediaPipe rotates the centred normalised offsets before scaling them by width and height,
    the crop matrix scales first: the two agree for square ROIs, which person ROIs always are.)

    Args:
        landmarks: (..., L, 2 or 3) crop-normalised.
        roi: (..., 5) the crop's ROI in image pixels.

    Returns:
        (..., L, 2 or 3) in image pixels (z in pixels of the ROI's width scale).
    """
    cx, cy, w, h, rot = (v[..., None] for v in roi.unbind(-1))
    c, s = torch.cos(rot), torch.sin(rot)
    x = (landmarks[..., 0] - 0.5) * w
    y = (landmarks[..., 1] - 0.5) * h
    xy = torch.stack([c * x - s * y + cx, s * x + c * y + cy], -1)
    if landmarks.shape[-1] < 3:
        return xy
    return torch.cat([xy, landmarks[..., 2:3] * w[..., None], landmarks[..., 3:]], -1)
