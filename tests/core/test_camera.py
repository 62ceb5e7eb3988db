"""Camera model, distortion models and units, checked against OpenCV on random realistic rigs."""

import array
import dataclasses
import math
import pickle

import cv2
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from lt_core import units
from lt_core.camera import (
    DISTORTION_MODELS,
    REMAP_OUTSIDE,
    Camera,
    CameraError,
    DistortionError,
    check_intrinsics_plausible,
    distort,
    distort_pixels,
    project_camera_frame,
    stack_projection_matrices,
    undistort,
    undistort_pixels,
)
from lt_core.camera.model import FOCAL_RANGE_PER_SIDE, MAX_SKEW_PER_FX, PRINCIPAL_POINT_MARGIN
from lt_core.geometry.projection import project_points

SIZES = [(640, 480), (800, 600), (1000, 1000), (960, 720)]


def random_coefficients(rng, model):
    if model == "plumb_bob":  # Human3.6M-like lenses
        return np.array(
            [
                rng.uniform(-0.25, 0.05),
                rng.uniform(-0.05, 0.25),
                rng.uniform(-2e-3, 2e-3),
                rng.uniform(-2e-3, 2e-3),
                rng.uniform(-0.02, 0.02),
            ]
        )
    if model == "rational_polynomial":  # typical 8-coefficient OpenCV calibration of a wide lens
        k1 = rng.uniform(0.1, 0.5)
        return np.array(
            [
                k1,
                rng.uniform(-0.05, 0.05),
                rng.uniform(-1e-3, 1e-3),
                rng.uniform(-1e-3, 1e-3),
                rng.uniform(-5e-3, 5e-3),
                k1 + rng.uniform(0.05, 0.2),
                rng.uniform(-0.05, 0.05),
                rng.uniform(-5e-3, 5e-3),
            ]
        )
    if model == "equidistant":
        return np.array(
            [
                rng.uniform(-0.05, 0.05),
                rng.uniform(-0.02, 0.02),
                rng.uniform(-5e-3, 5e-3),
                rng.uniform(-1e-3, 1e-3),
            ]
        )
    return np.zeros(0)


def images_whole_sensor(K, width, height, dist, model, margin=1.2):
    """Whether the lens is one-to-one out to ``margin`` times the image corners, as a real
    calibrated lens is (random coefficients with a short focal length may fold inside the image)."""
    if model == "none":
        return True
    corners = np.array([[0, 0, 1], [width, 0, 1], [0, height, 1], [width, height, 1]], float)
    reach = margin * np.linalg.norm((np.linalg.inv(K) @ corners.T)[:2], axis=0).max()
    r = torch.linspace(0, 4, 4001, dtype=torch.float64)
    if model == "equidistant":
        r = torch.tan(torch.linspace(0, 1.55, 4001, dtype=torch.float64))
    rd = distort(torch.stack([r, torch.zeros_like(r)], -1), dist, model)[:, 0]
    rising = torch.cumprod((rd[1:] > rd[:-1]).to(torch.int64), 0).bool()
    return bool(rd[1:][rising].max() > reach)


def look_at(center, target=(0.0, 0.0, 0.0), up=(0.0, 0.0, 1.0)):
    """World-to-camera R, t of a camera at ``center`` looking at ``target`` (world z up)."""
    center = np.asarray(center, float)
    forward = np.asarray(target, float) - center
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    R = np.stack([right, down, forward])
    return R, -R @ center


def random_camera(rng, model="plumb_bob", name="cam", unit="mm"):
    width, height = SIZES[rng.integers(len(SIZES))]
    fx = rng.uniform(500, 1500)
    K = np.array(
        [
            [fx, 0, width / 2 + rng.uniform(-20, 20)],
            [0, fx * rng.uniform(0.98, 1.02), height / 2 + rng.uniform(-20, 20)],
            [0, 0, 1],
        ]
    )
    dist = random_coefficients(rng, model)
    while not images_whole_sensor(K, width, height, dist, model):
        dist = random_coefficients(rng, model)
    azimuth, elevation = rng.uniform(0, 2 * np.pi), rng.uniform(-0.1, 0.5)
    distance = rng.uniform(3000, 6000)
    center = distance * np.array(
        [np.cos(azimuth) * np.cos(elevation), np.sin(azimuth) * np.cos(elevation), np.sin(elevation)]
    )
    R, t = look_at(center)
    cam = Camera(
        name=name, K=K, R=R, t=t, dist=dist, distortion_model=model, width=width, height=height, unit="mm"
    )
    return cam if unit == "mm" else cam.with_unit(unit)


def world_points(rng, n=200):
    return rng.uniform(-800, 800, size=(n, 3))


def image_pixels(cam, rng, n=300, margin=0.0):
    return np.stack(
        [rng.uniform(-margin, cam.width - 1 + margin, n), rng.uniform(-margin, cam.height - 1 + margin, n)],
        axis=-1,
    )


def point_at_pixel(cam, u, v, depth=4000.0):
    """The world point at ``depth`` seen at pinhole pixel (u, v) of ``cam``."""
    ray = np.linalg.inv(cam.K) @ [u, v, 1.0]
    return (cam.center + depth * cam.R.T @ ray)[None]


def blob(width, height, u0, v0, sigma=3.0):
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    return np.exp(-((u - u0) ** 2 + (v - v0) ** 2) / (2 * sigma**2)).astype(np.float32)


def centroid(img, threshold=0.05):
    w = np.where(img > threshold * img.max(), img, 0).astype(np.float64)
    v, u = np.mgrid[: img.shape[0], : img.shape[1]]
    return np.array([(w * u).sum() / w.sum(), (w * v).sum() / w.sum()])


def rvec(R):
    return cv2.Rodrigues(np.ascontiguousarray(R))[0]


FISHEYE_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-15)


# --- distortion functions ------------------------------------------------------------------


def test_distortion_models_constant():
    assert DISTORTION_MODELS == ("none", "plumb_bob", "rational_polynomial", "equidistant")


@pytest.mark.parametrize("model", ["plumb_bob", "rational_polynomial", "equidistant", "none"])
def test_project_matches_opencv(rng, model):
    for _ in range(3):
        cam = random_camera(rng, model)
        X = world_points(rng)
        if model == "equidistant":
            ref = cv2.fisheye.projectPoints(X[:, None], rvec(cam.R), cam.t, cam.K, cam.dist)[0][:, 0]
        else:
            ref = cv2.projectPoints(X, rvec(cam.R), cam.t, cam.K, cam.dist if cam.dist.size else None)[0][
                :, 0
            ]
        np.testing.assert_allclose(cam.project(X), ref, atol=1e-7)
        pinhole = cv2.projectPoints(X, rvec(cam.R), cam.t, cam.K, None)[0][:, 0]
        np.testing.assert_allclose(cam.project(X, distort=False), pinhole, atol=1e-7)


def test_distort_normalised_matches_opencv_with_identity_K(rng):
    xy = rng.uniform(-0.5, 0.5, size=(100, 2))
    pts = np.concatenate([xy, np.ones((100, 1))], axis=1)
    for model in ("plumb_bob", "rational_polynomial"):
        c = random_coefficients(rng, model)
        ref = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), np.eye(3), c)[0][:, 0]
        np.testing.assert_allclose(distort(torch.from_numpy(xy), c, model).numpy(), ref, atol=1e-12)
    c = random_coefficients(rng, "equidistant")
    ref = cv2.fisheye.distortPoints(xy[:, None], np.eye(3), c)[:, 0]
    np.testing.assert_allclose(distort(torch.from_numpy(xy), c, "equidistant").numpy(), ref, atol=1e-12)


def test_float32_distort_and_undistort(rng):
    xy64 = torch.from_numpy(rng.uniform(-0.5, 0.5, size=(100, 2)))
    for model in ("plumb_bob", "rational_polynomial", "equidistant"):
        c = random_coefficients(rng, model)
        d32 = distort(xy64.float(), torch.tensor(c, dtype=torch.float32), model)
        assert d32.dtype == torch.float32
        np.testing.assert_allclose(d32.double().numpy(), distort(xy64, c, model).numpy(), atol=1e-6)
        u32, valid = undistort(d32, c, model, return_valid=True)
        assert u32.dtype == torch.float32 and bool(valid.all())
        np.testing.assert_allclose(u32.double().numpy(), xy64.numpy(), atol=1e-5)


def test_short_plumb_bob_is_zero_padded(rng):
    xy = torch.from_numpy(rng.uniform(-0.5, 0.5, size=(50, 2)))
    c4 = [-0.2, 0.1, 1e-3, -1e-3]
    np.testing.assert_array_equal(
        distort(xy, c4, "plumb_bob").numpy(), distort(xy, c4 + [0.0], "plumb_bob").numpy()
    )
    pts = np.concatenate([xy.numpy(), np.ones((50, 1))], axis=1)
    ref = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), np.eye(3), np.array(c4))[0][:, 0]
    np.testing.assert_allclose(distort(xy, c4, "plumb_bob").numpy(), ref, atol=1e-12)
    np.testing.assert_array_equal(
        distort(xy, [0.3], "rational_polynomial").numpy(), distort(xy, [0.3, 0, 0, 0, 0], "plumb_bob").numpy()
    )


@pytest.mark.parametrize("model", ["plumb_bob", "rational_polynomial", "equidistant"])
def test_undistort_points_matches_opencv(rng, model):
    for _ in range(3):
        cam = random_camera(rng, model)
        uv = image_pixels(cam, rng)
        if model == "equidistant":
            ref = cv2.fisheye.undistortPoints(
                uv[:, None], cam.K, cam.dist, R=np.eye(3), P=cam.K, criteria=FISHEYE_CRITERIA
            )[:, 0]
        else:
            ref = cv2.undistortPoints(
                uv[:, None],
                cam.K,
                cam.dist,
                P=cam.K,
                criteria=(cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-15),
            )[:, 0]
        np.testing.assert_allclose(cam.undistort_points(uv), ref, atol=1e-6)


@pytest.mark.parametrize("model", ["plumb_bob", "rational_polynomial", "equidistant"])
def test_distort_undistort_round_trip(rng, model):
    for _ in range(3):
        cam = random_camera(rng, model)
        uv = image_pixels(cam, rng, margin=50)
        pinhole = cam.undistort_points(uv)
        np.testing.assert_allclose(cam.distort_points(pinhole), uv, atol=1e-8)
        # And in normalised coordinates, the accuracy the docstring promises.
        xy = torch.from_numpy(rng.uniform(-0.6, 0.6, size=(500, 2)))
        back = undistort(distort(xy, cam.dist, model), cam.dist, model)
        assert (back - xy).abs().max() < 1e-8


@settings(max_examples=60, deadline=None)
@given(
    k1=st.floats(-0.3, 0.1),
    k2=st.floats(-0.05, 0.3),
    p1=st.floats(-3e-3, 3e-3),
    p2=st.floats(-3e-3, 3e-3),
    k3=st.floats(-0.02, 0.02),
    x=st.floats(-0.42, 0.42),
    y=st.floats(-0.42, 0.42),
)
def test_undistort_inverts_plumb_bob_property(k1, k2, p1, p2, k3, x, y):
    xy = torch.tensor([[x, y]], dtype=torch.float64)
    c = [k1, k2, p1, p2, k3]
    back, valid = undistort(distort(xy, c, "plumb_bob"), c, "plumb_bob", return_valid=True)
    assert bool(valid.all())
    assert (back - xy).abs().max() < 1e-10


def test_undistort_outside_range_is_nan():
    # r_d = r - 0.5 r^3 peaks at 0.544 (r = 0.816): larger distorted radii have no inverse.
    xy_d = torch.tensor([[0.3, 0.0], [0.6, 0.0], [0.0, 0.7]], dtype=torch.float64)
    out, valid = undistort(xy_d, [-0.5], "plumb_bob", return_valid=True)
    assert valid.tolist() == [True, False, False]
    assert torch.isfinite(out[0]).all() and torch.isnan(out[1:]).all()
    # Equidistant with zero coefficients: theta_d = theta, so theta_d >= pi / 2 is behind the camera.
    out, valid = undistort(
        torch.tensor([[1.0, 0.0], [1.6, 0.0]], dtype=torch.float64),
        [0, 0, 0, 0],
        "equidistant",
        return_valid=True,
    )
    assert valid.tolist() == [True, False]
    assert out[0, 0].item() == pytest.approx(math.tan(1.0), abs=1e-12) and torch.isnan(out[1]).all()


@pytest.mark.parametrize("model", ["plumb_bob", "rational_polynomial", "equidistant"])
def test_gradients(rng, model):
    xy = torch.from_numpy(rng.uniform(-0.4, 0.4, size=(4, 2))).requires_grad_()
    c = torch.from_numpy(random_coefficients(rng, model)).requires_grad_()
    assert torch.autograd.gradcheck(lambda a, b: distort(a, b, model), (xy, c))
    xy_d = distort(xy, c, model).detach().requires_grad_()
    assert torch.autograd.gradcheck(lambda a, b: undistort(a, b, model), (xy_d, c), atol=1e-6)


def test_equidistant_smooth_at_optical_axis():
    xy = torch.zeros(1, 2, dtype=torch.float64, requires_grad=True)
    c = [0.1, 0.01, 0.0, 0.0]
    out = distort(xy, c, "equidistant")
    assert out.abs().max() == 0
    (jac,) = torch.autograd.functional.jacobian(lambda a: distort(a, c, "equidistant"), (xy,))
    np.testing.assert_allclose(jac.reshape(2, 2).numpy(), np.eye(2), atol=1e-12)
    back = undistort(out.detach(), c, "equidistant")
    assert back.abs().max() == 0


def test_batched_coefficients_broadcast(rng):
    xy = torch.from_numpy(rng.uniform(-0.4, 0.4, size=(3, 10, 2)))
    coeffs = torch.from_numpy(np.stack([random_coefficients(rng, "plumb_bob") for _ in range(3)]))
    batched = distort(xy, coeffs[:, None], "plumb_bob")
    for v in range(3):
        np.testing.assert_array_equal(batched[v].numpy(), distort(xy[v], coeffs[v], "plumb_bob").numpy())
    back = undistort(batched, coeffs[:, None], "plumb_bob")
    np.testing.assert_allclose(back.numpy(), xy.numpy(), atol=1e-12)


def test_pixel_helpers_and_camera_frame_projection(rng):
    cam = random_camera(rng, "rational_polynomial")
    K, c = torch.tensor(cam.K), torch.tensor(cam.dist)
    uv = torch.from_numpy(image_pixels(cam, rng))
    back = distort_pixels(undistort_pixels(uv, K, c, cam.distortion_model), K, c, cam.distortion_model)
    np.testing.assert_allclose(back.numpy(), uv.numpy(), atol=1e-8)
    Xc = torch.tensor([[100.0, 50.0, 2000.0], [0.0, 0.0, -10.0], [1.0, 1.0, 0.0]], dtype=torch.float64)
    pix, depth = project_camera_frame(Xc, K, c, cam.distortion_model)
    assert torch.isfinite(pix[0]).all() and torch.isnan(pix[1:]).all()
    assert depth.tolist() == [2000.0, -10.0, 0.0]


@pytest.mark.parametrize(
    "call, error, match",
    [
        (lambda xy: distort(xy, [0.1], "fisheye"), DistortionError, "model must be one of"),
        (lambda xy: distort(xy, [0.1] * 6, "plumb_bob"), DistortionError, "at most 5"),
        (lambda xy: distort(xy, [0.1] * 9, "rational_polynomial"), DistortionError, "at most 8"),
        (lambda xy: distort(xy, [0.1] * 5, "equidistant"), DistortionError, "at most 4"),
        (lambda xy: distort(xy, [0.1], "none"), DistortionError, "takes no coefficients"),
        (lambda xy: distort(xy, 0.1, "plumb_bob"), DistortionError, "scalar"),
        (lambda xy: undistort(xy, [0.1], "bogus"), DistortionError, "model must be one of"),
        (lambda xy: distort(xy[:, :1], [0.1], "plumb_bob"), ValueError, r"xy must have shape \(\.\.\., 2\)"),
        (lambda xy: distort(xy.long(), [0.1], "plumb_bob"), ValueError, "floating point"),
        (lambda xy: distort(xy.numpy(), [0.1], "plumb_bob"), TypeError, "torch.Tensor"),
        (lambda xy: undistort(xy, [0.1], "plumb_bob", iterations=0), ValueError, "iterations"),
    ],
)
def test_distortion_bad_input(call, error, match):
    with pytest.raises(error, match=match):
        call(torch.zeros(3, 2, dtype=torch.float64))


# --- Camera --------------------------------------------------------------------------------


def test_projection_matrix_center_and_depth(rng):
    cam = random_camera(rng)
    X = world_points(rng)
    P = cam.projection_matrix
    assert P.shape == (3, 4)
    np.testing.assert_allclose(P, cam.K @ np.hstack([cam.R, cam.t[:, None]]))
    uv, depth = project_points(torch.tensor(P), torch.from_numpy(X), return_depth=True)
    np.testing.assert_allclose(cam.project(X, distort=False), uv.numpy(), atol=1e-8)
    np.testing.assert_allclose(cam.depth(X), depth.numpy(), rtol=1e-12)
    np.testing.assert_allclose(cam.world_to_camera(cam.center[None]), np.zeros((1, 3)), atol=1e-9)
    # The camera looks at the origin from 3-6 m.
    assert 3000 <= np.linalg.norm(cam.center) <= 6000
    assert cam.depth(np.zeros((1, 3)))[0] == pytest.approx(np.linalg.norm(cam.center))
    np.testing.assert_allclose(cam.project(np.zeros((1, 3)), distort=False)[0], [cam.cx, cam.cy], atol=1e-9)


def test_points_behind_camera_are_nan(rng):
    cam = random_camera(rng)
    ahead = np.zeros(3)
    behind = 2 * cam.center  # the mirror of the origin through the camera centre
    in_plane = cam.center + cam.R[0] * 100  # on the camera's x axis, depth 0
    uv = cam.project(np.stack([ahead, behind, in_plane]))
    assert np.isfinite(uv[0]).all() and np.isnan(uv[1:]).all()
    assert cam.depth(behind[None])[0] < 0
    assert np.isnan(cam.project(behind[None], distort=False)).all()


@pytest.mark.parametrize("model", ["plumb_bob", "rational_polynomial", "equidistant"])
def test_undistortion_maps_match_opencv(rng, model):
    cam = random_camera(rng, model)
    map_x, map_y = cam.undistortion_maps()
    if model == "equidistant":
        ref_x, ref_y = cv2.fisheye.initUndistortRectifyMap(
            cam.K, cam.dist, np.eye(3), cam.K, cam.image_size, cv2.CV_32FC1
        )
    else:
        ref_x, ref_y = cv2.initUndistortRectifyMap(cam.K, cam.dist, None, cam.K, cam.image_size, cv2.CV_32FC1)
    assert map_x.shape == (cam.height, cam.width) and map_x.dtype == np.float32
    np.testing.assert_allclose(map_x, ref_x, atol=2e-3)
    np.testing.assert_allclose(map_y, ref_y, atol=2e-3)
    # Cached per camera object, read-only.
    assert cam.undistortion_maps()[0] is map_x
    assert not map_x.flags.writeable


def test_undistort_image_moves_dot_to_pinhole_projection(rng):
    cam = random_camera(rng, "plumb_bob").replace(dist=[-0.3, 0.1, 0.0, 0.0, 0.0])
    X = point_at_pixel(cam, 0.85 * cam.width, 0.8 * cam.height)
    u, v = cam.project(X)[0]
    img = blob(cam.width, cam.height, u, v)
    out = cam.undistort_image(img)
    expected = cam.project(X, distort=False)[0]
    assert np.linalg.norm(expected - (u, v)) > 2  # distortion moves it visibly
    np.testing.assert_allclose(centroid(out), expected, atol=0.05)
    with pytest.raises(ValueError, match="size"):
        cam.undistort_image(np.zeros((10, 10), np.float32))


@pytest.mark.parametrize("convention", ["exact", "published"])
def test_crop_and_resize_keep_image_content(rng, convention):
    cam = random_camera(rng, "plumb_bob")
    X = world_points(rng, 50)
    uv = cam.project(X)
    box = (-30, 40, 470, 540)  # extends outside the image on the left
    crop = cam.cropped(*box)
    assert (crop.width, crop.height) == (500, 500)
    np.testing.assert_allclose(crop.project(X), uv - [box[0], box[1]], atol=1e-9)
    small = crop.resized(384, 256, convention=convention)
    s = np.array([384 / 500, 256 / 500])
    offset = 0.5 * s - 0.5 if convention == "exact" else 0.0
    np.testing.assert_allclose(small.project(X), (uv - [box[0], box[1]]) * s + offset, atol=1e-9)
    assert small.distortion_model == cam.distortion_model and np.array_equal(small.dist, cam.dist)


@pytest.mark.parametrize("size", [(250, 250), (1000, 1000)])
def test_exact_resize_convention_agrees_with_cv2_resize(size):
    cam = Camera(name="c", K=[[800.0, 0, 250.3], [0, 810.0, 249.6], [0, 0, 1]], width=500, height=500)
    X = np.array([[37.0, -21.0, 1000.0]])
    u, v = cam.project(X)[0]
    img = blob(cam.width, cam.height, u, v, sigma=6.0)
    resized = cv2.resize(img, size, interpolation=cv2.INTER_LINEAR)
    found = centroid(resized)
    exact = cam.resized(*size, convention="exact").project(X)[0]
    published = cam.resized(*size, convention="published").project(X)[0]
    np.testing.assert_allclose(found, exact, atol=0.03)
    assert np.abs(found - published).min() > 0.2  # the half-pixel difference is visible


def test_remap_to_renders_dot_at_projection(rng):
    cam = random_camera(rng, "plumb_bob").replace(dist=[-0.25, 0.12, 1e-3, -1e-3, 0.0])
    X = np.array([[150.0, 200.0, 900.0]])
    u, v = cam.project(X)[0]
    img = blob(cam.width, cam.height, u, v, sigma=4.0)
    box = (int(u) - 160, int(v) - 120, int(u) + 140, int(v) + 180)
    target = cam.cropped(*box).resized(192, 192).undistorted()
    map_x, map_y = cam.remap_to(target)
    assert map_x.shape == (192, 192) and map_x.dtype == np.float32 and map_y.dtype == np.float32
    out = cam.render_view(img, target)
    np.testing.assert_allclose(centroid(out), target.project(X)[0], atol=0.05)
    # A virtual camera rotated about the same centre (e.g. pointing at a person) works too.
    angle = np.deg2rad(4.0)
    Ry = np.array([[np.cos(angle), 0, np.sin(angle)], [0, 1, 0], [-np.sin(angle), 0, np.cos(angle)]])
    turned = cam.undistorted().with_pose(Ry @ cam.R, Ry @ cam.t)
    np.testing.assert_allclose(turned.center, cam.center, atol=1e-6)
    out = cam.render_view(img, turned)
    np.testing.assert_allclose(centroid(out), turned.project(X)[0], atol=0.05)
    # And a target whose rays the source cannot see gets the sentinel, not garbage.
    half_turn = np.diag([-1.0, 1.0, -1.0])  # 180 degrees about the camera's y axis
    backwards = cam.undistorted().with_pose(half_turn @ cam.R, half_turn @ cam.t)
    assert np.all(cam.remap_to(backwards)[0] == REMAP_OUTSIDE)


def test_remap_to_undistorted_equals_undistortion_maps(rng):
    cam = random_camera(rng, "rational_polynomial")
    a = cam.remap_to(cam.undistorted())
    b = cam.undistortion_maps()
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    # Target in another unit: the centres are compared in a common unit.
    cam.remap_to(cam.undistorted().with_unit("m"))


@pytest.mark.parametrize("model", ["none", "plumb_bob", "equidistant"])
def test_derived_cameras_equal_validated_ones_and_stay_read_only(rng, model):
    """cropped / resized / undistorted skip re-validation: they must give exactly the camera the
    validating constructor gives, with read-only arrays and no cached values of the original."""
    cam = random_camera(rng, model)
    _ = cam.projection_matrix, cam.center  # fill the original's caches
    for derived, fields in (
        (cam.cropped(10, -20, 300, 250), None),
        (cam.resized(321, 123), None),
        (cam.resized(200, 150, convention="published"), None),
        (cam.undistorted(), dict(dist=np.zeros(0), distortion_model="none")),
    ):
        validated = Camera(
            **{
                **{
                    f: getattr(derived, f)
                    for f in ("name", "K", "R", "t", "dist", "distortion_model", "width", "height", "unit")
                },
                **(fields or {}),
            }
        )
        assert derived == validated
        for arr in (derived.K, derived.R, derived.t, derived.dist):
            assert not arr.flags.writeable
        np.testing.assert_allclose(derived.projection_matrix, validated.projection_matrix)
    # The crop's own projection, not the original's cached one.
    assert not np.allclose(cam.cropped(10, 20, 300, 250).projection_matrix, cam.projection_matrix)


@pytest.mark.parametrize("model", ["plumb_bob", "rational_polynomial", "equidistant"])
def test_remap_to_on_a_coarse_grid_matches_the_exact_maps(rng, model):
    cam = random_camera(rng, model)
    for box in [
        (0, 0, cam.width, cam.height),
        (cam.width // 3, cam.height // 4, cam.width // 2, cam.height // 2),
    ]:
        target = cam.undistorted().cropped(*box).resized(128, 128)
        exact, coarse = cam.remap_to(target), cam.remap_to(target, step=4)
        assert coarse[0].shape == (128, 128) and coarse[0].dtype == np.float32
        seen = exact[0] != REMAP_OUTSIDE
        # Nodes (every 127/32-th pixel, corners included) are exact; in between, bilinear, with an
        # error that is a tiny fraction of a target pixel (source pixels per target pixel: scale).
        scale = (box[2] - box[0]) / 128
        for e, c in zip(exact, coarse):
            assert np.abs(e - c)[seen].max() / scale < 0.05
            assert np.abs(e[0, 0] - c[0, 0]) < 1e-3 and np.abs(e[-1, -1] - c[-1, -1]) < 1e-3
    # Where part of the target is unseen, the exact maps (with the sentinel) come back.
    half_turn = np.diag([-1.0, 1.0, -1.0])
    backwards = cam.undistorted().with_pose(half_turn @ cam.R, half_turn @ cam.t)
    assert np.all(cam.remap_to(backwards, step=4)[0] == REMAP_OUTSIDE)
    for bad in (0, -2, 1.5, True):
        with pytest.raises(ValueError, match="step"):
            cam.remap_to(target, step=bad)


def test_remap_to_other_centre_raises(rng):
    cam = random_camera(rng)
    with pytest.raises(CameraError, match="centre"):
        cam.remap_to(cam.with_pose(cam.R, cam.t + [100.0, 0, 0]))


def test_undistorted_with_pose_with_unit_replace(rng):
    cam = random_camera(rng, "plumb_bob")
    X = world_points(rng, 20)
    flat = cam.undistorted()
    assert flat.distortion_model == "none" and flat.dist.size == 0 and not flat.has_distortion
    np.testing.assert_allclose(flat.project(X), cam.project(X, distort=False))
    metres = cam.with_unit("m")
    assert metres.unit == "m"
    np.testing.assert_allclose(metres.t, cam.t / 1000.0)
    np.testing.assert_allclose(metres.project(X / 1000.0), cam.project(X), atol=1e-8)
    np.testing.assert_allclose(metres.center * units.MM_PER_M, cam.center)
    assert metres.with_unit("mm") == cam.replace(t=metres.with_unit("mm").t)  # float rounding only in t
    np.testing.assert_allclose(metres.with_unit("mm").t, cam.t, rtol=1e-15)
    with pytest.raises(CameraError, match="unit"):
        cam.with_unit("cm")
    other = random_camera(rng)
    moved = cam.with_pose(other.R, other.t)
    np.testing.assert_array_equal(moved.R, other.R)
    np.testing.assert_array_equal(moved.K, cam.K)
    assert cam.replace(name="x").name == "x"
    with pytest.raises(CameraError, match="R is not a rotation"):
        cam.replace(R=2 * np.eye(3))


def test_camera_is_immutable_comparable_picklable(rng):
    cam = random_camera(rng, "equidistant")
    with pytest.raises(dataclasses.FrozenInstanceError):
        cam.width = 3
    for arr in (cam.K, cam.R, cam.t, cam.dist, cam.projection_matrix, cam.center):
        assert not arr.flags.writeable
    K = np.array(cam.K)
    copy = Camera(
        name=cam.name,
        K=K,
        R=cam.R,
        t=cam.t,
        dist=cam.dist,
        distortion_model=cam.distortion_model,
        width=cam.width,
        height=cam.height,
        unit=cam.unit,
    )
    K[0, 0] = 1.0  # the camera holds its own copy
    assert copy == cam and hash(copy) == hash(cam)
    assert cam != cam.replace(name="other")
    cam.undistortion_maps()
    back = pickle.loads(pickle.dumps(cam))
    assert back == cam and not back.K.flags.writeable
    assert "_undistortion_maps" not in back.__dict__
    assert "equidistant" in repr(cam)


def test_distortion_model_inference_and_padding():
    K = [[500.0, 0, 320], [0, 500, 240], [0, 0, 1]]
    assert Camera(K=K, width=640, height=480).distortion_model == "none"
    cam = Camera(K=K, dist=[0.1, 0.01, 0, 0], width=640, height=480)
    assert cam.distortion_model == "plumb_bob" and cam.dist.tolist() == [0.1, 0.01, 0, 0, 0]
    assert (
        Camera(K=K, dist=np.ones((8, 1)) * 0.01, width=640, height=480).distortion_model
        == "rational_polynomial"
    )
    cam = Camera(K=K, dist=[0.1], distortion_model="equidistant", width=640, height=480)
    assert cam.dist.tolist() == [0.1, 0, 0, 0]
    assert Camera(K=K, dist=[0, 0, 0, 0, 0], distortion_model="none", width=640, height=480).dist.size == 0


K_OK = [[800.0, 0.0, 320.0], [0.0, 800.0, 240.0], [0.0, 0.0, 1.0]]
REFLECTION = np.diag([1.0, 1.0, -1.0])


@pytest.mark.parametrize(
    "fields, match",
    [
        ({"K": np.eye(4)}, r"K must have shape \(3, 3\)"),
        ({"K": [[np.nan, 0, 320], [0, 800, 240], [0, 0, 1]]}, "K contains non-finite"),
        ({"K": [[0.0, 0, 320], [0, 800, 240], [0, 0, 1]]}, "K is singular"),
        ({"K": [[800.0, 0, 320], [0, 0.0, 240], [0, 0, 1]]}, "K is singular"),
        ({"K": [[-800.0, 0, 320], [0, 800, 240], [0, 0, 1]]}, "positive focal"),
        ({"K": [[800.0, 0, 320], [5, 800, 240], [0, 0, 1]]}, "upper triangular"),
        ({"K": [[800.0, 0, 320], [0, 800, 240], [0, 0, 2]]}, "upper triangular"),
        ({"K": "K"}, "K must be a numeric"),
        ({"R": np.eye(3)[:2]}, r"R must have shape \(3, 3\)"),
        ({"R": [[1.0, 0.1, 0], [0, 1, 0], [0, 0, 1]]}, "R is not a rotation"),
        ({"R": REFLECTION}, "det"),
        ({"R": np.full((3, 3), np.inf)}, "R contains non-finite"),
        ({"t": [1.0, 2.0]}, "t must have 3 elements"),
        ({"t": np.zeros((3, 3))}, "t must be a vector"),
        ({"t": [0.0, np.nan, 0.0]}, "t contains non-finite"),
        ({"dist": [0.1] * 6, "distortion_model": "plumb_bob"}, "at most 5"),
        ({"dist": [0.1] * 5, "distortion_model": "equidistant"}, "at most 4"),
        ({"dist": [0.1] * 6}, "cannot infer"),
        ({"dist": [0.1], "distortion_model": "fisheye"}, "distortion_model must be one of"),
        ({"dist": [0.1], "distortion_model": "none"}, "takes no coefficients"),
        ({"dist": [np.nan]}, "dist contains non-finite"),
        ({"width": 0}, "width must be positive"),
        ({"height": -480}, "height must be positive"),
        ({"width": 640.0}, "width must be an integer"),
        ({"height": True}, "height must be an integer"),
        ({"unit": "cm"}, "unit must be one of"),
        ({"name": 3}, "name must be a string"),
    ],
)
def test_camera_validation(fields, match):
    kwargs = {"K": K_OK, "width": 640, "height": 480, **fields}
    with pytest.raises(CameraError, match=match):
        Camera(**kwargs)


def test_camera_error_is_value_error():
    assert issubclass(CameraError, ValueError) and issubclass(DistortionError, ValueError)


def test_cropped_and_resized_bad_input():
    cam = Camera(K=K_OK, width=640, height=480)
    with pytest.raises(CameraError, match="left must be an integer"):
        cam.cropped(1.5, 0, 100, 100)
    with pytest.raises(CameraError, match="empty box"):
        cam.cropped(100, 0, 100, 100)
    with pytest.raises(CameraError, match="width must be positive"):
        cam.resized(0, 10)
    with pytest.raises(ValueError, match="convention"):
        cam.resized(10, 10, convention="half")
    with pytest.raises(ValueError, match=r"X must have shape \(\.\.\., 3\)"):
        cam.project(np.zeros((4, 2)))


def test_reduced_camera_is_the_jpeg_decoders_reduced_image():
    """A JPEG decoded at 1/f (cv2.IMREAD_REDUCED_*: ceil sizes, pixel k averaging source pixels
    [k f, (k + 1) f)): the reduced camera projects where the image's content is."""
    import cv2

    cam = Camera(K=K_OK, width=1081, height=723, dist=[0.05, -0.01, 0.001, 0.0, 0.0])
    X = np.array([[0.1, -0.05, 2.0], [-0.3, 0.2, 3.0]])
    for f, flag in (
        (2, cv2.IMREAD_REDUCED_COLOR_2),
        (4, cv2.IMREAD_REDUCED_COLOR_4),
        (8, cv2.IMREAD_REDUCED_COLOR_8),
    ):
        small = cam.reduced(f)
        assert small.image_size == (-(-1081 // f), -(-723 // f))
        np.testing.assert_allclose(small.project(X), (cam.project(X) + 0.5) / f - 0.5, atol=1e-9)
        np.testing.assert_array_equal(small.dist, cam.dist)
        # A bright block of 16 x 16 source pixels at (64, 32) decodes to the block whose pixels
        # the reduced camera's pixel grid says it covers.
        img = np.zeros((723, 1081, 3), np.uint8)
        img[32:48, 64:80] = 255
        jpeg = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 100])[1]
        out = cv2.imdecode(jpeg, flag)
        assert out.shape[:2] == (small.height, small.width)
        ys, xs = np.nonzero(out[..., 0] > 128)
        centre = np.array([xs.mean(), ys.mean()])  # in reduced pixels
        np.testing.assert_allclose(centre, (np.array([71.5, 39.5]) + 0.5) / f - 0.5, atol=0.35)
    assert cam.reduced(1) is cam
    for bad in (0, -2, 1.5, True):
        with pytest.raises(CameraError, match="factor must be"):
            cam.reduced(bad)


def test_stack_projection_matrices(rng):
    cams = [random_camera(rng) for _ in range(4)]
    P = stack_projection_matrices(cams)
    assert P.shape == (4, 3, 4)
    for v, cam in enumerate(cams):
        np.testing.assert_array_equal(P[v], cam.projection_matrix)
    with pytest.raises(CameraError, match="mix units"):
        stack_projection_matrices([cams[0], cams[1].with_unit("m")])
    with pytest.raises(ValueError, match="empty"):
        stack_projection_matrices([])
    with pytest.raises(TypeError, match=r"cameras\[1\]"):
        stack_projection_matrices([cams[0], "cam"])


# --- ROS CameraInfo ------------------------------------------------------------------------


@pytest.mark.parametrize("model", ["plumb_bob", "rational_polynomial", "equidistant", "none"])
def test_camera_info_round_trip(rng, model):
    cam = random_camera(rng, model, name="left", unit="m")
    info = cam.to_camera_info()
    assert set(info) == {
        "width",
        "height",
        "distortion_model",
        "d",
        "k",
        "r",
        "p",
        "binning_x",
        "binning_y",
        "roi",
    }
    assert len(info["k"]) == 9 and len(info["r"]) == 9 and len(info["p"]) == 12
    assert set(info["roi"]) == {"x_offset", "y_offset", "height", "width", "do_rectify"}
    if model == "none":
        assert info["distortion_model"] == "plumb_bob" and info["d"] == [0.0] * 5
    back = Camera.from_camera_info(info, R=cam.R, t=cam.t, name="left", unit="m")
    assert back == cam
    # Rectified view of an un-rotated rectification: the pinhole camera with the same K.
    assert (
        Camera.from_camera_info(info, R=cam.R, t=cam.t, name="left", use_rectified=True) == cam.undistorted()
    )


def test_camera_info_ros1_keys_and_defaults():
    info = {
        "width": 640,
        "height": 480,
        "distortion_model": "plumb_bob",
        "D": [0.1, 0, 0, 0, 0],
        "K": sum(K_OK, []),
        "R": [0.0] * 9,
        "P": [0.0] * 12,
    }
    cam = Camera.from_camera_info(info)
    assert cam.unit == "m" and np.array_equal(cam.R, np.eye(3)) and not np.any(cam.t)
    assert cam.distortion_model == "plumb_bob" and cam.dist[0] == 0.1
    # Empty model with zero d, or a known model with all-zero d: no distortion.
    assert Camera.from_camera_info({**info, "distortion_model": "", "D": []}).distortion_model == "none"
    assert Camera.from_camera_info({**info, "D": [0.0] * 5}).distortion_model == "none"
    # ...but a zero-coefficient fisheye is still a fisheye (angles map linearly, not tan).
    fish = Camera.from_camera_info({**info, "distortion_model": "equidistant", "D": [0.0] * 4})
    assert fish.distortion_model == "equidistant"
    # rclpy hands fixed-size arrays as numpy and sequences as array.array.
    ros2 = {
        "width": 640,
        "height": 480,
        "distortion_model": "plumb_bob",
        "d": array.array("d", [0.1, 0, 0, 0, 0]),
        "k": np.array(sum(K_OK, [])),
        "r": np.eye(3).reshape(-1),
        "p": np.zeros(12),
    }
    assert Camera.from_camera_info(ros2) == cam


def test_camera_info_binning(rng):
    cam = random_camera(rng, "plumb_bob", unit="m")
    X = world_points(rng, 30) / 1000.0
    info = {**cam.to_camera_info(), "binning_x": 2, "binning_y": 4}
    binned = Camera.from_camera_info(info, R=cam.R, t=cam.t)
    assert (binned.width, binned.height) == (cam.width // 2, cam.height // 4)
    uv = cam.project(X)
    np.testing.assert_allclose(binned.project(X), (uv + 0.5) / [2, 4] - 0.5, atol=1e-9)
    ros = Camera.from_camera_info(info, R=cam.R, t=cam.t, binning_convention="published")
    np.testing.assert_allclose(ros.project(X), uv / [2, 4], atol=1e-9)
    assert binned.fx == pytest.approx(cam.fx / 2) and binned.fy == pytest.approx(cam.fy / 4)


def test_camera_info_roi(rng):
    cam = random_camera(rng, "rational_polynomial", unit="m")
    X = world_points(rng, 30) / 1000.0
    roi = {"x_offset": 100, "y_offset": 60, "width": 320, "height": 200, "do_rectify": False}
    info = {**cam.to_camera_info(), "roi": roi}
    sub = Camera.from_camera_info(info, R=cam.R, t=cam.t, name="cam")
    assert (sub.width, sub.height) == (320, 200)
    np.testing.assert_allclose(sub.project(X), cam.project(X) - [100, 60], atol=1e-9)
    assert sub == cam.cropped(100, 60, 420, 260)
    # Zero roi size: up to the image border. Roi then binning.
    sub = Camera.from_camera_info({**info, "roi": {**roi, "width": 0, "height": 0}})
    assert (sub.width, sub.height) == (cam.width - 100, cam.height - 60)
    both = Camera.from_camera_info({**info, "binning_x": 2, "binning_y": 2}, R=cam.R, t=cam.t)
    np.testing.assert_allclose(both.project(X), (cam.project(X) - [100, 60] + 0.5) / 2 - 0.5, atol=1e-9)
    assert (both.width, both.height) == (160, 100)


def test_camera_info_rectified_agrees_with_opencv(rng):
    cam = random_camera(rng, "plumb_bob", unit="m")
    angle = np.deg2rad(3.0)
    r = np.array([[1, 0, 0], [0, np.cos(angle), -np.sin(angle)], [0, np.sin(angle), np.cos(angle)]])
    K_rect = np.array([[700.0, 0, 330.0], [0, 700.0, 250.0], [0, 0, 1]])
    P = np.hstack([K_rect, [[-700.0 * 0.12], [0], [0]]])  # second camera of a 12 cm stereo pair
    info = {**cam.to_camera_info(), "r": r.reshape(-1).tolist(), "p": P.reshape(-1).tolist()}
    raw = Camera.from_camera_info(info, R=cam.R, t=cam.t, name="cam")
    rect = Camera.from_camera_info(info, R=cam.R, t=cam.t, name="cam", use_rectified=True)
    assert raw == cam
    assert rect.distortion_model == "none" and np.array_equal(rect.K, K_rect)
    X = world_points(rng, 50) / 1000.0
    ref = cv2.undistortPoints(
        raw.project(X)[:, None],
        cam.K,
        cam.dist,
        R=r,
        P=K_rect,
        criteria=(cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-15),
    )[:, 0]
    np.testing.assert_allclose(rect.project(X), ref, atol=1e-6)
    # The stereo column of P is ignored: R, t are this camera's own pose.
    info0 = {**info, "p": np.hstack([K_rect, np.zeros((3, 1))]).reshape(-1).tolist()}
    assert Camera.from_camera_info(info0, R=cam.R, t=cam.t, name="cam", use_rectified=True) == rect


INFO_OK = {
    "width": 640,
    "height": 480,
    "distortion_model": "plumb_bob",
    "d": [0.1, 0.0, 0.0, 0.0, 0.0],
    "k": sum(K_OK, []),
    "r": np.eye(3).reshape(-1).tolist(),
    "p": np.hstack([K_OK, np.zeros((3, 1))]).reshape(-1).tolist(),
}


@pytest.mark.parametrize(
    "change, kwargs, match",
    [
        ({"k": [np.nan] + INFO_OK["k"][1:]}, {}, r"info\['k'\] contains NaN"),
        ({"k": [0.0] + INFO_OK["k"][1:]}, {}, "zero focal length"),
        ({"k": [0.0] * 9}, {}, "zero focal length"),
        ({"k": INFO_OK["k"][:8]}, {}, r"info\['k'\] must have 9 elements"),
        ({"p": [1.0] * 11}, {"use_rectified": True}, r"info\['p'\] must have 12 elements"),
        ({"r": [1.0] * 8}, {"use_rectified": True}, r"info\['r'\] must have 9 elements"),
        ({"d": [0.1, np.inf]}, {}, r"info\['d'\] contains NaN or inf"),
        ({"d": [0.1] * 6}, {}, "takes at most 5"),
        ({"distortion_model": "fisheye"}, {}, "'fisheye' is not supported"),
        ({"distortion_model": ""}, {}, "distortion_model'] is empty"),
        ({"distortion_model": 3}, {}, "must be a string"),
        ({"width": 0}, {}, r"info\['width'\] must be positive"),
        ({"height": 480.5}, {}, r"info\['height'\] must be an integer"),
        ({"binning_x": -1}, {}, "binning_x"),
        ({"p": [0.0] * 12}, {"use_rectified": True}, "no rectified projection"),
        ({"r": [2.0, 0, 0, 0, 1, 0, 0, 0, 1]}, {"use_rectified": True}, r"info\['r'\] is not a rotation"),
        ({"roi": {"x_offset": 10, "y_offset": 0, "width": 0, "height": 0}}, {"use_rectified": True}, "roi"),
        ({"roi": {"x_offset": 700, "y_offset": 0, "width": 0, "height": 0}}, {}, "outside the image"),
        ({}, {"unit": "km"}, "unit must be one of"),
        ({}, {"R": REFLECTION}, "det"),
    ],
)
def test_camera_info_errors(change, kwargs, match):
    with pytest.raises(CameraError, match=match):
        Camera.from_camera_info({**INFO_OK, **change}, **kwargs)


def test_camera_info_missing_field():
    info = dict(INFO_OK)
    del info["k"]
    with pytest.raises(CameraError, match="missing field 'k'"):
        Camera.from_camera_info(info)


# --- CameraInfo hardening: only the used fields, numbers only, plausible intrinsics -----------

NAN_ROW = [math.nan] * 3


def _k(fx=800.0, fy=800.0, cx=320.0, cy=240.0, skew=0.0) -> list[float]:
    return [fx, skew, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]


def _p(K: list[float], fourth=(0.0, 0.0, 0.0)) -> list[float]:
    rows = np.array(K, dtype=np.float64).reshape(3, 3)
    return np.hstack([rows, np.array(fourth, dtype=np.float64)[:, None]]).reshape(-1).tolist()


@pytest.mark.parametrize("use_rectified", [False, True])
@pytest.mark.parametrize(
    "intrinsics, match",
    [
        # The fuzzer's finding: accepted, it gave reprojection errors of 3e28 px.
        (_k(fx=1e30, fy=1e30), r"fx = 1e\+30 px is implausible for a 640x480 image"),
        (_k(fy=1e30), r"fy = 1e\+30 px is implausible"),
        # Focal length in mm (a 4 mm lens), not pixels.
        (_k(fx=4.0, fy=4.0), "fx = 4 px is implausible"),
        (_k(fx=8e5, fy=8e5), "fx = 800000 px is implausible"),  # a calibration in um
        (_k(fx=-800.0), "fx = -800 px is implausible"),
        (_k(cx=-1000.0), "cx = -1000 px is implausible"),
        (_k(cy=1e6), "cy = 1e\\+06 px is implausible"),
        (_k(skew=200.0), "skew = 200 px is implausible for fx = 800 px"),
        (_k(skew=-200.0), "skew = -200 px is implausible"),
    ],
)
def test_camera_info_implausible_intrinsics_are_rejected(intrinsics, match, use_rectified):
    field = "p" if use_rectified else "k"
    info = {**INFO_OK, "k": intrinsics, "p": _p(intrinsics)}
    with pytest.raises(CameraError, match=rf"info\['{field}'\]: {match}"):
        Camera.from_camera_info(info, use_rectified=use_rectified)


def test_camera_info_focal_in_mm_of_a_full_hd_camera_is_rejected():
    info = {**INFO_OK, "width": 1920, "height": 1080, "k": _k(fx=4.0, fy=4.0, cx=960.0, cy=540.0)}
    with pytest.raises(CameraError, match=r"fx = 4 px is implausible for a 1920x1080 image \(expected 96"):
        Camera.from_camera_info(info)


def test_camera_info_plausibility_is_judged_on_the_calibrated_size():
    # A 64x48 roi far from the centre of a long lens: its principal point lies far outside the
    # roi and the focal length is 60 times its size, yet the calibration is a sound one.
    K = _k(fx=3800.0, fy=3800.0)
    roi = {"x_offset": 560, "y_offset": 420, "width": 64, "height": 48, "do_rectify": False}
    cam = Camera.from_camera_info({**INFO_OK, "k": K, "roi": roi})
    assert (cam.width, cam.height) == (64, 48) and cam.cx == pytest.approx(320.0 - 560.0)


@pytest.mark.parametrize(
    "change",
    [
        {"p": [math.nan] * 12},
        {"p": [1.0] * 11},
        {"p": [math.inf, 0.0, 0.0] + [0.0] * 9},
        {"p": "not a matrix"},
        {"p": None},
        {"r": NAN_ROW * 3},
        {"r": [2.0] * 9},  # not a rotation
        {"r": [1.0] * 8},
        {"r": None},
    ],
)
def test_raw_camera_ignores_the_rectified_fields(change):
    ref = Camera.from_camera_info(INFO_OK)
    assert Camera.from_camera_info({**INFO_OK, **change}) == ref
    # Absent altogether.
    info = {k: v for k, v in INFO_OK.items() if k not in ("r", "p")}
    assert Camera.from_camera_info(info) == ref


@pytest.mark.parametrize(
    "change, match",
    [
        ({"k": [math.nan] + INFO_OK["k"][1:]}, r"info\['k'\] contains NaN or inf"),
        ({"k": INFO_OK["k"][:4] + [math.inf] + INFO_OK["k"][5:]}, r"info\['k'\] contains NaN or inf"),
        ({"d": [0.1, math.nan, 0.0, 0.0, 0.0]}, r"info\['d'\] contains NaN or inf"),
        ({"d": [-math.inf]}, r"info\['d'\] contains NaN or inf"),
    ],
)
def test_raw_camera_rejects_non_finite_intrinsics_and_distortion(change, match):
    with pytest.raises(CameraError, match=match):
        Camera.from_camera_info({**INFO_OK, **change})


@pytest.mark.parametrize(
    "change",
    [
        {"k": [math.nan] * 9},
        {"k": [1.0] * 8},
        {"k": None},
        {"d": [math.nan] * 5},
        {"d": [0.1] * 20},
        {"distortion_model": "fisheye"},
        {"distortion_model": 3},
        # P's fourth column (the stereo baseline term) is not used.
        {"p": _p(sum(K_OK, []), fourth=(math.nan, math.inf, -math.inf))},
    ],
)
def test_rectified_camera_ignores_the_raw_fields_and_the_fourth_column_of_p(change):
    ref = Camera.from_camera_info(INFO_OK, use_rectified=True)
    assert ref.distortion_model == "none" and np.array_equal(ref.K, K_OK)
    assert Camera.from_camera_info({**INFO_OK, **change}, use_rectified=True) == ref
    info = {k: v for k, v in INFO_OK.items() if k not in ("k", "d", "distortion_model")}
    assert Camera.from_camera_info(info, use_rectified=True) == ref


@pytest.mark.parametrize("index", [0, 1, 2, 4, 5, 6, 8, 9, 10])  # the 3x3 part of P, row major
@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_rectified_camera_rejects_non_finite_values_in_the_3x3_part_of_p(index, bad):
    P = _p(sum(K_OK, []))
    P[index] = bad
    with pytest.raises(CameraError, match=r"info\['p'\] contains NaN or inf in its first three columns"):
        Camera.from_camera_info({**INFO_OK, "p": P}, use_rectified=True)
    r = [math.nan] + INFO_OK["r"][1:]
    with pytest.raises(CameraError, match=r"info\['r'\] contains NaN or inf"):
        Camera.from_camera_info({**INFO_OK, "r": r}, use_rectified=True)


@pytest.mark.parametrize("use_rectified", [False, True])
@pytest.mark.parametrize(
    "bad",
    [
        "1e3",  # a string that float() would read
        None,  # np.float64 makes it NaN
        True,  # and booleans 1.0
        np.bool_(False),
        b"\x00",
        1 + 2j,
        [1.0, 2.0],  # a nested list
    ],
    ids=["str", "None", "bool", "np_bool", "bytes", "complex", "list"],
)
def test_camera_info_fields_take_numbers_only(bad, use_rectified):
    field = "p" if use_rectified else "k"
    value = list(INFO_OK[field])
    value[1] = bad  # the skew: a zero there changes nothing, so only the type can be the error
    with pytest.raises(CameraError, match=rf"info\['{field}'\] must (be a list of numbers|have)"):
        Camera.from_camera_info({**INFO_OK, field: value}, use_rectified=use_rectified)
    # Whole fields of non-numbers too.
    for whole in (["800"] * len(value), [True] * len(value), [None] * len(value), "8" * len(value)):
        with pytest.raises(CameraError, match=rf"info\['{field}'\] must"):
            Camera.from_camera_info({**INFO_OK, field: whole}, use_rectified=use_rectified)
    if not use_rectified:
        with pytest.raises(CameraError, match=r"info\['d'\] must be a list of numbers"):
            Camera.from_camera_info({**INFO_OK, "d": [0.1, None, 0.0, 0.0, 0.0]})


def test_camera_info_numbers_of_any_numeric_type_are_accepted():
    ref = Camera.from_camera_info(INFO_OK)
    ints = {**INFO_OK, "k": [800, 0, 320, 0, 800, 240, 0, 0, 1]}
    assert Camera.from_camera_info(ints) == ref
    as_numpy = {**INFO_OK, "k": np.array(INFO_OK["k"], np.float32), "d": np.array(INFO_OK["d"], np.float64)}
    assert Camera.from_camera_info(as_numpy) == ref
    nested = {**INFO_OK, "k": K_OK, "d": array.array("d", INFO_OK["d"])}
    assert Camera.from_camera_info(nested) == ref


def _plausible_calibrations():
    from lt_core.camera import load_h36m_camera_parameters, load_qualisys_calibration, load_toml_rig
    from lt_core.datasets.pose2sim import demo_trial
    from lt_core.synth.rigs import h36m_rig, random_rig

    cams = [c for subject in load_h36m_camera_parameters().values() for c in subject.values()]
    trial = demo_trial("static")
    cams += load_qualisys_calibration(trial.calibration_qca) + load_toml_rig(trial.calibration_toml)
    cams += list(h36m_rig("S9").cameras)
    rng = np.random.default_rng(11)
    cams += [c for _ in range(5) for c in random_rig(4, rng, image_size=None).cameras]
    return cams


def test_real_calibrations_are_plausible():
    cams = _plausible_calibrations()
    assert len(cams) > 40
    sizes = {(c.width, c.height) for c in cams}
    assert {(1000, 1002), (1000, 1000), (1088, 1920)} <= sizes  # Human3.6M and Pose2Sim
    for cam in cams:
        info = cam.to_camera_info()
        assert Camera.from_camera_info(info, R=cam.R, t=cam.t, name=cam.name, unit=cam.unit) == cam
        assert (
            Camera.from_camera_info(info, R=cam.R, t=cam.t, name=cam.name, unit=cam.unit, use_rectified=True)
            == cam.undistorted()
        )


def test_human36m_intrinsics_are_plausible():
    # Human3.6M camera 54138969 (S1): 1000x1002 pixels.
    K = [[1145.04940459, 0.0, 512.54150496], [0.0, 1143.78109572, 515.45148698], [0.0, 0.0, 1.0]]
    check_intrinsics_plausible(K, 1000, 1002)
    d = [-0.20709891, 0.24777518, -0.00142447, -0.0009782, -0.00307515]
    info = {"width": 1000, "height": 1002, "distortion_model": "plumb_bob", "d": d, "k": sum(K, [])}
    cam = Camera.from_camera_info(info)
    assert (cam.width, cam.height) == (1000, 1002) and cam.fx == pytest.approx(1145.04940459)


def _shifted(value: float, direction: float) -> float:
    return float(np.nextafter(value, direction * math.inf))


def test_check_intrinsics_plausible_boundaries():
    width, height = 1920, 1080
    lo, hi = (r * width for r in FOCAL_RANGE_PER_SIDE)
    assert (lo, hi) == pytest.approx((96.0, 192000.0))

    def K(fx=1000.0, fy=1000.0, cx=960.0, cy=540.0, skew=0.0):
        return np.array(_k(fx, fy, cx, cy, skew)).reshape(3, 3)

    for fx, fy in ((lo, lo), (hi, hi), (lo, hi)):
        check_intrinsics_plausible(K(fx=fx, fy=fy), width, height)
    for name in ("fx", "fy"):
        for f in (_shifted(lo, -1), _shifted(hi, 1), 0.0, -1000.0, 1e30):
            with pytest.raises(CameraError, match=rf"cal: {name} = .* implausible for a 1920x1080 image"):
                check_intrinsics_plausible(K(**{name: f}), width, height, "cal")
    for name, size in (("cx", width), ("cy", height)):
        margin = PRINCIPAL_POINT_MARGIN * size
        for c in (-margin, size + margin, 0.0, size):
            check_intrinsics_plausible(K(**{name: c}), width, height)
        for c in (_shifted(-margin, -1), _shifted(size + margin, 1)):
            with pytest.raises(CameraError, match=rf"{name} = .* implausible"):
                check_intrinsics_plausible(K(**{name: c}), width, height)
    most = MAX_SKEW_PER_FX * 1000.0
    for skew in (most, -most):
        check_intrinsics_plausible(K(skew=skew), width, height)
    for skew in (_shifted(most, 1), _shifted(-most, -1)):
        with pytest.raises(CameraError, match="skew = .* implausible for fx = 1000 px"):
            check_intrinsics_plausible(K(skew=skew), width, height)
    # The larger side sets the focal range, whatever the orientation.
    check_intrinsics_plausible(K(fx=lo, fy=lo, cx=540.0, cy=960.0), height, width)
    # Bad arguments.
    with pytest.raises(CameraError, match="contains non-finite"):
        check_intrinsics_plausible(K(fx=math.nan), width, height)
    with pytest.raises(CameraError, match=r"must have shape \(3, 3\)"):
        check_intrinsics_plausible(np.eye(2), width, height)
    for w, h in ((0, 1080), (1920, -1), (1920.0, 1080), (True, 1080)):
        with pytest.raises(CameraError, match="width|height"):
            check_intrinsics_plausible(K(), w, h)


def test_the_camera_constructor_does_not_judge_plausibility(rng):
    # Crops derived from a valid camera may have their principal point anywhere.
    cam = random_camera(rng, "plumb_bob")
    crop = cam.cropped(cam.width - 20, cam.height - 20, cam.width, cam.height)
    with pytest.raises(CameraError, match="implausible"):
        check_intrinsics_plausible(crop.K, crop.width, crop.height)
    assert np.array_equal(Camera(K=crop.K, width=crop.width, height=crop.height).K, crop.K)


# --- units ---------------------------------------------------------------------------------


def test_units():
    assert units.UNITS == ("mm", "m") and units.MM_PER_M == 1000.0
    assert units.to_metres(1500.0, "mm") == 1.5 and units.to_metres(1.5, "m") == 1.5
    assert units.from_metres(1.5, "mm") == 1500.0 and units.from_metres(2.0, "m") == 2.0
    np.testing.assert_array_equal(units.to_metres(np.array([1000.0, 10.0]), "mm"), [1.0, 0.01])
    assert torch.equal(units.from_metres(torch.tensor([0.25]), "mm"), torch.tensor([250.0]))
    assert units.convert(3.0, "m", "mm") == 3000.0 and units.unit_scale("mm", "m") == 1e-3
    for bad in ("cm", None, "M"):
        with pytest.raises(units.UnitError, match="unit must be one of"):
            units.to_metres(1.0, bad)
    assert issubclass(units.UnitError, ValueError)


def test_pad_to_camera_restores_encoder_crops_only():
    from lt_core.camera import pad_to_camera

    cam = Camera(name="c", K=[[500.0, 0, 544], [0, 500.0, 960], [0, 0, 1]], width=1088, height=1920)
    image = np.full((1920, 1080, 3), 7, np.uint8)
    padded = pad_to_camera(image, cam)
    assert padded.shape == (1920, 1088, 3) and (padded[:, :1080] == 7).all() and (padded[:, 1080:] == 0).all()
    same = np.zeros((1920, 1088, 3), np.uint8)
    assert pad_to_camera(same, cam) is same
    assert pad_to_camera(np.zeros((1920, 1060, 3), np.uint8), cam) is None  # 28 px: not a crop
    assert pad_to_camera(np.zeros((1920, 1080, 3), np.uint8), cam, max_pad=0) is None
    assert pad_to_camera(np.zeros((1920, 1090, 3), np.uint8), cam) is None  # larger than calibrated
