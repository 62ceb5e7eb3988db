"""Multi-view nets on the real-image 2D stage: BlazePose GHUM on person crops + a triangulation.

The renderer-trained ``live_*`` backbones do not transfer to real camera images; BlazePose GHUM
(MediaPipe's landmark model, trained on real photographs, converted by :mod:`.tflite`) does. These
nets run it on every view's 256 x 256 person crop in one batch, map its 33 landmarks to the 17
Human3.6M joints (:func:`lt_core.pose2d.blazepose_to_h36m`) and triangulate them:

- :class:`BlazePoseAlgebraicNet`: the paper's algebraic triangulation, a DLT weighted per view
  and joint by the 2D stage's confidence (BlazePose's visibility, times the crop's pose flag);
- :class:`BlazePoseRansacNet`: the RANSAC + Huber baseline on the same 2D joints;
- :class:`BlazePoseVolumetricNet`: the volumetric triangulation of the joints' evidence maps in a
  cube around the algebraic pelvis (``models.heatmap_volumetric``), then each joint read in a
  fine cube of its own around the V2V's answer (``geometry.refine_in_joint_cubes``).

They share the call signature of every net in this package (``triangulation_nets``): crops
``images`` (B, V, 3, 256, 256) RGB in [0, 1], their projection matrices (B, V, 3, 4) in crop pixels
(pixel centres at integer coordinates, as ``lt_core.pipeline.preprocess.crop_rotated_view`` makes
them), keyword-only extras they ignore but ``view_mask``. :meth:`BlazePoseNet.detect_2d` runs the
2D stage alone, for choosing the subject among several people before any triangulation.

Landmark coordinates: the model regresses x, y in [0, 1] over the crop, MediaPipe's corner
convention (pixel i covers [i, i + 1)); in pixel-centre coordinates that is ``x * 256 - 0.5``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from ..geometry.association import fix_left_right_swaps
from ..geometry.triangulation import triangulate_dlt, triangulate_ransac
from ..geometry.volume import refine_in_joint_cubes
from ..pose2d.evidence import CROP_TO_HEATMAP, joint_evidence
from ..pose2d.joints import blazepose_to_h36m
from ..pose2d.landmarks import NUM_BODY_LANDMARKS, decode_landmarks, refine_landmarks_from_heatmap
from ..pose2d.roi import LANDMARK_INPUT_SIZE
from ..skeleton import MIRROR, NUM_JOINTS, PELVIS
from .blazepose import LANDMARK_OUTPUTS, TWO_D_STAGE_OUTPUTS, load_pose_landmarker
from .triangulation_nets import TriangulationOutput

__all__ = [
    "BlazePose2D",
    "BlazePoseAlgebraicNet",
    "BlazePoseNet",
    "BlazePoseRansacNet",
    "BlazePoseVolumetricNet",
]


@dataclass
class BlazePose2D:
    """The 2D stage's output for N crops.

    keypoints_2d: (N, 17, 2) crop pixels (pixel centres at integer coordinates).
    confidences: (N, 17) in [0, 1]: the joint's visibility (the minimum over the landmarks it is
        built from) times the crop's pose flag.
    heatmaps: (N, 17, 64, 64) the joints' evidence maps in [0, 1]
        (:func:`lt_core.pose2d.evidence.joint_evidence`: a joint's landmark heatmap, a Gaussian at
        derived joints), on the heatmap grid ``CROP_TO_HEATMAP`` maps crop pixels to.
    pose_flag: (N,) probability that the crop holds a person.
    landmarks: (N, 33, 2) BlazePose's own body landmarks, crop pixels (the joints are their
        combinations, ``lt_core.pose2d.BLAZEPOSE_TO_H36M``).
    landmark_confidences: (N, 33) their visibility times the pose flag.
    """

    keypoints_2d: Tensor
    confidences: Tensor
    heatmaps: Tensor
    pose_flag: Tensor
    landmarks: Tensor
    landmark_confidences: Tensor


class BlazePoseNet(nn.Module):
    """BlazePose GHUM 2D joints on crops + a triangulation (see the module docstring).

    Before triangulating, a view whose 2D pose reads the person mirrored (BlazePose does in some
    side views: every left joint reported as the right one) is mirrored back when the other views
    say so (``lt_core.geometry.fix_left_right_swaps``, 3 views or more), or, while tracking,
    when the previous frame's skeleton (``prior``) does.

    Args:
        landmarker: the converted landmark model (default: the file fetched at setup, built with
            only the ``TWO_D_STAGE_OUTPUTS`` this net reads).
        min_confidence: views whose joint confidence is below this take no part in that joint
            (a joint BlazePose calls occluded would only pull the triangulation).
        fix_swaps: repair mirrored views (off: the plain BlazePose + DLT baseline).
    """

    uses_cube = False
    uses_prior = True  # takes the previous frame's skeleton (``prior``) as a judge of mirrored views

    def __init__(
        self, landmarker: nn.Module | None = None, min_confidence: float = 0.2, fix_swaps: bool = True
    ):
        super().__init__()
        if landmarker is None:  # only the outputs read here: no segmentation decoder
            landmarker = load_pose_landmarker(outputs=TWO_D_STAGE_OUTPUTS)
        self.landmarker = landmarker
        self.min_confidence = float(min_confidence)
        self.fix_swaps = bool(fix_swaps)
        self.register_buffer("mirror", torch.as_tensor(MIRROR), persistent=False)
        self.num_joints = NUM_JOINTS

    def detect_2d(self, crops: Tensor) -> BlazePose2D:
        """crops (N, 3, 256, 256) RGB in [0, 1] -> :class:`BlazePose2D`."""
        if crops.ndim != 4 or crops.shape[1:] != (3, LANDMARK_INPUT_SIZE, LANDMARK_INPUT_SIZE):
            raise ValueError(f"crops must be (N, 3, 256, 256), got {tuple(crops.shape)}")
        out = self.landmarker(crops)
        with torch.autocast(crops.device.type, enabled=False):
            raw = out[LANDMARK_OUTPUTS["landmarks"]].float()
            heatmap_logits = out[LANDMARK_OUTPUTS["heatmaps"]].float()
            pose_flag = out[LANDMARK_OUTPUTS["pose_flag"]].float().reshape(-1)
            xyz, visibility, _presence = decode_landmarks(raw)
            xy = refine_landmarks_from_heatmap(xyz[..., :2], heatmap_logits)
            body = slice(0, NUM_BODY_LANDMARKS)
            pixels = xy[:, body] * LANDMARK_INPUT_SIZE - 0.5
            joints, confidences = blazepose_to_h36m(pixels, visibility[:, body])
            heatmaps = joint_evidence(heatmap_logits, xyz[..., :2], visibility)
        return BlazePose2D(
            joints,
            confidences * pose_flag[:, None],
            heatmaps,
            pose_flag,
            pixels,
            visibility[:, body] * pose_flag[:, None],
        )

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
        """images (B, V, 3, 256, 256) RGB in [0, 1], proj_matrices (B, V, 3, 4) crop pixels,
        view_mask (B, V) bool or None; ``pelvis`` and ``cube_rotation`` are ignored (no cube),
        ``generator`` seeds RANSAC's hypothesis sampling; ``prior`` (B, J, 3) the previous frame's
        joints in the world of ``proj_matrices`` (NaN where unknown), while tracking."""
        if images.ndim != 5 or proj_matrices.shape != (*images.shape[:2], 3, 4):
            raise ValueError(
                f"images must be (B, V, 3, H, W) with proj_matrices (B, V, 3, 4), got "
                f"{tuple(images.shape)} and {tuple(proj_matrices.shape)}"
            )
        B, V = images.shape[:2]
        if view_mask is None:
            view_mask = torch.ones(B, V, dtype=torch.bool, device=images.device)
        # Only the present views go through the 2D stage.
        pose = self.detect_2d(images[view_mask])
        J = self.num_joints
        keypoints_2d = images.new_full((B, V, J, 2), float("nan"), dtype=torch.float32)
        confidences = images.new_zeros((B, V, J), dtype=torch.float32)
        heatmaps = images.new_zeros((B, V, J, *pose.heatmaps.shape[-2:]), dtype=torch.float32)
        keypoints_2d[view_mask], confidences[view_mask], heatmaps[view_mask] = (
            pose.keypoints_2d,
            pose.confidences,
            pose.heatmaps,
        )
        return self.triangulate_views(
            keypoints_2d,
            confidences,
            heatmaps,
            proj_matrices,
            view_mask=view_mask,
            pelvis=pelvis,
            cube_rotation=cube_rotation,
            generator=generator,
            prior=prior,
        )

    def triangulate_views(
        self,
        keypoints_2d: Tensor,
        confidences: Tensor,
        heatmaps: Tensor,
        proj_matrices: Tensor,
        *,
        view_mask: Tensor,
        pelvis: Tensor | None = None,
        cube_rotation: Tensor | None = None,
        generator: torch.Generator | None = None,
        prior: Tensor | None = None,
    ) -> TriangulationOutput:
        """The 3D stage on given 2D readings: ``forward`` after :meth:`detect_2d`, for callers that
        decide which reading belongs to which person before triangulating (the pipeline's
        association of several people; B = people).

        keypoints_2d (B, V, J, 2) crop pixels, confidences (B, V, J), heatmaps (B, V, J, h, w) as
        :class:`BlazePose2D` gives them per crop (anything where ``view_mask`` is False),
        proj_matrices (B, V, 3, 4), view_mask (B, V) bool; the rest as ``forward``."""
        keypoints_2d = torch.where(view_mask[..., None, None], keypoints_2d.float(), float("nan"))
        confidences = torch.where(view_mask[..., None], confidences.float(), 0.0)
        heatmaps = torch.where(view_mask[..., None, None, None], heatmaps.float(), 0.0)
        with torch.autocast(keypoints_2d.device.type, enabled=False):
            proj = proj_matrices.float()
            if self.fix_swaps:
                keypoints_2d, confidences, swapped = fix_left_right_swaps(
                    keypoints_2d,
                    confidences,
                    proj,
                    MIRROR,
                    view_mask,
                    prior_points=None if prior is None else prior.float(),
                    min_confidence=self.min_confidence,
                )
                heatmaps = torch.where(swapped[..., None, None, None], heatmaps[:, :, self.mirror], heatmaps)
            points, valid, inliers = self._triangulate(keypoints_2d, proj, confidences, view_mask, generator)
            out = TriangulationOutput(
                keypoints_3d=points,
                keypoints_2d=keypoints_2d,
                heatmaps=heatmaps,
                confidences=confidences,
                valid=valid,
                inliers=inliers,
            )
            return self._refine(out, proj, view_mask, pelvis, cube_rotation)

    def _joint_views(self, confidences: Tensor, view_mask: Tensor) -> Tensor:
        """(B, V, J) bool: the views that take part in each joint (present, confident enough)."""
        return view_mask[:, :, None] & (confidences >= self.min_confidence)

    def _triangulate(self, keypoints_2d, proj, confidences, view_mask, generator):
        """(B, V, J, 2), (B, V, 3, 4), (B, V, J), (B, V) -> points (B, J, 3), valid (B, J),
        inliers (B, V, J) or None."""
        raise NotImplementedError  # the subclasses below are the methods

    def _refine(
        self, out: TriangulationOutput, proj, view_mask, pelvis, cube_rotation
    ) -> TriangulationOutput:
        """A second stage on the triangulation (the volumetric net's); none here."""
        return out


class BlazePoseAlgebraicNet(BlazePoseNet):
    """Confidence-weighted DLT of the BlazePose joints (the paper's algebraic triangulation, with
    the 2D stage's own confidences in place of a learned head).

    Args:
        use_confidences: weight each view's joint by its confidence (off: a plain DLT of the views
            above ``min_confidence``).
    """

    def __init__(
        self,
        landmarker: nn.Module | None = None,
        min_confidence: float = 0.2,
        fix_swaps: bool = True,
        use_confidences: bool = True,
    ):
        super().__init__(landmarker, min_confidence, fix_swaps)
        self.use_confidences = bool(use_confidences)

    def _triangulate(self, keypoints_2d, proj, confidences, view_mask, generator):
        mask = self._joint_views(confidences, view_mask)
        weights = confidences if self.use_confidences else torch.ones_like(confidences)
        result = triangulate_dlt(
            keypoints_2d.transpose(1, 2),  # (B, J, V, 2)
            proj[:, None],  # (B, 1, V, 3, 4)
            weights=weights.transpose(1, 2),
            view_mask=mask.transpose(1, 2),
        )
        return result.points, result.valid, None


class BlazePoseRansacNet(BlazePoseNet):
    """RANSAC + Huber triangulation of the BlazePose joints (the paper's baseline).

    Args:
        inlier_threshold_px, huber_delta_px, refine_iterations: as ``triangulate_ransac``, in
            crop pixels (256 x 256 crops).
    """

    def __init__(
        self,
        landmarker: nn.Module | None = None,
        min_confidence: float = 0.2,
        inlier_threshold_px: float = 15.0,
        huber_delta_px: float = 5.0,
        refine_iterations: int = 10,
        fix_swaps: bool = True,
    ):
        super().__init__(landmarker, min_confidence, fix_swaps)
        self.inlier_threshold_px = float(inlier_threshold_px)
        self.huber_delta_px = float(huber_delta_px)
        self.refine_iterations = int(refine_iterations)

    def _triangulate(self, keypoints_2d, proj, confidences, view_mask, generator):
        mask = self._joint_views(confidences, view_mask)
        P = torch.where(view_mask[..., None, None], proj, torch.zeros_like(proj))
        result = triangulate_ransac(
            torch.nan_to_num(keypoints_2d).transpose(1, 2),
            P[:, None],
            view_mask=mask.transpose(1, 2),
            inlier_threshold_px=self.inlier_threshold_px,
            huber_delta_px=self.huber_delta_px,
            refine_iterations=self.refine_iterations,
            generator=generator,
        )
        return result.points, result.valid, result.inliers.transpose(1, 2)


class BlazePoseVolumetricNet(BlazePoseAlgebraicNet):
    """The paper's volumetric triangulation on the BlazePose evidence maps, algebraic THEN
    volumetric, coarse then fine:

    1. the confidence-weighted DLT places the cube (its pelvis);
    2. :class:`~lt_core.models.heatmap_volumetric.HeatmapVolumetricNet` unprojects every view's 17
       evidence maps into it (2.5 m, the shipped V2V's voxels), aggregates, refines with its V2V and
       reads the joints by 3D soft-argmax: the coarse joints, with the V2V's prior and the views'
       agreement over the whole body, but on voxels of 80 mm or more;
    3. the fine stage (``fine_cube_side`` > 0, :func:`~lt_core.geometry.refine_in_joint_cubes`):
       each joint read again in a cube of its own (``fine_cube_side``, ``fine_cube_voxels``^3, then
       twice in a 4x smaller one) around its coarse position, from the views' 2D joints (Gaussian
       evidence of width ``fine_sigma_px``, fused as a product); views whose 2D joint does not
       reach that cube take no part, so the coarse stage decides which views a joint is read from,
       the fine one where.

    Why the fine stage reads the 2D joints and not the evidence maps: BlazePose's regressed,
    heatmap-refined landmarks are sharper than its 64 x 64 heatmaps (on the balancing trial's tuning
    frames, see the README, the same product fusion of the heatmaps themselves was 2.4 mm worse).

    Args:
        volume_net: the trained ``HeatmapVolumetricNet`` (``load_heatmap_volumetric()``).
        fine_cube_side: side of each joint's fine cube in world units (0: no fine stage, the V2V's
            joints as they are).
        fine_cube_voxels: voxels per axis of the fine cubes.
        fine_sigma_px: the 2D joints' error in crop pixels (4 = one heatmap pixel, BlazePose's
            measured spread, ``docs/results/blazepose_error_model.md``).
    """

    uses_cube = True

    def __init__(
        self,
        volume_net: nn.Module,
        landmarker: nn.Module | None = None,
        min_confidence: float = 0.2,
        fix_swaps: bool = True,
        fine_cube_side: float = 400.0,
        fine_cube_voxels: int = 12,
        fine_sigma_px: float = 4.0,
    ):
        super().__init__(landmarker, min_confidence, fix_swaps, use_confidences=True)
        if fine_cube_side < 0 or fine_cube_voxels < 2 or fine_sigma_px <= 0:
            raise ValueError(
                "fine_cube_side must be >= 0, fine_cube_voxels >= 2 and fine_sigma_px > 0, got "
                f"{fine_cube_side}, {fine_cube_voxels}, {fine_sigma_px}"
            )
        self.volume_net = volume_net
        self.pelvis_index = PELVIS
        self.fine_cube_side = float(fine_cube_side)
        self.fine_cube_voxels = int(fine_cube_voxels)
        self.fine_sigma_px = float(fine_sigma_px)
        self.register_buffer("crop_to_heatmap", CROP_TO_HEATMAP.float(), persistent=False)

    def _refine(
        self, out: TriangulationOutput, proj, view_mask, pelvis, cube_rotation
    ) -> TriangulationOutput:
        # The cube's centre: this frame's algebraic pelvis; a given one (the previous frame's)
        # where the DLT could not place it.
        dlt_pelvis = out.keypoints_3d[:, self.pelvis_index]
        ok = out.valid[:, self.pelvis_index]
        centre = dlt_pelvis if pelvis is None else torch.where(ok[:, None], dlt_pelvis, pelvis.float())
        volumetric = self.volume_net(
            out.heatmaps,
            self.crop_to_heatmap @ proj,
            pelvis=centre,
            view_mask=view_mask,
            confidences=out.confidences,
            cube_rotation=cube_rotation,
        )
        points, views_used = volumetric.keypoints_3d, None
        if self.fine_cube_side > 0:
            usable = self._joint_views(out.confidences, view_mask)
            fine = refine_in_joint_cubes(
                points,
                out.keypoints_2d,
                proj,
                torch.where(usable, out.confidences, torch.zeros_like(out.confidences)),
                side_length=self.fine_cube_side,
                num_voxels=self.fine_cube_voxels,
                sigma_px=self.fine_sigma_px,
            )
            points, views_used = fine.points, fine.views_used
        return dataclasses.replace(
            volumetric,
            keypoints_3d=points,
            keypoints_2d=out.keypoints_2d,
            confidences=out.confidences,
            views_used=views_used,
        )
