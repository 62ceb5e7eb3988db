"""The paper's volumetric triangulation on the real 2D stage's per-joint evidence maps.

A deliberate, documented change from the paper (Iskakov et al. 2019, Sec. 3.2): the unprojected
features are not learned backbone features (1x1 conv of the backbone's intermediate maps) but the
17 per-joint evidence maps of BlazePose (``lt_core.pose2d.evidence.joint_evidence``), because
those carry over from real images while features of a backbone trained on the project's renders do
not, and because they can be simulated from motion capture without rendering
(``lt_core.synth.evidence``). The paper presets keep the paper's design
(``VolumetricTriangulationNet``).

Otherwise as in the paper: a cube of side ``cube_side`` (2.5 m) around the pelvis (from the
algebraic triangulation: algebraic THEN volumetric), optionally turned about the vertical axis
(training augmentation), the evidence of every view unprojected into it
(``geometry.unproject_features``, exact pixel centres), aggregated over views by softmax / sum /
confidence (``geometry.aggregate_volumes``), a V2V (``models.v2v.V2VNet``) and a 3D soft-argmax.

Two additions. ``evidence_blur_sigma``: the evidence is blurred (Gaussian, 1.5 heatmap pixels)
before it is sampled at the voxel centres. BlazePose's peaks are narrow (sigma 1.2 heatmap pixels,
about 40 mm at the subject) while a voxel of the 32^3 cube over 2.5 m is 81 mm: point-sampled, a
joint's peak falls between voxel centres and each view's samples miss it differently (on simulated
held-out data the untrained model's error fell from 273 to 173 mm with the blur, gain 60 vs 20).
And ``evidence_skip`` adds the aggregated evidence of joint j, times a learned per-joint gain, to
the V2V's output logits of joint j, and the V2V's output layer starts at zero. At initialisation
the model then already reads the joints where the views' evidence agrees, and the V2V learns the
correction (pose prior, swaps, occlusions); with the CPU budget of this project (minutes of
training), that start matters. The V2V can override it (the gain is learned, its logits unbounded).

The shipped weights (``DEFAULT_WEIGHTS``, their file records the architecture) are a 16^3 cube
(167 mm voxels, blur 3 heatmap pixels, about 0.6 voxel as the 1.5 of the 32^3 default): in the
default pipeline this net is the coarse stage, followed by a fine one per joint
(``BlazePoseVolumetricNet``), and at 16^3 the pair was as accurate as with a 32^3 net (on the
simulated validation and on the real footage's tuning frames) for a third less time per frame.
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import math
import os
from pathlib import Path

import torch
from torch import Tensor, nn

from ..geometry.soft_argmax import soft_argmax_2d, soft_argmax_3d
from ..geometry.volume import AGGREGATION_METHODS, aggregate_volumes, cube_coordinates, unproject_features
from ..skeleton import NUM_JOINTS
from .triangulation_nets import TriangulationOutput
from .v2v import V2VNet

__all__ = [
    "DEFAULT_WEIGHTS",
    "HeatmapVolumetricConfig",
    "HeatmapVolumetricNet",
    "load_heatmap_volumetric",
    "save_heatmap_volumetric",
]

DEFAULT_WEIGHTS = Path(os.fspath(importlib.resources.files("lt_core") / "data" / "weights")) / (
    "blazepose_vol_softmax.pth"
)


@dataclasses.dataclass(frozen=True)
class HeatmapVolumetricConfig:
    """Architecture of :class:`HeatmapVolumetricNet` (stored with its weights)."""

    num_joints: int = NUM_JOINTS
    volume_aggregation: str = "softmax"
    volume_size: int = 32
    cube_side: float = 2500.0  # mm
    v2v_front_channels: int = 8
    v2v_channels: tuple[int, ...] = (8, 16, 32, 32)
    v2v_front_kernel: int = 3
    vertical_axis: int = 2
    volume_inverse_temperature: float = 1.0
    evidence_skip: bool = True
    evidence_skip_gain: float = 60.0  # initial gain of the skip (logits per unit of evidence)
    evidence_blur_sigma: float = 1.5  # heatmap px; anti-aliasing before sampling at voxel centres


class HeatmapVolumetricNet(nn.Module):
    """Evidence maps of V views -> 3D joints in the projections' world unit (mm).

    Call::

        out = net(evidence, proj, pelvis=pelvis, view_mask=None, confidences=None, cube_rotation=None)

    Args of forward:
        evidence: (B, V, J, h, w) per-joint evidence in [0, 1].
        proj: (B, V, 3, 4) projection matrices into the evidence maps' pixel grid (pixel centres
            at integers; ``CROP_TO_HEATMAP @ crop_camera.projection_matrix``).
        pelvis: (B, 3) cube centres (the algebraic pelvis; non-finite: that sample is invalid).
        view_mask: (B, V) bool, False views are ignored.
        confidences: (B, V, J) per-view per-joint confidences for the "conf" aggregation (default:
            each map's maximum).
        cube_rotation: (B,) radians about ``vertical_axis`` (training augmentation) or None.

    Returns :class:`TriangulationOutput`: keypoints_3d (B, J, 3), keypoints_2d (B, V, J, 2) the
    soft-argmax of the evidence (heatmap pixels), heatmaps = the evidence, confidences, volumes
    (B, J, D, D, D) probabilities, cube_coords, pelvis, valid.
    """

    uses_cube = True

    def __init__(self, config: HeatmapVolumetricConfig | None = None, **overrides):
        super().__init__()
        config = dataclasses.replace(config or HeatmapVolumetricConfig(), **overrides)
        if config.volume_aggregation not in AGGREGATION_METHODS:
            raise ValueError(f"volume_aggregation must be one of {AGGREGATION_METHODS}")
        self.config = config
        self.volume_net = V2VNet(
            config.num_joints,
            config.num_joints,
            front_channels=config.v2v_front_channels,
            channels=config.v2v_channels,
            front_kernel=config.v2v_front_kernel,
        )
        if config.volume_size % (2**self.volume_net.levels):
            raise ValueError(f"volume_size must be divisible by 2**{self.volume_net.levels}")
        self.skip_gain = (
            nn.Parameter(torch.full((config.num_joints,), float(config.evidence_skip_gain)))
            if config.evidence_skip
            else None
        )
        if config.evidence_skip:
            # Zero output layer: the model starts as the soft-argmax of the (gained) aggregated
            # evidence, and the V2V's correction grows from 0 (its weights still get gradients).
            nn.init.zeros_(self.volume_net.output_layer.weight)
            nn.init.zeros_(self.volume_net.output_layer.bias)

    @property
    def volume_aggregation(self) -> str:
        return self.config.volume_aggregation

    def forward(
        self,
        evidence: Tensor,
        proj: Tensor,
        *,
        pelvis: Tensor,
        view_mask: Tensor | None = None,
        confidences: Tensor | None = None,
        cube_rotation: Tensor | None = None,
    ) -> TriangulationOutput:
        cfg = self.config
        if evidence.ndim != 5 or evidence.shape[2] != cfg.num_joints:
            raise ValueError(f"evidence must be (B, V, {cfg.num_joints}, h, w), got {tuple(evidence.shape)}")
        B, V = evidence.shape[:2]
        if pelvis is None or pelvis.shape != (B, 3):
            raise ValueError(
                f"pelvis must be ({B}, 3), got {None if pelvis is None else tuple(pelvis.shape)}"
            )
        evidence = evidence.float()
        if cfg.evidence_blur_sigma > 0:
            evidence = _blur(evidence, cfg.evidence_blur_sigma)
        if view_mask is None:
            view_mask = torch.ones(B, V, dtype=torch.bool, device=evidence.device)
        ok = torch.isfinite(pelvis).all(-1) & view_mask.any(1)
        # An unusable centre would put NaN through the V2V: build that cube at the origin, report invalid.
        centre = torch.where(ok[:, None], pelvis, torch.zeros_like(pelvis)).float()
        cube = cube_coordinates(
            centre, cfg.cube_side, cfg.volume_size, rotation=cube_rotation, vertical_axis=cfg.vertical_axis
        )
        proj = torch.where(view_mask[..., None, None], proj, torch.zeros_like(proj)).float()
        views = unproject_features(evidence, proj, cube, view_mask, sampling="exact")
        if cfg.volume_aggregation == "conf" and confidences is None:
            confidences = evidence.amax((-2, -1))
        volume = aggregate_volumes(
            views, cfg.volume_aggregation, confidences=confidences, view_mask=view_mask
        )
        logits = self.volume_net(volume)
        if self.skip_gain is not None:
            logits = logits + self.skip_gain.view(1, -1, 1, 1, 1) * volume
        points, probs = soft_argmax_3d(
            logits.float(), cube.unsqueeze(1), inverse_temperature=cfg.volume_inverse_temperature
        )
        valid = ok[:, None] & torch.isfinite(points).all(-1)
        points = torch.where(valid[..., None], points, torch.full_like(points, float("nan")))
        kp2d = soft_argmax_2d(evidence, 100.0)
        kp2d = torch.where(view_mask[..., None, None], kp2d, torch.full_like(kp2d, float("nan")))
        return TriangulationOutput(
            keypoints_3d=points,
            keypoints_2d=kp2d,
            heatmaps=evidence,
            confidences=confidences,
            valid=valid,
            volumes=probs,
            cube_coords=cube,
            pelvis=pelvis,
        )


def _blur(maps: Tensor, sigma: float) -> Tensor:
    """Separable Gaussian blur of (..., h, w) maps (zero padding: the crop's outside has no evidence).

    As two matrix products with the banded (Toeplitz) blur matrices, ``B_h @ maps @ B_w^T``: for
    64 x 64 maps that is several times faster on CPU than a single-channel ``conv2d`` (the wide
    kernel of the 16^3 net, sigma 3, was 5 % of the node's model time as a convolution)."""
    h, w = maps.shape[-2:]
    rows = _blur_matrix(h, sigma, maps.dtype, maps.device)
    cols = rows if w == h else _blur_matrix(w, sigma, maps.dtype, maps.device)
    return rows @ maps @ cols.transpose(0, 1)


def _blur_matrix(n: int, sigma: float, dtype: torch.dtype, device: torch.device) -> Tensor:
    """(n, n): row i holds the normalised Gaussian taps around pixel i, cut at 3 sigma and at the
    edges (zero padding, so rows near an edge sum to less than 1, as the convolution's would)."""
    radius = max(1, int(math.ceil(3.0 * sigma)))
    x = torch.arange(-radius, radius + 1, dtype=dtype, device=device)
    k = torch.exp(-0.5 * (x / sigma) ** 2)
    k = k / k.sum()
    offset = torch.arange(n, device=device)[None, :] - torch.arange(n, device=device)[:, None]  # j - i
    taps = k[(offset + radius).clamp(0, 2 * radius)]
    return torch.where(offset.abs() <= radius, taps, torch.zeros((), dtype=dtype, device=device))


def save_heatmap_volumetric(model: HeatmapVolumetricNet, path, *, half: bool = True, extra=None) -> None:
    """Write ``{"config", "state_dict" (fp16 if ``half``), "extra"}``."""
    state = {k: (v.half() if half and v.is_floating_point() else v) for k, v in model.state_dict().items()}
    cfg = dataclasses.asdict(model.config)
    torch.save(
        {"format": "lt_core.heatmap_volumetric/1", "config": cfg, "state_dict": state, "extra": extra}, path
    )


def load_heatmap_volumetric(path=None, *, aggregation: str | None = None) -> HeatmapVolumetricNet:
    """Load weights written by :func:`save_heatmap_volumetric` (fp32 model). ``aggregation`` may
    switch the view aggregation (the three share the architecture)."""
    blob = torch.load(path or DEFAULT_WEIGHTS, map_location="cpu", weights_only=True)
    cfg = dict(blob["config"])
    cfg["v2v_channels"] = tuple(cfg["v2v_channels"])
    if aggregation is not None:
        cfg["volume_aggregation"] = aggregation
    model = HeatmapVolumetricNet(HeatmapVolumetricConfig(**cfg))
    model.load_state_dict(
        {k: v.float() if v.is_floating_point() else v for k, v in blob["state_dict"].items()}
    )
    return model
