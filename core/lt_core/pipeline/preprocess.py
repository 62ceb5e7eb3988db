"""Per-view image preparation: person boxes, crop + resize (+ undistortion), normalisation.

Boxes are (left, top, right, bottom) in pixels of the *pinhole* (undistorted) image plane of a
camera. For a pinhole camera that is the image itself; for a camera with lens distortion the crop
is rendered directly from the raw image with one ``cv2.remap`` (undistortion, crop and resize in
a single resampling), so nothing is undistorted twice and no full-frame undistortion is needed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np
import torch

from ..camera import Camera

COLOR_ORDERS = ("rgb", "bgr")
REMAP_STEP = 4  # pixels between exactly computed lens-map nodes of a crop (Camera.remap_to)


def square_box(box: Sequence[float], scale: float = 1.0, min_size: float = 1.0) -> np.ndarray:
    """Square (left, top, right, bottom) box with the same centre, side = scale x the longer side."""
    left, top, right, bottom = (float(v) for v in box)
    if not all(np.isfinite([left, top, right, bottom])) or right <= left or bottom <= top:
        raise ValueError(f"box must be finite with right > left and bottom > top, got {tuple(box)}")
    cx, cy = 0.5 * (left + right), 0.5 * (top + bottom)
    half = 0.5 * max(min_size, scale * max(right - left, bottom - top))
    return np.array([cx - half, cy - half, cx + half, cy + half])


def box_around_points(points_2d: np.ndarray, scale: float, min_size: float) -> np.ndarray | None:
    """Square box around the finite (N, 2) points, or None when fewer than 2 are finite."""
    finite = np.isfinite(points_2d).all(axis=1)
    if finite.sum() < 2:
        return None
    pts = points_2d[finite]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    hi = np.maximum(hi, lo + 1.0)
    return square_box((lo[0], lo[1], hi[0], hi[1]), scale=scale, min_size=min_size)


def boxes_from_3d(
    points: np.ndarray, cameras: Sequence[Camera | None], scale: float, min_size: float
) -> np.ndarray:
    """(N, 4) boxes around the (P, 3) world points seen by each camera; NaN rows where < 2 in front
    or where the camera is None."""
    boxes = np.full((len(cameras), 4), np.nan)
    for i, cam in enumerate(cameras):
        if cam is None:
            continue
        in_front = cam.depth(points) > 0
        if in_front.sum() < 2:
            continue
        box = box_around_points(cam.project(points[in_front], distort=False), scale, min_size)
        if box is not None:
            boxes[i] = box
    return boxes


def full_image_box(camera: Camera) -> np.ndarray:
    """Square box covering the whole image (letterboxed), for a coarse whole-frame pass."""
    return square_box((0.0, 0.0, float(camera.width), float(camera.height)))


def crop_view(
    image: np.ndarray,
    camera: Camera,
    box: Sequence[float],
    size: tuple[int, int],
    convention: str = "exact",
) -> tuple[np.ndarray, Camera]:
    """Render the box of the pinhole image plane at ``size`` = (height, width).

    Returns the patch (H, W, C) with the image's dtype and channel order, and the camera of the
    patch (pinhole, same pose). Pixels outside the source image are black.

    The patch is always rendered geometrically exactly (as ``cv2.resize`` of the crop would be);
    ``convention="published"`` only changes the returned camera's intrinsics to the published
    implementation's approximation, which is what its checkpoints were trained with.
    """
    out_h, out_w = size
    # Crops are whole pixels (a sub-pixel shift would only move K by less than the resampling
    # error); the side is kept so that square boxes stay square.
    left, top = math.floor(box[0]), math.floor(box[1])
    right, bottom = left + max(1, round(box[2] - box[0])), top + max(1, round(box[3] - box[1]))
    cropped = camera.undistorted().cropped(left, top, right, bottom)
    exact_camera = cropped.resized(out_w, out_h, convention="exact")
    patch_camera = (
        exact_camera if convention == "exact" else cropped.resized(out_w, out_h, convention=convention)
    )

    # Shrinking by a large factor with bilinear sampling aliases: reduce the source first with
    # INTER_AREA by an integer factor (the camera follows exactly, distortion is unaffected since
    # it acts on normalised coordinates).
    src, src_camera = image, camera
    factor = int(min((right - left) / out_w, (bottom - top) / out_h))
    if factor >= 2:
        # Only the part of the raw image that the box can read is reduced (the whole frame for a
        # coarse pass, a fraction of it while tracking), on a grid aligned to ``factor``.
        x0, y0, x1, y1 = _source_window(camera, (left, top, right, bottom), image.shape, margin=2 * factor)
        x0, y0 = x0 // factor * factor, y0 // factor * factor
        x1 = x0 + (x1 - x0) // factor * factor
        y1 = y0 + (y1 - y0) // factor * factor
        if x1 > x0 and y1 > y0:
            w, h = (x1 - x0) // factor, (y1 - y0) // factor
            src = cv2.resize(image[y0:y1, x0:x1], (w, h), interpolation=cv2.INTER_AREA)
            src_camera = camera.cropped(x0, y0, x1, y1).resized(w, h, convention="exact")

    if camera.distortion_model != "none":
        # Maps on a 4-pixel grid, interpolated: far below the resampling's error, several
        # times faster than per pixel (see Camera.remap_to).
        map_x, map_y = src_camera.remap_to(exact_camera, step=REMAP_STEP)
        patch = cv2.remap(src, map_x, map_y, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    else:
        # Pinhole: one affine warp, patch pixel -> source pixel through the two intrinsics.
        patch_to_src = src_camera.K @ np.linalg.inv(exact_camera.K)
        patch = cv2.warpAffine(
            src,
            patch_to_src[:2],
            (out_w, out_h),
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_CONSTANT,
        )
    return patch, patch_camera


def _source_window(camera: Camera, box, shape, margin: int) -> tuple[int, int, int, int]:
    """Integer (x0, y0, x1, y1) of the raw image holding every pixel a pinhole-plane box reads."""
    left, top, right, bottom = box
    if camera.distortion_model != "none":
        # The box's outline through the lens (distortion bends edges; 9 points per side suffice
        # for the smooth lens models here, the margin covers the rest).
        t = np.linspace(0.0, 1.0, 9)
        xs, ys = left + t * (right - left), top + t * (bottom - top)
        outline = np.concatenate(
            [
                np.stack([xs, np.full_like(xs, top)], 1),
                np.stack([xs, np.full_like(xs, bottom)], 1),
                np.stack([np.full_like(ys, left), ys], 1),
                np.stack([np.full_like(ys, right), ys], 1),
            ]
        )
        raw = camera.distort_points(outline)
        if not np.isfinite(raw).all():
            return 0, 0, shape[1], shape[0]
        left, top = raw.min(axis=0)
        right, bottom = raw.max(axis=0)
    x0 = max(0, math.floor(left) - margin)
    y0 = max(0, math.floor(top) - margin)
    x1 = min(shape[1], math.ceil(right) + margin)
    y1 = min(shape[0], math.ceil(bottom) + margin)
    return x0, y0, x1, y1


def normalize_patches(
    patches: np.ndarray,
    color_order: str,
    model_color_order: str,
    mean: Sequence[float],
    std: Sequence[float],
    device: torch.device | str = "cpu",
    max_value: float = 255.0,
) -> torch.Tensor:
    """(V, H, W, 3) uint8 patches in ``color_order`` -> (V, 3, H, W) float tensor for the model.

    Channels are put in ``model_color_order`` and then normalised with ``mean``/``std`` given in
    that channel order (the paper presets feed BGR with the ImageNet RGB statistics unswapped: the
    preset records that as data, this function just applies it).
    """
    color_order, model_color_order = color_order.lower(), model_color_order.lower()
    if color_order not in COLOR_ORDERS or model_color_order not in COLOR_ORDERS:
        raise ValueError(
            f"colour orders must be in {COLOR_ORDERS}, got {color_order!r}, {model_color_order!r}"
        )
    if patches.ndim != 4 or patches.shape[-1] != 3:
        raise ValueError(f"patches must be (V, H, W, 3), got {patches.shape}")
    x = torch.from_numpy(np.ascontiguousarray(patches)).to(device)
    if color_order != model_color_order:
        x = x.flip(-1)
    x = x.permute(0, 3, 1, 2).float().div_(max_value)
    mean_t = torch.as_tensor(mean, dtype=x.dtype, device=x.device).view(1, 3, 1, 1)
    std_t = torch.as_tensor(std, dtype=x.dtype, device=x.device).view(1, 3, 1, 1)
    return (x - mean_t) / std_t


def as_three_channel_uint8(image: np.ndarray) -> np.ndarray:
    """Validate an (H, W, 3) or (H, W) uint8 image; grey images become 3 equal channels."""
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
        raise ValueError(
            f"images must be uint8 numpy arrays, got {type(image).__name__} {getattr(image, 'dtype', '')}"
        )
    if image.ndim == 2:
        return np.repeat(image[:, :, None], 3, axis=2)
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"images must be (H, W, 3) or (H, W), got {image.shape}")
    return image


def rotated_crop_camera(
    camera: Camera, centre: Sequence[float], side: float, angle: float, size: int
) -> Camera:
    """The pinhole camera of a square, rotated person crop: a virtual camera at ``camera``'s
    centre, turned by ``angle`` about its optical axis, whose ``size`` x ``size`` image shows the
    square of side ``side`` about ``centre`` (pinhole-plane pixels of ``camera``).

    ``angle`` (radians) is the direction in ``camera``'s pinhole image (x right, y down) that
    becomes the crop's +x axis: 0 is an axis-aligned crop; :func:`upright_angle` gives the angle
    that shows a person upright (head towards the crop's top), as BlazePose's crops do (the same
    meaning as MediaPipe's rect rotation). Square pixels of focal length
    ``size / side * sqrt(fx * fy)``, pixel centres at integer coordinates (cv2's convention): the
    crop is a true pinhole view, so its projection matrix is exact for triangulation and
    unprojection (the lens distortion is removed when the crop is rendered, see
    :func:`crop_rotated_view`).
    """
    if not (np.isfinite(side) and side > 0 and np.isfinite(angle)) or not np.isfinite(centre).all():
        raise ValueError(f"crop needs a finite centre, side > 0 and angle, got {centre}, {side}, {angle}")
    cos, sin = math.cos(angle), math.sin(angle)
    turn = np.array([[cos, sin, 0.0], [-sin, cos, 0.0], [0.0, 0.0, 1.0]])  # image direction -> +x
    ray = np.linalg.solve(camera.K, np.array([centre[0], centre[1], 1.0]))
    ray_virtual = turn @ ray  # same depth: the turn is about the optical axis
    focal = size / side * math.sqrt(camera.fx * camera.fy)
    # cv2's pixel centres: the crop's middle is at (size - 1) / 2.
    principal = 0.5 * (size - 1) - focal * ray_virtual[:2] / ray_virtual[2]
    K = np.array([[focal, 0.0, principal[0]], [0.0, focal, principal[1]], [0.0, 0.0, 1.0]])
    R, t = turn @ camera.R, turn @ camera.t
    return Camera(name=camera.name, K=K, R=R, t=t, width=size, height=size, unit=camera.unit)


def upright_angle(direction_up: Sequence[float]) -> float:
    """The crop angle (:func:`rotated_crop_camera`) that turns ``direction_up`` (an image-plane
    vector from the hips towards the head, x right, y down) to the crop's -y (up): 0 for a person
    already upright (``direction_up`` = (0, -1)), pi/2 for one whose head points along +x."""
    return math.atan2(float(direction_up[1]), float(direction_up[0])) + 0.5 * math.pi


def crop_rotated_view(
    image: np.ndarray, camera: Camera, centre: Sequence[float], side: float, angle: float, size: int
) -> tuple[np.ndarray, Camera]:
    """Render a square rotated crop (see :func:`rotated_crop_camera`) from the raw image.

    Undistortion, rotation and scaling are one ``cv2.remap``; where the crop shrinks the source
    by 2x or more, the window it reads is first reduced with ``INTER_AREA`` by that integer factor
    (bilinear sampling alone would alias). Pixels outside the source are black.

    Returns:
        patch (size, size, C) with the image's dtype, and the crop's pinhole camera.
    """
    crop_camera = rotated_crop_camera(camera, centre, side, angle, size)
    map_x, map_y = camera.remap_to(crop_camera, step=REMAP_STEP)
    src = image
    factor = int(side / size)
    seen = (map_x > -1) & (map_y > -1) & (map_x < image.shape[1]) & (map_y < image.shape[0])
    if factor >= 2 and seen.any():
        x0 = max(0, (int(math.floor(map_x[seen].min())) - 2 * factor) // factor * factor)
        y0 = max(0, (int(math.floor(map_y[seen].min())) - 2 * factor) // factor * factor)
        x1 = min(image.shape[1], int(math.ceil(map_x[seen].max())) + 2 * factor)
        y1 = min(image.shape[0], int(math.ceil(map_y[seen].max())) + 2 * factor)
        x1, y1 = x0 + (x1 - x0) // factor * factor, y0 + (y1 - y0) // factor * factor
        if x1 > x0 and y1 > y0:
            w, h = (x1 - x0) // factor, (y1 - y0) // factor
            src = cv2.resize(image[y0:y1, x0:x1], (w, h), interpolation=cv2.INTER_AREA)
            # Reduced pixel k averages source pixels [k f, (k + 1) f): its centre is k f + (f - 1) / 2.
            offset = 0.5 * (factor - 1)
            map_x = (map_x - x0 - offset) / factor
            map_y = (map_y - y0 - offset) / factor
    patch = cv2.remap(src, map_x, map_y, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    return patch, crop_camera
