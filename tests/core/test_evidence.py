"""BlazePose evidence maps (lt_core.pose2d.evidence) and their simulator (lt_core.synth.evidence)."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from lt_core import skeleton
from lt_core.pose2d import blazepose_to_h36m
from lt_core.pose2d.evidence import (
    CROP_TO_HEATMAP,
    DERIVED_JOINTS,
    DIRECT_JOINTS,
    DIRECT_LANDMARK,
    joint_evidence,
    normalized_to_heatmap_pixels,
)
from lt_core.synth.evidence import ErrorModel, EvidenceSimulator, occluded

ZERO = ErrorModel.noiseless(visibility=(0.99, 0.0))


@pytest.fixture(scope="module")
def sim():
    return EvidenceSimulator("01_01", max_views=4, error_model=ZERO, random_rigs=2, spread_scale_range=(1, 1))


def test_crop_to_heatmap_is_a_quarter():
    assert torch.allclose(CROP_TO_HEATMAP, torch.diag(torch.tensor([0.25, 0.25, 1.0], dtype=torch.float64)))
    # crop pixel (256 x - 0.5) / 4
    assert float(normalized_to_heatmap_pixels(torch.tensor([0.5]))) == pytest.approx(31.875)


def test_joint_evidence_direct_and_derived():
    g = torch.Generator().manual_seed(0)
    logits = torch.randn(2, 39, 64, 64, generator=g)
    lms = torch.rand(2, 39, 2, generator=g) * 0.6 + 0.2
    vis = torch.rand(2, 39, generator=g)
    ev = joint_evidence(logits, lms, vis)
    assert ev.shape == (2, 17, 64, 64) and float(ev.min()) >= 0 and float(ev.max()) <= 1
    assert torch.allclose(ev[:, DIRECT_JOINTS], torch.sigmoid(logits[:, DIRECT_LANDMARK]))
    assert torch.allclose(joint_evidence(logits.permute(0, 2, 3, 1), lms, vis, layout="hwc"), ev)
    joints, conf = blazepose_to_h36m(lms[:, :33], vis[:, :33])
    centres = normalized_to_heatmap_pixels(joints[:, DERIVED_JOINTS])
    flat = ev[:, DERIVED_JOINTS].flatten(2)
    peak = torch.stack([flat.argmax(-1) % 64, flat.argmax(-1) // 64], -1).float()
    assert (peak - centres).abs().max() <= 0.5 + 1e-4
    # On the grid the peak is at most half a pixel off the centre: between 0.8 and 1 x amplitude.
    amp, want = flat.amax(-1), conf[:, DERIVED_JOINTS]
    assert (amp <= want + 1e-5).all() and (amp >= 0.8 * want - 1e-5).all()


def test_simulator_shapes_and_determinism(sim):
    a, b = sim.batch(3, seed=7), sim.batch(3, seed=7)
    assert a.evidence.shape == (3, 4, 17, 64, 64)
    assert a.proj.shape == (3, 4, 3, 4) and a.joints.shape == (3, 17, 3) and a.pelvis.shape == (3, 3)
    assert a.view_mask.dtype == torch.bool and (a.view_mask.sum(1) >= 2).all()
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        assert torch.equal(torch.nan_to_num(x.float()), torch.nan_to_num(y.float())), f.name
    assert not torch.equal(sim.batch(3, seed=8).joints, a.joints)
    assert float(a.evidence.min()) >= 0 and float(a.evidence.max()) <= 1
    assert (a.evidence[~a.view_mask] == 0).all()


def test_zero_noise_peaks_where_joints_project(sim):
    b = sim.batch(4, seed=3)
    hom = (
        torch.einsum("bvij,bnj->bvni", b.proj[..., :3].double(), b.joints.double()) + b.proj[:, :, None, :, 3]
    )
    uv = (hom[..., :2] / hom[..., 2:]).float()
    assert torch.allclose(b.pelvis, b.joints[:, skeleton.PELVIS])
    flat = b.evidence.flatten(-2)
    peak = torch.stack([flat.argmax(-1) % 64, flat.argmax(-1) // 64], -1).float()
    inside = b.view_mask[..., None] & (uv > 1).all(-1) & (uv < 62).all(-1)
    assert inside.sum() > 50
    assert ((peak - uv).abs().amax(-1)[inside] <= 0.5 + 1e-3).all()
    assert torch.allclose(b.keypoints[b.view_mask], uv[b.view_mask], atol=1e-3)


def test_swap_and_miss_rates_match_configuration():
    em = dataclasses.replace(ZERO, view_swap_rate=0.2, miss_rate=0.1, occlusion_visibility=1.0)
    sim = EvidenceSimulator("01_01", max_views=4, error_model=em, h36m_share=1.0, spread_scale_range=(1, 1))
    b = sim.batch(64, seed=11)
    hom = (
        torch.einsum("bvij,bnj->bvni", b.proj[..., :3].double(), b.joints.double()) + b.proj[:, :, None, :, 3]
    )
    uv = (hom[..., :2] / hom[..., 2:]).float()
    # A swapped view shows each left/right joint at its mirror's projection (misses aside).
    rw, lw = skeleton.JOINT_NAMES.index("right_wrist"), skeleton.JOINT_NAMES.index("left_wrist")
    rk, lk = skeleton.JOINT_NAMES.index("right_knee"), skeleton.JOINT_NAMES.index("left_knee")
    not_missed = (b.confidences[..., [rw, lw, rk, lk]] > 0.5).all(-1)
    swapped = ((b.keypoints[..., rw, :] - uv[..., lw, :]).norm(dim=-1) < 1e-2) & (
        (b.keypoints[..., rk, :] - uv[..., lk, :]).norm(dim=-1) < 1e-2
    )
    views = b.view_mask & not_missed
    assert views.sum() > 150
    assert float(swapped[views].float().mean()) == pytest.approx(0.2, abs=0.08)
    missed = b.confidences[b.view_mask] < 0.5
    assert float(missed.float().mean()) == pytest.approx(0.1, abs=0.03)


def test_occluded_joints_are_weaker():
    em = dataclasses.replace(ZERO, amplitude=(0.8, 0.0))
    sim = EvidenceSimulator("01_01", max_views=4, error_model=em, h36m_share=1.0, spread_scale_range=(1, 1))
    b = sim.batch(8, seed=5)
    hidden = occluded(b.joints.double(), b.proj.double(), b.view_mask, em.occlusion_margin_mm)
    direct = torch.zeros(17, dtype=torch.bool)
    direct[torch.tensor(DIRECT_JOINTS)] = True
    amp = b.evidence.amax((-2, -1))
    h, v = hidden & direct, ~hidden & direct & b.view_mask[..., None]
    assert h.sum() > 5 and v.sum() > 50
    # Peaks read on the grid lose up to ~20 %; occlusion halves them.
    assert float(amp[h].mean()) < 0.6 * float(amp[v].mean())
    assert float(b.confidences[hidden].mean()) < 0.6 * float(
        b.confidences[~hidden & b.view_mask[..., None]].mean()
    )
