"""The paper's multi-view networks: algebraic (learned-confidence DLT), volumetric, and RANSAC.

All three take a batch of synchronised crops ``images`` (B, V, 3, H, W), already normalised as
their config says, and the projection matrices ``proj_matrices`` (B, V, 3, 4) of those crops
(intrinsics already shifted and scaled to the crop), and return a :class:`TriangulationOutput`.
World coordinates come out in the unit of the projection matrices (mm for the paper presets).

They share one call signature, so that callers (pipeline, trainer, evaluation, benchmarks) never
ask which net they hold::

    out = model(images, proj_matrices, pelvis=None, view_mask=None, cube_rotation=None, generator=None,
                prior=None)

Everything after ``proj_matrices`` is keyword-only, and a net ignores the keywords it has no use
for: ``pelvis`` and ``cube_rotation`` place the volumetric net's cube, ``generator`` seeds RANSAC's
hypothesis sampling, ``prior`` (the previous skeleton, while tracking) guides the BlazePose nets'
left/right repair, ``view_mask`` applies to all. ``model.uses_cube`` says whether ``pelvis`` and
``cube_rotation`` matter (e.g. whether cube rotation augmentation is worth drawing).

Every view of every sample goes through the backbone in one pass (B*V images); views missing
from a sample (``view_mask`` False) are left out of that pass, of the triangulation and of the
volume aggregation, so their pixels (even NaN) cannot change the result nor, in training, the
batch-norm statistics.

Geometry (soft-argmax, DLT, unprojection, 3D soft-argmax) runs outside autocast in at least
float32: a x100 soft-argmax on bfloat16 logits would quantise the keypoints to a large fraction
of a heatmap pixel.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from ..geometry.projection import PIXEL_CONVENTIONS, heatmap_coords_to_image, pixel_rescale_matrix
from ..geometry.soft_argmax import soft_argmax_2d, soft_argmax_3d
from ..geometry.triangulation import triangulate_dlt, triangulate_ransac
from ..geometry.volume import aggregate_volumes, cube_coordinates, unproject_features
from ..skeleton import PELVIS
from .heads import normalize_view_confidences
from .resnet import BackboneOutput, PoseResNet
from .v2v import V2VNet

__all__ = [
    "TriangulationOutput",
    "AlgebraicTriangulationNet",
    "VolumetricTriangulationNet",
    "RansacTriangulationNet",
]


@dataclass
class TriangulationOutput:
    """Result of a multi-view net for a batch of B samples with V views and J joints.

    keypoints_3d: (B, J, 3) world coordinates (NaN where not ``valid``).
    keypoints_2d: (B, V, J, 2) per-view 2D estimates in crop-image pixels (NaN for missing views).
    heatmaps: (B, V, J, h, w) heatmap logits (zeros for missing views).
    confidences: (B, V, J) the per-view DLT weights actually used (normalised learned confidences,
        or 1 without the confidence head; 0 for missing views), None for RANSAC.
    valid: (B, J) bool.
    volumes: (B, J, D, D, D) softmax probabilities of the 3D heatmaps (volumetric only).
    cube_coords: (B, D, D, D, 3) world coordinates of the voxel centres (volumetric only).
    pelvis: (B, 3) cube centre used (volumetric only).
    vol_confidences: (B, V, K) per-view, per-channel confidences of the "conf" aggregation.
    inliers: (B, V, J) bool RANSAC's inlier views (the RANSAC nets); None otherwise.
    views_used: (B, V, J) bool the views the BlazePose volumetric net's fine stage read each joint
        from; None otherwise.
    """

    keypoints_3d: Tensor
    keypoints_2d: Tensor
    heatmaps: Tensor
    confidences: Tensor | None
    valid: Tensor
    volumes: Tensor | None = None
    cube_coords: Tensor | None = None
    pelvis: Tensor | None = None
    vol_confidences: Tensor | None = None
    inliers: Tensor | None = None
    views_used: Tensor | None = None


def _full_precision(x: Tensor) -> Tensor:
    return x.float() if x.dtype in (torch.float16, torch.bfloat16) else x


class _MultiViewNet(nn.Module):
    """Shared plumbing: input checks, one backbone pass over all views, heatmaps -> image pixels.

    Subclasses implement ``forward`` with exactly the module docstring's signature.
    """

    # Whether the net builds a cube around ``pelvis`` (and so reads ``pelvis``/``cube_rotation``).
    uses_cube: bool = False

    def __init__(self, backbone: PoseResNet, inverse_temperature: float, pixel_convention: str):
        super().__init__()
        if pixel_convention not in PIXEL_CONVENTIONS:
            raise ValueError(f"pixel_convention must be one of {PIXEL_CONVENTIONS}, got {pixel_convention!r}")
        if inverse_temperature <= 0:
            raise ValueError(f"inverse_temperature must be positive, got {inverse_temperature!r}")
        self.backbone = backbone
        self.inverse_temperature = float(inverse_temperature)
        self.pixel_convention = pixel_convention

    @property
    def num_joints(self) -> int:
        return self.backbone.num_joints

    def _check_inputs(self, images: Tensor, proj_matrices: Tensor, view_mask: Tensor | None):
        if images.dim() != 5 or images.shape[2] != 3:
            raise ValueError(f"images must be (B, V, 3, H, W), got {tuple(images.shape)}")
        B, V, _, H, W = images.shape
        if H % 32 or W % 32:
            # Otherwise the heatmap grid is not an exact 1/stride scaling of the image grid.
            raise ValueError(f"images: H and W must be multiples of 32, got {H}x{W}")
        if proj_matrices.shape != (B, V, 3, 4):
            raise ValueError(
                f"proj_matrices must be (B, V, 3, 4) = {(B, V, 3, 4)}, got {tuple(proj_matrices.shape)}"
            )
        if view_mask is not None:
            if view_mask.shape != (B, V) or view_mask.dtype != torch.bool:
                raise ValueError(
                    f"view_mask must be a bool (B, V) = {(B, V)} tensor, "
                    f"got {view_mask.dtype} {tuple(view_mask.shape)}"
                )
            if bool(view_mask.all()):
                view_mask = None  # the common case: no masking work at all
        return B, V, H, W, view_mask

    def _run_backbone(self, images: Tensor, view_mask: Tensor | None) -> BackboneOutput:
        """One backbone pass over the present views; outputs reshaped to (B, V, ...)."""
        B, V = images.shape[:2]
        flat = images.flatten(0, 1)
        if view_mask is None or not bool(view_mask.any()):
            out = self.backbone(flat)
            return BackboneOutput(*(None if t is None else t.unflatten(0, (B, V)) for t in out))
        index = view_mask.flatten().nonzero().squeeze(1)
        out = self.backbone(flat.index_select(0, index))

        def scatter(t: Tensor | None) -> Tensor | None:
            if t is None:
                return None
            full = t.new_zeros((B * V,) + t.shape[1:])
            return full.index_copy(0, index, t).unflatten(0, (B, V))

        return BackboneOutput(*(scatter(t) for t in out))

    def _keypoints_2d(self, heatmaps: Tensor, image_hw: tuple[int, int]) -> Tensor:
        """(B, V, J, h, w) heatmaps -> (B, V, J, 2) image pixels (x = column, y = row)."""
        h, w = heatmaps.shape[-2:]
        coords = soft_argmax_2d(_full_precision(heatmaps), inverse_temperature=self.inverse_temperature)
        return heatmap_coords_to_image(coords, image_hw[1] / w, image_hw[0] / h, self.pixel_convention)

    @staticmethod
    def _triangulate(points_2d: Tensor, proj: Tensor, weights: Tensor, view_mask: Tensor | None):
        """Weighted DLT of all joints, views and samples in one call.

        points_2d (B, V, J, 2), proj (B, V, 3, 4), weights (B, V, J) -> points (B, J, 3), valid (B, J).
        """
        B, V, J = points_2d.shape[:3]
        dtype = torch.promote_types(points_2d.dtype, proj.dtype)
        pts = points_2d.to(dtype).transpose(1, 2)  # (B, J, V, 2)
        P = proj.to(dtype).unsqueeze(1)  # (B, 1, V, 3, 4)
        wts = weights.to(dtype).transpose(1, 2)  # (B, J, V)
        mask = None
        if view_mask is not None:
            mask = view_mask.unsqueeze(1).expand(B, J, V)
            # Missing views may carry garbage (NaN) matrices; keep them out of the arithmetic too.
            P = torch.where(view_mask[:, None, :, None, None], P, torch.zeros_like(P))
        result = triangulate_dlt(pts, P, weights=wts, view_mask=mask)
        return result.points, result.valid

    def _view_weights(self, alg_confidences: Tensor | None, like: Tensor, view_mask: Tensor | None) -> Tensor:
        """(B, V, J) DLT weights: normalised learned confidences, else 1 (0 for missing views)."""
        if alg_confidences is not None:
            return normalize_view_confidences(_full_precision(alg_confidences), view_mask)
        weights = torch.ones(like.shape[:3], dtype=like.dtype, device=like.device)
        if view_mask is not None:
            weights = weights * view_mask.unsqueeze(-1).to(weights.dtype)
        return weights

    @staticmethod
    def _nan_missing_views(keypoints_2d: Tensor, view_mask: Tensor | None) -> Tensor:
        if view_mask is None:
            return keypoints_2d
        return torch.where(
            view_mask[..., None, None], keypoints_2d, torch.full_like(keypoints_2d, float("nan"))
        )


class AlgebraicTriangulationNet(_MultiViewNet):
    """Backbone heatmaps -> soft-argmax (x inverse temperature) -> confidence-weighted DLT.

    With a confidence head on the backbone (``backbone.alg_confidences``) each view's DLT rows
    are weighted by its sigmoid confidence divided by the sum over views, plus 1e-5 (the published
    normalisation); without it all views weigh the same.

    Args:
        backbone: :class:`PoseResNet`.
        inverse_temperature: 2D soft-argmax multiplier (paper 100).
        pixel_convention: "published" (heatmap coordinate x stride, no half-pixel offset; what the
            released checkpoints were trained with) or "exact" (pixel centres).
    """

    def __init__(
        self, backbone: PoseResNet, inverse_temperature: float = 100.0, pixel_convention: str = "exact"
    ):
        super().__init__(backbone, inverse_temperature, pixel_convention)

    @property
    def use_confidences(self) -> bool:
        return self.backbone.alg_confidences is not None

    def forward(
        self,
        images: Tensor,
        proj_matrices: Tensor,
        *,
        pelvis: Tensor | None = None,
        view_mask: Tensor | None = None,
        cube_rotation: Tensor | None = None,
        generator: torch.Generator | None = None,
        prior: Tensor | None = None,
    ) -> TriangulationOutput:
        """images (B, V, 3, H, W), proj_matrices (B, V, 3, 4), view_mask (B, V) bool or None.

        ``pelvis``, ``cube_rotation``, ``generator`` and ``prior`` are accepted for the common
        signature and ignored: the DLT needs no cube, draws nothing at random and repairs no swap.
        """
        B, V, H, W, view_mask = self._check_inputs(images, proj_matrices, view_mask)
        out = self._run_backbone(images, view_mask)
        with torch.autocast(images.device.type, enabled=False):
            keypoints_2d = self._keypoints_2d(out.heatmaps, (H, W))
            weights = self._view_weights(out.alg_confidences, keypoints_2d, view_mask)
            points, valid = self._triangulate(keypoints_2d, proj_matrices, weights, view_mask)
        return TriangulationOutput(
            keypoints_3d=points,
            keypoints_2d=self._nan_missing_views(keypoints_2d, view_mask),
            heatmaps=out.heatmaps,
            confidences=weights,
            valid=valid,
        )


class VolumetricTriangulationNet(_MultiViewNet):
    """Backbone features -> 1x1 conv to K channels -> unprojection into a cube around the pelvis
    -> aggregation over views -> V2V -> 3D soft-argmax over the voxel centres.

    The cube (``volume_size``^3 voxels, side ``cube_side``) is centred on ``pelvis`` when given
    (the paper: the algebraic model's pelvis; ground truth in training). Without it, the pelvis is
    triangulated (DLT) from the same backbone pass's heatmaps, weighted by the algebraic confidence
    head if the backbone has one: one backbone pass per frame for live use. That estimate is
    detached: where the cube sits is not something the loss should move.

    The projection matrices are rescaled to the heatmap resolution for the unprojection, and the
    feature maps are sampled, both under ``pixel_convention``.

    Args:
        backbone: :class:`PoseResNet` (with ``vol_confidences`` for the "conf" aggregation).
        volume_net: :class:`V2VNet` from K to J channels.
        volume_features: K.
        volume_aggregation: "sum", "max", "softmax" or "conf".
        volume_size: voxels per side (divisible by 2**volume_net.levels).
        cube_side: cube side in world units.
        vertical_axis: world axis of the training-time ``cube_rotation``.
        pelvis_index: joint triangulated for the cube centre when ``pelvis`` is None
            (default ``skeleton.PELVIS``).
        inverse_temperature: 2D soft-argmax multiplier (for keypoints_2d and that pelvis).
        volume_inverse_temperature: 3D soft-argmax multiplier (paper 1).
        pixel_convention: "published" or "exact".
    """

    uses_cube = True

    def __init__(
        self,
        backbone: PoseResNet,
        volume_net: V2VNet,
        volume_features: int = 32,
        volume_aggregation: str = "softmax",
        volume_size: int = 64,
        cube_side: float = 2500.0,
        vertical_axis: int = 2,
        pelvis_index: int = PELVIS,
        inverse_temperature: float = 100.0,
        volume_inverse_temperature: float = 1.0,
        pixel_convention: str = "exact",
    ):
        super().__init__(backbone, inverse_temperature, pixel_convention)
        if volume_aggregation not in ("sum", "max", "softmax", "conf"):
            raise ValueError(
                f"volume_aggregation must be sum, max, softmax or conf, got {volume_aggregation!r}"
            )
        if volume_aggregation == "conf" and backbone.vol_confidences is None:
            raise ValueError("volume_aggregation 'conf' needs a backbone built with vol_confidence_outputs=K")
        if backbone.vol_confidences is not None and backbone.vol_confidences.num_outputs != volume_features:
            raise ValueError(
                f"backbone.vol_confidences has {backbone.vol_confidences.num_outputs} outputs, "
                f"volume_features is {volume_features}"
            )
        first = volume_net.front_layers[0].block[0]
        if (
            first.in_channels != volume_features
            or volume_net.output_layer.out_channels != backbone.num_joints
        ):
            raise ValueError(
                f"volume_net must map volume_features={volume_features} to {backbone.num_joints} joints, "
                f"it maps {first.in_channels} to {volume_net.output_layer.out_channels}"
            )
        if volume_size % (2**volume_net.levels):
            raise ValueError(f"volume_size {volume_size} must be divisible by 2**{volume_net.levels}")
        if not 0 <= pelvis_index < backbone.num_joints:
            raise ValueError(f"pelvis_index must be in 0..{backbone.num_joints - 1}, got {pelvis_index}")
        self.process_features = nn.Sequential(nn.Conv2d(backbone.feature_channels, volume_features, 1))
        self.volume_net = volume_net
        self.volume_features = volume_features
        self.volume_aggregation = volume_aggregation
        self.volume_size = volume_size
        self.cube_side = float(cube_side)
        self.vertical_axis = vertical_axis
        self.pelvis_index = pelvis_index
        self.volume_inverse_temperature = float(volume_inverse_temperature)

    def forward(
        self,
        images: Tensor,
        proj_matrices: Tensor,
        *,
        pelvis: Tensor | None = None,
        view_mask: Tensor | None = None,
        cube_rotation: Tensor | None = None,
        generator: torch.Generator | None = None,
        prior: Tensor | None = None,
    ) -> TriangulationOutput:
        """images (B, V, 3, H, W), proj_matrices (B, V, 3, 4), pelvis (B, 3) cube centres or None
        (triangulated from this pass), view_mask (B, V) bool or None, cube_rotation (B,) radians
        about ``vertical_axis`` or None. ``generator`` and ``prior`` are ignored (nothing is drawn
        at random; no swap repair)."""
        B, V, H, W, view_mask = self._check_inputs(images, proj_matrices, view_mask)
        if pelvis is not None and pelvis.shape != (B, 3):
            raise ValueError(f"pelvis must be (B, 3) = {(B, 3)}, got {tuple(pelvis.shape)}")
        if cube_rotation is not None and cube_rotation.shape != (B,):
            raise ValueError(f"cube_rotation must be (B,) = {(B,)}, got {tuple(cube_rotation.shape)}")
        device_type = images.device.type

        out = self._run_backbone(images, view_mask)
        h, w = out.heatmaps.shape[-2:]
        features = self.process_features(out.features.flatten(0, 1)).unflatten(0, (B, V))

        with torch.autocast(device_type, enabled=False):
            keypoints_2d = self._keypoints_2d(out.heatmaps, (H, W))
            features = _full_precision(features)
            dtype = features.dtype
            confidences = None
            if pelvis is None or out.alg_confidences is not None:
                confidences = self._view_weights(out.alg_confidences, keypoints_2d, view_mask)
            if pelvis is None:
                p = self.pelvis_index
                centre, centre_ok = self._triangulate(
                    keypoints_2d[:, :, p : p + 1], proj_matrices, confidences[:, :, p : p + 1], view_mask
                )
                pelvis, pelvis_ok = centre[:, 0].detach(), centre_ok[:, 0]
            else:
                pelvis_ok = torch.isfinite(pelvis).all(dim=-1)
            if view_mask is not None:
                pelvis_ok = pelvis_ok & view_mask.any(dim=1)  # nothing seen, nothing to report
            # An unusable centre would put NaN through V2V (and its batch statistics in training):
            # build that sample's cube at the origin and report it invalid instead.
            centre = torch.where(pelvis_ok[:, None], pelvis, torch.zeros_like(pelvis)).to(dtype)

            scale = pixel_rescale_matrix(
                w / W, h / H, self.pixel_convention, dtype=proj_matrices.dtype, device=proj_matrices.device
            )
            proj_heatmap = scale @ proj_matrices
            if view_mask is not None:
                proj_heatmap = torch.where(
                    view_mask[..., None, None], proj_heatmap, torch.zeros_like(proj_heatmap)
                )
            cube = cube_coordinates(
                centre,
                self.cube_side,
                self.volume_size,
                rotation=cube_rotation,
                vertical_axis=self.vertical_axis,
            )
            view_volumes = unproject_features(
                features, proj_heatmap.to(dtype), cube, view_mask, sampling=self.pixel_convention
            )
            vol_confidences = None if out.vol_confidences is None else _full_precision(out.vol_confidences)
            volume = aggregate_volumes(
                view_volumes, self.volume_aggregation, confidences=vol_confidences, view_mask=view_mask
            )

        logits = self.volume_net(volume)

        with torch.autocast(device_type, enabled=False):
            logits = _full_precision(logits)
            # (B, 1, D, D, D, 3) broadcasts over joints without copying the grid J times.
            points, probabilities = soft_argmax_3d(
                logits, cube.unsqueeze(1), inverse_temperature=self.volume_inverse_temperature
            )
            valid = pelvis_ok[:, None] & torch.isfinite(points).all(dim=-1)
            points = torch.where(valid[..., None], points, torch.full_like(points, float("nan")))

        return TriangulationOutput(
            keypoints_3d=points,
            keypoints_2d=self._nan_missing_views(keypoints_2d, view_mask),
            heatmaps=out.heatmaps,
            confidences=confidences,
            valid=valid,
            volumes=probabilities,
            cube_coords=cube,
            pelvis=pelvis,
            vol_confidences=vol_confidences,
        )


class RansacTriangulationNet(_MultiViewNet):
    """The paper's baseline: per-view 2D keypoints -> RANSAC triangulation (Huber-refined inliers).

    2D keypoints come from the same soft-argmax (x ``inverse_temperature``) as the algebraic net,
    not a hard argmax: sub-pixel, and identical 2D inputs make the comparison with the algebraic
    net a comparison of the triangulation alone. RANSAC thresholds are in crop-image pixels.
    No gradient reaches views RANSAC rejects; this net is for evaluation.
    """

    def __init__(
        self,
        backbone: PoseResNet,
        inverse_temperature: float = 100.0,
        pixel_convention: str = "exact",
        inlier_threshold_px: float = 15.0,
        huber_delta_px: float = 5.0,
        refine_iterations: int = 10,
    ):
        super().__init__(backbone, inverse_temperature, pixel_convention)
        self.inlier_threshold_px = float(inlier_threshold_px)
        self.huber_delta_px = float(huber_delta_px)
        self.refine_iterations = int(refine_iterations)

    def forward(
        self,
        images: Tensor,
        proj_matrices: Tensor,
        *,
        pelvis: Tensor | None = None,
        view_mask: Tensor | None = None,
        cube_rotation: Tensor | None = None,
        generator: torch.Generator | None = None,
        prior: Tensor | None = None,
    ) -> TriangulationOutput:
        """images (B, V, 3, H, W), proj_matrices (B, V, 3, 4), view_mask (B, V) bool or None;
        ``generator`` seeds the hypothesis sampling when RANSAC has more hypotheses than it
        enumerates. ``pelvis``, ``cube_rotation`` and ``prior`` are ignored (no cube, no swap
        repair)."""
        B, V, H, W, view_mask = self._check_inputs(images, proj_matrices, view_mask)
        out = self._run_backbone(images, view_mask)
        with torch.autocast(images.device.type, enabled=False):
            keypoints_2d = self._keypoints_2d(out.heatmaps, (H, W))
            J = keypoints_2d.shape[2]
            dtype = torch.promote_types(keypoints_2d.dtype, proj_matrices.dtype)
            P = proj_matrices.to(dtype)
            mask = None
            if view_mask is not None:
                P = torch.where(view_mask[..., None, None], P, torch.zeros_like(P))
                mask = view_mask.unsqueeze(1).expand(B, J, V)
            result = triangulate_ransac(
                keypoints_2d.to(dtype).transpose(1, 2),
                P.unsqueeze(1),
                view_mask=mask,
                inlier_threshold_px=self.inlier_threshold_px,
                huber_delta_px=self.huber_delta_px,
                refine_iterations=self.refine_iterations,
                generator=generator,
            )
        return TriangulationOutput(
            keypoints_3d=result.points,
            keypoints_2d=self._nan_missing_views(keypoints_2d, view_mask),
            heatmaps=out.heatmaps,
            confidences=None,
            valid=result.valid,
            inliers=result.inliers.transpose(1, 2),
        )
