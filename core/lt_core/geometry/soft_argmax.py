"""Differentiable soft-argmax over 2D heatmaps and 3D volumes (paper, Eqs. 1-2 and 9-10)."""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["soft_argmax_2d", "soft_argmax_3d"]


def _scaled_softmax(logits: Tensor, inverse_temperature, start_dim: int) -> Tensor:
    flat = logits.flatten(start_dim)
    # torch.softmax subtracts the maximum internally, so large inverse temperatures are safe.
    return torch.softmax(flat * inverse_temperature, dim=-1)


def soft_argmax_2d(heatmaps: Tensor, inverse_temperature: float = 100.0) -> Tensor:
    """Expected pixel position under the softmax of ``inverse_temperature * heatmaps``.

    Args:
        heatmaps: (..., H, W) logits, e.g. (B, V, J, H, W).
        inverse_temperature: the paper's alpha (100 for the algebraic model). A float or a tensor
            broadcastable to (..., 1).

    Returns:
        (..., 2) as (x = column, y = row) in heatmap pixel units, the centre of pixel (0, 0)
        being (0, 0). To map to image pixels see
        :func:`lt_core.geometry.projection.heatmap_coords_to_image`.
    """
    if not isinstance(heatmaps, Tensor) or heatmaps.ndim < 2:
        raise ValueError(f"heatmaps must have shape (..., H, W), got {tuple(getattr(heatmaps, 'shape', ()))}")
    if not heatmaps.is_floating_point():
        raise ValueError(f"heatmaps must be floating point, got {heatmaps.dtype}")
    h, w = heatmaps.shape[-2:]
    prob = _scaled_softmax(heatmaps, inverse_temperature, heatmaps.ndim - 2).unflatten(-1, (h, w))
    # Marginals first: H + W multiply-adds per map instead of 2 H W.
    xs = torch.arange(w, dtype=prob.dtype, device=prob.device)
    ys = torch.arange(h, dtype=prob.dtype, device=prob.device)
    x = (prob.sum(-2) * xs).sum(-1)
    y = (prob.sum(-1) * ys).sum(-1)
    return torch.stack([x, y], dim=-1)


def soft_argmax_3d(
    volumes: Tensor, coords: Tensor, inverse_temperature: float = 1.0
) -> tuple[Tensor, Tensor]:
    """Expected coordinates under the softmax over all voxels of ``inverse_temperature * volumes``.

    Args:
        volumes: (..., D, H, W) logits, e.g. (B, J, D, D, D).
        coords: (..., D, H, W, 3) world coordinates of the voxel centres, leading dims
            broadcastable against ``volumes``' (e.g. (B, 1, D, D, D, 3) for (B, J, D, D, D)).
        inverse_temperature: multiplier of the logits (1 in the published model).

    Returns:
        ``points`` (..., 3) and ``probabilities`` (..., D, H, W) (the softmax, e.g. for the
        volumetric cross-entropy term).
    """
    if not isinstance(volumes, Tensor) or volumes.ndim < 3:
        raise ValueError(
            f"volumes must have shape (..., D, H, W), got {tuple(getattr(volumes, 'shape', ()))}"
        )
    if not isinstance(coords, Tensor) or coords.ndim < 4 or coords.shape[-1] != 3:
        raise ValueError(
            f"coords must have shape (..., D, H, W, 3), got {tuple(getattr(coords, 'shape', ()))}"
        )
    if coords.shape[-4:-1] != volumes.shape[-3:]:
        raise ValueError(
            f"coords grid {tuple(coords.shape[-4:-1])} does not match "
            f"volumes grid {tuple(volumes.shape[-3:])}"
        )
    if not volumes.is_floating_point():
        raise ValueError(f"volumes must be floating point, got {volumes.dtype}")
    try:
        lead = torch.broadcast_shapes(volumes.shape[:-3], coords.shape[:-4])
    except RuntimeError as exc:
        raise ValueError(
            f"leading dims of volumes {tuple(volumes.shape[:-3])} and "
            f"coords {tuple(coords.shape[:-4])} do not broadcast"
        ) from exc
    prob_flat = _scaled_softmax(volumes, inverse_temperature, volumes.ndim - 3)  # (..., N)
    coords_flat = coords.flatten(-4, -2).to(prob_flat.dtype)  # (..., N, 3)
    # A (..., 1, N) @ (..., N, 3) contraction; einsum keeps broadcast (size-1) dims of coords
    # unexpanded instead of materialising (..., N, 3) per joint.
    points = torch.einsum("...n,...nc->...c", prob_flat, coords_flat)
    points = points.expand(*lead, 3)
    return points, prob_flat.unflatten(-1, volumes.shape[-3:])
