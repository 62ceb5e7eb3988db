"""Rotated person crops rendered through the lens: geometry of the crop camera and pixels."""

import math

import numpy as np
import pytest

from lt_core.camera import Camera
from lt_core.pipeline.preprocess import crop_rotated_view, rotated_crop_camera, upright_angle


def _camera(dist=(0.0, 0.0, 0.0, 0.0)):
    K = [[1150.0, 0.0, 512.0], [0.0, 1148.0, 500.0], [0.0, 0.0, 1.0]]
    a = 0.3
    R = np.array([[math.cos(a), 0.0, math.sin(a)], [0.0, 1.0, 0.0], [-math.sin(a), 0.0, math.cos(a)]])
    return Camera(name="c", K=K, R=R, t=[10.0, -20.0, 4000.0], dist=list(dist), width=1024, height=1000)


@pytest.mark.parametrize("angle", [0.0, 0.7, math.pi / 2, -2.5])
def test_crop_camera_maps_the_roi_onto_the_crop(angle):
    cam = _camera()
    centre, side, size = np.array([600.0, 420.0]), 300.0, 256
    crop = rotated_crop_camera(cam, centre, side, angle, size)
    # World points whose pinhole pixels are the ROI centre and a point along `angle` at half a side.
    direction = np.array([math.cos(angle), math.sin(angle)])
    perpendicular = np.array([-math.sin(angle), math.cos(angle)])  # 90 degrees clockwise (y down)
    pix = np.stack([centre, centre + 0.5 * side * direction, centre + 0.5 * side * perpendicular])
    depth = 3000.0
    rays = np.linalg.solve(cam.K, np.concatenate([pix, np.ones((3, 1))], axis=1).T).T
    X = ((rays * depth) - cam.t) @ cam.R  # camera frame -> world (R orthonormal)
    np.testing.assert_allclose(cam.project(X, distort=False), pix, atol=1e-6)
    uv = crop.project(X, distort=False)
    mid = 0.5 * (size - 1)
    np.testing.assert_allclose(uv[0], [mid, mid], atol=1e-6)
    # Half a side along `angle` -> half the crop along +x; the perpendicular -> +y (square pixels
    # of the mean focal length: fx and fy differ by 0.2 %, so within 0.3 px here).
    np.testing.assert_allclose(uv[1], [mid + 0.5 * size, mid], atol=0.3)
    np.testing.assert_allclose(uv[2], [mid, mid + 0.5 * size], atol=0.3)


def test_upright_angle():
    assert upright_angle((0.0, -1.0)) == pytest.approx(0.0)
    assert upright_angle((1.0, 0.0)) == pytest.approx(math.pi / 2)
    cam = _camera()
    # A person lying with the head towards +x: after the crop the head is above the hips.
    hips, head = np.array([400.0, 500.0]), np.array([700.0, 500.0])
    crop = rotated_crop_camera(cam, 0.5 * (hips + head), 500.0, upright_angle(head - hips), 128)
    K_inv = np.linalg.inv(cam.K)
    X = (np.stack([K_inv @ [*hips, 1.0], K_inv @ [*head, 1.0]]) * 2500.0 - cam.t) @ cam.R
    (hx, hy), (tx, ty) = crop.project(X, distort=False)
    assert ty < hy - 50 and abs(tx - hx) < 1.0


def test_rendered_crop_shows_the_source_pixels_through_the_lens():
    cam = _camera(dist=(-0.2, 0.05, 0.001, -0.0005))
    rng = np.random.default_rng(0)
    image = np.zeros((cam.height, cam.width, 3), np.uint8)
    # Smooth image so that interpolation and area reduction agree: a gradient plus a bright disc.
    yy, xx = np.mgrid[: cam.height, : cam.width]
    image[..., 0] = (xx / cam.width * 255).astype(np.uint8)
    image[..., 1] = (yy / cam.height * 255).astype(np.uint8)
    disc_raw = np.array([640.0, 380.0])
    image[(xx - disc_raw[0]) ** 2 + (yy - disc_raw[1]) ** 2 < 30**2, 2] = 255
    centre = cam.undistort_points(disc_raw[None])[0]
    for side, angle in ((200.0, 0.0), (700.0, 0.4 + rng.uniform())):  # 700 px: reduced first (factor 5)
        patch, crop = crop_rotated_view(image, cam, centre, side, angle, 128)
        assert patch.shape == (128, 128, 3) and patch.dtype == np.uint8
        # The disc's centre lands in the crop's middle, wherever the crop turns.
        ys, xs = np.nonzero(patch[..., 2] > 128)
        np.testing.assert_allclose([xs.mean(), ys.mean()], [63.5, 63.5], atol=1.0)
        # Gradient pixels: each crop pixel holds the raw pixel its ray hits (undistorted, turned).
        probe = np.array([[20.0, 100.0], [110.0, 15.0]])
        K_inv = np.linalg.inv(crop.K)
        X = (np.stack([K_inv @ [*p, 1.0] for p in probe]) * 3000.0 - crop.t) @ crop.R
        raw = cam.project(X)  # with distortion
        for (u, v), (x, y) in zip(probe.astype(int), raw):
            assert abs(int(patch[v, u, 0]) - x / cam.width * 255) < 4
            assert abs(int(patch[v, u, 1]) - y / cam.height * 255) < 4


def test_rotated_crop_rejects_bad_rois():
    cam = _camera()
    bad = (((np.nan, 1.0), 10.0, 0.0), ((1.0, 1.0), 0.0, 0.0), ((1.0, 1.0), 5.0, np.inf))
    for centre, side, angle in bad:
        with pytest.raises(ValueError):
            rotated_crop_camera(cam, centre, side, angle, 64)
