"""Pictures of skeletons (lt_core.tools.visualize): drawn where the cameras project them."""

import numpy as np
import pytest

from lt_core.camera import Camera
from lt_core.skeleton import NUM_JOINTS
from lt_core.tools.visualize import ESTIMATE_RGB, draw_skeleton, overlay_views, save_figure, save_gif


def _camera(name="c", x=0.0):
    K = np.array([[500.0, 0, 160], [0, 500.0, 120], [0, 0, 1]])
    return Camera(name=name, K=K, R=np.eye(3), t=np.array([x, 0.0, 3000.0]), width=320, height=240)


def _pose():
    rng = np.random.default_rng(0)
    return rng.uniform(-400, 400, size=(NUM_JOINTS, 3))


def test_joints_are_drawn_at_their_projections_and_invalid_ones_are_not():
    cam, pose = _camera(), _pose()
    valid = np.ones(NUM_JOINTS, bool)
    valid[3] = False
    img = draw_skeleton(np.zeros((240, 320, 3), np.uint8), cam.project(pose), valid)
    uv = cam.project(pose).round().astype(int)
    for j in range(NUM_JOINTS):
        x, y = uv[j]
        if 0 <= x < 320 and 0 <= y < 240 and j != 3:
            assert (img[max(0, y - 1) : y + 2, max(0, x - 1) : x + 2] == ESTIMATE_RGB).all(axis=-1).any(), j
    # Non-finite points are skipped, not drawn at the origin or crashing OpenCV.
    bad = cam.project(pose)
    bad[:] = np.nan
    assert draw_skeleton(np.zeros((240, 320, 3), np.uint8), bad).sum() == 0


def test_overlay_tiles_views_and_files_are_written(tmp_path):
    cams = [_camera(str(k), x=100.0 * k) for k in range(4)]
    images = [np.full((240, 320, 3), 40 * k, np.uint8) for k in range(4)]
    tiled = overlay_views(images, cams, _pose(), _pose() + 30.0, tile_width=160, labels=list("abcd"))
    assert tiled.shape == (240, 320, 3) and tiled.dtype == np.uint8  # 2 x 2 tiles of 160 x 120
    png = save_figure(tmp_path / "f.png", tiled, _pose(), _pose() + 30.0, title="t")
    gif = save_gif([tiled, tiled[::-1]], tmp_path / "f.gif", fps=5)
    from PIL import Image

    assert png.stat().st_size > 1000 and Image.open(gif).n_frames == 2
    with pytest.raises(ValueError):
        save_gif([], tmp_path / "none.gif")
