"""Tests of lt_core.geometry.soft_argmax."""

import pytest
import torch

from lt_core.geometry import cube_coordinates, soft_argmax_2d, soft_argmax_3d


def log_gaussian_2d(centres, h, w, sigma):
    """centres (..., 2) as (x, y) -> (..., h, w) log-densities of isotropic Gaussians."""
    ys = torch.arange(h, dtype=centres.dtype).view(h, 1)
    xs = torch.arange(w, dtype=centres.dtype).view(1, w)
    cx, cy = centres[..., 0, None, None], centres[..., 1, None, None]
    return -((xs - cx) ** 2 + (ys - cy) ** 2) / (2 * sigma**2)


@pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-6), (torch.float32, 1e-3)])
def test_2d_subpixel_on_gaussians(dtype, tol):
    g = torch.Generator().manual_seed(1)
    h, w = 40, 56  # non-square: catches swapped x / y
    centres = torch.stack(
        [torch.rand(2, 3, 5, generator=g) * (w - 24) + 12, torch.rand(2, 3, 5, generator=g) * (h - 24) + 12],
        -1,
    ).to(dtype)
    alpha = 100.0
    # Logits whose softmax at inverse temperature alpha is a sampled Gaussian (sigma 2 px): its
    # mean is the centre up to aliasing ~exp(-2 pi^2 sigma^2) and truncation, both negligible.
    heatmaps = log_gaussian_2d(centres, h, w, 2.0) / alpha
    out = soft_argmax_2d(heatmaps, inverse_temperature=alpha)
    assert out.shape == (2, 3, 5, 2) and out.dtype == dtype
    assert (out - centres).abs().max() < tol
    # Off-grid on purpose: rounding to the nearest pixel would be much worse.
    assert (centres - centres.round()).abs().max() > 0.3


def test_2d_paper_temperature_is_close_to_argmax():
    # Backbone-like heatmaps (Gaussian values in [0, 1]) with alpha = 100: the soft-argmax is
    # dominated by the pixels around the maximum.
    centres = torch.tensor([[17.3, 9.8], [40.0, 25.0]], dtype=torch.float64)
    heat = torch.exp(log_gaussian_2d(centres, 48, 64, 2.0))
    out = soft_argmax_2d(heat)
    assert (out - centres).norm(dim=-1).max() < 0.5
    # With alpha = 1 the softmax of [0, 1] values is nearly uniform: pulled to the map centre.
    flat = soft_argmax_2d(heat, inverse_temperature=1.0)
    assert (flat - torch.tensor([31.5, 23.5], dtype=torch.float64)).norm(dim=-1).max() < 5.0


def test_2d_stable_and_differentiable():
    heat = torch.zeros(1, 8, 9, dtype=torch.float64)
    heat[0, 3, 7] = 1e4  # exp(1e6) would overflow without the max subtraction
    out = soft_argmax_2d(heat)
    assert torch.allclose(out, torch.tensor([[7.0, 3.0]], dtype=torch.float64))
    x = torch.randn(2, 6, 7, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda t: soft_argmax_2d(t, 3.0), (x,))


def test_2d_bad_input():
    with pytest.raises(ValueError, match="heatmaps"):
        soft_argmax_2d(torch.zeros(5))
    with pytest.raises(ValueError, match="floating"):
        soft_argmax_2d(torch.zeros(3, 3, dtype=torch.long))


@pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-5), (torch.float32, 2e-2)])
def test_3d_subpixel_on_gaussians(dtype, tol):
    g = torch.Generator().manual_seed(2)
    b, j, d, side = 2, 4, 16, 1500.0
    centre = (torch.randn(b, 3, generator=g) * 300).to(dtype)
    coords = cube_coordinates(centre, side, d)  # (B, D, D, D, 3), 100 mm voxels
    # Off-grid targets at least 6 sigma from the cube faces (truncation ~exp(-18)).
    targets = centre.unsqueeze(1) + (torch.rand(b, j, 3, generator=g).to(dtype) - 0.5) * side * 0.2
    sigma = 100.0
    logits = -((coords.unsqueeze(1) - targets.view(b, j, 1, 1, 1, 3)) ** 2).sum(-1) / (2 * sigma**2)
    points, prob = soft_argmax_3d(logits, coords.unsqueeze(1))
    assert points.shape == (b, j, 3) and prob.shape == (b, j, d, d, d)
    assert torch.allclose(prob.sum((-3, -2, -1)), torch.ones(b, j, dtype=dtype))
    assert (points - targets).abs().max() < tol
    # The inverse temperature multiplies the logits.
    p2, _ = soft_argmax_3d(logits / 4, coords.unsqueeze(1), inverse_temperature=4.0)
    assert torch.allclose(p2, points, atol=tol)


def test_3d_matches_explicit_expectation():
    g = torch.Generator().manual_seed(3)
    vol = torch.randn(3, 2, 4, 5, 6, generator=g, dtype=torch.float64)
    coords = torch.randn(3, 1, 4, 5, 6, 3, generator=g, dtype=torch.float64)
    points, prob = soft_argmax_3d(vol, coords, inverse_temperature=2.0)
    ref_prob = torch.softmax(2.0 * vol.flatten(2), -1).view_as(vol)
    ref = (ref_prob.unsqueeze(-1) * coords).sum((2, 3, 4))
    assert torch.allclose(prob, ref_prob) and torch.allclose(points, ref)
    # Shared (unbatched) coordinates broadcast too.
    p_shared, _ = soft_argmax_3d(vol, coords[0, 0])
    ref_shared = (torch.softmax(vol.flatten(2), -1).view_as(vol).unsqueeze(-1) * coords[0, 0]).sum((2, 3, 4))
    assert torch.allclose(p_shared, ref_shared)


def test_3d_bad_input():
    with pytest.raises(ValueError, match="coords"):
        soft_argmax_3d(torch.zeros(1, 4, 4, 4), torch.zeros(1, 4, 4, 3, 3))
    with pytest.raises(ValueError, match="volumes"):
        soft_argmax_3d(torch.zeros(4, 4), torch.zeros(4, 4, 4, 3))
    with pytest.raises(ValueError, match="broadcast"):
        soft_argmax_3d(torch.zeros(2, 4, 4, 4), torch.zeros(3, 4, 4, 4, 3))
