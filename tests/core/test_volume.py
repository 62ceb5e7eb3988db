"""Tests of lt_core.geometry.volume (cube grids, unprojection, aggregation, nearest-voxel lookup)."""

import math

import numpy as np
import pytest
import torch

from lt_core.geometry import (
    aggregate_volumes,
    cube_coordinates,
    refine_in_joint_cubes,
    triangulate_dlt,
    unproject_features,
    volume_values_at,
)

H, W = 24, 32  # feature maps; non-square to catch swapped axes


def look_at(center, target, up=(0.0, 0.0, 1.0)):
    z = np.asarray(target, float) - center
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z])


def camera(center, target, focal=40.0):
    k = np.array([[focal, 0, W / 2 - 0.5], [0, focal, H / 2 - 0.5], [0, 0, 1]])
    r = look_at(np.asarray(center, float), target)
    t = -r @ np.asarray(center, float)
    return k, r, t, torch.from_numpy(k @ np.concatenate([r, t[:, None]], 1))


def back_project(k, r, t, u, v, depth):
    x_cam = np.linalg.solve(k, np.array([u, v, 1.0])) * depth
    return r.T @ (x_cam - t)


def random_rig(rng, views):
    mats = []
    for a in rng.uniform(0, 2 * math.pi, views):
        c = [3000 * math.cos(a), 3000 * math.sin(a), rng.uniform(800, 1600)]
        mats.append(camera(c, rng.normal(0, 100, 3) + [0, 0, 900])[3])
    return torch.stack(mats)


def bilinear_zero_padded(img, u, v):
    """Reference sampler (numpy): img (K, h, w), pixel-centre coordinates u, v (N,) -> (K, N)."""
    k, h, w = img.shape
    u0, v0 = np.floor(u).astype(int), np.floor(v).astype(int)
    out = np.zeros((k, u.size))
    for du in (0, 1):
        for dv in (0, 1):
            uu, vv = u0 + du, v0 + dv
            wt = (1 - np.abs(u - uu)) * (1 - np.abs(v - vv))
            ok = (uu >= 0) & (uu < w) & (vv >= 0) & (vv < h)
            out[:, ok] += wt[ok] * img[:, vv[ok], uu[ok]]
    return out


# ----------------------------------------------------------------------------------------------
# cube_coordinates


@pytest.mark.parametrize("d", [2, 5, 8])
def test_cube_centre_corner_spacing_order(d):
    centre = torch.tensor([[10.0, -20.0, 900.0], [0.0, 0.0, 0.0]], dtype=torch.float64)
    side = torch.tensor([2500.0, 10.0], dtype=torch.float64)
    c = cube_coordinates(centre, side, d)
    assert c.shape == (2, d, d, d, 3) and c.dtype == torch.float64
    assert torch.allclose(c.mean((1, 2, 3)), centre)
    assert torch.allclose(c[:, 0, 0, 0], centre - side[:, None] / 2)
    assert torch.allclose(c[:, -1, -1, -1], centre + side[:, None] / 2)
    step = side / (d - 1)
    # Index order [i, j, k] -> (x_i, y_j, z_k).
    eye = torch.eye(3, dtype=torch.float64)
    assert torch.allclose(c[:, 1, 0, 0] - c[:, 0, 0, 0], step[:, None] * eye[0])
    assert torch.allclose(c[:, 0, 1, 0] - c[:, 0, 0, 0], step[:, None] * eye[1])
    assert torch.allclose(c[:, 0, 0, 1] - c[:, 0, 0, 0], step[:, None] * eye[2])
    assert torch.allclose(c.diff(dim=1)[..., 0], step.view(2, 1, 1, 1).expand(2, d - 1, d, d))
    # A float side length means the same for every cube.
    assert torch.allclose(cube_coordinates(centre, 2500.0, d)[0], c[0])


def test_cube_rotation():
    centre = torch.tensor([[100.0, 200.0, 900.0], [0.0, 0.0, 0.0]], dtype=torch.float64)
    plain = cube_coordinates(centre, 1000.0, 4)
    rot = cube_coordinates(centre, 1000.0, 4, rotation=torch.tensor([0.7, math.pi / 2], dtype=torch.float64))
    assert torch.allclose(rot.mean((1, 2, 3)), centre)
    flat_p, flat_r = plain.reshape(2, -1, 1, 3), rot.reshape(2, -1, 1, 3)
    dist = lambda f: (f - f.transpose(1, 2)).norm(dim=-1)  # noqa: E731
    assert torch.allclose(dist(flat_p), dist(flat_r))
    assert torch.allclose(rot[..., 2], plain[..., 2])  # about the vertical (z) axis
    assert not torch.allclose(rot[0], plain[0], atol=1.0)
    # +90 degrees about z (right-handed) turns the x step into the y step.
    step_i = rot[1, 1, 0, 0] - rot[1, 0, 0, 0]
    assert torch.allclose(step_i, torch.tensor([0.0, 1000.0 / 3, 0.0], dtype=torch.float64))
    # vertical_axis = 1 (CMU Panoptic) keeps y instead.
    rot_y = cube_coordinates(
        centre, 1000.0, 4, rotation=torch.tensor([0.7, 0.3], dtype=torch.float64), vertical_axis=1
    )
    assert torch.allclose(rot_y[..., 1], plain[..., 1]) and not torch.allclose(rot_y[..., 2], plain[..., 2])


def test_cube_bad_input():
    with pytest.raises(ValueError, match="center"):
        cube_coordinates(torch.zeros(3), 1.0, 4)
    with pytest.raises(ValueError, match="num_voxels"):
        cube_coordinates(torch.zeros(1, 3), 1.0, 1)
    with pytest.raises(ValueError, match="side_length"):
        cube_coordinates(torch.zeros(2, 3), torch.ones(3), 4)
    with pytest.raises(ValueError, match="rotation"):
        cube_coordinates(torch.zeros(2, 3), 1.0, 4, rotation=torch.zeros(3))


# ----------------------------------------------------------------------------------------------
# unproject_features


def test_hot_pixel_lands_on_its_voxel():
    k, r, t, p = camera([3000.0, 500.0, 1500.0], [0.0, 0.0, 900.0])
    u0, v0 = 13, 9
    x = back_project(k, r, t, u0, v0, 3000.0)
    coords = cube_coordinates(torch.from_numpy(x)[None], 1000.0, 5)  # voxel [2, 2, 2] is x
    feats = torch.zeros(1, 1, 1, H, W, dtype=torch.float64)
    feats[0, 0, 0, v0, u0] = 1.0
    vol = unproject_features(feats, p[None, None], coords)
    assert vol.shape == (1, 1, 1, 5, 5, 5)
    assert vol[0, 0, 0, 2, 2, 2] == pytest.approx(1.0, abs=1e-9)
    # Every other voxel gets the bilinear weight of the hot pixel at its projection (0 when it
    # projects a pixel or more away); several lie near the ray through x.
    hom = torch.cat([coords.reshape(-1, 3), torch.ones(125, 1, dtype=torch.float64)], 1) @ p.T
    du = (hom[:, 0] / hom[:, 2] - u0).abs()
    dv = (hom[:, 1] / hom[:, 2] - v0).abs()
    weight = (1 - du).clamp_min(0) * (1 - dv).clamp_min(0)
    assert torch.allclose(vol.reshape(-1), weight, atol=1e-9)
    assert (weight > 0).sum() > 1 and (weight == 0).sum() > 100
    # The published convention reads pixel u at u (W - 1) / W: the hot pixel's bilinear weight.
    pub = unproject_features(feats, p[None, None], coords, sampling="published")
    assert pub[0, 0, 0, 2, 2, 2] == pytest.approx((1 - u0 / W) * (1 - v0 / H), abs=1e-9)


def test_behind_camera_outside_and_masked_views_are_zero():
    target = np.array([0.0, 0.0, 900.0])
    centre = torch.from_numpy(target)[None]
    coords = cube_coordinates(centre, 200.0, 3)
    front = camera([3000.0, 0.0, 900.0], target)[3]
    # Camera 2 m beyond the target, looking away from it: the cube is behind it, yet its
    # projections (negative depth) fall inside the image.
    behind = camera([-2000.0, 0.0, 900.0], [-5000.0, 0.0, 900.0])[3]
    # Camera looking 60 degrees away (half field of view 22 degrees): the cube is in front of it
    # but projects outside the image.
    aside = camera([3000.0, 0.0, 900.0], [1500.0, 2600.0, 900.0])[3]
    proj = torch.stack([front, behind, aside, front])[None]
    h = (proj[0, 1] @ torch.cat([coords.reshape(-1, 3), torch.ones(27, 1, dtype=torch.float64)], 1).T).T
    uv = h[:, :2] / h[:, 2:]
    assert (h[:, 2] < 0).all() and (uv[:, 0] > 0).all() and (uv[:, 0] < W - 1).all() and (uv[:, 1] > 0).all()
    feats = torch.ones(1, 4, 2, H, W, dtype=torch.float64)
    mask = torch.tensor([[True, True, True, False]])
    vol = unproject_features(feats, proj, coords, view_mask=mask)
    assert torch.allclose(vol[0, 0], torch.ones(2, 3, 3, 3, dtype=torch.float64))
    assert (vol[0, 1:] == 0).all()
    assert torch.allclose(unproject_features(feats, proj, coords)[0, 3], vol[0, 0])


def test_matches_reference_sampler_and_per_view_loop(rng):
    b, v, k = 2, 3, 4
    proj = torch.stack([random_rig(rng, v) for _ in range(b)])
    centre = torch.from_numpy(rng.normal(0, 50, (b, 3)) + [0, 0, 900])
    coords = cube_coordinates(centre, 2000.0, 6, rotation=torch.tensor([0.0, 0.4], dtype=torch.float64))
    feats = torch.from_numpy(rng.normal(size=(b, v, k, H, W)))
    vol = unproject_features(feats, proj, coords)
    assert vol.shape == (b, v, k, 6, 6, 6)
    pts = torch.cat([coords.reshape(b, -1, 3), torch.ones(b, 216, 1, dtype=torch.float64)], -1)
    covered = 0
    for bi in range(b):
        for vi in range(v):
            h = (proj[bi, vi] @ pts[bi].T).T
            u, vv = (h[:, 0] / h[:, 2]).numpy(), (h[:, 1] / h[:, 2]).numpy()
            ref = bilinear_zero_padded(feats[bi, vi].numpy(), u, vv)
            assert np.allclose(vol[bi, vi].reshape(k, -1).numpy(), ref, atol=1e-9)
            covered += int((np.abs(ref) > 0).any(0).sum())
            one = unproject_features(
                feats[bi : bi + 1, vi : vi + 1], proj[bi : bi + 1, vi : vi + 1], coords[bi : bi + 1]
            )
            assert torch.allclose(one[0, 0], vol[bi, vi])
    # The test is not vacuous: most voxels see the images, some fall outside.
    assert 0.3 * b * v * 216 < covered < b * v * 216


def test_published_sampling_equals_exact_at_scaled_pixels(rng):
    proj = random_rig(rng, 2)[None]
    coords = cube_coordinates(torch.tensor([[0.0, 0.0, 900.0]], dtype=torch.float64), 1500.0, 5)
    feats = torch.from_numpy(rng.normal(size=(1, 2, 3, H, W)))
    scale = torch.diag(torch.tensor([(W - 1) / W, (H - 1) / H, 1.0], dtype=torch.float64))
    pub = unproject_features(feats, proj, coords, sampling="published")
    exact_scaled = unproject_features(feats, scale @ proj, coords, sampling="exact")
    exact = unproject_features(feats, proj, coords, sampling="exact")
    assert torch.allclose(pub, exact_scaled, atol=1e-9)
    assert (pub - exact).abs().max() > 1e-2


def test_unprojection_float32_and_bad_input(rng):
    proj = random_rig(rng, 2)[None]
    coords = cube_coordinates(torch.tensor([[0.0, 0.0, 900.0]]), 1500.0, 4)
    feats = torch.randn(1, 2, 3, H, W)
    out = unproject_features(feats, proj.float(), coords)
    assert out.dtype == torch.float32
    ref = unproject_features(feats.double(), proj, coords.double())
    assert torch.allclose(out.double(), ref, atol=1e-4)
    with pytest.raises(ValueError, match="sampling"):
        unproject_features(feats, proj, coords, sampling="nearest")
    with pytest.raises(ValueError, match="proj"):
        unproject_features(feats, proj[:, :1], coords)
    with pytest.raises(ValueError, match="coords"):
        unproject_features(feats, proj, coords[0])
    with pytest.raises(ValueError, match="view_mask"):
        unproject_features(feats, proj, coords, view_mask=torch.ones(1, 3, dtype=torch.bool))


# ----------------------------------------------------------------------------------------------
# aggregate_volumes


def tiny_volumes():
    # (B=2, V=3, K=2, 1, 1, 2): [b, view, channel] -> two voxel values.
    vals = torch.tensor(
        [
            [[[1.0, 2.0], [0.0, -1.0]], [[3.0, 0.0], [2.0, 2.0]], [[-1.0, 5.0], [1.0, 0.0]]],
            [[[1.0, 1.0], [1.0, 1.0]], [[2.0, 2.0], [2.0, 2.0]], [[3.0, 3.0], [3.0, 3.0]]],
        ],
        dtype=torch.float64,
    )
    conf = torch.tensor(
        [[[1.0, 2.0], [3.0, 1.0], [0.0, 1.0]], [[1.0, 1.0], [1.0, 1.0], [1.0, 1.0]]], dtype=torch.float64
    )
    return vals.view(2, 3, 2, 1, 1, 2), conf


def softmax_by_hand(values):
    e = [math.exp(x) for x in values]
    return sum(w * x for w, x in zip(e, values)) / sum(e)


def test_aggregations_by_hand():
    vols, conf = tiny_volumes()
    get = lambda out: out[0].reshape(2, 2).tolist()  # noqa: E731
    assert get(aggregate_volumes(vols, "sum")) == [[3.0, 7.0], [3.0, 1.0]]
    assert get(aggregate_volumes(vols, "max")) == [[3.0, 5.0], [2.0, 2.0]]
    soft = get(aggregate_volumes(vols, "softmax"))
    expected = [
        [softmax_by_hand([1, 3, -1]), softmax_by_hand([2, 0, 5])],
        [softmax_by_hand([0, 2, 1]), softmax_by_hand([-1, 2, 0])],
    ]
    assert np.allclose(soft, expected)
    assert np.allclose(get(aggregate_volumes(vols, "conf", conf)), [[10 / 4, 2 / 4], [3 / 4, 0.0]])
    assert aggregate_volumes(vols, "sum").shape == (2, 2, 1, 1, 2)


def test_aggregations_with_masks():
    vols, conf = tiny_volumes()
    vols = vols.clone()
    vols[0, 1] = float("nan")  # masked views must not contribute, whatever they hold
    vols[1] = float("inf")
    mask = torch.tensor([[True, False, True], [False, False, False]])
    get = lambda out: out[0].reshape(2, 2).tolist()  # noqa: E731
    out = {m: aggregate_volumes(vols, m, conf, view_mask=mask) for m in ("sum", "max", "softmax", "conf")}
    assert get(out["sum"]) == [[0.0, 7.0], [1.0, -1.0]]
    assert get(out["max"]) == [[1.0, 5.0], [1.0, 0.0]]
    expected = [
        [softmax_by_hand([1, -1]), softmax_by_hand([2, 5])],
        [softmax_by_hand([0, 1]), softmax_by_hand([-1, 0])],
    ]
    assert np.allclose(get(out["softmax"]), expected)
    assert np.allclose(get(out["conf"]), [[1.0, 2.0], [1 / 3, -2 / 3]])
    for m, o in out.items():
        assert torch.equal(o[1], torch.zeros_like(o[1])), m  # no valid view: 0, not NaN / -inf


def test_aggregation_bad_input():
    vols, conf = tiny_volumes()
    with pytest.raises(ValueError, match="method"):
        aggregate_volumes(vols, "mean")
    with pytest.raises(ValueError, match="confidences"):
        aggregate_volumes(vols, "conf")
    with pytest.raises(ValueError, match="confidences"):
        aggregate_volumes(vols, "conf", conf[:, :2])
    with pytest.raises(ValueError, match="view_mask"):
        aggregate_volumes(vols, "sum", view_mask=torch.ones(2, 3))


@pytest.mark.parametrize("method", ["sum", "max", "softmax", "conf"])
def test_gradients_reach_features(rng, method):
    b, v, k = 1, 3, 2
    proj = random_rig(rng, v)[None]
    coords = cube_coordinates(torch.tensor([[0.0, 0.0, 900.0]], dtype=torch.float64), 1500.0, 4)
    feats = torch.from_numpy(rng.normal(size=(b, v, k, H, W))).requires_grad_()
    conf = torch.from_numpy(rng.uniform(0.2, 1.0, (b, v, k))).requires_grad_()
    mask = torch.tensor([[True, False, True]])
    out = aggregate_volumes(
        unproject_features(feats, proj, coords, view_mask=mask), method, conf, view_mask=mask
    )
    (out * torch.randn_like(out)).sum().backward()
    assert torch.isfinite(feats.grad).all()
    assert feats.grad[0, 0].abs().sum() > 0 and feats.grad[0, 2].abs().sum() > 0
    assert feats.grad[0, 1].abs().sum() == 0  # masked view
    if method == "conf":
        assert conf.grad[0, 0].abs().sum() > 0 and conf.grad[0, 1].abs().sum() == 0
    if method in ("softmax", "conf"):
        small = (
            feats.detach()[..., 8:12, 10:16].clone().requires_grad_(),
            conf.detach().clone().requires_grad_(),
        )
        p_small = proj.clone()
        p_small[:, :, :2] -= torch.tensor([10.0, 8.0], dtype=torch.float64).view(2, 1) * p_small[:, :, 2:3]

        def fn(f, c):
            vols = unproject_features(f, p_small, coords)
            return aggregate_volumes(vols, method, c)

        assert torch.autograd.gradcheck(fn, small)


# ----------------------------------------------------------------------------------------------
# volume_values_at


@pytest.mark.parametrize("d", [5, 6])
def test_values_at_nearest_voxel_brute_force(rng, d):
    b, j = 2, 40
    centre = torch.from_numpy(rng.normal(0, 100, (b, 3)))
    coords = cube_coordinates(centre, 1000.0, d, rotation=torch.tensor([0.0, 0.9], dtype=torch.float64))
    vols = torch.from_numpy(rng.normal(size=(b, j, d, d, d)))
    # Most points inside, some beyond the faces (they take the nearest voxel).
    points = centre[:, None] + torch.from_numpy(rng.uniform(-700, 700, (b, j, 3)))
    got = volume_values_at(vols, coords, points)
    assert got.shape == (b, j)
    dist = (coords.reshape(b, 1, -1, 3) - points.unsqueeze(2)).norm(dim=-1)  # (B, J, D^3)
    nearest = dist.argmin(-1)
    ref = vols.flatten(2).gather(2, nearest.unsqueeze(-1)).squeeze(-1)
    assert torch.equal(got, ref)
    outside = (points - centre[:, None]).abs().amax(-1) > 500
    assert outside.any() and (~outside).any()
    # Differentiable w.r.t. the volumes (the cross-entropy term).
    v = vols.clone().requires_grad_()
    volume_values_at(v, coords, points).sum().backward()
    assert v.grad.sum() == pytest.approx(b * j)


def test_values_at_bad_input():
    coords = cube_coordinates(torch.zeros(1, 3), 1.0, 4)
    with pytest.raises(ValueError, match="coords"):
        volume_values_at(torch.zeros(1, 2, 5, 5, 5), coords, torch.zeros(1, 2, 3))
    with pytest.raises(ValueError, match="points"):
        volume_values_at(torch.zeros(1, 2, 4, 4, 4), coords, torch.zeros(1, 3, 3))


# ----------------------------------------------------------------------------------------------
# refine_in_joint_cubes (the fine per-joint stage)


def fine_rig(views=4, focal=1000.0):
    """(V, 3, 4) cameras 3 m around a point 0.9 m up, ~3 mm per pixel there."""
    mats = []
    for a in np.linspace(0, 2 * math.pi, views, endpoint=False) + 0.3:
        c = [3000 * math.cos(a), 3000 * math.sin(a), 1200.0]
        mats.append(camera(c, [0.0, 0.0, 900.0], focal=focal)[3])
    return torch.stack(mats)


def project(proj, points):
    """(V, 3, 4), (J, 3) -> (V, J, 2)."""
    hom = torch.einsum(
        "vrc,jc->vjr", proj, torch.cat([points, torch.ones(len(points), 1, dtype=points.dtype)], 1)
    )
    return hom[..., :2] / hom[..., 2:]


def test_fine_cubes_recover_the_joints_from_offset_centres(rng):
    proj = fine_rig().double()
    truth = torch.from_numpy(rng.normal(0, 300, (5, 3)) + [0, 0, 900])
    kp = project(proj, truth)
    centres = truth + torch.from_numpy(rng.uniform(-100, 100, (5, 3)))
    out = refine_in_joint_cubes(
        centres[None],
        kp[None],
        proj[None],
        torch.ones(1, 4, 5, dtype=torch.float64),
        side_length=400.0,
        sigma_px=2.0,
    )
    assert out.refined.all() and out.views_used.all()
    np.testing.assert_allclose(out.points[0].numpy(), truth.numpy(), atol=1.0)
    assert (centres - truth).norm(dim=-1).min() > 10  # the centres alone were not the answer


def test_fine_cubes_under_noise_agree_with_the_weighted_dlt(rng):
    proj = fine_rig(6).double()
    truth = torch.from_numpy(rng.normal(0, 300, (8, 3)) + [0, 0, 900])
    kp = project(proj, truth) + torch.from_numpy(rng.normal(0, 2.0, (6, 8, 2)))
    w = torch.from_numpy(rng.uniform(0.5, 1.0, (1, 6, 8)))
    dlt = triangulate_dlt(kp[None].transpose(1, 2), proj[None, None], weights=w.transpose(1, 2)).points
    out = refine_in_joint_cubes(dlt + 30.0, kp[None], proj[None], w, side_length=400.0, sigma_px=2.0)
    # Both minimise a weighted reprojection error (geometric vs algebraic): close, not equal.
    assert (out.points - dlt).norm(dim=-1).max() < 3.0
    assert (out.points - truth).norm(dim=-1).mean() < 8.0


def test_fine_cubes_drop_a_view_whose_joint_misses_the_cube(rng):
    proj = fine_rig().double()
    truth = torch.tensor([[100.0, -50.0, 1000.0], [-200.0, 150.0, 500.0]], dtype=torch.float64)
    kp = project(proj, truth)
    kp[2, 0] += 250.0  # view 2 reads joint 0 at another limb, ~0.75 m away
    w = torch.ones(1, 4, 2, dtype=torch.float64)
    out = refine_in_joint_cubes(truth[None] + 20.0, kp[None], proj[None], w, side_length=400.0, sigma_px=3.0)
    assert out.views_used[0, :, 0].tolist() == [True, True, False, True] and out.views_used[0, :, 1].all()
    np.testing.assert_allclose(out.points[0].numpy(), truth.numpy(), atol=1.0)
    # What the wrong view does to a triangulation that keeps it.
    dlt = triangulate_dlt(kp[None].transpose(1, 2), proj[None, None], weights=w.transpose(1, 2)).points
    assert (dlt[0, 0] - truth[0]).norm() > 50.0


def test_fine_cubes_keep_the_centre_where_too_few_views_reach_it(rng):
    proj = fine_rig().float()
    truth = torch.tensor([[0.0, 0.0, 900.0], [300.0, 0.0, 1200.0], [0.0, 200.0, 400.0]])
    kp = project(proj, truth)
    w = torch.ones(1, 4, 3)
    w[0, 1:, 0] = 0.0  # joint 0: one view only
    kp[:2, 1] = float("nan")  # joint 1: two views have no 2D joint
    centres = truth + 15.0
    centres[2] = float("nan")  # joint 2: no centre
    out = refine_in_joint_cubes(centres[None], kp[None], proj[None], w, side_length=400.0, sigma_px=2.0)
    assert out.refined[0].tolist() == [False, True, False]
    assert torch.equal(out.points[0, 0], centres[0])  # kept as given
    assert (out.points[0, 1] - truth[1]).norm() < 1.0  # the two other views suffice
    assert torch.isnan(out.points[0, 2]).all() and not out.views_used[0, :, 2].any()
    assert out.views_used[0, :, 1].tolist() == [False, False, True, True]


def test_fine_cubes_batched_equals_one_by_one_and_bad_input(rng):
    proj = torch.stack([fine_rig(), fine_rig(focal=800.0)]).float()
    truth = torch.from_numpy(rng.normal(0, 300, (2, 4, 3)) + [0, 0, 900]).float()
    kp = torch.stack([project(proj[b], truth[b]) for b in range(2)]) + 0.5
    w = torch.ones(2, 4, 4)
    both = refine_in_joint_cubes(truth + 10, kp, proj, w, side_length=300.0).points
    for b in range(2):
        one = refine_in_joint_cubes(
            truth[b : b + 1] + 10, kp[b : b + 1], proj[b : b + 1], w[:1], side_length=300.0
        )
        torch.testing.assert_close(one.points[0], both[b], atol=1e-3, rtol=0)
    with pytest.raises(ValueError, match="keypoints_2d"):
        refine_in_joint_cubes(truth, kp[:, :, :2], proj, w, side_length=300.0)
    with pytest.raises(ValueError, match="weights"):
        refine_in_joint_cubes(truth, kp, proj, w[:, :3], side_length=300.0)
    with pytest.raises(ValueError, match="side_length"):
        refine_in_joint_cubes(truth, kp, proj, w, side_length=0.0)
