"""Analytic ray intersections of the renderer's volumes: spheres, capsules, ellipsoids, boxes, cylinders.

World coordinates on construction; ``in_camera`` gives the same shape in a camera frame
(x_cam = R X + t), where ``hit`` and ``surface`` work on rays ``t * (x, y, 1)``: ``t`` is the
depth along the optical axis (see ``render``). ``hit`` gives the nearest positive depth per ray
(inf where missed), ``surface`` the normals and the local coordinates that materials read.

Intersection formulas are written with cross products (Lagrange's identity) instead of
``b^2 - a c``: that avoids the cancellation of two ~1e7 mm^2 terms, so float32 per-pixel arrays
are accurate enough.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["PRIMITIVES", "Box", "Capsule", "Cylinder", "Ellipsoid", "Sphere", "cross3", "ray_dot"]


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


def ray_dot(c, x, y):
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
        t = (ray_dot(center, x, y) - np.sqrt(disc)) / a
    return np.where((disc >= 0) & (t > 0), t, np.float32(np.inf))


@dataclass(frozen=True)
class Sphere:
    center: np.ndarray
    radius: float

    def __post_init__(self):
        object.__setattr__(self, "center", np.asarray(self.center, dtype=np.float64).reshape(3))
        if not self.radius > 0:
            raise ValueError(f"radius must be positive, got {self.radius}")

    def in_camera(self, R, t) -> Sphere:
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

    def in_camera(self, R, t) -> Capsule:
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
        de = ray_dot(e, x, y)
        A = a - de * de  # |d x e|^2: zero only for rays along the axis, where the end spheres hit first
        p0e = float(self.p0 @ e)
        B = ray_dot(self.p0 - p0e * e, x, y)
        det = ray_dot(cross3(self.p0, e), x, y)  # d . (p0 x e)
        disc = A * np.float32(self.radius**2) - det * det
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

    def in_camera(self, R, t) -> Ellipsoid:
        return Ellipsoid(R @ self.center + t, R @ self.axes, self.semi_axes)

    def support_spheres(self):
        return self.center[None], np.array([self.semi_axes.max()])

    def _to_unit(self) -> np.ndarray:
        return (self.axes / self.semi_axes).T  # diag(1/s) M^T

    def hit(self, x, y):
        A = self._to_unit()
        dp = [ray_dot(A[i], x, y) for i in range(3)]  # d' = A d, linear in (x, y)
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
        normal = (local / (self.semi_axes**2).astype(np.float32)) @ self.axes.T.astype(np.float32)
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

    def in_camera(self, R, t) -> Box:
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
                dk = ray_dot(self.axes[:, k], x, y)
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

    def in_camera(self, R, t) -> Cylinder:
        return Cylinder(R @ self.p0 + t, R @ self.p1 + t, self.radius)

    def support_spheres(self):
        # Spheres around the two cap discs contain the cylinder's convex hull.
        return np.stack([self.p0, self.p1]), np.array([self.radius, self.radius])

    def hit(self, x, y):
        length = self.length
        e = (self.p1 - self.p0) / length
        a = x * x + y * y + np.float32(1)
        de = ray_dot(e, x, y)
        A = a - de * de
        p0e = float(self.p0 @ e)
        B = ray_dot(self.p0 - p0e * e, x, y)
        det = ray_dot(cross3(self.p0, e), x, y)
        disc = A * np.float32(self.radius**2) - det * det
        with np.errstate(invalid="ignore", divide="ignore"):
            tc = (B - np.sqrt(disc)) / A
        s = tc * de - np.float32(p0e)
        best = np.where(
            (disc >= 0) & (A > 1e-12) & (tc > 0) & (s >= 0) & (s <= np.float32(length)),
            tc,
            np.float32(np.inf),
        )
        r2 = np.float32(self.radius**2)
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
        normal = np.where(
            (s < 1.0)[:, None], -frame[:, 2], np.where((s > self.length - 1.0)[:, None], frame[:, 2], radial)
        )
        return normal, local


PRIMITIVES = (Sphere, Capsule, Ellipsoid, Box, Cylinder)
