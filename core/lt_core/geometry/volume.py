"""Volumetric triangulation geometry: voxel grids, unprojection of 2D features, view aggregation.

Conventions (those of the published implementation unless stated):

- A cube of side ``L`` with ``D`` voxels per axis has voxel centres at ``corner + i * L / (D - 1)``,
  ``corner = center - L / 2``: the grid spans the cube edge to edge.
- ``coords[b, i, j, k] = (x_i, y_j, z_k)`` (before the optional rotation about the vertical axis).
- Unprojection samples every view bilinearly with zero padding; voxels behind a camera
  (projected depth <= 0), outside its image or in a masked view get 0.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor

from lt_core.geometry.projection import to_homogeneous

__all__ = [
    "AGGREGATION_METHODS",
    "SAMPLING_CONVENTIONS",
    "cube_coordinates",
    "unproject_features",
    "aggregate_volumes",
    "volume_values_at",
    "JointCubeRefinement",
    "refine_in_joint_cubes",
]

AGGREGATION_METHODS = ("sum", "max", "softmax", "conf")
SAMPLING_CONVENTIONS = ("exact", "published")


def _vertical_rotation(angle: Tensor, vertical_axis: int) -> Tensor:
    """(B,) radians -> (B, 3, 3) right-handed rotations about world axis ``vertical_axis``."""
    a, b = (vertical_axis + 1) % 3, (vertical_axis + 2) % 3  # cyclic order keeps it right-handed
    cos, sin = torch.cos(angle), torch.sin(angle)
    rot = torch.zeros(angle.shape + (3, 3), dtype=angle.dtype, device=angle.device)
    rot[..., vertical_axis, vertical_axis] = 1.0
    rot[..., a, a] = cos
    rot[..., a, b] = -sin
    rot[..., b, a] = sin
    rot[..., b, b] = cos
    return rot


def cube_coordinates(
    center: Tensor,
    side_length: float | Tensor,
    num_voxels: int,
    rotation: Tensor | None = None,
    vertical_axis: int = 2,
) -> Tensor:
    """World coordinates of the voxel centres of cubes around ``center``.

    Args:
        center: (B, 3) cube centres (e.g. the pelvis from the algebraic model).
        side_length: cube side ``L`` in world units, a float or a (B,) tensor.
        num_voxels: voxels per axis ``D`` (>= 2).
        rotation: optional (B,) angles in radians of a rotation of the grid about the vertical
            world axis through the centre (training augmentation); ``None`` means axis-aligned.
        vertical_axis: index of the vertical world axis (2 = z for Human3.6M, 1 = y for CMU).

    Returns:
        (B, D, D, D, 3), ``coords[b, i, j, k]`` the centre of voxel (i, j, k).
    """
    if not isinstance(center, Tensor) or center.ndim != 2 or center.shape[-1] != 3:
        raise ValueError(f"center must have shape (B, 3), got {tuple(getattr(center, 'shape', ()))}")
    if not center.is_floating_point():
        raise ValueError(f"center must be floating point, got {center.dtype}")
    if int(num_voxels) != num_voxels or num_voxels < 2:
        raise ValueError(f"num_voxels must be an integer >= 2, got {num_voxels}")
    if vertical_axis not in (0, 1, 2):
        raise ValueError(f"vertical_axis must be 0, 1 or 2, got {vertical_axis}")
    batch = center.shape[0]
    side = torch.as_tensor(side_length, dtype=center.dtype, device=center.device)
    if side.ndim == 0:
        side = side.expand(batch)
    if side.shape != (batch,):
        raise ValueError(f"side_length must be a float or a ({batch},) tensor, got shape {tuple(side.shape)}")
    num_voxels = int(num_voxels)
    # Unit offsets in [-1/2, 1/2] on every axis, then one (B, 3, 3) linear map per cube.
    t = torch.linspace(-0.5, 0.5, num_voxels, dtype=center.dtype, device=center.device)
    grid = torch.stack(torch.meshgrid(t, t, t, indexing="ij"), dim=-1)  # (D, D, D, 3)
    basis = torch.diag_embed(side.unsqueeze(-1).expand(batch, 3))  # (B, 3, 3), columns = axes
    if rotation is not None:
        if not isinstance(rotation, Tensor) or rotation.shape != (batch,):
            raise ValueError(
                f"rotation must be a ({batch},) tensor of radians, got {getattr(rotation, 'shape', rotation)}"
            )
        basis = _vertical_rotation(rotation.to(center.dtype), vertical_axis) @ basis
    offsets = torch.einsum("bij,dhwj->bdhwi", basis, grid)
    return center.view(batch, 1, 1, 1, 3) + offsets


def _normalized_grid(uv: Tensor, width: int, height: int, sampling: str) -> Tensor:
    size = uv.new_tensor([width, height])
    if sampling == "exact":
        # Pixel centres at integers, image edges at -0.5 and size - 0.5 (align_corners=False).
        return (2.0 * uv + 1.0) / size - 1.0
    # The published normalisation 2 (u / W - 1/2), read with align_corners=True: pixel u lands
    # at u (W - 1) / W, i.e. slightly towards the top-left corner.
    return 2.0 * (uv / size - 0.5)


def unproject_features(
    features: Tensor,
    proj: Tensor,
    coords: Tensor,
    view_mask: Tensor | None = None,
    *,
    sampling: str = "exact",
) -> Tensor:
    """Fill one volume per view by bilinearly sampling its feature map at the projected voxels.

    All views of all samples go through a single ``F.grid_sample`` call (B * V folded into its
    batch).

    Args:
        features: (B, V, K, h, w) feature maps.
        proj: (B, V, 3, 4) projection matrices in feature-map pixel coordinates (see
            :func:`lt_core.geometry.projection.pixel_rescale_matrix`).
        coords: (B, D1, D2, D3, 3) world coordinates of the voxel centres.
        view_mask: (B, V) bool, ``False`` views give all-zero volumes.
        sampling: ``"exact"``: pixel ``u`` is normalised to ``(2 u + 1) / w - 1`` and sampled with
            ``align_corners=False``, so pixel centres are at integer coordinates (OpenCV).
            ``"published"``: ``2 (u / w - 1/2)`` sampled with ``align_corners=True``, so ``u`` is
            effectively read at ``u (w - 1) / w``; the published checkpoints were trained so.

    Returns:
        (B, V, K, D1, D2, D3) per-view volumes (0 behind the camera, outside the image and in
        masked views).
    """
    if sampling not in SAMPLING_CONVENTIONS:
        raise ValueError(f"sampling must be one of {SAMPLING_CONVENTIONS}, got {sampling!r}")
    if not isinstance(features, Tensor) or features.ndim != 5:
        raise ValueError(
            f"features must have shape (B, V, K, h, w), got {tuple(getattr(features, 'shape', ()))}"
        )
    b, v, k, h, w = features.shape
    if not isinstance(proj, Tensor) or proj.shape != (b, v, 3, 4):
        raise ValueError(f"proj must have shape ({b}, {v}, 3, 4), got {tuple(getattr(proj, 'shape', ()))}")
    if not isinstance(coords, Tensor) or coords.ndim != 5 or coords.shape[0] != b or coords.shape[-1] != 3:
        raise ValueError(
            f"coords must have shape ({b}, D1, D2, D3, 3), got {tuple(getattr(coords, 'shape', ()))}"
        )
    if view_mask is not None and (view_mask.shape != (b, v) or view_mask.dtype != torch.bool):
        raise ValueError(
            f"view_mask must be a ({b}, {v}) bool tensor, got {tuple(view_mask.shape)} {view_mask.dtype}"
        )
    grid_shape = coords.shape[1:4]
    dtype = features.dtype
    points = to_homogeneous(coords.reshape(b, 1, -1, 3).to(dtype))  # (B, 1, N, 4)
    # (N, 4) @ (4, 3) per view: one matmul, instead of N tiny (3, 4) @ (4, 1) products.
    hom = points @ proj.to(dtype).transpose(-1, -2)  # (B, V, N, 3)
    depth = hom[..., 2]
    visible = depth > 0
    if view_mask is not None:
        visible = visible & view_mask.view(b, v, 1)
    uv = hom[..., :2] / torch.where(visible, depth, torch.ones_like(depth)).unsqueeze(-1)
    grid = _normalized_grid(uv, w, h, sampling)
    # Hidden voxels are sent far outside the image, where zero padding makes them exactly 0 (and
    # their inf/NaN projections never reach grid_sample).
    grid = torch.where(visible.unsqueeze(-1), grid, torch.full_like(grid, -4.0))
    sampled = F.grid_sample(
        features.reshape(b * v, k, h, w),
        grid.reshape(b * v, 1, -1, 2),
        mode="bilinear",
        padding_mode="zeros",
        align_corners=(sampling == "published"),
    )  # (B * V, K, 1, N)
    return sampled.view(b, v, k, *grid_shape)


def aggregate_volumes(
    volumes: Tensor,
    method: str,
    confidences: Tensor | None = None,
    view_mask: Tensor | None = None,
) -> Tensor:
    """Aggregate per-view volumes into one (paper, Eqs. 6-8).

    Args:
        volumes: (B, V, K, D1, D2, D3).
        method: ``"sum"`` (sum over views), ``"max"`` (maximum over views), ``"softmax"`` (per
            voxel and channel a softmax over views of the values, no temperature, weighting the
            values), or ``"conf"`` (``sum_c d_c V_c / sum_c d_c``).
        confidences: (B, V, K) per-view, per-channel confidences ``d``, required for ``"conf"``
            (ignored otherwise).
        view_mask: (B, V) bool; masked views never contribute (whatever their values). A sample
            with no valid view (or zero total confidence) aggregates to 0.

    Returns:
        (B, K, D1, D2, D3).
    """
    if method not in AGGREGATION_METHODS:
        raise ValueError(f"method must be one of {AGGREGATION_METHODS}, got {method!r}")
    if not isinstance(volumes, Tensor) or volumes.ndim != 6:
        raise ValueError(
            f"volumes must have shape (B, V, K, D1, D2, D3), got {tuple(getattr(volumes, 'shape', ()))}"
        )
    b, v, k = volumes.shape[:3]
    if view_mask is not None and (view_mask.shape != (b, v) or view_mask.dtype != torch.bool):
        raise ValueError(
            f"view_mask must be a ({b}, {v}) bool tensor, got {tuple(view_mask.shape)} {view_mask.dtype}"
        )
    mask6 = None if view_mask is None else view_mask.view(b, v, 1, 1, 1, 1)
    zero = torch.zeros((), dtype=volumes.dtype, device=volumes.device)
    values = volumes if mask6 is None else torch.where(mask6, volumes, zero)

    if method == "sum":
        return values.sum(1)

    if method == "conf":
        if confidences is None:
            raise ValueError('method "conf" needs confidences of shape (B, V, K)')
        if confidences.shape != (b, v, k):
            raise ValueError(f"confidences must have shape ({b}, {v}, {k}), got {tuple(confidences.shape)}")
        conf = confidences.to(volumes.dtype)
        if view_mask is not None:
            conf = torch.where(view_mask.unsqueeze(-1), conf, zero)
        total = conf.sum(1)  # (B, K)
        safe = torch.where(total != 0, total, torch.ones_like(total))
        weighted = torch.einsum("bvk,bvk...->bk...", conf, values)
        return weighted / safe.view(b, k, 1, 1, 1)

    if view_mask is None:
        if method == "max":
            return volumes.amax(1)
        return (torch.softmax(volumes, dim=1) * volumes).sum(1)

    # log(mask) adds -inf to masked views (0 elsewhere) without another full-size where. A
    # sample without any valid view treats all its (zeroed) views as valid, so it aggregates to
    # 0, never to -inf or NaN.
    any_valid = view_mask.any(1, keepdim=True)
    effective = (view_mask | ~any_valid).to(volumes.dtype).log().view(b, v, 1, 1, 1, 1)
    logits = values + effective
    if method == "max":
        return logits.amax(1)
    return (torch.softmax(logits, dim=1) * values).sum(1)


def volume_values_at(volumes: Tensor, coords: Tensor, points: Tensor) -> Tensor:
    """Value of each joint's volume at the voxel nearest to that joint's point.

    The regular grid's affine map ``coords[i, j, k] = c_000 + i e_i + j e_j + k e_k`` is inverted
    (works for rotated cubes), the fractional index rounded and clamped: points outside the cube
    take the nearest voxel of the grid (per-axis clamping is exact for the Euclidean nearest
    voxel because the grid axes are orthogonal).

    Args:
        volumes: (B, J, D1, D2, D3), e.g. the softmaxed output volumes.
        coords: (B, D1, D2, D3, 3) voxel centres (from :func:`cube_coordinates`).
        points: (B, J, 3) world points (e.g. ground-truth joints); NaN points read voxel 0.

    Returns:
        (B, J) values, differentiable w.r.t. ``volumes``.
    """
    if not isinstance(volumes, Tensor) or volumes.ndim != 5:
        raise ValueError(
            f"volumes must have shape (B, J, D1, D2, D3), got {tuple(getattr(volumes, 'shape', ()))}"
        )
    b, j = volumes.shape[:2]
    grid = volumes.shape[2:]
    if not isinstance(coords, Tensor) or coords.shape != (b, *grid, 3):
        raise ValueError(
            f"coords must have shape ({b}, {', '.join(map(str, grid))}, 3), got {tuple(coords.shape)}"
        )
    if not isinstance(points, Tensor) or points.shape != (b, j, 3):
        raise ValueError(f"points must have shape ({b}, {j}, 3), got {tuple(getattr(points, 'shape', ()))}")
    if min(grid) < 2:
        raise ValueError(f"the grid needs at least 2 voxels per axis, got {tuple(grid)}")
    dtype = torch.promote_types(coords.dtype, torch.float32)
    c = coords.to(dtype)
    origin = c[:, 0, 0, 0]
    axes = torch.stack(
        [
            (c[:, -1, 0, 0] - origin) / (grid[0] - 1),
            (c[:, 0, -1, 0] - origin) / (grid[1] - 1),
            (c[:, 0, 0, -1] - origin) / (grid[2] - 1),
        ],
        dim=-1,
    )  # (B, 3, 3), columns are the per-index steps
    frac = torch.linalg.solve(
        axes.unsqueeze(1), (points.to(dtype) - origin.unsqueeze(1)).unsqueeze(-1)
    ).squeeze(-1)
    # Non-finite points (e.g. missing ground truth) read voxel (0, 0, 0); mask them in the loss.
    frac = torch.nan_to_num(frac, nan=0.0)
    upper = frac.new_tensor([g - 1 for g in grid])
    idx = torch.minimum(frac.round().clamp_min(0), upper).long()  # (B, J, 3)
    flat = (idx[..., 0] * grid[1] + idx[..., 1]) * grid[2] + idx[..., 2]
    return volumes.flatten(2).gather(2, flat.unsqueeze(-1)).squeeze(-1)


class JointCubeRefinement(NamedTuple):
    """Result of :func:`refine_in_joint_cubes`.

    points: (B, J, 3) the refined joints (the given centre where fewer than ``min_views`` views
        reach the joint's cube).
    views_used: (B, V, J) bool, the views that took part in each joint.
    refined: (B, J) bool, joints refined (False: the centre was kept).
    """

    points: Tensor
    views_used: Tensor
    refined: Tensor


def refine_in_joint_cubes(
    centres: Tensor,
    keypoints_2d: Tensor,
    proj: Tensor,
    weights: Tensor,
    *,
    side_length: float,
    num_voxels: int = 12,
    sigma_px: float = 4.0,
    gate_sigmas: float = 3.0,
    passes: int = 3,
    shrink: float = 4.0,
    min_views: int = 2,
) -> JointCubeRefinement:
    """Fine volumetric stage: each joint read in its own small cube from the views' 2D joints.

    Per joint, a cube of side ``side_length`` around its centre (a coarse estimate, e.g. the
    V2V's); in every voxel, each view's evidence is a Gaussian of width ``sigma_px`` around its 2D
    joint, and the views are fused as a product (the sum of their log-evidence, weighted by
    ``weights``): the volume is the posterior of the joint under independent 2D errors, whose
    3D soft-argmax (posterior mean) is read. A product, not the coarse stage's softmax / sum: that
    fusion keeps only the points where the views agree, so the result is as sharp as the 2D
    joints, not the voxel. Further passes repeat it in a cube ``shrink`` times smaller around the
    last result (voxels small against the posterior's width).

    A view whose 2D joint is more than ``gate_sigmas`` x ``sigma_px`` from the projection of every
    voxel of the (first) cube takes no part in that joint: its evidence is not in the cube (another
    limb, another person, a mirrored reading the coarse stage did not follow), so it must not pull.

    Args:
        centres: (B, J, 3) cube centres in world units (non-finite: the joint is left as it is).
        keypoints_2d: (B, V, J, 2) 2D joints in the pixels of ``proj`` (non-finite: not used).
        proj: (B, V, 3, 4) projection matrices.
        weights: (B, V, J) >= 0, a view's weight in a joint (0: not used), e.g. its confidence.
        side_length: the first cube's side in world units.
        num_voxels: voxels per axis of each cube.
        sigma_px: the 2D joints' error (standard deviation) in pixels of ``proj``.
        gate_sigmas, passes, shrink, min_views: see above; a joint reached by fewer than
            ``min_views`` views keeps its centre.

    Returns:
        :class:`JointCubeRefinement`.
    """
    if centres.ndim != 3 or centres.shape[-1] != 3:
        raise ValueError(f"centres must be (B, J, 3), got {tuple(centres.shape)}")
    b, j = centres.shape[:2]
    if keypoints_2d.ndim != 4 or keypoints_2d.shape[0] != b or keypoints_2d.shape[2:] != (j, 2):
        raise ValueError(f"keypoints_2d must be ({b}, V, {j}, 2), got {tuple(keypoints_2d.shape)}")
    v = keypoints_2d.shape[1]
    if proj.shape != (b, v, 3, 4):
        raise ValueError(f"proj must be ({b}, {v}, 3, 4), got {tuple(proj.shape)}")
    if weights.shape != (b, v, j):
        raise ValueError(f"weights must be ({b}, {v}, {j}), got {tuple(weights.shape)}")
    if not (side_length > 0 and sigma_px > 0 and passes >= 1 and shrink > 1):
        raise ValueError("side_length, sigma_px must be > 0, passes >= 1 and shrink > 1")
    dtype = torch.promote_types(centres.dtype, torch.float32)
    kp = keypoints_2d.to(dtype)
    usable = (weights > 0) & torch.isfinite(kp).all(-1)  # (B, V, J)
    kp = torch.nan_to_num(kp)
    w = torch.where(usable, weights.to(dtype), torch.zeros((), dtype=dtype, device=centres.device))
    ok_centre = torch.isfinite(centres).all(-1)  # (B, J)
    points = torch.nan_to_num(centres.to(dtype))
    P = proj.to(dtype)
    side = float(side_length)
    inv_var = 1.0 / (float(sigma_px) ** 2)
    refined = ok_centre
    r = int(num_voxels)
    index = torch.arange(r, dtype=dtype, device=centres.device)  # voxel i at corner + i * step
    for step_number in range(int(passes)):
        step = side / (r - 1)
        corner = points - side / 2  # (B, J, 3)
        # The grid is regular, so its projection is too: hom(i, j, k) = hom(corner) + i h_x + j h_y
        # + k h_z with h_a = step * P[:, a]. Three broadcast adds instead of a (N, 4) @ (4, 3) per
        # joint and view.
        hom0 = torch.einsum("bvrc,bjc->bvjr", P[..., :3], corner) + P[:, :, None, :, 3]  # (B, V, J, 3)
        axes = (
            P[..., :3].transpose(-1, -2)[:, :, :, None, :] * (step * index)[:, None]
        )  # (B, V, 3 axes, R, 3)
        hom = (
            hom0[:, :, :, None, None, None]
            + axes[:, :, None, 0, :, None, None]
            + axes[:, :, None, 1, None, :, None]
            + axes[:, :, None, 2, None, None, :]
        ).reshape(b, v, j, r**3, 3)
        depth = hom[..., 2]
        in_front = depth > 0
        uv = hom[..., :2] / torch.where(in_front, depth, torch.ones_like(depth)).unsqueeze(-1)
        d2 = ((uv - kp.unsqueeze(3)) ** 2).sum(-1) * inv_var  # (B, V, J, N) in sigma^2
        d2 = torch.where(in_front, d2, torch.full_like(d2, float("inf")))
        if step_number == 0:
            usable = usable & (d2.amin(-1) <= gate_sigmas**2)
            w = torch.where(usable, w, torch.zeros_like(w))
            refined = ok_centre & (usable.sum(1) >= min_views)
        # Views not used contribute 0 everywhere (0 * inf would be NaN: zero their d2 first).
        d2 = torch.where(usable.unsqueeze(-1), d2, torch.zeros_like(d2))
        log_post = -0.5 * (w.unsqueeze(-1) * d2).sum(1)  # (B, J, N)
        probs = torch.softmax(log_post, dim=-1).view(b, j, r, r, r)
        # The posterior mean from the three marginals (the grid is separable).
        marginals = torch.stack(
            [probs.sum((3, 4)), probs.sum((2, 4)), probs.sum((2, 3))], dim=2
        )  # (B, J, 3, R)
        new = corner + step * (marginals * index).sum(-1)
        refined = refined & torch.isfinite(new).all(-1)
        points = torch.where(refined.unsqueeze(-1), new, points)
        side /= float(shrink)
    out = torch.where(refined.unsqueeze(-1), points, centres.to(dtype))
    return JointCubeRefinement(out, usable & refined.unsqueeze(1), refined)
