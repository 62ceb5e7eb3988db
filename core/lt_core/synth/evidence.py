"""Multi-view BlazePose-like evidence maps simulated from motion capture (no rendering).

Training data for ``lt_core.models.heatmap_volumetric``: for a pose of the vendored CMU captures
(``lt_core.datasets.mocap``; limb perturbation and mirroring from ``lt_core.synth.poses``), placed at
a random heading and position in a rig (the Human3.6M cameras or a random 2-8 camera rig,
``lt_core.synth.rigs``), each view gets the person crop the pipeline would make (centre the projected
pelvis, side 2.5 x the projected body radius about it, turned upright along pelvis -> thorax:
``rotated_crop_camera``) and the 17 evidence maps of ``lt_core.pose2d.evidence`` (64 x 64) as the real
2D stage would produce them, under an error model measured on real footage (:class:`ErrorModel`,
defaults from ``docs/results/blazepose_error_model.json``):

- per-joint Gaussian jitter of the 2D position, ``spread`` body radii (robust std per joint);
- gross errors (the peak lands elsewhere on the body, 0.25-1 body radius away), left/right swaps of
  single pairs and of a whole view (front/back confusion), misses (low amplitude, wrong place);
- occlusion by depth: a joint hidden behind another body part (capsules around the bones and the
  trunk, nearer the camera) gets lower amplitude and visibility, and more spread;
- the heatmap shape: isotropic Gaussians of the measured width and amplitude for the direct
  joints, width ``DERIVED_SIGMA_HM`` and amplitude = visibility for the derived ones, as
  :func:`lt_core.pose2d.evidence.joint_evidence` draws them.

Everything is drawn from one ``numpy`` generator per batch (``seed``), so a batch is reproducible.
Geometry per view is numpy (a few dozen cameras per batch); the per-joint noise, occlusion tests and
the map rendering are batched torch.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import torch
from torch import Tensor

from .. import skeleton
from ..datasets.mocap import load_cmu_motion, motion_split
from ..pipeline.preprocess import rotated_crop_camera, upright_angle
from ..pose2d.evidence import CROP_TO_HEATMAP, DERIVED_JOINTS, DERIVED_SIGMA_HM, HEATMAP_SIZE, gaussian_maps
from .poses import mirror_pose, perturb_pose
from .rigs import h36m_rig, random_rig

__all__ = [
    "CROP_SIDE_RADII",
    "MEASURED_SPREAD_RADII",
    "occluded",
    "ErrorModel",
    "EvidenceBatch",
    "EvidenceSimulator",
    "render_evidence",
]

CROP_SIZE = 256
CROP_SIDE_RADII = 2.5  # crop side / projected body radius about the pelvis (the pipeline's crops)
H36M_SUBJECTS = ("S1", "S5", "S6", "S7", "S8", "S9", "S11")

# Measured on the static trial (docs/results/blazepose_error_model.json, per_joint.*.spread_radii:
# leave-one-view-out, 44 crops of 4 views): robust std of the 2D error in body radii, skeleton order.
MEASURED_SPREAD_RADII = (
    0.0171, 0.0224, 0.0472, 0.0279, 0.0393, 0.0265,  # r ankle, r knee, r hip, l hip, l knee, l ankle
    0.0262, 0.0208, 0.0149, 0.0718,  # pelvis, spine, thorax, head_top
    0.0642, 0.0487, 0.0234, 0.0177, 0.0312, 0.047,  # r wrist, r elbow, r sh., l sh., l elbow, l wrist
    0.0895,  # nose
)  # fmt: skip

# Bones as occluders: (joint a, joint b, radius mm). The trunk is covered by four segments.
_OCCLUDERS = tuple((a, b, 55.0) for a, b in skeleton.BONES) + (
    (2, 12, 110.0),  # right hip - right shoulder
    (3, 13, 110.0),  # left hip - left shoulder
    (7, 2, 110.0),
    (7, 3, 110.0),
    (7, 12, 110.0),
    (7, 13, 110.0),
)
_POINTS_PER_OCCLUDER = 5


@dataclasses.dataclass(frozen=True)
class ErrorModel:
    """The 2D stage's errors, per joint and view (see the module docstring). Lengths in body radii
    (the largest projected distance of a joint from the pelvis), maps in heatmap pixels.

    ``spread`` comes from the static trial; the static trial (a T-pose seen by 4 cameras, 11 nearly
    identical frames) showed no gross error, swap, or low-visibility joint in its 44 crops, so the
    rates below are priors, not measurements (0 of 44 bounds a rate to under 7% at 95%)."""

    spread: tuple[float, ...] = MEASURED_SPREAD_RADII
    spread_scale: float = 1.0  # multiplies ``spread`` (training draws it per sample)
    gross_rate: float = 0.03
    gross_range: tuple[float, float] = (0.25, 1.0)
    pair_swap_rate: float = 0.02
    view_swap_rate: float = 0.03
    miss_rate: float = 0.03
    miss_amplitude: tuple[float, float] = (0.0, 0.3)
    amplitude: tuple[float, float] = (0.82, 0.065)  # measured median / robust std of direct peaks
    visibility: tuple[float, float] = (0.99, 0.02)
    sigma_hm: tuple[float, float] = (1.19, 0.11)  # measured median / robust std of direct peaks
    occlusion_amplitude: float = 0.5
    occlusion_visibility: float = 0.5
    occlusion_spread: float = 2.0
    occlusion_margin_mm: float = 60.0
    pelvis_noise_mm: float = 20.0  # per axis, the algebraic pelvis (leave-one-out spread 17 mm)
    crop_jitter: tuple[float, float, float] = (0.05, 0.05, 0.08)  # centre (radii), log side, angle (rad)

    @classmethod
    def noiseless(cls, **changes) -> ErrorModel:
        """No spread, gross error, swap, miss, pelvis noise or crop jitter (``changes`` override)."""
        zero = dict(
            spread=(0.0,) * skeleton.NUM_JOINTS,
            gross_rate=0.0,
            pair_swap_rate=0.0,
            view_swap_rate=0.0,
            miss_rate=0.0,
            pelvis_noise_mm=0.0,
            crop_jitter=(0.0, 0.0, 0.0),
        )
        return cls(**{**zero, **changes})


@dataclasses.dataclass
class EvidenceBatch:
    """B samples of V (padded) views, J = 17 joints.

    evidence (B, V, J, 64, 64) in [0, 1]; proj (B, V, 3, 4) heatmap-pixel projections (zero for
    padded views); joints (B, J, 3) ground truth mm; pelvis (B, 3) the noisy cube centre;
    view_mask (B, V) bool; confidences (B, V, J) visibilities (the DLT / "conf" weights);
    keypoints (B, V, J, 2) the simulated 2D positions in heatmap pixels (what the maps peak at)."""

    evidence: Tensor
    proj: Tensor
    joints: Tensor
    pelvis: Tensor
    view_mask: Tensor
    confidences: Tensor
    keypoints: Tensor


@functools.lru_cache(maxsize=2)
def _motion(name: str) -> np.ndarray:
    return load_cmu_motion(name, rate_hz=25.0).joints


@functools.lru_cache(maxsize=1)
def _h36m_rigs() -> tuple:
    return tuple(h36m_rig(s) for s in H36M_SUBJECTS)


def _project(P: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(3, 4), (N, 3) -> pixels (N, 2), depth (N,)."""
    h = X @ P[:, :3].T + P[:, 3]
    return h[:, :2] / h[:, 2:], h[:, 2]


def _occluder_points(joints: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """(B, J, 3) -> points (B, N, 3), radii (N,), and (N, J) bool "the point belongs to a segment
    touching joint j" (a joint is not hidden by its own bones)."""
    a = torch.tensor([o[0] for o in _OCCLUDERS])
    b = torch.tensor([o[1] for o in _OCCLUDERS])
    t = torch.linspace(0.15, 0.85, _POINTS_PER_OCCLUDER, dtype=joints.dtype)
    pts = joints[:, a, None] + t[:, None] * (joints[:, b, None] - joints[:, a, None])  # (B, S, T, 3)
    radii = torch.tensor([o[2] for o in _OCCLUDERS], dtype=joints.dtype).repeat_interleave(len(t))
    own = torch.zeros(len(_OCCLUDERS), skeleton.NUM_JOINTS, dtype=torch.bool)
    own[torch.arange(len(a)), a] = True
    own[torch.arange(len(b)), b] = True
    # Trunk segments also "touch" the trunk's inner joints (pelvis, spine, thorax).
    trunk = torch.tensor([r > 100.0 for r in radii[:: len(t)].tolist()])
    own[trunk, skeleton.PELVIS] = True
    own[trunk, 7] = True
    own[trunk, 8] = True
    return pts.flatten(1, 2), radii, own.repeat_interleave(len(t), 0)


def occluded(joints: Tensor, proj: Tensor, view_mask: Tensor, margin_mm: float) -> Tensor:
    """(B, V, J) bool: the joint's ray passes within a capsule radius of another body part that
    is at least ``margin_mm`` nearer the camera. joints (B, J, 3) mm, proj (B, V, 3, 4)."""
    pts, radii, own = _occluder_points(joints)

    def project(x):  # (B, N, 3) -> uv (B, V, N, 2), depth (B, V, N)
        h = torch.einsum("bvij,bnj->bvni", proj[..., :3], x) + proj[:, :, None, :, 3]
        depth = h[..., 2]
        return h[..., :2] / depth.clamp(min=1e-6)[..., None], depth

    uv_j, d_j = project(joints)
    uv_p, d_p = project(pts)
    # Pixel radius of a capsule at its depth: r f / d, f = the projection's focal (row norm).
    focal = proj[..., 0, :3].norm(dim=-1)[..., None]  # (B, V, 1), scale of the rotation rows
    r_px = radii * focal / d_p.clamp(min=1e-6)  # (B, V, N)
    dist = (uv_j[:, :, :, None] - uv_p[:, :, None]).norm(dim=-1)  # (B, V, J, N)
    nearer = d_p[:, :, None] < d_j[..., None] - margin_mm
    hits = (dist < r_px[:, :, None]) & nearer & ~own.T[None, None]
    return hits.any(-1) & view_mask[..., None]


def render_evidence(centres: Tensor, sigma: Tensor, amplitude: Tensor, size: int = HEATMAP_SIZE) -> Tensor:
    """(..., J, 2) centres, (..., J) sigma and amplitude -> (..., J, size, size) maps in [0, 1]."""
    return gaussian_maps(centres, sigma, amplitude, size).clamp_(0.0, 1.0)


class EvidenceSimulator:
    """Draws :class:`EvidenceBatch` es of one motion split.

    Args:
        motion: ``"01_01"`` (training) or ``"01_03"`` (held out).
        max_views: V of the batches (views beyond a rig's cameras are padded, masked).
        error_model: :class:`ErrorModel`.
        h36m_share: share of samples in a Human3.6M rig (others: random 2-8 camera rigs).
        random_rigs: how many random rigs to draw once (a fixed pool, seeded by ``rig_seed``).
        pose_jitter_deg, mirror_prob: pose diversity (``perturb_pose``, ``mirror_pose``).
        spread_scale_range: per-sample range of ``ErrorModel.spread_scale`` (wider than measured, so
            that the model copes with harder footage than the static trial).
        offset_mm: largest horizontal offset of the pelvis from the rig's centre.
    """

    def __init__(
        self,
        motion: str = "01_01",
        *,
        max_views: int = 8,
        error_model: ErrorModel | None = None,
        h36m_share: float = 0.5,
        random_rigs: int = 24,
        rig_seed: int = 0,
        pose_jitter_deg: float = 8.0,
        mirror_prob: float = 0.5,
        spread_scale_range: tuple[float, float] = (0.7, 2.5),
        offset_mm: float = 500.0,
    ):
        motion_split(motion)  # only the vendored, split-tagged captures
        self.motion = motion
        self.poses = _motion(motion)
        self.max_views = int(max_views)
        self.error_model = error_model or ErrorModel()
        self.h36m_share = float(h36m_share)
        rng = np.random.default_rng(rig_seed)
        counts = rng.integers(2, min(8, self.max_views) + 1, size=random_rigs)
        self.random_rigs = tuple(random_rig(int(n), rng, distortion=False) for n in counts)
        self.pose_jitter_deg = float(pose_jitter_deg)
        self.mirror_prob = float(mirror_prob)
        self.spread_scale_range = spread_scale_range
        self.offset_mm = float(offset_mm)

    # -- geometry (numpy, per sample) ------------------------------------------------------------
    def _sample_geometry(self, rng: np.random.Generator):
        """One pose in one rig: joints (17, 3), heatmap projections (V, 3, 4), mask (V,)."""
        pose = self.poses[int(rng.integers(len(self.poses)))]
        if self.pose_jitter_deg > 0:
            pose = perturb_pose(pose, rng, self.pose_jitter_deg)
        if rng.random() < self.mirror_prob:
            pose = mirror_pose(pose)
        use_h36m = rng.random() < self.h36m_share
        rigs = _h36m_rigs() if use_h36m else self.random_rigs
        rig = rigs[int(rng.integers(len(rigs)))]
        cams = rig.cameras[: self.max_views]
        em = self.error_model
        for _ in range(50):
            heading = rng.uniform(-math.pi, math.pi)
            c, s = math.cos(heading), math.sin(heading)
            rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            centred = pose - pose[skeleton.PELVIS] * np.array([1.0, 1.0, 0.0])
            r = self.offset_mm * math.sqrt(rng.uniform())
            a = rng.uniform(0, 2 * math.pi)
            shift = np.array([rig.center[0] + r * math.cos(a), rig.center[1] + r * math.sin(a), 0.0])
            joints = centred @ rot.T + shift
            proj = np.zeros((self.max_views, 3, 4))
            mask = np.zeros(self.max_views, dtype=bool)
            for v, cam in enumerate(cams):
                uv, depth = _project(cam.projection_matrix, joints)
                pel = uv[skeleton.PELVIS]
                if depth.min() <= 100.0 or not (0 <= pel[0] < cam.width and 0 <= pel[1] < cam.height):
                    continue
                radius = np.linalg.norm(uv - pel, axis=-1).max()
                jc, js, ja = em.crop_jitter
                centre = pel + rng.normal(0.0, jc * radius, 2)
                side = CROP_SIDE_RADII * radius * math.exp(rng.normal(0.0, js))
                angle = upright_angle(uv[8] - pel) + rng.normal(0.0, ja)
                crop = rotated_crop_camera(cam, centre, side, angle, CROP_SIZE)
                proj[v] = CROP_TO_HEATMAP.numpy() @ crop.projection_matrix
                mask[v] = True
            if mask.sum() >= 2:
                return joints, proj, mask
        raise RuntimeError(f"could not place a pose in rig {rig.name} within 50 tries")

    # -- batch ------------------------------------------------------------------------------------
    def batch(self, batch_size: int, seed) -> EvidenceBatch:
        """A reproducible batch: the same ``seed`` (int or tuple of ints) gives the same tensors."""
        rng = np.random.default_rng(seed)
        geo = [self._sample_geometry(rng) for _ in range(batch_size)]
        joints = torch.from_numpy(np.stack([g[0] for g in geo]))  # (B, J, 3) float64
        proj = torch.from_numpy(np.stack([g[1] for g in geo]))
        mask = torch.from_numpy(np.stack([g[2] for g in geo]))
        spread_scale = rng.uniform(*self.spread_scale_range, size=batch_size)
        gen = torch.Generator().manual_seed(int(rng.integers(2**62)))
        return self._render(joints, proj, mask, torch.from_numpy(spread_scale), gen)

    def _render(self, joints: Tensor, proj: Tensor, mask: Tensor, spread_scale: Tensor, gen) -> EvidenceBatch:
        em = self.error_model
        B, V = mask.shape
        J = skeleton.NUM_JOINTS
        dt = torch.float64
        h = torch.einsum("bvij,bnj->bvni", proj[..., :3], joints) + proj[:, :, None, :, 3]
        uv = h[..., :2] / h[..., 2:3].clamp(min=1e-6)  # (B, V, J, 2) heatmap pixels
        radius = (uv - uv[:, :, skeleton.PELVIS : skeleton.PELVIS + 1]).norm(dim=-1).amax(-1)  # (B, V)

        def rand(*shape):
            return torch.rand(*shape, generator=gen, dtype=dt)

        def randn(*shape):
            return torch.randn(*shape, generator=gen, dtype=dt)

        hidden = occluded(joints, proj, mask, em.occlusion_margin_mm)
        spread = torch.tensor(em.spread, dtype=dt) * (em.spread_scale * spread_scale)[:, None, None]
        spread = spread * torch.where(hidden, em.occlusion_spread, 1.0)
        pos = uv + randn(B, V, J, 2) * (spread * radius[..., None])[..., None]

        # Left/right swaps: a whole view (front/back confusion) or single pairs.
        mirror = torch.tensor(skeleton.MIRROR)
        view_swap = rand(B, V, 1) < em.view_swap_rate
        pair = rand(B, V, J) < em.pair_swap_rate
        pair = pair | pair[..., mirror]  # both joints of a pair swap together
        swap = view_swap | pair
        pos = torch.where(swap[..., None], pos[:, :, mirror], pos)
        hidden = torch.where(swap, hidden[:, :, mirror], hidden)

        # Gross errors and misses: the peak lands elsewhere on the body.
        gross = rand(B, V, J) < em.gross_rate
        miss = rand(B, V, J) < em.miss_rate
        lo, hi = em.gross_range
        dist = (lo + (hi - lo) * rand(B, V, J)) * radius[..., None]
        ang = 2 * math.pi * rand(B, V, J)
        jump = torch.stack([torch.cos(ang), torch.sin(ang)], -1) * dist[..., None]
        pos = torch.where((gross | miss)[..., None], pos + jump, pos)

        # Heatmap shape: amplitude, width, visibility.
        a_mu, a_sd = em.amplitude
        amp = (a_mu + a_sd * randn(B, V, J)).clamp(0.05, 1.0)
        v_mu, v_sd = em.visibility
        vis = (v_mu - (v_sd * randn(B, V, J)).abs()).clamp(0.0, 1.0)
        s_mu, s_sd = em.sigma_hm
        sigma = (s_mu + s_sd * randn(B, V, J)).clamp(0.6, 3.0)
        sigma = torch.where(hidden, sigma * math.sqrt(em.occlusion_spread), sigma)
        amp = torch.where(hidden, amp * em.occlusion_amplitude, amp)
        vis = torch.where(hidden, vis * em.occlusion_visibility, vis)
        m_lo, m_hi = em.miss_amplitude
        low = m_lo + (m_hi - m_lo) * rand(B, V, J)
        amp = torch.where(miss, low, amp)
        vis = torch.where(miss, low, vis)
        # Derived joints are Gaussians of fixed width with amplitude = visibility (joint_evidence).
        derived = torch.zeros(J, dtype=torch.bool)
        derived[torch.tensor(DERIVED_JOINTS)] = True
        amp = torch.where(derived, vis, amp)
        sigma = torch.where(derived, torch.full_like(sigma, DERIVED_SIGMA_HM), sigma)

        maps = render_evidence(pos.float(), sigma.float(), amp.float())
        maps = maps * mask[..., None, None, None]
        vis = vis * mask[..., None]
        noise = randn(B, 3) * em.pelvis_noise_mm
        return EvidenceBatch(
            evidence=maps,
            proj=proj.float(),
            joints=joints.float(),
            pelvis=(joints[:, skeleton.PELVIS] + noise).float(),
            view_mask=mask,
            confidences=vis.float(),
            keypoints=torch.where(mask[..., None, None], pos, torch.nan).float(),
        )
