"""Tests of lt_core.geometry.triangulation (DLT, reprojection errors, RANSAC)."""

import math

import cv2
import numpy as np
import pytest
import torch

from lt_core.geometry import (
    reprojection_errors,
    triangulate_dlt,
    triangulate_ransac,
)
from lt_core.geometry.triangulation import _adjugate4


def look_at(center, target, up=(0.0, 0.0, 1.0)):
    """World-to-camera rotation of a camera at ``center`` looking at ``target`` (x right, y down)."""
    z = np.asarray(target, float) - center
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z])


def make_rig(
    num_views, rng, radius=4500.0, focal=1100.0, spread=2 * math.pi, height=(1000.0, 2000.0), target=900.0
):
    """(V, 3, 4) float64 Human3.6M-like projection matrices (mm) of cameras around the origin.

    Cameras sit at random angles within ``spread`` (radians) on a circle, looking at a point near
    (0, 0, target).
    """
    mats = []
    angles = rng.uniform(0, spread, num_views)
    for a in angles:
        c = np.array([radius * math.cos(a), radius * math.sin(a), rng.uniform(*height)])
        r = look_at(c, np.array([0.0, 0.0, target]) + rng.normal(0, target / 9, 3))
        fx, cx, cy = focal * rng.uniform(0.9, 1.1), 500 + rng.normal(0, 10), 500 + rng.normal(0, 10)
        k = np.array([[fx, 0, cx], [0, focal, cy], [0, 0, 1]])
        mats.append(k @ np.concatenate([r, (-r @ c)[:, None]], 1))
    return torch.from_numpy(np.stack(mats))


def make_points(shape, rng):
    return torch.from_numpy(rng.normal(0, 400, shape + (3,)) + np.array([0.0, 0.0, 900.0]))


def project(proj, points):
    """proj (..., V, 3, 4), points (..., 3) -> (..., V, 2)."""
    h = (
        proj @ torch.cat([points, torch.ones_like(points[..., :1])], -1).unsqueeze(-2).unsqueeze(-1)
    ).squeeze(-1)
    return h[..., :2] / h[..., 2:]


# ----------------------------------------------------------------------------------------------
# DLT


def test_adjugate_identity():
    a = torch.randn(4, 4, 50, dtype=torch.float64)
    a = a + a.transpose(0, 1)  # the solver's matrices are symmetric
    adj = _adjugate4(a)
    prod = torch.einsum("ijn,jkn->nik", adj, a)
    det = torch.linalg.det(a.permute(2, 0, 1))
    assert torch.allclose(prod, det.view(-1, 1, 1) * torch.eye(4, dtype=a.dtype), atol=1e-10)


@pytest.mark.parametrize("solver", ["eig", "svd"])
def test_matches_opencv_two_views(rng, solver):
    for _ in range(5):
        proj = make_rig(2, rng)
        pts = make_points((50,), rng)
        obs = project(proj, pts) + torch.from_numpy(rng.normal(0, 3, (50, 2, 2)))
        ref = cv2.triangulatePoints(
            proj[0].numpy(), proj[1].numpy(), obs[:, 0].T.numpy().copy(), obs[:, 1].T.numpy().copy()
        )
        ref = torch.from_numpy((ref[:3] / ref[3]).T)
        out = triangulate_dlt(obs, proj, solver=solver)
        assert out.valid.all()
        assert (out.points - ref).norm(dim=-1).max() < 1e-6
        # The noise moved the points: agreement is not trivial agreement with the ground truth.
        assert (out.points - pts).norm(dim=-1).max() > 1.0


@pytest.mark.parametrize("dtype,tol_mm", [(torch.float64, 1e-6), (torch.float32, 2e-2)])
@pytest.mark.parametrize("num_views", [2, 3, 4, 5, 8])
def test_exact_recovery_batched(rng, dtype, tol_mm, num_views):
    b, j = 3, 17
    proj = torch.stack([make_rig(num_views, rng) for _ in range(b)]).unsqueeze(1)  # (B, 1, V, 3, 4)
    pts = make_points((b, j), rng)
    obs = project(proj, pts)  # (B, J, V, 2)
    out = triangulate_dlt(obs.to(dtype), proj.to(dtype))
    assert out.points.shape == (b, j, 3) and out.points.dtype == dtype
    assert out.valid.shape == (b, j) and out.valid.all()
    assert (out.points.double() - pts).norm(dim=-1).max() < tol_mm


def test_float32_accuracy_and_compute_dtype(rng):
    proj = make_rig(4, rng)
    pts = make_points((500,), rng)
    obs = project(proj, pts) + torch.from_numpy(rng.normal(0, 2, (500, 4, 2)))
    ref = triangulate_dlt(obs, proj).points  # float64
    out32 = triangulate_dlt(obs.float(), proj.float())
    out64 = triangulate_dlt(obs.float(), proj.float(), compute_dtype=torch.float64)
    assert out64.points.dtype == torch.float32
    assert (out32.points.double() - ref).norm(dim=-1).max() < 0.05
    assert (out64.points.double() - ref).norm(dim=-1).max() < 1e-3


def test_eig_matches_svd_on_hard_systems(rng):
    # Narrow baselines and large noise make lambda_4 / lambda_3 approach 1 (slow inverse
    # iteration: the squaring branch of the solver).
    proj = make_rig(3, rng, spread=0.15)
    pts = make_points((400,), rng)
    obs = project(proj, pts) + torch.from_numpy(rng.normal(0, 25, (400, 3, 2)))
    eig = triangulate_dlt(obs, proj, solver="eig")
    svd = triangulate_dlt(obs, proj, solver="svd")
    both = eig.valid & svd.valid
    assert both.float().mean() > 0.95
    scale = svd.points[both].norm(dim=-1)
    assert ((eig.points[both] - svd.points[both]).norm(dim=-1) / scale).max() < 1e-8


def test_weights_reject_corrupted_view(rng):
    proj = make_rig(4, rng)
    pts = make_points((30,), rng)
    obs = project(proj, pts)
    obs[:, 2] += torch.tensor([80.0, -60.0], dtype=obs.dtype)
    uniform = triangulate_dlt(obs, proj, torch.ones(30, 4, dtype=obs.dtype))
    weights = torch.ones(30, 4, dtype=obs.dtype)
    weights[:, 2] = 1e-6
    weighted = triangulate_dlt(obs, proj, weights)
    assert (uniform.points - pts).norm(dim=-1).min() > 10.0
    assert (weighted.points - pts).norm(dim=-1).max() < 0.05


def test_weights_are_row_multipliers(rng):
    # Scaling a view's weight by s is the same as scaling its two rows by s: with w = 2 for every
    # view the solution does not change, with one view doubled it does (noisy data).
    proj = make_rig(3, rng)
    pts = make_points((20,), rng)
    obs = project(proj, pts) + torch.from_numpy(rng.normal(0, 5, (20, 3, 2)))
    base = triangulate_dlt(obs, proj).points
    assert torch.allclose(
        triangulate_dlt(obs, proj, torch.full((20, 3), 2.0, dtype=obs.dtype)).points, base, atol=1e-8
    )
    w = torch.tensor([1.0, 3.0, 1.0], dtype=obs.dtype)
    other = triangulate_dlt(obs, proj, w).points
    assert (other - base).norm(dim=-1).max() > 0.1
    # Reference: SVD of the explicitly weighted matrix.
    rows = torch.cat([obs[..., :1] * proj[:, 2] - proj[:, 0], obs[..., 1:] * proj[:, 2] - proj[:, 1]], -1)
    rows = (rows.view(20, 3, 2, 4) * w.view(1, 3, 1, 1)).reshape(20, 6, 4)
    y = torch.linalg.svd(rows).Vh[:, -1]
    assert torch.allclose(other, y[:, :3] / y[:, 3:], atol=1e-7)


def test_view_mask_ignores_nan_views(rng):
    proj = make_rig(5, rng)
    pts = make_points((10,), rng)
    obs = project(proj, pts) + torch.from_numpy(rng.normal(0, 2, (10, 5, 2)))
    mask = torch.tensor([True, True, False, True, False])
    ref = triangulate_dlt(obs[:, mask], proj[mask])
    bad = obs.clone()
    bad[:, ~mask] = float("nan")
    proj_bad = proj.clone()
    proj_bad[4] = float("inf")
    out = triangulate_dlt(bad, proj_bad, view_mask=mask.expand(10, 5))
    assert out.valid.all()
    assert torch.allclose(out.points, ref.points, atol=1e-8)
    # Zero weights act like the mask; NaN points without a mask make a view unusable too.
    w = mask.to(obs.dtype).expand(10, 5)
    assert torch.allclose(triangulate_dlt(obs, proj, w).points, ref.points, atol=1e-8)
    assert torch.allclose(triangulate_dlt(bad, proj_bad).points, ref.points, atol=1e-8)


def test_invalid_with_fewer_than_two_views(rng):
    proj = make_rig(3, rng)
    pts = make_points((4,), rng)
    obs = project(proj, pts)
    mask = torch.tensor(
        [[True, True, True], [True, False, False], [False, False, False], [False, True, True]]
    )
    out = triangulate_dlt(obs, proj, view_mask=mask)
    assert out.valid.tolist() == [True, False, False, True]
    assert torch.isnan(out.points[1:3]).all() and torch.isfinite(out.points[[0, 3]]).all()
    one = triangulate_dlt(obs[:, :1], proj[:1])
    assert not one.valid.any() and torch.isnan(one.points).all()
    w = torch.tensor([[1.0, 0.0, 0.0]], dtype=obs.dtype)
    assert not triangulate_dlt(obs[:1], proj, w).valid.any()


def test_invalid_when_degenerate(rng):
    pts = make_points((6,), rng)
    # Two cameras with the same centre: every point on a ray fits, the system has rank 2.
    c = np.array([4000.0, 0.0, 1500.0])
    k = np.array([[1000.0, 0, 500], [0, 1000.0, 500], [0, 0, 1]])
    mats = []
    for target in ([0.0, 0.0, 900.0], [0.0, 300.0, 1000.0]):
        r = look_at(c, np.array(target))
        mats.append(k @ np.concatenate([r, (-r @ c)[:, None]], 1))
    same_centre = torch.from_numpy(np.stack(mats))
    out = triangulate_dlt(project(same_centre, pts), same_centre)
    assert not out.valid.any() and torch.isnan(out.points).all()
    # Parallel rays (identical orientation, same pixel in both views): the point is at infinity.
    r = look_at(c, np.array([0.0, 0.0, 1500.0]))
    c2 = c + np.array([0.0, 500.0, 0.0])
    parallel = torch.from_numpy(np.stack([k @ np.concatenate([r, (-r @ cc)[:, None]], 1) for cc in (c, c2)]))
    obs = torch.full((6, 2, 2), 400.0, dtype=torch.float64)
    out = triangulate_dlt(obs, parallel)
    assert not out.valid.any() and torch.isnan(out.points).all()
    # All-zero projection matrices.
    assert not triangulate_dlt(obs, torch.zeros(2, 3, 4, dtype=torch.float64)).valid.any()


@pytest.mark.parametrize("solver", ["eig", "svd"])
def test_gradcheck(rng, solver):
    # Metres and a moderate focal length keep finite differences well scaled.
    proj = make_rig(3, rng, radius=4.0, focal=300.0, height=(1.0, 2.0), target=0.9)
    pts = torch.from_numpy(rng.normal(0, 0.3, (2, 3)) + np.array([0, 0, 0.9]))
    obs = project(proj, pts) + torch.from_numpy(rng.normal(0, 2, (2, 3, 2)))
    weights = torch.from_numpy(rng.uniform(0.5, 1.5, (2, 3)))

    def fn(o, w, p):
        return triangulate_dlt(o, p, w, solver=solver).points

    inputs = (obs.clone().requires_grad_(), weights.clone().requires_grad_(), proj.clone().requires_grad_())
    assert torch.autograd.gradcheck(fn, inputs, eps=1e-6, atol=1e-6, rtol=1e-4)


def test_gradients_finite_in_mixed_batch(rng):
    proj = make_rig(3, rng)
    pts = make_points((4,), rng)
    obs = project(proj, pts) + torch.from_numpy(rng.normal(0, 2, (4, 3, 2)))
    obs[2, 1] = float("nan")  # view unusable ...
    mask = torch.tensor([[True, True, True], [True, False, False], [True, False, True], [True, True, True]])
    # ... entry 2 still has two views; entry 3 is degenerate (all three rays identical pixels of
    # a single camera repeated).
    proj_b = proj.expand(4, 3, 3, 4).clone()
    proj_b[3] = proj[0]
    obs[3] = obs[3, :1]
    x = obs.clone().requires_grad_()
    w = torch.ones(4, 3, dtype=torch.float64, requires_grad=True)
    p = proj_b.clone().requires_grad_()
    out = triangulate_dlt(x, p, w, view_mask=mask)
    assert out.valid.tolist() == [True, False, True, False]
    loss = torch.where(out.valid.unsqueeze(-1), out.points, torch.zeros_like(out.points)).sum()
    loss.backward()
    for g in (x.grad, w.grad, p.grad):
        assert torch.isfinite(g).all()
    assert x.grad[[1, 3]].abs().max() == 0 and x.grad[2, 1].abs().max() == 0
    # The valid entries get exactly the gradients they get alone.
    x0 = obs[:1].clone().requires_grad_()
    triangulate_dlt(x0, proj_b[:1]).points.sum().backward()
    assert torch.allclose(x.grad[:1], x0.grad, atol=1e-10)


def test_bad_shapes():
    p = torch.zeros(3, 3, 4)
    with pytest.raises(ValueError, match="points_2d"):
        triangulate_dlt(torch.zeros(3, 3), p)
    with pytest.raises(ValueError, match="proj"):
        triangulate_dlt(torch.zeros(3, 2), torch.zeros(3, 4, 4))
    with pytest.raises(ValueError, match="broadcast"):
        triangulate_dlt(torch.zeros(5, 3, 2), torch.zeros(4, 3, 3, 4))
    with pytest.raises(ValueError, match="broadcast"):
        triangulate_dlt(torch.zeros(3, 2), p, torch.ones(4))
    with pytest.raises(ValueError, match="view_mask"):
        triangulate_dlt(torch.zeros(3, 2), p, view_mask=torch.ones(3))
    with pytest.raises(ValueError, match="solver"):
        triangulate_dlt(torch.zeros(3, 2), p, solver="qr")


# ----------------------------------------------------------------------------------------------
# Reprojection errors and RANSAC


def test_reprojection_errors_by_hand():
    k = torch.tensor([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]], dtype=torch.float64)
    p0 = k @ torch.cat([torch.eye(3, dtype=torch.float64), torch.zeros(3, 1, dtype=torch.float64)], 1)
    p1 = k @ torch.cat(
        [torch.eye(3, dtype=torch.float64), torch.tensor([[-200.0], [0], [0]], dtype=torch.float64)], 1
    )
    proj = torch.stack([p0, p1])
    point = torch.tensor([100.0, -50.0, 1000.0], dtype=torch.float64)
    # View 0 sees (370, 215), view 1 sees (270, 215).
    obs = torch.tensor([[373.0, 211.0], [270.0, 215.0]], dtype=torch.float64)
    err = reprojection_errors(point, obs, proj)
    assert torch.allclose(err, torch.tensor([5.0, 0.0], dtype=torch.float64))
    batched = reprojection_errors(point.expand(7, 3), obs.expand(7, 2, 2), proj)
    assert batched.shape == (7, 2) and torch.allclose(batched, err.expand(7, 2))


def huber_cost(points, obs, proj, mask, delta):
    e = reprojection_errors(points, obs, proj)
    h = torch.where(e <= delta, 0.5 * e**2, delta * (e - 0.5 * delta))
    return torch.where(mask, h, torch.zeros_like(h)).sum(-1)


def test_ransac_rejects_outlier_views(rng):
    j = 40
    proj = make_rig(6, rng)
    pts = make_points((j,), rng)
    obs = project(proj, pts) + torch.from_numpy(rng.normal(0, 1.0, (j, 6, 2)))
    bad = torch.zeros(j, 6, dtype=torch.bool)
    for i in range(j):
        bad[i, rng.choice(6, 2, replace=False)] = True
    obs[bad] += torch.from_numpy(
        rng.uniform(150, 300, (int(bad.sum()), 2)) * rng.choice([-1, 1], (int(bad.sum()), 2))
    )
    plain = triangulate_dlt(obs, proj)
    assert (plain.points - pts).norm(dim=-1).median() > 50.0
    out = triangulate_ransac(obs, proj)
    assert out.valid.all()
    assert torch.equal(out.inliers, ~bad)
    err = (out.points - pts).norm(dim=-1)
    oracle = (triangulate_dlt(obs, proj, view_mask=~bad).points - pts).norm(dim=-1)
    # 1 px of noise is ~4 mm at 4.5 m: as good as the DLT that knows the outliers.
    assert err.max() < 15.0 and err.mean() < 1.2 * oracle.mean()
    # The robust refinement does not increase the Huber cost of the inlier DLT it starts from.
    init = triangulate_dlt(obs, proj, view_mask=out.inliers).points
    cost = lambda x: huber_cost(x, obs, proj, out.inliers, 5.0)  # noqa: E731
    assert (cost(out.points) <= cost(init) + 1e-9).all()
    # Batched like the DLT: a (2, J) batch gives the same per-entry answer.
    twice = triangulate_ransac(obs.expand(2, j, 6, 2), proj)
    assert twice.points.shape == (2, j, 3) and torch.allclose(twice.points[1], out.points, atol=1e-9)


def test_ransac_sampled_hypotheses_and_mask(rng):
    j = 20
    proj = make_rig(6, rng)
    pts = make_points((j,), rng)
    obs = project(proj, pts) + torch.from_numpy(rng.normal(0, 0.5, (j, 6, 2)))
    obs[:, 5] += 250.0
    mask = torch.ones(j, 6, dtype=torch.bool)
    mask[:, 0] = False
    obs[:, 0] = float("nan")
    proj_nan = proj.clone()
    proj_nan[0] = float("nan")
    gen = torch.Generator().manual_seed(3)
    out = triangulate_ransac(obs, proj_nan, view_mask=mask, max_hypotheses=6, generator=gen)
    assert out.valid.all()
    assert not out.inliers[:, 0].any() and not out.inliers[:, 5].any() and out.inliers[:, 1:5].all()
    assert (out.points - pts).norm(dim=-1).max() < 8.0
    # float32 in, float32 out, same answer.
    gen = torch.Generator().manual_seed(3)
    out32 = triangulate_ransac(obs.float(), proj_nan.float(), view_mask=mask, max_hypotheses=6, generator=gen)
    assert out32.points.dtype == torch.float32 and torch.equal(out32.inliers, out.inliers)
    assert (out32.points.double() - out.points).norm(dim=-1).max() < 0.1
    # Too few usable views: invalid.
    lonely = triangulate_ransac(obs[:, :2], proj[:2], view_mask=mask[:, :2])
    assert not lonely.valid.any() and torch.isnan(lonely.points).all() and not lonely.inliers.any()


def test_ransac_tie_break_by_reprojection_error(rng):
    # Views 0, 1 agree on a wrong point (noisily), views 2, 3 on the true point (exactly): both
    # pairs have two inliers; the smaller total error must win although pair (0, 1) comes first.
    j = 10
    proj = make_rig(4, rng)
    pts = make_points((j,), rng)
    wrong = pts + torch.tensor([400.0, -300.0, 200.0], dtype=pts.dtype)
    obs = project(proj, pts)
    obs[:, :2] = project(proj[:2], wrong) + torch.from_numpy(rng.normal(0, 2.0, (j, 2, 2)))
    out = triangulate_ransac(obs, proj)
    assert out.valid.all()
    assert out.inliers.tolist() == [[False, False, True, True]] * j
    assert (out.points - pts).norm(dim=-1).max() < 1e-3


def test_ransac_refinement_minimises_huber_cost(rng):
    j = 30
    proj = make_rig(5, rng)
    pts = make_points((j,), rng)
    # Heavy-tailed noise: the algebraic (DLT) optimum is not the Huber optimum.
    noise = rng.standard_t(2, (j, 5, 2)) * 3.0
    obs = project(proj, pts) + torch.from_numpy(np.clip(noise, -12, 12))
    out = triangulate_ransac(obs, proj, inlier_threshold_px=40.0, huber_delta_px=3.0, refine_iterations=20)
    assert out.inliers.all()
    init = triangulate_dlt(obs, proj).points

    def cost_and_grad(x):
        x = x.clone().requires_grad_()
        c = huber_cost(x, obs, proj, out.inliers, 3.0)
        (g,) = torch.autograd.grad(c.sum(), x)
        return c.detach(), g.norm(dim=-1)

    c_ref, g_ref = cost_and_grad(out.points)
    c_init, g_init = cost_and_grad(init)
    assert (c_ref <= c_init + 1e-9).all() and c_ref.sum() < 0.99 * c_init.sum()
    # A stationary point of the Huber cost.
    assert (g_ref < 1e-4 * g_init).all()


def test_ransac_requires_points_in_front(rng):
    # View 4 looks away from the scene, yet its observation is the (mirrored) projection of the
    # true point: algebraically consistent, geometrically impossible.
    proj = make_rig(4, rng)
    c = np.array([0.0, 0.0, 900.0]) + np.array([0.0, -6000.0, 0.0])
    r = look_at(c, c + np.array([0.0, -1000.0, 0.0]))
    k = np.array([[1100.0, 0, 500], [0, 1100.0, 500], [0, 0, 1]])
    away = torch.from_numpy(k @ np.concatenate([r, (-r @ c)[:, None]], 1))
    proj = torch.cat([proj, away[None]])
    pts = make_points((8,), rng) * 0.3 + torch.tensor([0.0, 0.0, 630.0], dtype=torch.float64)
    obs = project(proj, pts) + torch.from_numpy(rng.normal(0, 1.0, (8, 5, 2)))
    out = triangulate_ransac(obs, proj)
    assert out.valid.all()
    assert out.inliers[:, :4].all() and not out.inliers[:, 4].any()
