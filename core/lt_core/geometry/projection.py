"""Pinhole projection helpers shared by cameras, triangulation and unprojection.

All functions take batched torch tensors and broadcast over leading dimensions.
"""

from __future__ import annotations

import torch
from torch import Tensor

PIXEL_CONVENTIONS = ("exact", "published")


def to_homogeneous(points: Tensor) -> Tensor:
    """(..., N) -> (..., N + 1) with a trailing 1."""
    return torch.cat([points, torch.ones_like(points[..., :1])], dim=-1)


def from_homogeneous(points: Tensor) -> Tensor:
    """(..., N + 1) -> (..., N), dividing by the last coordinate (inf/NaN where it is 0)."""
    return points[..., :-1] / points[..., -1:]


def project_points(proj: Tensor, points: Tensor, return_depth: bool = False):
    """Project world points with 3x4 projection matrices.

    Args:
        proj: (..., 3, 4) projection matrices (broadcast against ``points``' leading dims).
        points: (..., 3) world points.
        return_depth: also return the third homogeneous coordinate, which has the sign of the
            depth in front of the camera (it equals the depth when K[2] = (0, 0, 1) and R is a
            rotation).

    Returns:
        (..., 2) pixel coordinates, and (...,) depth when ``return_depth``.
    """
    h = (proj @ to_homogeneous(points).unsqueeze(-1)).squeeze(-1)
    uv = h[..., :2] / h[..., 2:]
    return (uv, h[..., 2]) if return_depth else uv


def pixel_rescale_matrix(
    scale_x, scale_y, convention: str = "exact", *, dtype=torch.float64, device=None
) -> Tensor:
    """3x3 matrix S such that S @ K is the intrinsics of an image resized by (scale_x, scale_y).

    ``"exact"``: pixel centres map as u' = (u + 0.5) * s - 0.5, which is what ``cv2.resize`` and
    ``grid_sample(align_corners=False)`` do. ``"published"``: u' = u * s, the convention of the
    published implementation (its checkpoints were trained with it).

    Args:
        scale_x, scale_y: floats or tensors of shape (...,).
    Returns:
        (..., 3, 3) tensor.
    """
    if convention not in PIXEL_CONVENTIONS:
        raise ValueError(f"convention must be one of {PIXEL_CONVENTIONS}, got {convention!r}")
    sx = torch.as_tensor(scale_x, dtype=dtype, device=device)
    sy = torch.as_tensor(scale_y, dtype=dtype, device=device)
    sx, sy = torch.broadcast_tensors(sx, sy)
    zero, one = torch.zeros_like(sx), torch.ones_like(sx)
    if convention == "exact":
        ox, oy = 0.5 * sx - 0.5, 0.5 * sy - 0.5
    else:
        ox, oy = zero, zero
    rows = [
        torch.stack([sx, zero, ox], dim=-1),
        torch.stack([zero, sy, oy], dim=-1),
        torch.stack([zero, zero, one], dim=-1),
    ]
    return torch.stack(rows, dim=-2)


def heatmap_coords_to_image(
    coords: Tensor, scale_x: float, scale_y: float, convention: str = "exact"
) -> Tensor:
    """Map (..., 2) heatmap pixel coordinates (x, y) to image pixels of an image ``scale`` times larger.

    Inverse of resizing the image by (1 / scale_x, 1 / scale_y) under ``convention``.
    """
    if convention not in PIXEL_CONVENTIONS:
        raise ValueError(f"convention must be one of {PIXEL_CONVENTIONS}, got {convention!r}")
    scale = coords.new_tensor([scale_x, scale_y])
    if convention == "exact":
        return (coords + 0.5) * scale - 0.5
    return coords * scale
