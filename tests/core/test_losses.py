"""Tests of the training losses (lt_core.losses)."""

import math

import pytest
import torch

from lt_core.losses import (
    CE_EPS,
    gaussian_heatmaps,
    heatmap_mse_loss,
    keypoints_2d_loss,
    l1_loss,
    pelvis_relative,
    relative_where,
    soft_mse_loss,
    volumetric_ce_loss,
    volumetric_loss,
)
from lt_core.skeleton import NUM_JOINTS, PELVIS


def poses(batch=2, joints=NUM_JOINTS, dtype=torch.float64):
    return torch.randn(batch, joints, 3, dtype=dtype) * 300.0


def reference_soft_mse(pred, target, valid, threshold=400.0, scale=0.1):
    """Entry-by-entry restatement of the published normalisation, for comparison."""
    total, count = 0.0, 0.0
    for b in range(pred.shape[0]):
        for j in range(pred.shape[1]):
            w = float(valid[b, j])
            count += w
            for c in range(3):
                e = (float(pred[b, j, c] - target[b, j, c]) * scale) ** 2
                if e > threshold:
                    e = e**0.1 * threshold**0.9
                total += w * e
    return total / (3 * max(count, 1.0))


def test_soft_mse_matches_entrywise_reference():
    pred, target = poses(3), poses(3)  # errors of hundreds of mm: many entries above 20 cm
    valid = torch.rand(3, NUM_JOINTS) > 0.3
    got = soft_mse_loss(pred, target, valid)
    assert got.item() == pytest.approx(reference_soft_mse(pred, target, valid), rel=1e-12)


def test_soft_mse_below_threshold_is_mse_in_cm():
    target = poses(1)
    pred = target + 50.0  # 5 cm per coordinate -> 25 cm^2 < 400
    assert soft_mse_loss(pred, target).item() == pytest.approx(25.0)
    # With scale 1 the same error is 2500 mm^2, above a 400 threshold.
    big = soft_mse_loss(pred, target, scale=1.0).item()
    assert big == pytest.approx(2500.0**0.1 * 400.0**0.9)


def test_soft_mse_single_outlier_value_and_continuity():
    target = torch.zeros(1, 2, 3, dtype=torch.float64)
    pred = target.clone()
    pred[0, 0, 0] = 1000.0  # 100 cm -> 10000 cm^2
    expected = 10000.0**0.1 * 400.0**0.9 / 6.0
    assert soft_mse_loss(pred, target).item() == pytest.approx(expected)
    below, above = target.clone(), target.clone()
    below[0, 0, 0] = 200.0 - 1e-6
    above[0, 0, 0] = 200.0 + 1e-6
    assert soft_mse_loss(below, target).item() == pytest.approx(soft_mse_loss(above, target).item(), rel=1e-6)


def test_soft_mse_gradients_finite_and_correct():
    target = poses(2)
    pred = target.clone()
    pred[0, :5] += 1000.0  # above threshold
    pred[1, :5] += 10.0  # below threshold; the rest has exactly zero error
    pred.requires_grad_(True)
    soft_mse_loss(pred, target).backward()
    assert torch.isfinite(pred.grad).all()
    assert (pred.grad[:, 5:] == 0).all()
    check = pred.detach().clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda p: soft_mse_loss(p, target), (check,))


def test_outliers_pull_much_less_than_inliers():
    target = torch.zeros(1, 1, 3, dtype=torch.float64)
    grads = []
    for err in (100.0, 10000.0):  # 10 cm vs 10 m
        pred = torch.full((1, 1, 3), err, dtype=torch.float64, requires_grad=True)
        soft_mse_loss(pred, target).backward()
        grads.append(pred.grad.abs().max().item())
    assert grads[1] < grads[0]


def test_validity_normalisation_and_shapes():
    pred, target = poses(2), poses(2)
    valid = torch.zeros(2, NUM_JOINTS, dtype=torch.bool)
    valid[0, :4] = True
    full = l1_loss(pred[:1, :4], target[:1, :4])
    assert l1_loss(pred, target, valid).item() == pytest.approx(full.item())
    assert l1_loss(pred, target, valid[..., None]).item() == pytest.approx(full.item())
    assert l1_loss(pred, target, valid.double()).item() == pytest.approx(full.item())
    # Invalid joints may hold anything, NaN included (missing ground truth), without changing
    # the loss or poisoning the gradient.
    garbage = pred.clone()
    garbage[~valid] = 1e9
    nan_target = target.clone()
    nan_target[~valid] = float("nan")
    expected = soft_mse_loss(pred, target, valid).item()
    assert soft_mse_loss(garbage, target, valid).item() == pytest.approx(expected)
    leaf = pred.clone().requires_grad_(True)
    loss = soft_mse_loss(leaf, nan_target, valid) + l1_loss(leaf, nan_target, valid, relative=True)
    assert math.isfinite(loss.item())
    loss.backward()
    assert torch.isfinite(leaf.grad).all() and (leaf.grad[~valid] == 0).all()
    p = torch.rand(2, NUM_JOINTS, dtype=torch.float64)
    p[~valid] = float("nan")
    assert math.isfinite(volumetric_ce_loss(p, valid).item())


def test_no_valid_joint_gives_zero_not_nan():
    pred = poses(2).requires_grad_(True)
    valid = torch.zeros(2, NUM_JOINTS)
    loss = soft_mse_loss(pred, poses(2), valid) + l1_loss(pred, poses(2), valid)
    assert loss.item() == 0.0
    loss.backward()
    assert (pred.grad == 0).all()
    assert volumetric_ce_loss(torch.rand(2, NUM_JOINTS), valid).item() == 0.0


def test_l1_value_and_scale():
    target = torch.zeros(2, 3, 3)
    pred = torch.tensor([1.0, -2.0, 3.0]).expand(2, 3, 3)
    assert l1_loss(pred, target).item() == pytest.approx(2.0)
    assert l1_loss(pred, target, scale=0.1).item() == pytest.approx(0.2)


def test_ce_value_and_mask():
    p = torch.tensor([[1.0, 0.5, 0.0], [0.25, 1.0, 1.0]])
    valid = torch.tensor([[True, True, True], [True, False, False]])
    expected = -sum(math.log(x + CE_EPS) for x in (1.0, 0.5, 0.0, 0.25)) / 4
    assert volumetric_ce_loss(p, valid).item() == pytest.approx(expected, rel=1e-6)
    assert math.isfinite(volumetric_ce_loss(torch.zeros(1, 2)).item())


def test_volumetric_loss_is_l1_plus_beta_ce():
    pred, target = poses(2), poses(2)
    p = torch.rand(2, NUM_JOINTS, dtype=torch.float64)
    valid = torch.rand(2, NUM_JOINTS) > 0.2
    expected = l1_loss(pred, target, valid) + 0.01 * volumetric_ce_loss(p, valid)
    assert volumetric_loss(pred, target, valid, p).item() == pytest.approx(expected.item())
    assert volumetric_loss(pred, target, valid, p, beta=0).item() == pytest.approx(
        l1_loss(pred, target, valid).item()
    )
    p.requires_grad_(True)
    volumetric_loss(pred, target, valid, p).backward()
    assert (p.grad[~valid] == 0).all() and (p.grad[valid] < 0).all()


def test_pelvis_relative():
    x = poses(3)
    rel = pelvis_relative(x)
    assert (rel[:, PELVIS] == 0).all()
    assert torch.allclose(rel + x[:, PELVIS : PELVIS + 1], x)
    assert pelvis_relative(x[0]).shape == (NUM_JOINTS, 3)


def test_relative_flag_ignores_global_translation():
    pred, target = poses(2), poses(2)
    shifted = pred + torch.tensor([500.0, -200.0, 80.0], dtype=pred.dtype)
    for loss in (soft_mse_loss, l1_loss):
        assert loss(shifted, target, relative=True).item() == pytest.approx(
            loss(pred, target, relative=True).item()
        )
        assert loss(shifted, target).item() != pytest.approx(loss(pred, target).item())


def test_relative_mask_selects_single_view_samples():
    pred, target = poses(2), poses(2)
    num_views = torch.tensor([1, 4])
    shift = torch.zeros_like(pred)
    shift[0] += 300.0  # moves only the single-view sample: the loss must not change
    a = l1_loss(pred, target, relative=num_views == 1)
    assert l1_loss(pred + shift, target, relative=num_views == 1).item() == pytest.approx(a.item())
    shift2 = torch.zeros_like(pred)
    shift2[1] += 300.0  # the multi-view sample stays absolute
    assert l1_loss(pred + shift2, target, relative=num_views == 1).item() != pytest.approx(a.item())


def test_relative_needs_a_valid_pelvis():
    pred, target = poses(1), poses(1)
    valid = torch.ones(1, NUM_JOINTS, dtype=torch.bool)
    valid[0, PELVIS] = False
    _, _, w = relative_where(pred, target, valid, True)
    assert (w == 0).all()
    _, _, w = relative_where(pred, target, valid, False)
    assert w.sum() == NUM_JOINTS - 1


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_dtype_is_kept(dtype):
    pred, target = poses(2, dtype=dtype), poses(2, dtype=dtype)
    p = torch.rand(2, NUM_JOINTS, dtype=dtype)
    for value in (soft_mse_loss(pred, target), l1_loss(pred, target), volumetric_loss(pred, target, None, p)):
        assert value.dtype == dtype and value.ndim == 0


def test_bad_input_raises():
    pred = poses(2)
    with pytest.raises(ValueError, match="pred"):
        soft_mse_loss(pred[..., :2], pred[..., :2])
    with pytest.raises(ValueError, match="target"):
        l1_loss(pred, pred[:1])
    with pytest.raises(ValueError, match="valid"):
        l1_loss(pred, pred, torch.ones(2, 3))
    with pytest.raises(ValueError, match="threshold"):
        soft_mse_loss(pred, pred, threshold=0.0)
    with pytest.raises(ValueError, match="scale"):
        l1_loss(pred, pred, scale=float("nan"))
    with pytest.raises(ValueError, match="beta"):
        volumetric_loss(pred, pred, None, torch.rand(2, NUM_JOINTS), beta=-1)
    with pytest.raises(ValueError, match="probabilities_at_gt"):
        volumetric_loss(pred, pred, None, torch.rand(2, 3))
    with pytest.raises(ValueError, match="probabilities_at_gt"):
        volumetric_ce_loss(torch.rand(2))
    with pytest.raises(ValueError, match="relative"):
        l1_loss(pred, pred, relative=torch.ones(3, dtype=torch.bool))
    with pytest.raises(ValueError, match="pelvis_index"):
        pelvis_relative(pred, 40)
    with pytest.raises(ValueError, match="torch"):
        l1_loss(pred.numpy(), pred.numpy())


def test_keypoints_2d_loss_value_mask_and_nan_safety():
    pred = torch.zeros(1, 2, 3, 2, dtype=torch.float64, requires_grad=True)
    target = torch.tensor(
        [[[[3.0, 4.0], [1.0, -1.0], [float("nan"), 0.0]], [[10.0, 0.0], [0.0, 0.0], [0.0, 0.0]]]],
        dtype=torch.float64,
    )
    weights = torch.tensor([[[True, True, False], [False, True, True]]])
    loss = keypoints_2d_loss(pred, target, weights)
    # |3|+|4| + |1|+|-1| + 0 + 0 over 2 x 4 counted pairs; the NaN target and the 10 px miss are not counted
    assert loss.item() == pytest.approx(9.0 / 8.0)
    loss.backward()
    assert torch.isfinite(pred.grad).all() and pred.grad[0, 1, 0].abs().sum() == 0
    assert keypoints_2d_loss(pred, target, weights, scale=0.5).item() == pytest.approx(9.0 / 16.0)
    nothing = keypoints_2d_loss(pred, target, torch.zeros(1, 2, 3, dtype=torch.bool))
    assert nothing.item() == 0.0
    with pytest.raises(ValueError, match="weights must have shape"):
        keypoints_2d_loss(pred, target, weights[:, :1])


def test_gaussian_heatmaps_peak_where_asked():
    coords = torch.tensor([[3.0, 5.0], [0.5, 0.0]], dtype=torch.float64)
    maps = gaussian_heatmaps(coords, (8, 6), sigma=1.0)
    assert maps.shape == (2, 8, 6)
    assert maps[0, 5, 3] == 1.0 and maps[0].argmax() == 5 * 6 + 3  # (x=3, y=5): row 5, column 3
    assert maps[1, 0, 0] == pytest.approx(math.exp(-0.125)) and maps[1, 0, 1] == pytest.approx(
        math.exp(-0.125)
    )


def test_heatmap_mse_loss_zero_at_target_and_masked():
    coords = torch.tensor([[[[2.0, 3.0], [float("nan"), 1.0]]]], dtype=torch.float64)  # (1, 1, 2, 2)
    weights = torch.tensor([[[True, False]]])
    perfect = torch.zeros(1, 1, 2, 6, 6, dtype=torch.float64)
    perfect[0, 0, 0] = gaussian_heatmaps(coords[0, 0, 0], (6, 6), 1.5)
    assert heatmap_mse_loss(perfect, coords, weights).item() == pytest.approx(0.0, abs=1e-12)
    flat = torch.zeros_like(perfect, requires_grad=True)
    loss = heatmap_mse_loss(flat, coords, weights)
    assert loss.item() == pytest.approx(float((perfect[0, 0, 0] ** 2).sum()))
    loss.backward()
    assert torch.isfinite(flat.grad).all() and flat.grad[0, 0, 1].abs().sum() == 0  # the masked joint
    with pytest.raises(ValueError, match="coords must have shape"):
        heatmap_mse_loss(flat, coords[..., :1], weights)
