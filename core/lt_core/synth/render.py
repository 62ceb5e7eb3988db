"""Ray casting renderer for synthetic multi-camera images of a body made of simple volumes.

Every pixel of a (distorted) camera image is a ray of the camera model: the pixel's undistorted
normalised coordinates ``(x, y)`` come from ``Camera.undistort_points`` of the pixel centre, so
the ray in the camera frame is ``t * (x, y, 1)`` and lens distortion is the camera model's own,
exactly. With that parametrisation the ray parameter ``t`` is the depth along the optical axis,
which is what the depth buffer holds.

Primitives (spheres, capsules, ellipsoids, boxes, closed cylinders) are intersected analytically;
the nearest hit wins, so self-occlusion and occluding objects are resolved by depth. Intersection
formulas are written with cross products (Lagrange's identity) instead of ``b^2 - a c``: that
avoids the cancellation of two ~1e7 mm^2 terms, so float32 per-pixel arrays are accurate enough.

Speed: each primitive is intersected only inside its own pixel rectangle (the exact bounds of its
bounding spheres in the pinhole plane, mapped through the distortion), so the cost follows the
body's size on the image, not the image size.

Colours are float RGB in [0, 1] while shading; rendered views (``ViewRender.rgb``) and
``finish_image`` are uint8 **RGB** (H, W, 3). OpenCV writes BGR: convert with
``cv2.cvtColor(img, cv2.COLOR_RGB2BGR)`` before ``cv2.imwrite`` (the dataset writer does).

Rays are exact per pixel centre (no anti-aliasing): edges are hard, camera blur softens them.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch

from ..camera import Camera

__all__ = [
    "Box",
    "Capsule",
    "Cylinder",
    "Ellipsoid",
    "Floor",
    "Item",
    "Light",
    "Material",
    "NoiseField",
    "RayGrid",
    "Sphere",
    "ViewRender",
    "ViewRenderer",
    "finish_image",
    "random_background",
    "ray_grid",
]

_NEAR_MM = 50.0  # primitives closer to a camera than this are not drawn in it (see ViewRenderer.render)
_RECT_SAMPLES = 9  # samples per edge of a pinhole-plane rectangle when mapping it through the distortion
_RECT_MARGIN_PX = 2  # covers the curvature of a distorted edge between samples
_TILE = 64  # pixels per side of the lazily computed ray tiles


# ---------------------------------------------------------------------------------------------
# Primitives. World coordinates on construction; ``in_camera`` gives the same shape in a camera
# frame (x_cam = R X + t), where ``hit`` and ``surface`` work on rays (x, y, 1).


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v)
    if not np.isfinite(n) or n == 0:
        raise ValueError(f"direction must be a finite non-zero vector, got {v.tolist()}")
    return v / n


def cross3(a, b) -> np.ndarray:
    """Cross product of two 3-vectors (np.cross costs ~20x more for single vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _perpendicular_frame(e: np.ndarray) -> np.ndarray:
    """(3, 3) rotation whose third column is the unit vector ``e`` (columns: u, w, e)."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(e[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = cross3(helper, e)
    u /= np.linalg.norm(u)
    return np.stack([u, cross3(e, u), e], axis=1)


def _orthonormal(axes) -> np.ndarray:
    """Nearest rotation to ``axes`` (columns), so ellipsoid/box frames are exact rotations."""
    a = np.asarray(axes, dtype=np.float64)
    if a.shape != (3, 3) or not np.isfinite(a).all():
        raise ValueError(f"axes must be a finite (3, 3) matrix, got shape {a.shape}")
    u, _, vt = np.linalg.svd(a)
    r = u @ vt
    if np.linalg.det(r) < 0:
        u[:, -1] *= -1
        r = u @ vt
    return r


def _lin(c) -> tuple[np.float32, np.float32, np.float32]:
    """Coefficients of ``d . c`` for d = (x, y, 1) as float32 scalars."""
    return np.float32(c[0]), np.float32(c[1]), np.float32(c[2])


def _dot_d(c, x, y):
    cx, cy, cz = _lin(c)
    return x * cx + y * cy + cz


def _cross_d_sq(c, x, y):
    """|d x c|^2 for d = (x, y, 1)."""
    cx, cy, cz = _lin(c)
    a = y * cz - cy
    b = cx - x * cz
    g = x * cy - y * cx
    return a * a + b * b + g * g


def _sphere_t(center, radius, x, y, a):
    """Nearest positive depth of the ray hits with a sphere (inf where missed)."""
    disc = a * np.float32(radius * radius) - _cross_d_sq(center, x, y)
    with np.errstate(invalid="ignore"):
        t = (_dot_d(center, x, y) - np.sqrt(disc)) / a
    return np.where((disc >= 0) & (t > 0), t, np.float32(np.inf))


@dataclass(frozen=True)
class Sphere:
    center: np.ndarray
    radius: float

    def __post_init__(self):
        object.__setattr__(self, "center", np.asarray(self.center, dtype=np.float64).reshape(3))
        if not self.radius > 0:
            raise ValueError(f"radius must be positive, got {self.radius}")

    def in_camera(self, R, t) -> "Sphere":
        return Sphere(R @ self.center + t, self.radius)

    def support_spheres(self):
        return self.center[None], np.array([self.radius])

    def hit(self, x, y):
        return _sphere_t(self.center, self.radius, x, y, x * x + y * y + np.float32(1))

    def surface(self, x, y, t):
        q = np.stack([x * t, y * t, t], axis=-1)
        rel = q - self.center.astype(np.float32)
        return rel / np.float32(self.radius), rel


def _init_segment(item) -> None:
    """Normalise the end points and check the radius of a segment primitive (frozen)."""
    object.__setattr__(item, "p0", np.asarray(item.p0, dtype=np.float64).reshape(3))
    object.__setattr__(item, "p1", np.asarray(item.p1, dtype=np.float64).reshape(3))
    if not item.radius > 0:
        raise ValueError(f"radius must be positive, got {item.radius}")


@dataclass(frozen=True)
class Capsule:
    """Segment ``p0``-``p1`` with a radius: a cylinder with hemispherical ends.

    Local coordinates for textures: (u, w, s), s along the axis from ``p0`` in mm.
    """

    p0: np.ndarray
    p1: np.ndarray
    radius: float

    def __post_init__(self):
        _init_segment(self)

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.p1 - self.p0))

    def _frame(self) -> np.ndarray:
        # A degenerate (zero length) capsule is a sphere; any axis serves.
        v = self.p1 - self.p0
        e = v / np.linalg.norm(v) if np.linalg.norm(v) > 1e-9 else np.array([0.0, 0.0, 1.0])
        return _perpendicular_frame(e)

    def in_camera(self, R, t) -> "Capsule":
        return Capsule(R @ self.p0 + t, R @ self.p1 + t, self.radius)

    def support_spheres(self):
        return np.stack([self.p0, self.p1]), np.array([self.radius, self.radius])

    def hit(self, x, y):
        a = x * x + y * y + np.float32(1)
        t = np.minimum(_sphere_t(self.p0, self.radius, x, y, a), _sphere_t(self.p1, self.radius, x, y, a))
        length = self.length
        if length <= 1e-6:
            return t
        e = (self.p1 - self.p0) / length
        de = _dot_d(e, x, y)
        A = a - de * de  # |d x e|^2: zero only for rays along the axis, where the end spheres hit first
        p0e = float(self.p0 @ e)
        B = _dot_d(self.p0 - p0e * e, x, y)
        det = _dot_d(cross3(self.p0, e), x, y)  # d . (p0 x e)
        disc = A * np.float32(self.radius ** 2) - det * det
        with np.errstate(invalid="ignore", divide="ignore"):
            tc = (B - np.sqrt(disc)) / A
        s = tc * de - np.float32(p0e)
        ok = (disc >= 0) & (A > 1e-12) & (tc > 0) & (s >= 0) & (s <= np.float32(length))
        return np.where(ok, np.minimum(t, tc), t)

    def surface(self, x, y, t):
        q = np.stack([x * t, y * t, t], axis=-1)
        frame = self._frame().astype(np.float32)
        rel = q - self.p0.astype(np.float32)
        local = rel @ frame
        # The closest point of the segment gives the normal on the cylinder and on both caps.
        s = np.clip(local[:, 2], 0, np.float32(self.length))
        normal = (rel - s[:, None] * frame[:, 2]) / np.float32(self.radius)
        return normal, local


def _init_oriented(item, sizes_field: str) -> None:
    """Normalise the centre, axes and positive per-axis sizes of an oriented primitive (frozen)."""
    object.__setattr__(item, "center", np.asarray(item.center, dtype=np.float64).reshape(3))
    object.__setattr__(item, "axes", _orthonormal(item.axes))
    sizes = np.asarray(getattr(item, sizes_field), dtype=np.float64).reshape(3)
    if not np.all(sizes > 0):
        raise ValueError(f"{sizes_field} must be positive, got {sizes.tolist()}")
    object.__setattr__(item, sizes_field, sizes)


@dataclass(frozen=True)
class Ellipsoid:
    """Centre, axes (columns, a rotation) and semi-axes in mm. Local coordinates: along the axes."""

    center: np.ndarray
    axes: np.ndarray
    semi_axes: np.ndarray

    def __post_init__(self):
        _init_oriented(self, "semi_axes")

    def in_camera(self, R, t) -> "Ellipsoid":
        return Ellipsoid(R @ self.center + t, R @ self.axes, self.semi_axes)

    def support_spheres(self):
        return self.center[None], np.array([self.semi_axes.max()])

    def _to_unit(self) -> np.ndarray:
        return (self.axes / self.semi_axes).T  # diag(1/s) M^T

    def hit(self, x, y):
        A = self._to_unit()
        dp = [_dot_d(A[i], x, y) for i in range(3)]  # d' = A d, linear in (x, y)
        o = -(A @ self.center)  # ray origin in the unit-sphere space
        a = dp[0] * dp[0] + dp[1] * dp[1] + dp[2] * dp[2]
        o = o.astype(np.float32)
        c0 = dp[1] * o[2] - dp[2] * o[1]
        c1 = dp[2] * o[0] - dp[0] * o[2]
        c2 = dp[0] * o[1] - dp[1] * o[0]
        disc = a - (c0 * c0 + c1 * c1 + c2 * c2)
        b = -(dp[0] * o[0] + dp[1] * o[1] + dp[2] * o[2])
        with np.errstate(invalid="ignore"):
            t = (b - np.sqrt(disc)) / a
        return np.where((disc >= 0) & (t > 0), t, np.float32(np.inf))

    def surface(self, x, y, t):
        q = np.stack([x * t, y * t, t], axis=-1)
        local = (q - self.center.astype(np.float32)) @ self.axes.astype(np.float32)
        # Gradient of |S^-1 M^T (q - c)|^2 is M S^-2 local.
        normal = (local / (self.semi_axes ** 2).astype(np.float32)) @ self.axes.T.astype(np.float32)
        normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
        return normal, local


@dataclass(frozen=True)
class Box:
    """Oriented box: centre, axes (columns, a rotation), half sizes in mm."""

    center: np.ndarray
    axes: np.ndarray
    half_sizes: np.ndarray

    def __post_init__(self):
        _init_oriented(self, "half_sizes")

    def in_camera(self, R, t) -> "Box":
        return Box(R @ self.center + t, R @ self.axes, self.half_sizes)

    def corners(self) -> np.ndarray:
        signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=np.float64)
        return self.center + (signs * self.half_sizes) @ self.axes.T

    def support_spheres(self):
        return self.corners(), np.zeros(8)

    def hit(self, x, y):
        o = -(self.axes.T @ self.center)
        t_near = np.full(x.shape, -np.inf, dtype=np.float32)
        t_far = np.full(x.shape, np.inf, dtype=np.float32)
        with np.errstate(divide="ignore", invalid="ignore"):
            for k in range(3):
                dk = _dot_d(self.axes[:, k], x, y)
                t1 = (np.float32(-self.half_sizes[k] - o[k])) / dk
                t2 = (np.float32(self.half_sizes[k] - o[k])) / dk
                t_near = np.maximum(t_near, np.minimum(t1, t2))
                t_far = np.minimum(t_far, np.maximum(t1, t2))
        return np.where((t_near <= t_far) & (t_near > 0), t_near, np.float32(np.inf))

    def surface(self, x, y, t):
        q = np.stack([x * t, y * t, t], axis=-1)
        local = (q - self.center.astype(np.float32)) @ self.axes.astype(np.float32)
        rel = np.abs(local) / self.half_sizes.astype(np.float32)
        k = np.argmax(rel, axis=-1)
        n_local = np.zeros_like(local)
        rows = np.arange(len(k))
        n_local[rows, k] = np.sign(local[rows, k])
        return n_local @ self.axes.T.astype(np.float32), local


@dataclass(frozen=True)
class Cylinder:
    """Closed cylinder from ``p0`` to ``p1`` (flat caps) with a radius."""

    p0: np.ndarray
    p1: np.ndarray
    radius: float

    def __post_init__(self):
        _init_segment(self)
        if np.linalg.norm(self.p1 - self.p0) <= 0:
            raise ValueError("a cylinder needs p1 != p0")

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.p1 - self.p0))

    def in_camera(self, R, t) -> "Cylinder":
        return Cylinder(R @ self.p0 + t, R @ self.p1 + t, self.radius)

    def support_spheres(self):
        # Spheres around the two cap discs contain the cylinder's convex hull.
        return np.stack([self.p0, self.p1]), np.array([self.radius, self.radius])

    def hit(self, x, y):
        length = self.length
        e = (self.p1 - self.p0) / length
        a = x * x + y * y + np.float32(1)
        de = _dot_d(e, x, y)
        A = a - de * de
        p0e = float(self.p0 @ e)
        B = _dot_d(self.p0 - p0e * e, x, y)
        det = _dot_d(cross3(self.p0, e), x, y)
        disc = A * np.float32(self.radius ** 2) - det * det
        with np.errstate(invalid="ignore", divide="ignore"):
            tc = (B - np.sqrt(disc)) / A
        s = tc * de - np.float32(p0e)
        best = np.where((disc >= 0) & (A > 1e-12) & (tc > 0) & (s >= 0) & (s <= np.float32(length)),
                        tc, np.float32(np.inf))
        r2 = np.float32(self.radius ** 2)
        for cap in (self.p0, self.p1):
            with np.errstate(invalid="ignore", divide="ignore"):
                tp = np.float32(cap @ e) / de  # plane through the cap, normal e
            q = [x * tp - np.float32(cap[0]), y * tp - np.float32(cap[1]), tp - np.float32(cap[2])]
            inside = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] <= r2
            best = np.where(inside & (tp > 0) & (tp < best), tp, best)
        return best

    def surface(self, x, y, t):
        q = np.stack([x * t, y * t, t], axis=-1)
        frame = _perpendicular_frame((self.p1 - self.p0) / self.length).astype(np.float32)
        rel = q - self.p0.astype(np.float32)
        local = rel @ frame
        s = local[:, 2]
        radial = rel - s[:, None] * frame[:, 2]
        radial /= np.maximum(np.linalg.norm(radial, axis=-1, keepdims=True), np.float32(1e-6))
        # 1 mm from a cap plane counts as the cap (float32 depth error is far below that).
        normal = np.where((s < 1.0)[:, None], -frame[:, 2], np.where((s > self.length - 1.0)[:, None], frame[:, 2],
                                                                       radial))
        return normal, local


PRIMITIVES = (Sphere, Capsule, Ellipsoid, Box, Cylinder)


# ---------------------------------------------------------------------------------------------
# Appearance


MATERIAL_PATTERNS = ("solid", "bands", "hair", "checker")


@dataclass(frozen=True)
class Material:
    """Surface colour of a primitive, as a function of its local coordinates (same in every view).

    Patterns: ``"solid"`` (``colour``); ``"bands"``: stripes across local axis 2 (the capsule axis,
    an ellipsoid's third axis), ``colour2`` on a ``duty`` share of each ``period`` mm;
    ``"hair"``: for head ellipsoids (axes lateral, forward, up), ``colour2`` on the back and top
    of the head and ``colour`` (skin) on the face, so a view tells front from back;
    ``"checker"``: 3D checker of ``period`` mm cells in ``colour`` / ``colour2``.
    """

    colour: tuple
    colour2: tuple | None = None
    pattern: str = "solid"
    period: float = 60.0
    duty: float = 0.5

    def __post_init__(self):
        c = np.clip(np.asarray(self.colour, dtype=np.float64).reshape(3), 0, 1)
        object.__setattr__(self, "colour", tuple(c.tolist()))
        c2 = c if self.colour2 is None else np.clip(np.asarray(self.colour2, dtype=np.float64).reshape(3), 0, 1)
        object.__setattr__(self, "colour2", tuple(c2.tolist()))
        if self.pattern not in MATERIAL_PATTERNS:
            raise ValueError(f"pattern must be one of {MATERIAL_PATTERNS}, got {self.pattern!r}")
        if not self.period > 0 or not 0 <= self.duty <= 1:
            raise ValueError(f"period must be > 0 and duty in [0, 1], got {self.period}, {self.duty}")

    def albedo(self, primitive, local: np.ndarray) -> np.ndarray:
        """(N, 3) colours at (N, 3) local coordinates of ``primitive``."""
        c1 = np.asarray(self.colour, dtype=np.float32)
        c2 = np.asarray(self.colour2, dtype=np.float32)
        if self.pattern == "solid":
            return np.broadcast_to(c1, local.shape)
        if self.pattern == "bands":
            second = np.mod(local[:, 2], np.float32(self.period)) < np.float32(self.duty * self.period)
        elif self.pattern == "hair":
            semi = getattr(primitive, "semi_axes", np.ones(3)).astype(np.float32)
            u = local / semi
            # Face: the front of the head below the hairline; hair everywhere else.
            second = (u[:, 1] < 0.25) | (u[:, 2] > 0.45 + 0.25 * u[:, 1])
        else:
            cells = np.floor(local / np.float32(self.period)).astype(np.int64).sum(axis=-1)
            second = (cells & 1).astype(bool)
        return np.where(second[:, None], c2, c1)


@dataclass(frozen=True)
class Item:
    """A primitive with its material; ``is_body`` marks the person (for masks and boxes)."""

    primitive: object
    material: Material
    is_body: bool = True
    name: str = ""


@dataclass(frozen=True)
class Light:
    """Lambert + ambient shading. ``direction``: world unit vector towards the light.

    ``fill`` is a weak light at the camera (its share of n . view), which keeps the sides facing
    away from the main light from being flat.
    """

    direction: tuple = (0.3, -0.4, 0.87)
    ambient: float = 0.35
    diffuse: float = 0.65
    fill: float = 0.15

    def __post_init__(self):
        object.__setattr__(self, "direction", tuple(_unit(self.direction).tolist()))


@dataclass(frozen=True)
class Floor:
    """A floor plane at world z = 0: a checker of ``tile`` mm in two colours, plus a noise texture.

    Drawn within ``extent`` mm (a square half side) of ``center_xy``; beyond it the backdrop shows.
    """

    colour: tuple = (0.55, 0.5, 0.45)
    colour2: tuple = (0.4, 0.37, 0.33)
    tile: float = 500.0
    texture_amplitude: float = 0.06
    extent: float = 6000.0
    center_xy: tuple = (0.0, 0.0)
    texture_seed: int = 0

    def texture(self, xw: np.ndarray, yw: np.ndarray) -> np.ndarray:
        """(N, 3) albedo at world floor points."""
        cell = np.floor(xw / self.tile).astype(np.int64) + np.floor(yw / self.tile).astype(np.int64)
        second = (cell & 1).astype(bool)
        col = np.where(second[:, None], np.asarray(self.colour2, np.float32), np.asarray(self.colour, np.float32))
        # A fixed random texture of 25 mm cells wrapped over 64 cells, as grain on the tiles.
        grain = np.random.default_rng(self.texture_seed).uniform(-1, 1, (64, 64)).astype(np.float32)
        gi = np.mod(np.floor(xw / 25.0).astype(np.int64), 64)
        gj = np.mod(np.floor(yw / 25.0).astype(np.int64), 64)
        return col * (1 + np.float32(self.texture_amplitude) * grain[gi, gj])[:, None]


# ---------------------------------------------------------------------------------------------
# Rays of a camera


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
                v, u = np.mgrid[ty * _TILE:min((ty + 1) * _TILE, self.height),
                                tx * _TILE:min((tx + 1) * _TILE, self.width)]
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
            border = np.concatenate([np.stack([s * w, 0 * s], -1), np.stack([s * w, 0 * s + h], -1),
                                     np.stack([0 * s, s * h], -1), np.stack([0 * s + w, s * h], -1)])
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
        if len(_RAY_GRIDS) >= 16:
            _RAY_GRIDS.pop(next(iter(_RAY_GRIDS)))
        grid = _RAY_GRIDS[key] = RayGrid(camera.replace(R=np.eye(3), t=np.zeros(3)))
    return grid


# ---------------------------------------------------------------------------------------------
# Backgrounds and finishing


def random_background(height: int, width: int, rng: np.random.Generator) -> np.ndarray:
    """(H, W, 3) float32 RGB backdrop: a gradient, low-frequency noise texture and random shapes."""
    c0, c1 = rng.uniform(0.05, 0.95, 3), rng.uniform(0.05, 0.95, 3)
    angle = rng.uniform(0, 2 * np.pi)
    v, u = np.mgrid[0:height, 0:width].astype(np.float32)
    ramp = (u * np.cos(angle) + v * np.sin(angle))
    ramp = (ramp - ramp.min()) / max(float(np.ptp(ramp)), 1.0)
    img = (c0 + (c1 - c0) * ramp[..., None]).astype(np.float32)
    # Noise textures at two scales: blotches (walls, curtains) and grain.
    for cells, amp in ((rng.integers(3, 12), rng.uniform(0.05, 0.25)), (rng.integers(20, 80), rng.uniform(0.0, 0.1))):
        small = rng.uniform(-1, 1, (int(cells), int(cells), 3)).astype(np.float32)
        img += amp * cv2.resize(small, (width, height), interpolation=cv2.INTER_CUBIC)
    canvas = np.ascontiguousarray(img)
    scale = min(height, width)
    for _ in range(int(rng.integers(3, 16))):
        colour = tuple(float(c) for c in rng.uniform(0, 1, 3))
        kind = rng.integers(0, 3)
        cx, cy = int(rng.integers(0, width)), int(rng.integers(0, height))
        size = int(rng.uniform(0.03, 0.3) * scale) + 1
        if kind == 0:
            cv2.rectangle(canvas, (cx - size, cy - size // 2), (cx + size, cy + size), colour, -1)
        elif kind == 1:
            axes = (size, int(size * rng.uniform(0.3, 1.0)) + 1)
            cv2.ellipse(canvas, (cx, cy), axes, float(rng.uniform(0, 180)), 0, 360, colour, -1)
        else:
            pts = np.stack([rng.integers(0, width, 4), rng.integers(0, height, 4)], -1).astype(np.int32)
            cv2.fillPoly(canvas, [pts], colour)
    return np.clip(canvas, 0, 1)


class NoiseField:
    """Gaussian sensor noise for one image size, drawn once and sampled at random offsets.

    Drawing 3 million normal numbers per 1000x1000 image costs as much as rendering it; a field
    64 pixels larger than the image, read at a random offset per frame, gives
    noise that is independent between neighbouring pixels and different in every frame. Stored
    as uint8 ``128 + 32 N(0, 1)`` (clipped at 4 sigma) for one fused saturating add in OpenCV.
    """

    PAD = 64
    SCALE = 32.0

    def __init__(self, height: int, width: int, rng: np.random.Generator):
        self.height, self.width = int(height), int(width)
        n = rng.standard_normal((self.height + self.PAD, self.width + self.PAD, 3), dtype=np.float32)
        self.field = np.clip(np.rint(128.0 + self.SCALE * n), 0, 255).astype(np.uint8)

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        """(H, W, 3) uint8 window at a random offset (a view, no copy)."""
        dy, dx = (int(v) for v in rng.integers(0, self.PAD + 1, 2))
        return self.field[dy:dy + self.height, dx:dx + self.width]


def finish_image(rgb: np.ndarray, rng: np.random.Generator, *, noise_sigma: float = 0.0, blur_sigma: float = 0.0,
                 gain: float = 1.0, noise: NoiseField | None = None) -> np.ndarray:
    """Camera effects on a uint8 RGB image: Gaussian blur, then gain and Gaussian noise -> uint8 RGB.

    Args:
        rgb: (H, W, 3) uint8 (or float in [0, 1]) RGB.
        noise_sigma: noise standard deviation as a share of the full range (0.02 = 5 grey levels).
        blur_sigma: Gaussian blur in pixels (below 0.05: none).
        gain: brightness factor.
        noise: a ``NoiseField`` of the image's size (made here from ``rng`` when None).
    """
    img = np.asarray(rgb)
    if img.dtype != np.uint8:
        img = np.clip(np.rint(img * 255.0), 0, 255).astype(np.uint8)
    img = np.ascontiguousarray(img)
    if blur_sigma > 0.05:
        img = cv2.GaussianBlur(img, (0, 0), float(blur_sigma))
    if noise_sigma <= 0:
        return img if gain == 1.0 else cv2.convertScaleAbs(img, alpha=float(gain))
    if noise is None:
        noise = NoiseField(img.shape[0], img.shape[1], rng)
    if (noise.height, noise.width) != img.shape[:2]:
        raise ValueError(f"noise field is {noise.width}x{noise.height}, image {img.shape[1]}x{img.shape[0]}")
    beta = noise_sigma * 255.0 / NoiseField.SCALE
    # gain * img + beta * (field - 128), saturated to uint8, in one pass.
    return cv2.addWeighted(img, float(gain), noise.sample(rng), beta, -128.0 * beta, dtype=cv2.CV_8U)


# ---------------------------------------------------------------------------------------------
# One view


@dataclass
class ViewRender:
    """One rendered view.

    Attributes:
        rgb: (H, W, 3) uint8 RGB, before ``finish_image``.
        item_index: (H, W) int16, index of the item seen at each pixel, -1 for background/floor
            (None when rendered with ``maps=False``).
        body_mask: (H, W) bool, visible body pixels (after occlusion by objects), or None.
        box: (top, left, bottom, right) int, bottom/right exclusive (``img[top:bottom,
            left:right]``), in pixels of the undistorted (pinhole, same K) image: the box of every
            body pixel in front of the floor, occluding objects ignored (the person's extent, as
            a mask-based box would be), grown by one pixel per side so it holds the silhouette
            between the pixel samples too; clipped to the image. All zeros when no body pixel is
            in the image.
    """

    rgb: np.ndarray
    item_index: np.ndarray
    body_mask: np.ndarray
    box: tuple


class ViewRenderer:
    """Renders scenes in one camera over a static backdrop and floor (set up once per sequence).

    Args:
        camera: the camera (mm world).
        background: (H, W, 3) RGB backdrop, uint8 or float in [0, 1], or None for mid grey.
        floor: a ``Floor`` drawn at world z = 0, or None.
        light: shading.
    """

    def __init__(self, camera: Camera, *, background: np.ndarray | None = None, floor: Floor | None = None,
                 light: Light = Light()):
        self.camera = camera
        self.rays = ray_grid(camera)
        h, w = camera.height, camera.width
        if background is None:
            background = np.full((h, w, 3), 0.5, dtype=np.float32)
        background = np.asarray(background)
        if background.shape != (h, w, 3):
            raise ValueError(f"background must have shape ({h}, {w}, 3), got {background.shape}")
        background = background.astype(np.float32) / (255.0 if background.dtype == np.uint8 else 1.0)
        self.floor = floor
        self.light = light
        self._light_cam = (camera.R @ np.asarray(light.direction)).astype(np.float32)
        # Floor plane z = 0 in the camera frame, and the world x, y of a ray's hit, as linear
        # functions of the ray (x, y, 1): world = depth * (R^T d) - R^T t.
        self._floor_normal = camera.R[:, 2]
        self._floor_offset = float(camera.R[:, 2] @ camera.t)
        self._rt_t = camera.R.T @ camera.t
        if floor is not None:
            x, y = self.rays.approximate()
            depth, wx, wy = self._floor_hit(x.reshape(-1), y.reshape(-1), world=True)
            hit = np.isfinite(depth)
            shade = light.ambient + light.diffuse * max(0.0, float(light.direction[2]))
            flat = background.reshape(-1, 3)
            flat[hit] = np.clip(floor.texture(wx[hit], wy[hit]) * np.float32(shade), 0, 1)
        self.background = np.clip(np.rint(background * 255.0), 0, 255).astype(np.uint8)

    def _floor_hit(self, x: np.ndarray, y: np.ndarray, world: bool = False):
        """Depth of the rays' hits with the floor (inf where missed), and optionally world x, y."""
        if self.floor is None:
            depth = np.full(x.shape, np.inf, dtype=np.float32)
            return (depth, None, None) if world else depth
        with np.errstate(divide="ignore", invalid="ignore"):
            depth = np.float32(self._floor_offset) / _dot_d(self._floor_normal, x, y)
        R = self.camera.R
        wx = depth * _dot_d(R[:, 0], x, y) - np.float32(self._rt_t[0])
        wy = depth * _dot_d(R[:, 1], x, y) - np.float32(self._rt_t[1])
        f = self.floor
        with np.errstate(invalid="ignore"):
            ok = ((depth > 0) & (np.abs(wx - np.float32(f.center_xy[0])) <= f.extent)
                  & (np.abs(wy - np.float32(f.center_xy[1])) <= f.extent))
        depth = np.where(ok, depth, np.float32(np.inf))
        return (depth, wx, wy) if world else depth
    def _rects(self, prims_cam: list) -> np.ndarray:
        """(N, 4) pixel rectangles (top, left, bottom, right), exclusive ends, clipped; empty = not drawn."""
        cam = self.camera
        x_lo, x_hi, y_lo, y_hi = self.rays.footprint()
        out = np.zeros((len(prims_cam), 4), dtype=np.int64)
        pinhole_rects = np.zeros((len(prims_cam), 4))
        drawn = np.zeros(len(prims_cam), dtype=bool)
        for i, prim in enumerate(prims_cam):
            centers, radii = prim.support_spheres()
            if np.any(centers[:, 2] - radii < _NEAR_MM):
                continue
            # Exact extent of a sphere's image on the pinhole plane: the tangent planes through the
            # camera's y (resp. x) axis, in the xz (resp. yz) plane.
            bounds = []
            for axis in (0, 1):
                ang = np.arctan2(centers[:, axis], centers[:, 2])
                half = np.arcsin(np.clip(radii / np.hypot(centers[:, axis], centers[:, 2]), 0, 1))
                bounds += [np.tan(ang - half).min(), np.tan(ang + half).max()]
            rect = np.array([max(bounds[0], x_lo), min(bounds[1], x_hi), max(bounds[2], y_lo), min(bounds[3], y_hi)])
            if rect[0] >= rect[1] or rect[2] >= rect[3]:
                continue
            pinhole_rects[i] = rect
            drawn[i] = True
        if not drawn.any():
            return out
        # The rectangle's border, mapped through the distortion, bounds its image (the map is
        # one-to-one over the image), so its samples give the pixel rectangle.
        s = np.linspace(0.0, 1.0, _RECT_SAMPLES)
        r = pinhole_rects[drawn]
        xs = r[:, 0:1] + (r[:, 1:2] - r[:, 0:1]) * s
        ys = r[:, 2:3] + (r[:, 3:4] - r[:, 2:3]) * s
        ones = np.ones_like(s)
        border_x = np.concatenate([xs, xs, r[:, 0:1] * ones, r[:, 1:2] * ones], axis=1)
        border_y = np.concatenate([r[:, 2:3] * ones, r[:, 3:4] * ones, ys, ys], axis=1)
        K = cam.K
        pin = np.stack([K[0, 0] * border_x + K[0, 1] * border_y + K[0, 2], K[1, 1] * border_y + K[1, 2]], axis=-1)
        uv = cam.distort_points(pin)
        lo = np.floor(np.nanmin(uv, axis=1)).astype(np.int64) - _RECT_MARGIN_PX
        hi = np.ceil(np.nanmax(uv, axis=1)).astype(np.int64) + _RECT_MARGIN_PX + 1
        rect = np.stack([lo[:, 1], lo[:, 0], hi[:, 1], hi[:, 0]], axis=1)
        rect = np.clip(rect, 0, [cam.height, cam.width, cam.height, cam.width])
        empty = (rect[:, 2] <= rect[:, 0]) | (rect[:, 3] <= rect[:, 1])
        rect[empty] = 0
        out[drawn] = rect
        return out

    def render(self, items, *, maps: bool = True) -> ViewRender:
        """Render ``items`` (a sequence of ``Item``) over the backdrop and floor.

        ``maps=False`` skips the full-size ``item_index`` and ``body_mask`` (None then), which
        a dataset writer does not need. Primitives that come within 50 mm of the camera plane
        are not drawn in this view (a generator keeps objects away from the cameras; the person
        never comes that close).
        """
        cam = self.camera
        h, w = cam.height, cam.width
        items = list(items)
        prims = [it.primitive.in_camera(cam.R, cam.t) for it in items]
        rects = self._rects(prims)
        rgb = self.background.copy()
        index = np.full((h, w), -1, dtype=np.int16) if maps else None
        body_mask = np.zeros((h, w), dtype=bool) if maps else None
        valid = (rects[:, 2] > rects[:, 0]) & (rects[:, 3] > rects[:, 1])
        if not valid.any():
            return ViewRender(rgb, index, body_mask, (0, 0, 0, 0))
        # Buffers over the union of the rectangles; rays and floor depth per rectangle, so the
        # rays of the empty space between a person and a distant object are never computed.
        top, left = rects[valid, 0].min(), rects[valid, 1].min()
        bottom, right = rects[valid, 2].max(), rects[valid, 3].max()
        depth = np.full((bottom - top, right - left), np.inf, dtype=np.float32)
        idx = np.full(depth.shape, -1, dtype=np.int16)
        col = rgb[top:bottom, left:right]  # a view: writes go to rgb
        body_cover = np.zeros(depth.shape, dtype=bool)
        body_u, body_v = [], []
        light = self.light
        K = cam.K
        for i in np.flatnonzero(valid):
            x, y = self.rays.get(*rects[i])
            r0, c0, r1, c1 = rects[i] - [top, left, top, left]
            t = prims[i].hit(x, y)
            floor_t = self._floor_hit(x, y)
            front = t < floor_t
            if items[i].is_body:
                cover = front & ~body_cover[r0:r1, c0:c1]
                if cover.any():
                    body_cover[r0:r1, c0:c1] |= cover
                    body_u.append(K[0, 0] * x[cover] + K[0, 1] * y[cover] + K[0, 2])
                    body_v.append(K[1, 1] * y[cover] + K[1, 2])
            win = front & (t < depth[r0:r1, c0:c1])
            if not win.any():
                continue
            rr, cc = np.nonzero(win)
            xs, ys, ts = x[rr, cc], y[rr, cc], t[rr, cc]
            normal, local = prims[i].surface(xs, ys, ts)
            view = -np.stack([xs, ys, np.ones_like(xs)], axis=-1)
            view /= np.linalg.norm(view, axis=-1, keepdims=True)
            shade = (np.float32(light.ambient) + np.float32(light.diffuse) * np.maximum(normal @ self._light_cam, 0)
                     + np.float32(light.fill) * np.maximum(np.sum(normal * view, axis=-1), 0))
            colour = items[i].material.albedo(prims[i], local) * shade[:, None]
            depth[r0 + rr, c0 + cc] = ts
            col[r0 + rr, c0 + cc] = np.clip(np.rint(colour * 255.0), 0, 255).astype(np.uint8)
            idx[r0 + rr, c0 + cc] = i
        if maps:
            is_body = np.array([it.is_body for it in items])
            index[top:bottom, left:right] = idx
            body_mask[top:bottom, left:right] = (idx >= 0) & is_body[np.maximum(idx, 0)]
        box = (0, 0, 0, 0)
        if body_u:
            u, v = np.concatenate(body_u), np.concatenate(body_v)
            # The silhouette reaches up to a pixel spacing past the outermost body pixel centres
            # (the next centre is not on the body): the box keeps that pixel, so it contains the
            # body itself and not only its samples. Pixel i covers [i - 0.5, i + 0.5].
            b_top, b_left = max(int(np.floor(v.min() - 0.5)), 0), max(int(np.floor(u.min() - 0.5)), 0)
            b_bottom, b_right = min(int(np.ceil(v.max() + 1.5)), h), min(int(np.ceil(u.max() + 1.5)), w)
            if b_bottom > b_top and b_right > b_left:
                box = (b_top, b_left, b_bottom, b_right)
        return ViewRender(rgb, index, body_mask, box)
