"""Training losses of the paper, normalised as in the published implementation.

All losses take batched torch tensors and are differentiable with respect to ``pred`` (and the
volume probabilities). Joint coordinates are in the world unit of the cameras (mm for Human3.6M
and the paper presets); ``scale`` multiplies both poses before the loss, so that, for example,
``scale=0.1`` turns mm into cm, the unit in which the soft-MSE threshold of 400 cm^2 (= (20 cm)^2)
is expressed.

Normalisation (``sum over valid joints and coordinates / (3 x number of valid joints)``) is the
one of the published implementation: the loss is a mean per coordinate, not per joint, which
matters for reproducing its learning rates.

Single-view samples: the paper trains monocular samples on pelvis-relative coordinates. Every
loss accepts ``relative`` (a bool, or a (B,) bool tensor selecting samples, e.g.
``num_views == 1``) to take the loss on pelvis-relative coordinates for those samples.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from .skeleton import PELVIS

# Added inside the log so that a volume probability of exactly 0 gives a large finite loss
# instead of inf (value of the published implementation).
CE_EPS = 1e-6


def _check_poses(pred: Tensor, target: Tensor) -> None:
    if not isinstance(pred, Tensor) or not isinstance(target, Tensor):
        raise ValueError("pred and target must be torch tensors")
    if pred.ndim != 3 or pred.shape[-1] != 3:
        raise ValueError(f"pred must have shape (B, J, 3), got {tuple(pred.shape)}")
    if target.shape != pred.shape:
        raise ValueError(f"target must have the shape of pred {tuple(pred.shape)}, got {tuple(target.shape)}")


def _validity(valid: Tensor | None, batch_joints: tuple[int, int], like: Tensor) -> Tensor:
    """(B, J) or (B, J, 1) validity (bool or float weights) or None -> (B, J) in like's dtype."""
    if valid is None:
        return torch.ones(batch_joints, dtype=like.dtype, device=like.device)
    if not isinstance(valid, Tensor):
        raise ValueError("valid must be a torch tensor or None")
    if valid.ndim == 3 and valid.shape[-1] == 1:
        valid = valid.squeeze(-1)
    if tuple(valid.shape) != tuple(batch_joints):
        raise ValueError(
            f"valid must have shape {tuple(batch_joints)} or {tuple(batch_joints) + (1,)}, "
            f"got {tuple(valid.shape)}"
        )
    return valid.to(like.dtype)


def _check_positive(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")


def pelvis_relative(points: Tensor, pelvis_index: int = PELVIS) -> Tensor:
    """Subtract the root joint from every joint.

    Args:
        points: (..., J, 3) joints.
        pelvis_index: index of the root joint (the pelvis of the Human3.6M skeleton by default).
    Returns:
        (..., J, 3) joints relative to the root (the root itself becomes 0).
    """
    if points.ndim < 2 or points.shape[-1] != 3:
        raise ValueError(f"points must have shape (..., J, 3), got {tuple(points.shape)}")
    num_joints = points.shape[-2]
    if not -num_joints <= pelvis_index < num_joints:
        raise ValueError(f"pelvis_index {pelvis_index} out of range for {num_joints} joints")
    return points - points[..., pelvis_index : pelvis_index + 1, :]


def relative_where(
    pred: Tensor, target: Tensor, valid: Tensor | None, relative: bool | Tensor, pelvis_index: int = PELVIS
) -> tuple[Tensor, Tensor, Tensor]:
    """Make the selected samples pelvis-relative (the single-view variant of the losses).

    Args:
        pred, target: (B, J, 3) poses.
        valid: (B, J) or (B, J, 1) validity or None.
        relative: bool (all samples or none) or (B,) bool tensor, e.g. ``num_views == 1``.
        pelvis_index: root joint.
    Returns:
        pred, target (B, J, 3) and validity (B, J). In a relative sample a joint stays valid only
        if the pelvis is valid too, since its relative position is otherwise meaningless.
    """
    _check_poses(pred, target)
    batch, joints = pred.shape[:2]
    weights = _validity(valid, (batch, joints), pred)
    if isinstance(relative, bool):
        if not relative:
            return pred, target, weights
        mask = torch.ones(batch, dtype=torch.bool, device=pred.device)
    elif isinstance(relative, Tensor):
        if relative.shape != (batch,):
            raise ValueError(
                f"relative must be a bool or a ({batch},) tensor, got shape {tuple(relative.shape)}"
            )
        mask = relative.to(device=pred.device, dtype=torch.bool)
    else:
        raise ValueError(f"relative must be a bool or a (B,) bool tensor, got {type(relative).__name__}")
    rel_pred = pelvis_relative(pred, pelvis_index)
    rel_target = pelvis_relative(target, pelvis_index)
    # Select per sample without Python branching so the batch stays one tensor op.
    m3 = mask[:, None, None]
    pelvis_weight = weights[:, pelvis_index : pelvis_index + 1]
    rel_weights = weights * (pelvis_weight != 0).to(weights.dtype)
    return (
        torch.where(m3, rel_pred, pred),
        torch.where(m3, rel_target, target),
        torch.where(mask[:, None], rel_weights, weights),
    )


def _masked_difference(pred: Tensor, target: Tensor, weights: Tensor, scale: float) -> Tensor:
    """scale x (pred - target), zeroed at invalid joints before any nonlinearity, so that NaN in
    an invalid joint (missing ground truth) reaches neither the loss nor the gradient."""
    zero = torch.zeros((), dtype=pred.dtype, device=pred.device)
    return torch.where((weights != 0)[..., None], (pred - target) * scale, zero)


def _normalised_sum(per_coordinate: Tensor, weights: Tensor) -> Tensor:
    """sum(per_coordinate (B, J, 3) x weights (B, J)) / (3 x max(1, sum(weights)))."""
    total = (per_coordinate * weights[..., None]).sum()
    # max(1, .) keeps a batch without any valid joint at loss 0 with zero gradient, not NaN.
    count = weights.sum().clamp(min=1.0)
    return total / (3.0 * count)


def soft_mse_loss(
    pred: Tensor,
    target: Tensor,
    valid: Tensor | None = None,
    *,
    threshold: float = 400.0,
    scale: float = 0.1,
    relative: bool | Tensor = False,
    pelvis_index: int = PELVIS,
) -> Tensor:
    """Soft MSE of the algebraic model (paper eq. for L^alg), published normalisation.

    Both poses are multiplied by ``scale`` (0.1: mm -> cm). Each squared coordinate error e above
    ``threshold`` (in scaled units squared: 400 cm^2 = (20 cm)^2) is replaced by
    e^0.1 * threshold^0.9, which is continuous at the threshold and grows very slowly beyond it,
    so outliers barely pull the gradient. Result: sum over coordinates of valid joints divided by
    3 x the number of valid joints.

    Args:
        pred, target: (B, J, 3) in the camera world unit (mm).
        valid: (B, J) or (B, J, 1) bool or float weights; None: all valid.
        threshold: in (scaled unit)^2.
        scale: multiplier applied to coordinates before the loss.
        relative: bool or (B,) bool tensor: samples whose loss is taken pelvis-relative.
    Returns:
        scalar tensor in (scaled unit)^2.
    """
    _check_positive("threshold", threshold)
    _check_positive("scale", scale)
    pred, target, weights = relative_where(pred, target, valid, relative, pelvis_index)
    sq = _masked_difference(pred, target, weights, scale) ** 2
    # Clamping before the power keeps the unused branch's gradient finite (0^0.1 has an infinite
    # derivative, and torch.where would turn 0 * inf into NaN).
    soft = sq.clamp(min=threshold) ** 0.1 * threshold**0.9
    return _normalised_sum(torch.where(sq > threshold, soft, sq), weights)


def l1_loss(
    pred: Tensor,
    target: Tensor,
    valid: Tensor | None = None,
    *,
    scale: float = 1.0,
    relative: bool | Tensor = False,
    pelvis_index: int = PELVIS,
) -> Tensor:
    """L1 of the volumetric model: sum |scale x (pred - target)| over coordinates of valid joints
    / (3 x number of valid joints).

    Args:
        pred, target: (B, J, 3) in the camera world unit (mm).
        valid: (B, J) or (B, J, 1) or None.
        scale: multiplier applied to coordinates (1.0: the loss is in mm).
        relative: bool or (B,) bool tensor: samples whose loss is taken pelvis-relative.
    Returns:
        scalar tensor in the scaled unit.
    """
    _check_positive("scale", scale)
    pred, target, weights = relative_where(pred, target, valid, relative, pelvis_index)
    return _normalised_sum(_masked_difference(pred, target, weights, scale).abs(), weights)


def volumetric_ce_loss(probabilities_at_gt: Tensor, valid: Tensor | None = None) -> Tensor:
    """Heatmap regulariser: mean over valid joints of -log(p + 1e-6).

    Args:
        probabilities_at_gt: (B, J) softmaxed volume value at the voxel nearest each ground-truth
            joint (see ``lt_core.geometry.volume_values_at``), in [0, 1].
        valid: (B, J) or (B, J, 1) or None.
    Returns:
        scalar tensor (nats); 0 when no joint is valid.
    """
    if not isinstance(probabilities_at_gt, Tensor) or probabilities_at_gt.ndim != 2:
        shape = tuple(probabilities_at_gt.shape) if isinstance(probabilities_at_gt, Tensor) else None
        raise ValueError(f"probabilities_at_gt must be a (B, J) tensor, got {shape}")
    weights = _validity(valid, tuple(probabilities_at_gt.shape), probabilities_at_gt)
    one = torch.ones((), dtype=weights.dtype, device=weights.device)
    p = torch.where(weights != 0, probabilities_at_gt, one)  # NaN at invalid joints stays out
    ce = -torch.log(p + CE_EPS)
    return (ce * weights).sum() / weights.sum().clamp(min=1.0)


def volumetric_loss(
    pred: Tensor,
    target: Tensor,
    valid: Tensor | None,
    probabilities_at_gt: Tensor,
    *,
    beta: float = 0.01,
    scale: float = 1.0,
    relative: bool | Tensor = False,
    pelvis_index: int = PELVIS,
) -> Tensor:
    """L1 (``l1_loss``) + beta x cross-entropy (``volumetric_ce_loss``), the paper's L^vol.

    Args:
        pred, target: (B, J, 3) in the camera world unit (mm).
        valid: (B, J) or (B, J, 1) or None.
        probabilities_at_gt: (B, J), see ``volumetric_ce_loss``.
        beta: weight of the regulariser (0.01 in the paper; 0 disables it).
        scale: multiplier of the coordinates in the L1 term.
        relative: bool or (B,) bool tensor, applied to the L1 term only (the volume term does not
            depend on the root).
    Returns:
        scalar tensor.
    """
    if not (isinstance(beta, (int, float)) and math.isfinite(beta) and beta >= 0):
        raise ValueError(f"beta must be a non-negative finite number, got {beta!r}")
    _check_poses(pred, target)
    if not isinstance(probabilities_at_gt, Tensor) or probabilities_at_gt.shape != pred.shape[:2]:
        raise ValueError(
            f"probabilities_at_gt must have shape {tuple(pred.shape[:2])}, "
            f"got {tuple(getattr(probabilities_at_gt, 'shape', ()))}"
        )
    l1 = l1_loss(pred, target, valid, scale=scale, relative=relative, pelvis_index=pelvis_index)
    if beta == 0:
        return l1
    return l1 + beta * volumetric_ce_loss(probabilities_at_gt, valid)


def keypoints_2d_loss(pred: Tensor, target: Tensor, weights: Tensor, *, scale: float = 1.0) -> Tensor:
    """L1 between per-view 2D joints: sum |scale x (pred - target)| x weights / (2 x sum(weights)).

    The 2D supervision that the paper gets from its COCO-pretrained backbone: with no pretrained
    weights at hand, adding it to the triangulation losses teaches the heatmaps directly (and
    keeps a volumetric model's own heatmaps, which place its cube at inference, meaningful).

    Args:
        pred, target: (B, V, J, 2) pixel coordinates (NaN allowed where the weight is 0).
        weights: (B, V, J) bool or float: which view/joint pairs count (e.g. seen, inside the crop).
        scale: multiplier of the coordinates (e.g. 1 / crop size for a size-free loss).
    Returns:
        scalar tensor in scaled pixels (0 with zero gradient when nothing counts).
    """
    _check_positive("scale", scale)
    if not isinstance(pred, Tensor) or pred.ndim != 4 or pred.shape[-1] != 2:
        raise ValueError(f"pred must have shape (B, V, J, 2), got {tuple(getattr(pred, 'shape', ()))}")
    if not isinstance(target, Tensor) or target.shape != pred.shape:
        raise ValueError(
            f"target must have the shape of pred {tuple(pred.shape)}, "
            f"got {tuple(getattr(target, 'shape', ()))}"
        )
    if not isinstance(weights, Tensor) or weights.shape != pred.shape[:3]:
        raise ValueError(
            f"weights must have shape {tuple(pred.shape[:3])}, got {tuple(getattr(weights, 'shape', ()))}"
        )
    weights = weights.to(pred.dtype)
    zero = torch.zeros((), dtype=pred.dtype, device=pred.device)
    diff = torch.where((weights != 0)[..., None], (pred - target.to(pred.dtype)) * scale, zero)
    return (diff.abs() * weights[..., None]).sum() / (2.0 * weights.sum().clamp(min=1.0))


def gaussian_heatmaps(coords: Tensor, size: tuple[int, int], sigma: float) -> Tensor:
    """Unnormalised Gaussians (peak 1) centred at ``coords``, the 2D targets of "simple baselines".

    Args:
        coords: (..., 2) heatmap-pixel coordinates (x, y), pixel centres at integers.
        size: (h, w) of the heatmaps.
        sigma: standard deviation in heatmap pixels.
    Returns:
        (..., h, w) in coords' dtype.
    """
    _check_positive("sigma", sigma)
    h, w = size
    ys = torch.arange(h, dtype=coords.dtype, device=coords.device)
    xs = torch.arange(w, dtype=coords.dtype, device=coords.device)
    dx = (xs - coords[..., 0:1]) ** 2  # (..., w)
    dy = (ys - coords[..., 1:2]) ** 2  # (..., h)
    return torch.exp(-(dy[..., :, None] + dx[..., None, :]) / (2.0 * sigma**2))


def heatmap_mse_loss(heatmaps: Tensor, coords: Tensor, weights: Tensor, *, sigma: float = 1.5) -> Tensor:
    """Squared error of heatmaps against Gaussian targets at ``coords``: sum over pixels, mean over
    the counted (view, joint) pairs.

    How "simple baselines" trains its 2D heatmaps (the backbone the paper starts from, pretrained
    on COCO): regressed directly, not through a softmax. Those heatmaps peak near 1 at the joint,
    which the soft-argmax's x100 multiplier then turns into a sharp distribution.

    Args:
        heatmaps: (B, V, J, h, w) raw heatmaps (the model's output before the soft-argmax).
        coords: (B, V, J, 2) target positions in heatmap pixels (NaN allowed where not counted).
        weights: (B, V, J) bool or float.
        sigma: target width in heatmap pixels.
    Returns:
        scalar tensor (0 with zero gradient when nothing counts).
    """
    if not isinstance(heatmaps, Tensor) or heatmaps.ndim != 5:
        raise ValueError(
            f"heatmaps must have shape (B, V, J, h, w), got {tuple(getattr(heatmaps, 'shape', ()))}"
        )
    if not isinstance(coords, Tensor) or coords.shape != heatmaps.shape[:3] + (2,):
        raise ValueError(
            f"coords must have shape {tuple(heatmaps.shape[:3]) + (2,)}, "
            f"got {tuple(getattr(coords, 'shape', ()))}"
        )
    if not isinstance(weights, Tensor) or weights.shape != heatmaps.shape[:3]:
        raise ValueError(
            f"weights must have shape {tuple(heatmaps.shape[:3])}, got {tuple(getattr(weights, 'shape', ()))}"
        )
    weights = weights.to(heatmaps.dtype)
    counted = weights != 0
    safe = torch.where(
        counted[..., None], coords.to(heatmaps.dtype), torch.zeros_like(coords, dtype=heatmaps.dtype)
    )
    target = gaussian_heatmaps(safe, heatmaps.shape[-2:], sigma)
    per_map = ((heatmaps - target) ** 2).sum(dim=(-2, -1))
    per_map = torch.where(counted, per_map, torch.zeros_like(per_map))
    return (per_map * weights).sum() / weights.sum().clamp(min=1.0)
