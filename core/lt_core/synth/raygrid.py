"""The rays of a camera's pixels: undistorted normalised coordinates, computed lazily in tiles.

Every pixel of a (distorted) camera image is a ray of the camera model: the pixel's undistorted
normalised coordinates ``(x, y)`` come from ``Camera.undistort_points`` of the pixel centre, so
the ray in the camera frame is ``t * (x, y, 1)`` and lens distortion is the camera model's own,
exactly. Rays depend on the intrinsics only, so cameras with the same lens share one grid
(``ray_grid``).
"""

from __future__ import annotations

import numpy as np
import torch

from ..camera import Camera

__all__ = ["RayGrid", "ray_grid"]

_TILE = 64  # pixels per side of the lazily computed ray tiles
_MAX_SHARED_GRIDS = 16  # grids kept by ray_grid (a few rigs' lenses)


class RayGrid:
    """Undistorted normalised coordinates (x, y) of every pixel centre of one camera's image.

    Computed with ``Camera.undistort_points`` (the camera model's exact inversion), lazily in
    tiles of 64x64 pixels: a full 1000x1000 grid costs seconds, and a person covers a small part
    of the image. NaN where the distortion model cannot be inverted (no ray: background).
    ``approximate()`` gives the whole image from a coarse exact grid with bilinear interpolation,
    for the background only (floor), never for the body.
    """

    def __init__(self, camera: Camera):
        self.camera = camera
        self.width, self.height = camera.width, camera.height
        self.x = np.full((self.height, self.width), np.nan, dtype=np.float32)
        self.y = np.full((self.height, self.width), np.nan, dtype=np.float32)
        self._done = np.zeros((-(-self.height // _TILE), -(-self.width // _TILE)), dtype=bool)
        self._approx = None

    def _undistort(self, uv: np.ndarray) -> np.ndarray:
        # One thread: on a shared few-core machine torch's thread pool makes this many times
        # slower (measured 12x on 2 busy cores); restored afterwards.
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            pinhole = self.camera.undistort_points(uv)
        finally:
            torch.set_num_threads(threads)
        K = self.camera.K
        y = (pinhole[..., 1] - K[1, 2]) / K[1, 1]
        x = (pinhole[..., 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
        return np.stack([x, y], axis=-1)

    def get(self, top: int, left: int, bottom: int, right: int) -> tuple[np.ndarray, np.ndarray]:
        """(x, y) views of the rows top:bottom and columns left:right (computed if needed)."""
        ty0, ty1 = top // _TILE, -(-bottom // _TILE)
        tx0, tx1 = left // _TILE, -(-right // _TILE)
        todo = np.argwhere(~self._done[ty0:ty1, tx0:tx1]) + [ty0, tx0]
        if len(todo):
            blocks = []
            for ty, tx in todo:
                v, u = np.mgrid[
                    ty * _TILE : min((ty + 1) * _TILE, self.height),
                    tx * _TILE : min((tx + 1) * _TILE, self.width),
                ]
                blocks.append((v.reshape(-1), u.reshape(-1)))
            rows = np.concatenate([b[0] for b in blocks])
            cols = np.concatenate([b[1] for b in blocks])
            xy = self._undistort(np.stack([cols, rows], axis=-1).astype(np.float64))
            self.x[rows, cols] = xy[:, 0]
            self.y[rows, cols] = xy[:, 1]
            self._done[todo[:, 0], todo[:, 1]] = True
        return self.x[top:bottom, left:right], self.y[top:bottom, left:right]

    def approximate(self, step: int = 8) -> tuple[np.ndarray, np.ndarray]:
        """(x, y) of the whole image, bilinear between exact values on a grid every ``step`` pixels."""
        if self._approx is None:
            us = np.unique(np.append(np.arange(0, self.width, step), self.width - 1)).astype(np.float64)
            vs = np.unique(np.append(np.arange(0, self.height, step), self.height - 1)).astype(np.float64)
            gu, gv = np.meshgrid(us, vs)
            xy = self._undistort(np.stack([gu, gv], axis=-1)).astype(np.float32)
            iu = np.minimum(np.arange(self.width) // step, len(us) - 2)
            iv = np.minimum(np.arange(self.height) // step, len(vs) - 2)
            fu = ((np.arange(self.width) - us[iu]) / (us[iu + 1] - us[iu])).astype(np.float32)[None, :, None]
            fv = ((np.arange(self.height) - vs[iv]) / (vs[iv + 1] - vs[iv])).astype(np.float32)[:, None, None]
            g = xy
            top = g[iv][:, iu] * (1 - fu) + g[iv][:, iu + 1] * fu
            bot = g[iv + 1][:, iu] * (1 - fu) + g[iv + 1][:, iu + 1] * fu
            full = top * (1 - fv) + bot * fv
            self._approx = (full[..., 0], full[..., 1])
        return self._approx

    def footprint(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the normalised coordinates the image sees (from its border)."""
        if not hasattr(self, "_footprint"):
            w, h = self.width - 1.0, self.height - 1.0
            s = np.linspace(0, 1, 33)
            border = np.concatenate(
                [
                    np.stack([s * w, 0 * s], -1),
                    np.stack([s * w, 0 * s + h], -1),
                    np.stack([0 * s, s * h], -1),
                    np.stack([0 * s + w, s * h], -1),
                ]
            )
            # Pixels up to half a pixel beyond the border centres still belong to the image.
            border = border + np.sign(border - [w / 2, h / 2]) * 0.5
            xy = self._undistort(border)
            xy = xy[np.isfinite(xy).all(axis=1)]
            if len(xy) == 0:
                self._footprint = (0.0, 0.0, 0.0, 0.0)
            else:
                lo, hi = xy.min(axis=0), xy.max(axis=0)
                pad = 0.02 * (hi - lo)
                self._footprint = (lo[0] - pad[0], hi[0] + pad[0], lo[1] - pad[1], hi[1] + pad[1])
        return self._footprint


_RAY_GRIDS: dict = {}


def ray_grid(camera: Camera) -> RayGrid:
    """The shared ``RayGrid`` of a camera's intrinsics (pose does not change the rays in its frame)."""
    key = (camera.K.tobytes(), camera.dist.tobytes(), camera.distortion_model, camera.width, camera.height)
    grid = _RAY_GRIDS.get(key)
    if grid is None:
        # A few rigs at a time; older grids are dropped so long runs with random rigs stay bounded.
        if len(_RAY_GRIDS) >= _MAX_SHARED_GRIDS:
            _RAY_GRIDS.pop(next(iter(_RAY_GRIDS)))
        grid = _RAY_GRIDS[key] = RayGrid(camera.replace(R=np.eye(3), t=np.zeros(3)))
    return grid
