"""Lens distortion models on batched torch tensors (OpenCV / ROS conventions).

All functions work on normalised image coordinates ``(x, y) = (X / Z, Y / Z)`` of camera-frame
points unless their name says pixels, broadcast over leading dimensions, keep the dtype and
device of their inputs and are differentiable (``undistort`` through its fixed point, see there).

Broadcasting: ``xy`` has shape ``(..., 2)`` and ``coeffs`` shape ``(n,)`` or ``(..., n)``; the
leading dimensions of ``coeffs`` broadcast against those of ``xy`` as a whole. For per-view
coefficients ``(V, n)`` with points ``(V, N, 2)`` pass ``coeffs[:, None]`` (shape ``(V, 1, n)``).

Models (names as in ROS ``sensor_msgs/CameraInfo``):

- ``"none"``: identity, no coefficients.
- ``"plumb_bob"``: Brown-Conrady, ``k1 k2 p1 p2 k3``; fewer coefficients are zero padded
  (OpenCV's 4- and 5-coefficient models).
- ``"rational_polynomial"``: ``k1 k2 p1 p2 k3 k4 k5 k6`` (OpenCV's 8-coefficient model); fewer
  are zero padded.
- ``"equidistant"``: OpenCV's fisheye model, ``k1 k2 k3 k4`` on the angle ``theta = atan(r)``;
  fewer are zero padded.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import Tensor

DISTORTION_MODELS = ("none", "plumb_bob", "rational_polynomial", "equidistant")

# Largest number of coefficients each model takes; shorter vectors are zero padded.
MAX_COEFFICIENTS = {"none": 0, "plumb_bob": 5, "rational_polynomial": 8, "equidistant": 4}

DEFAULT_UNDISTORT_ITERATIONS = 20


class DistortionError(ValueError):
    """Unknown distortion model or a coefficient vector that does not fit it."""


def check_model(model, argument: str = "model") -> str:
    """Return ``model`` if it is a known distortion model name, else raise ``DistortionError``."""
    if not isinstance(model, str) or model not in DISTORTION_MODELS:
        raise DistortionError(f"{argument} must be one of {DISTORTION_MODELS}, got {model!r}")
    return model


def check_num_coefficients(model: str, n: int, argument: str = "coeffs") -> None:
    """Raise ``DistortionError`` unless ``n`` coefficients fit ``model`` (at most its maximum)."""
    check_model(model)
    most = MAX_COEFFICIENTS[model]
    if n > most:
        if model == "none":
            raise DistortionError(f"{argument}: distortion model 'none' takes no coefficients, got {n}")
        raise DistortionError(
            f"{argument}: distortion model {model!r} takes at most {most} coefficients, got {n}"
        )


def _coefficients(coeffs, model: str, like: Tensor) -> Tensor | None:
    """Coefficients as a tensor ``(..., MAX_COEFFICIENTS[model])`` in ``like``'s dtype, or None for 'none'."""
    check_model(model)
    if coeffs is None:
        coeffs = like.new_zeros((0,))
    elif isinstance(coeffs, Tensor):
        # Cast only: moving between devices is the caller's decision.
        coeffs = coeffs.to(dtype=like.dtype)
    else:
        # np.array copies: camera arrays are read-only, which torch refuses to wrap silently.
        coeffs = torch.tensor(np.array(coeffs, dtype=np.float64), dtype=like.dtype, device=like.device)
    if coeffs.ndim == 0:
        raise DistortionError("coeffs must have shape (n,) or (..., n), got a scalar")
    check_num_coefficients(model, coeffs.shape[-1])
    if model == "none":
        return None
    missing = MAX_COEFFICIENTS[model] - coeffs.shape[-1]
    if missing:
        coeffs = torch.nn.functional.pad(coeffs, (0, missing))
    return coeffs


def _check_points(xy: Tensor, argument: str = "xy") -> None:
    if not isinstance(xy, Tensor):
        raise TypeError(f"{argument} must be a torch.Tensor, got {type(xy).__name__}")
    if xy.ndim == 0 or xy.shape[-1] != 2:
        raise ValueError(f"{argument} must have shape (..., 2), got {tuple(xy.shape)}")
    if not xy.is_floating_point():
        raise ValueError(f"{argument} must be a floating point tensor, got {xy.dtype}")


def _brown(x: Tensor, y: Tensor, c: Tensor, rational: bool, jacobian: bool = False):
    """Brown-Conrady / rational distortion of (x, y) and optionally its 2x2 Jacobian."""
    k1, k2, p1, p2, k3 = (c[..., i] for i in range(5))
    r2 = x * x + y * y
    num = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    if rational:
        k4, k5, k6 = c[..., 5], c[..., 6], c[..., 7]
        den = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
        a = num / den
    else:
        a = num
    xd = x * a + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * a + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    if not jacobian:
        return xd, yd
    dnum = k1 + r2 * (2 * k2 + r2 * 3 * k3)
    if rational:
        dden = k4 + r2 * (2 * k5 + r2 * 3 * k6)
        da = (dnum * den - num * dden) / (den * den)
    else:
        da = dnum
    # d r2 / dx = 2x, d r2 / dy = 2y.
    j00 = a + 2 * x * x * da + 2 * p1 * y + 6 * p2 * x
    j01 = 2 * x * y * da + 2 * p1 * x + 2 * p2 * y
    j10 = 2 * x * y * da + 2 * p1 * x + 2 * p2 * y
    j11 = a + 2 * y * y * da + 6 * p1 * y + 2 * p2 * x
    return xd, yd, (j00, j01, j10, j11)


def _theta_poly(theta: Tensor, c: Tensor, derivative: bool = False):
    k1, k2, k3, k4 = (c[..., i] for i in range(4))
    t2 = theta * theta
    thd = theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
    if not derivative:
        return thd
    return thd, 1 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)))


def _safe_norm(x: Tensor, y: Tensor):
    """Radius and a mask of radii too small to divide by (with finite gradients at 0)."""
    r2 = x * x + y * y
    tiny = r2 < torch.finfo(r2.dtype).eps ** 2
    r = torch.sqrt(torch.where(tiny, torch.ones_like(r2), r2))
    return r, tiny


def distort(xy: Tensor, coeffs, model: str) -> Tensor:
    """Apply lens distortion to normalised undistorted coordinates.

    Args:
        xy: (..., 2) normalised coordinates ``(X / Z, Y / Z)``.
        coeffs: (n,) or (..., n) coefficients (tensor or sequence), see the module docstring;
            may be None for ``"none"``.
        model: one of ``DISTORTION_MODELS``.

    Returns:
        (..., 2) distorted normalised coordinates (pixels are ``K @ (x_d, y_d, 1)``).
    """
    _check_points(xy)
    c = _coefficients(coeffs, model, xy)
    if c is None:
        return xy.clone()
    x, y = xy[..., 0], xy[..., 1]
    if model == "equidistant":
        r, tiny = _safe_norm(x, y)
        thd = _theta_poly(torch.atan(r), c)
        # atan(r)(1 + O(r^2)) / r -> 1 at the optical axis.
        scale = torch.where(tiny, torch.ones_like(r), thd / r)
        return torch.stack([x * scale, y * scale], dim=-1)
    xd, yd = _brown(x, y, c, rational=model == "rational_polynomial")
    return torch.stack([xd, yd], dim=-1)


def undistort(
    xy_distorted: Tensor,
    coeffs,
    model: str,
    iterations: int = DEFAULT_UNDISTORT_ITERATIONS,
    return_valid: bool = False,
):
    """Invert ``distort``: normalised distorted coordinates -> normalised undistorted ones.

    Newton's method on the 2D distortion map (on the angle for ``"equidistant"``), started at
    the distorted point. With the default 20 iterations it reaches about 1e-12 (float64) on lenses
    such as Human3.6M's up to the image corners and on wide-angle calibrations; float32 reaches
    its rounding level (about 1e-7).

    Range: a point is inverted when its preimage lies on the branch of the distortion map that
    contains the optical axis, i.e. inside the radius at which ``r * radial(r)`` stops
    increasing (the "fold" of a polynomial fitted only inside the image; checked at 16 points
    along the segment from the axis) and, for ``"equidistant"``, at angles below 90 degrees.
    Points outside that range, or where Newton's method did not converge, are NaN (and False in
    the validity mask): the lens did not image them, the polynomial has no meaningful inverse.

    Gradients: the iterations run without autograd and one last Newton step is taken with it,
    which gives the exact implicit derivative at the solution (with respect to ``xy_distorted``
    and ``coeffs``) at the memory cost of one step.

    Args:
        xy_distorted: (..., 2) distorted normalised coordinates.
        coeffs: (n,) or (..., n), see ``distort``.
        model: one of ``DISTORTION_MODELS``.
        iterations: number of Newton iterations (>= 1).
        return_valid: also return the (...,) boolean mask of converged points.

    Returns:
        (..., 2) undistorted normalised coordinates, and the mask when ``return_valid``.
    """
    _check_points(xy_distorted, "xy_distorted")
    if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 1:
        raise ValueError(f"iterations must be an integer >= 1, got {iterations!r}")
    c = _coefficients(coeffs, model, xy_distorted)
    if c is None:
        out = xy_distorted.clone()
        valid = torch.isfinite(out).all(dim=-1)
        return (out, valid) if return_valid else out
    if model == "equidistant":
        out, valid = _undistort_equidistant(xy_distorted, c, iterations)
    else:
        out, valid = _undistort_brown(xy_distorted, c, iterations, rational=model == "rational_polynomial")
    out = torch.where(valid.unsqueeze(-1), out, torch.full_like(out, math.nan))
    return (out, valid) if return_valid else out


# Fractions of the way from the optical axis to a solution at which ``undistort`` checks that
# the distortion map is still one-to-one.
_SEGMENT_SAMPLES = torch.linspace(1.0 / 16, 1.0, 16, dtype=torch.float64)  # a CPU constant, read as floats


def _tolerance(dtype: torch.dtype) -> float:
    # Loose on purpose: this only separates converged points (residual near rounding level)
    # from diverged or folded ones (residual of order 1), it is not the accuracy.
    return math.sqrt(torch.finfo(dtype).eps)


def _undistort_brown(xy_d: Tensor, c: Tensor, iterations: int, rational: bool):
    xd, yd = xy_d[..., 0], xy_d[..., 1]

    def newton_step(x, y, xd, yd, c):
        fx, fy, (j00, j01, j10, j11) = _brown(x, y, c, rational, jacobian=True)
        ex, ey = fx - xd, fy - yd
        det = j00 * j11 - j01 * j10
        return x - (j11 * ex - j01 * ey) / det, y - (j00 * ey - j10 * ex) / det

    with torch.no_grad():
        x, y = xd.detach(), yd.detach()
        cd = c.detach()
        for _ in range(iterations - 1):
            x, y = newton_step(x, y, xd.detach(), yd.detach(), cd)
    x, y = newton_step(x, y, xd, yd, c)
    with torch.no_grad():
        fx, fy, (j00, j01, j10, j11) = _brown(x, y, c, rational, jacobian=True)
        residual = torch.sqrt((fx - xd) ** 2 + (fy - yd) ** 2)
        scale = 1 + torch.sqrt(xd * xd + yd * yd)
        valid = (residual <= _tolerance(xy_d.dtype) * scale) & torch.isfinite(x) & torch.isfinite(y)
        # A solution counts only on the branch that contains the optical axis: the map must stay
        # orientation preserving (det J > 0) along the segment from the axis to the solution.
        # Without this, more iterations can land on a far branch beyond the fold, whose points
        # the lens never imaged.
        # One sample at a time keeps memory at one Jacobian (maps have millions of points).
        for s in _SEGMENT_SAMPLES.tolist():
            _, _, (j00, j01, j10, j11) = _brown(s * x, s * y, c, rational, jacobian=True)
            valid &= j00 * j11 - j01 * j10 > 0
    return torch.stack([x, y], dim=-1), valid


def _undistort_equidistant(xy_d: Tensor, c: Tensor, iterations: int):
    xd, yd = xy_d[..., 0], xy_d[..., 1]
    thd, tiny = _safe_norm(xd, yd)
    thd = torch.where(tiny, torch.zeros_like(thd), thd)

    def newton_step(theta, thd, c):
        f, df = _theta_poly(theta, c, derivative=True)
        return theta - (f - thd) / df

    with torch.no_grad():
        theta = thd.detach()
        cd = c.detach()
        for _ in range(iterations - 1):
            theta = newton_step(theta, thd.detach(), cd)
    theta = newton_step(theta, thd, c)
    with torch.no_grad():
        f, _ = _theta_poly(theta, c, derivative=True)
        valid = torch.abs(f - thd) <= _tolerance(xy_d.dtype) * (1 + thd)
        valid &= (theta >= 0) & (theta < math.pi / 2) & torch.isfinite(theta)
        # Same branch test as for the polynomial models: theta_d(theta) increasing up to theta.
        for s in _SEGMENT_SAMPLES.tolist():
            _, df = _theta_poly(s * theta, c, derivative=True)
            valid &= df > 0
    r = torch.tan(theta)
    # tan(theta) / theta_d -> 1 at the optical axis.
    scale = torch.where(tiny, torch.ones_like(r), r / torch.where(tiny, torch.ones_like(thd), thd))
    return torch.stack([xd * scale, yd * scale], dim=-1), valid & torch.isfinite(scale)


def normalised_to_pixels(xy: Tensor, K: Tensor) -> Tensor:
    """(..., 2) normalised coordinates -> (..., 2) pixels with intrinsics K (..., 3, 3).

    K is upper triangular with last row (0, 0, 1); skew ``K[0, 1]`` is honoured.
    """
    x, y = xy[..., 0], xy[..., 1]
    u = K[..., 0, 0] * x + K[..., 0, 1] * y + K[..., 0, 2]
    v = K[..., 1, 1] * y + K[..., 1, 2]
    return torch.stack([u, v], dim=-1)


def pixels_to_normalised(uv: Tensor, K: Tensor) -> Tensor:
    """(..., 2) pixels -> (..., 2) normalised coordinates; inverse of ``normalised_to_pixels``."""
    y = (uv[..., 1] - K[..., 1, 2]) / K[..., 1, 1]
    x = (uv[..., 0] - K[..., 0, 2] - K[..., 0, 1] * y) / K[..., 0, 0]
    return torch.stack([x, y], dim=-1)


def distort_pixels(uv: Tensor, K: Tensor, coeffs, model: str) -> Tensor:
    """Pixels of the ideal pinhole camera with intrinsics K -> pixels of the distorted camera (same K)."""
    _check_points(uv, "uv")
    return normalised_to_pixels(distort(pixels_to_normalised(uv, K), coeffs, model), K)


def undistort_pixels(
    uv: Tensor,
    K: Tensor,
    coeffs,
    model: str,
    iterations: int = DEFAULT_UNDISTORT_ITERATIONS,
    return_valid: bool = False,
):
    """Pixels of the distorted camera -> pixels of the ideal pinhole camera with the same K.

    NaN where ``undistort`` cannot invert (see its range).
    """
    _check_points(uv, "uv")
    xy, valid = undistort(pixels_to_normalised(uv, K), coeffs, model, iterations, return_valid=True)
    out = normalised_to_pixels(xy, K)
    return (out, valid) if return_valid else out


def project_camera_frame(points_cam: Tensor, K: Tensor, coeffs=None, model: str = "none"):
    """Project camera-frame points (x_cam = R X + t) to pixels, with lens distortion.

    Args:
        points_cam: (..., 3) points in the camera frame.
        K: (..., 3, 3) intrinsics (upper triangular, last row (0, 0, 1)).
        coeffs, model: distortion, see ``distort``.

    Returns:
        (..., 2) pixels and (...,) depth ``Z``. Pixels of points with depth <= 0 are NaN: the
        distortion polynomials are defined for rays in front of the camera only, and a
        perspective division by a negative depth would put such points at a mirrored, wrong place.
    """
    if not isinstance(points_cam, Tensor) or points_cam.ndim == 0 or points_cam.shape[-1] != 3:
        shape = tuple(points_cam.shape) if isinstance(points_cam, Tensor) else type(points_cam).__name__
        raise ValueError(f"points_cam must be a tensor of shape (..., 3), got {shape}")
    depth = points_cam[..., 2]
    front = depth > 0
    safe_depth = torch.where(front, depth, torch.ones_like(depth))
    xy = points_cam[..., :2] / safe_depth.unsqueeze(-1)
    uv = normalised_to_pixels(distort(xy, coeffs, model), K)
    uv = torch.where(front.unsqueeze(-1), uv, torch.full_like(uv, math.nan))
    return uv, depth
