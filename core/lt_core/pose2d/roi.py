"""Rotated regions of interest: the detector's letterbox, the person ROI, and their image warps.

A ROI is a (..., 5) tensor ``(x_center, y_center, width, height, rotation)`` in image pixels and
radians: MediaPipe's ``NormalizedRect`` times the image size (``image_to_tensor_utils.cc``
``GetRoi``). Pixel coordinates here are MediaPipe's: a normalised coordinate times the image width
(or height), so (0, 0) is the image's top-left corner and (W, H) its bottom-right one.

Rotation follows MediaPipe: positive rotation turns the ROI's axes clockwise on screen (y points
down), so a crop point (u, v) relative to the ROI centre lands at R(rotation) (u, v) with
R = [[cos, -sin], [sin, cos]] (``GetRotatedSubRectToRectTransformMatrix``,
``LandmarkProjectionCalculator``). The crop is the ROI turned upright: for the person ROI, the body's
hip-to-head direction points up in the crop.

Where the constants come from:

- ``AlignmentPointsRectsCalculator`` (``pose_detection_to_roi.pbtxt`` and
  ``pose_landmarks_to_roi.pbtxt``): ``rotation_vector_start_keypoint_index: 0``,
  ``rotation_vector_end_keypoint_index: 1``, ``rotation_vector_target_angle_degrees: 90``. The centre
  is the start keypoint (the hip centre), the side is twice the start-end distance (the end point
  sits on the circle around the whole body) and the rotation is
  ``NormalizeRadians(target - atan2(-(y1 - y0), x1 - x0))`` (``DetectionsToRectsCalculator::
  ComputeRotation``), all in pixels.
- ``RectTransformationCalculator`` (same two graphs): ``scale_x: 1.25``, ``scale_y: 1.25``,
  ``square_long: true``, no shift. The person ROI's side is therefore 2.5 x |end - start| pixels.
- ``ImageToTensorCalculator``: ``keep_aspect_ratio: true`` pads the ROI to the tensor's aspect
  ratio (``PadRoi``): for the detector that is the letterbox of the whole image to 224 x 224
  (``border_mode: BORDER_ZERO``); the person ROI is already square, so the 256 x 256 landmark crop
  has no padding, and its ``border_mode`` is unset, i.e. the proto's default ``BORDER_REPLICATE``.
- The OpenCV converter (``image_to_tensor_converter_opencv.cc``) maps the ROI's corners
  (``cv::boxPoints``) onto the tensor's corners (0, 0) ... (W, H) and warps with bilinear
  interpolation; :func:`roi_affine` is that map.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import torch
from torch import Tensor

# AlignmentPointsRectsCalculator / RectTransformationCalculator options of pose_detection_to_roi.pbtxt and
# pose_landmarks_to_roi.pbtxt (identical in both, and in the Tasks pose detector / landmarks graphs).
ROI_TARGET_ANGLE = math.pi / 2  # rotation_vector_target_angle_degrees: 90
ROI_SCALE = 1.25  # scale_x, scale_y
DETECTOR_INPUT_SIZE = 224  # ImageToTensorCalculator output_tensor_width/height, pose_detection_cpu.pbtxt
LANDMARK_INPUT_SIZE = 256  # ImageToTensorCalculator output_tensor_width/height, pose_landmark_by_roi_cpu
# Auxiliary landmarks 33 (start: hip centre) and 34 (end: the point on the body's circle), the
# SplitNormalizedLandmarkListCalculator range 33..35 of tensors_to_pose_landmarks_and_segmentation.pbtxt
# that pose_landmark_cpu.pbtxt feeds to PoseLandmarksToRoi for the next frame.
AUX_START, AUX_END = 33, 34

BORDER_MODES = {"zero": cv2.BORDER_CONSTANT, "replicate": cv2.BORDER_REPLICATE}

__all__ = [
    "AUX_END",
    "AUX_START",
    "BORDER_MODES",
    "DETECTOR_INPUT_SIZE",
    "LANDMARK_INPUT_SIZE",
    "ROI_SCALE",
    "ROI_TARGET_ANGLE",
    "alignment_rect",
    "crop_rois",
    "detection_to_roi",
    "image_roi",
    "landmarks_to_roi",
    "letterbox_padding",
    "letterbox_roi",
    "normalize_radians",
    "pad_roi",
    "roi_affine",
    "transform_points",
    "transform_rect",
]


def normalize_radians(angle: Tensor) -> Tensor:
    """Angle wrapped to [-pi, pi), MediaPipe's ``NormalizeRadians``."""
    return angle - 2 * math.pi * torch.floor((angle + math.pi) / (2 * math.pi))


def image_roi(image_hw: tuple[int, int], *, dtype=torch.float32, device=None) -> Tensor:
    """(5,) ROI of a whole (H, W) image: ``GetRoi`` without a rect."""
    h, w = image_hw
    return torch.tensor([w / 2, h / 2, float(w), float(h), 0.0], dtype=dtype, device=device)


def pad_roi(roi: Tensor, out_hw: tuple[int, int] = (DETECTOR_INPUT_SIZE, DETECTOR_INPUT_SIZE)):
    """Grow a ROI to the tensor's aspect ratio, as ``PadRoi`` does for ``keep_aspect_ratio``.

    Args:
        roi: (..., 5) ROI in pixels.
        out_hw: the tensor's (height, width).

    Returns:
        (padded ROI (..., 5), padding (..., 4)): the padding is MediaPipe's ``LETTERBOX_PADDING``,
        (left, top, right, bottom) as fractions of the tensor's width / height.
    """
    tensor_aspect = out_hw[0] / out_hw[1]
    w, h = roi[..., 2], roi[..., 3]
    roi_aspect = h / w
    taller = tensor_aspect > roi_aspect  # the tensor is relatively taller: pad top and bottom
    new_w = torch.where(taller, w, h / tensor_aspect)
    new_h = torch.where(taller, w * tensor_aspect, h)
    zero = torch.zeros_like(w)
    vertical = torch.where(taller, (1 - roi_aspect / tensor_aspect) / 2, zero)
    horizontal = torch.where(taller, zero, (1 - tensor_aspect / roi_aspect) / 2)
    padded = torch.stack([roi[..., 0], roi[..., 1], new_w, new_h, roi[..., 4]], -1)
    return padded, torch.stack([horizontal, vertical, horizontal, vertical], -1)


def letterbox_roi(
    image_hw: tuple[int, int], size: int = DETECTOR_INPUT_SIZE, *, dtype=torch.float32, device=None
):
    """The detector's letterbox as a ROI: the whole image padded to a centred square.

    Returns:
        (ROI (5,), padding (4,)); warp with ``roi_affine(roi, size)`` / :func:`crop_rois` (border zero,
        ``border_mode: BORDER_ZERO`` of pose_detection_cpu.pbtxt).
    """
    return pad_roi(image_roi(image_hw, dtype=dtype, device=device), (size, size))


def letterbox_padding(image_hw: tuple[int, int], size: int = DETECTOR_INPUT_SIZE) -> tuple[float, ...]:
    """MediaPipe's (left, top, right, bottom) letterbox padding for an (H, W) image, as floats."""
    return tuple(float(p) for p in letterbox_roi(image_hw, size, dtype=torch.float64)[1])


def _as_size(out_size) -> tuple[float, float]:
    """(width, height) of an int or (width, height) output size."""
    if isinstance(out_size, int | float):
        return float(out_size), float(out_size)
    return float(out_size[0]), float(out_size[1])


def roi_affine(roi: Tensor, out_size: int | tuple[int, int] = LANDMARK_INPUT_SIZE):
    """Affine maps between image pixels and the pixels of a ROI's crop.

    The crop's corner (0, 0) is the ROI's corner at (-w/2, -h/2) from the centre, turned by the
    rotation, and (out_w, out_h) the opposite corner, as in MediaPipe's OpenCV converter.

    Args:
        roi: (..., 5) ROI in image pixels.
        out_size: the crop's size, an int or (width, height).

    Returns:
        (M, M_inv), each (..., 2, 3): ``M`` maps image pixels to crop pixels (``cv2.warpAffine``'s
        matrix for the crop), ``M_inv`` crop pixels to image pixels.
    """
    out_w, out_h = _as_size(out_size)
    cx, cy, w, h, rot = roi.unbind(-1)
    c, s = torch.cos(rot), torch.sin(rot)
    sx, sy = w / out_w, h / out_h
    # image = centre + R(rot) @ diag(sx, sy) @ (crop - out / 2)
    a00, a01, a10, a11 = c * sx, -s * sy, s * sx, c * sy
    t0 = cx - (a00 * out_w + a01 * out_h) / 2
    t1 = cy - (a10 * out_w + a11 * out_h) / 2
    m_inv = torch.stack([torch.stack([a00, a01, t0], -1), torch.stack([a10, a11, t1], -1)], -2)
    # crop = diag(1/sx, 1/sy) @ R(-rot) @ (image - centre) + out / 2
    b00, b01, b10, b11 = c / sx, s / sx, -s / sy, c / sy
    u0 = out_w / 2 - (b00 * cx + b01 * cy)
    u1 = out_h / 2 - (b10 * cx + b11 * cy)
    m = torch.stack([torch.stack([b00, b01, u0], -1), torch.stack([b10, b11, u1], -1)], -2)
    return m, m_inv


def transform_points(matrix: Tensor, points: Tensor) -> Tensor:
    """Apply (..., 2, 3) affine matrices to (..., N, 2) points -> (..., N, 2)."""
    return points @ matrix[..., :2].transpose(-1, -2) + matrix[..., None, :, 2]


def alignment_rect(start: Tensor, end: Tensor, target_angle: float = ROI_TARGET_ANGLE) -> Tensor:
    """``AlignmentPointsRectsCalculator`` with its rotation: (..., 2) pixel points -> (..., 5) ROI.

    Centre = ``start``; width = height = 2 |end - start|; rotation =
    ``NormalizeRadians(target_angle - atan2(-(y1 - y0), x1 - x0))`` so that the start-to-end vector
    points at ``target_angle`` (90 degrees: up) in the upright crop.
    """
    d = end - start
    size = 2 * torch.linalg.vector_norm(d, dim=-1)
    rot = normalize_radians(target_angle - torch.atan2(-d[..., 1], d[..., 0]))
    return torch.stack([start[..., 0], start[..., 1], size, size, rot], -1)


def transform_rect(
    roi: Tensor,
    scale: tuple[float, float] | float = ROI_SCALE,
    shift: tuple[float, float] = (0.0, 0.0),
    square_long: bool = True,
) -> Tensor:
    """``RectTransformationCalculator`` on (..., 5) pixel ROIs (no extra rotation option).

    The shift is along the ROI's own (rotated) axes, in fractions of its size; ``square_long``
    makes both sides the longer one (in pixels, as ``TransformNormalizedRect`` does), then the sides
    are scaled.
    """
    sx, sy = (scale, scale) if isinstance(scale, int | float) else scale
    cx, cy, w, h, rot = roi.unbind(-1)
    c, s = torch.cos(rot), torch.sin(rot)
    cx = cx + w * shift[0] * c - h * shift[1] * s
    cy = cy + w * shift[0] * s + h * shift[1] * c
    if square_long:
        w = h = torch.maximum(w, h)
    return torch.stack([cx, cy, w * sx, h * sy, rot], -1)


def detection_to_roi(
    keypoints: Tensor,
    start_index: int = 0,
    end_index: int = 1,
    scale: float = ROI_SCALE,
    target_angle: float = ROI_TARGET_ANGLE,
) -> Tensor:
    """Person ROI from a detection, ``PoseDetectionToRoi`` (pose_detection_to_roi.pbtxt).

    Args:
        keypoints: (..., K, 2) the detection's keypoints in image pixels (after the letterbox is
            removed). For the full-body detector, keypoint 0 is the hip centre and keypoint 1 the
            point that fixes the size and rotation of the circle around the whole body.

    Returns:
        (..., 5) square ROI in pixels: centre = keypoint 0, side = 2 * scale * |kp1 - kp0|,
        rotation such that kp0 -> kp1 points up in the crop.
    """
    raw = alignment_rect(keypoints[..., start_index, :], keypoints[..., end_index, :], target_angle)
    return transform_rect(raw, scale, square_long=True)


def landmarks_to_roi(
    landmarks: Tensor,
    start_index: int = AUX_START,
    end_index: int = AUX_END,
    scale: float = ROI_SCALE,
    target_angle: float = ROI_TARGET_ANGLE,
) -> Tensor:
    """Tracking ROI for the next frame from this frame's landmarks, ``PoseLandmarksToRoi``.

    MediaPipe feeds the two auxiliary landmarks (33: hip centre, 34: the body-circle point) through
    ``LandmarksToDetectionCalculator`` and the same alignment + 1.25 square transformation as for a
    detection (pose_landmarks_to_roi.pbtxt).

    Args:
        landmarks: (..., L, C >= 2) landmarks in image pixels, L = 39 (the model's full list) with
            the default indices; pass ``start_index=0, end_index=1`` for MediaPipe's 2-point
            auxiliary list.

    Returns:
        (..., 5) square ROI in pixels.
    """
    pts = landmarks[..., :2]
    return detection_to_roi(pts, start_index, end_index, scale, target_angle)


def crop_rois(
    image: np.ndarray,
    rois,
    out_size: int | tuple[int, int] = LANDMARK_INPUT_SIZE,
    border: str = "replicate",
) -> np.ndarray:
    """Warp each ROI of one image to an upright crop with ``cv2.warpAffine`` (bilinear).

    Args:
        image: (H, W) or (H, W, C) array (RGB for the BlazePose models).
        rois: (N, 5) ROIs in pixels (tensor or array).
        out_size: crop size, an int or (width, height).
        border: "replicate" (the landmark crop: ``ImageToTensorCalculatorOptions.border_mode``
            unset in pose_landmark_by_roi_cpu.pbtxt, whose default is BORDER_REPLICATE) or "zero"
            (the detector's letterbox, ``border_mode: BORDER_ZERO``).

    Returns:
        (N, out_h, out_w[, C]) crops, the image's dtype.
    """
    if border not in BORDER_MODES:
        raise ValueError(f"border must be one of {tuple(BORDER_MODES)}, got {border!r}")
    out_w, out_h = (int(v) for v in _as_size(out_size))
    rois_t = torch.as_tensor(rois, dtype=torch.float64).reshape(-1, 5)
    matrices = roi_affine(rois_t, (out_w, out_h))[0].numpy()
    crops = [
        cv2.warpAffine(
            image, m, (out_w, out_h), flags=cv2.INTER_LINEAR, borderMode=BORDER_MODES[border], borderValue=0
        )
        for m in matrices
    ]
    if not crops:
        return np.zeros((0, out_h, out_w) + image.shape[2:], dtype=image.dtype)
    return np.stack(crops)
