"""Crop + resize (+ undistortion) of views: the patch content agrees with the patch camera."""

import numpy as np
import pytest
import torch

from lt_core.camera import Camera, load_h36m_camera_parameters
from lt_core.pipeline.preprocess import box_around_points, crop_view, normalize_patches, square_box


def _dot_image(camera: Camera, point: np.ndarray, radius: float = 2.5) -> np.ndarray:
    """A black image of ``camera`` with a Gaussian dot where ``point`` projects (with distortion)."""
    u, v = camera.project(point[None])[0]
    yy, xx = np.mgrid[0 : camera.height, 0 : camera.width]
    img = 255.0 * np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * radius**2))
    return np.repeat(img[:, :, None], 3, axis=2).astype(np.uint8)


def _centroid(img: np.ndarray) -> np.ndarray:
    w = img[:, :, 0].astype(np.float64)
    w[w < 10] = 0
    yy, xx = np.mgrid[0 : img.shape[0], 0 : img.shape[1]]
    return np.array([(w * xx).sum() / w.sum(), (w * yy).sum() / w.sum()])


@pytest.fixture(scope="module")
def h36m_camera():
    return load_h36m_camera_parameters()["S9"]["54138969"]


@pytest.mark.parametrize("distorted", [True, False])
@pytest.mark.parametrize("out", [64, 192])
def test_patch_content_matches_patch_camera(h36m_camera, distorted, out):
    camera = h36m_camera if distorted else h36m_camera.undistorted()
    point = np.array([350.0, -250.0, 1100.0])  # a point in the capture volume, mm
    img = _dot_image(camera, point, radius=4.0)
    centre = camera.project(point[None], distort=False)[0]
    box = square_box((centre[0] - 150, centre[1] - 120, centre[0] + 130, centre[1] + 160))
    patch, patch_cam = crop_view(img, camera, box, (out, out))
    assert patch.shape == (out, out, 3)
    expected = patch_cam.project(point[None])[0]
    scale = out / (box[2] - box[0])
    # The dot is blurred by the resampling; its centroid stays put to a fraction of a patch pixel.
    assert np.linalg.norm(_centroid(patch) - expected) < max(0.35, 0.6 * scale)


def test_published_convention_keeps_content_and_changes_camera(h36m_camera):
    img = np.zeros((h36m_camera.height, h36m_camera.width, 3), np.uint8)
    box = (100, 100, 500, 500)
    p_exact, c_exact = crop_view(img, h36m_camera, box, (96, 96), "exact")
    p_pub, c_pub = crop_view(img, h36m_camera, box, (96, 96), "published")
    np.testing.assert_array_equal(p_exact, p_pub)
    # Published: u * s, exact: (u + 0.5) * s - 0.5 -> principal points differ by 0.5 (1 - s).
    s = 96 / 400
    np.testing.assert_allclose(c_exact.K[0, 2] - c_pub.K[0, 2], 0.5 * s - 0.5, atol=1e-9)


def test_box_outside_image_is_black(h36m_camera):
    img = np.full((h36m_camera.height, h36m_camera.width, 3), 200, np.uint8)
    patch, _ = crop_view(img, h36m_camera.undistorted(), (-400, -400, 0, 0), (32, 32))
    assert patch.max() == 0


def test_box_helpers():
    np.testing.assert_allclose(square_box((0, 0, 10, 20), scale=1.5), (-10, -5, 20, 25))
    with pytest.raises(ValueError, match="box"):
        square_box((0, 0, -1, 5))
    assert box_around_points(np.array([[np.nan, 1.0], [2.0, 3.0]]), 1.0, 1.0) is None
    b = box_around_points(np.array([[0.0, 0.0], [10.0, 4.0], [np.nan, np.nan]]), 1.2, 1.0)
    np.testing.assert_allclose(b, (-1, -4, 11, 8))


def test_normalize_patches_orders_and_statistics():
    patches = np.zeros((2, 4, 4, 3), np.uint8)
    patches[..., 0] = 255  # red in RGB
    x = normalize_patches(patches, "rgb", "bgr", mean=(0.0, 0.0, 0.0), std=(1.0, 1.0, 1.0))
    assert x.shape == (2, 3, 4, 4)
    assert torch.all(x[:, 2] == 1.0) and torch.all(x[:, 0] == 0.0)  # red moved to the last channel
    y = normalize_patches(patches, "rgb", "rgb", mean=(0.5, 0.5, 0.5), std=(0.5, 0.5, 0.5))
    assert torch.allclose(y[:, 0], torch.ones(1)) and torch.allclose(y[:, 1], -torch.ones(1))
    with pytest.raises(ValueError, match="colour"):
        normalize_patches(patches, "rgba", "rgb", (0, 0, 0), (1, 1, 1))
