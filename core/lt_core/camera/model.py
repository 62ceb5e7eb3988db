"""The ``Camera`` type: intrinsics, lens distortion, pose and image size of one view.

Conventions (OpenCV / ROS): ``x_cam = R @ X + t`` maps world points to the camera frame
(x right, y down, z forward); pixels are ``K @ distort(x_cam / z_cam)``; pixel (u, v) = (column,
row) with the centre of the top-left pixel at (0, 0). World points and ``t`` are in ``unit``.

Methods take and return numpy arrays; the geometry itself runs through the torch functions of
``lt_core.camera.distortion`` so that batched code and this class share one implementation.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
from collections.abc import Iterable, Mapping

import cv2
import numpy as np
import torch

from lt_core.camera import distortion as _dist
from lt_core.geometry.projection import pixel_rescale_matrix
from lt_core.units import UNITS, UnitError, convert

# Remap coordinate written where a target pixel has no source (behind the camera, outside the
# distortion model's range). cv2.remap turns NaN maps into garbage with some border modes, so a
# coordinate far outside every image is used instead; the border mode then decides the colour.
REMAP_OUTSIDE = -1.0e4

# Tolerances for calibration data read from float32 files (Human3.6M labels store float32).
_ROTATION_TOL = 1e-5
_K_STRUCTURE_TOL = 1e-9


class CameraError(ValueError):
    """Invalid camera parameters."""


def _as_matrix(value, shape, argument: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise CameraError(f"{argument} must be a numeric array of shape {shape}: {exc}") from None
    if arr.shape != shape:
        raise CameraError(f"{argument} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise CameraError(f"{argument} contains non-finite values (NaN or inf): {arr.tolist()}")
    return arr


def _as_vector(value, argument: str, length: int | None = None) -> np.ndarray:
    """A 1D float64 vector; (n, 1) and (1, n) arrays as written by OpenCV are accepted too."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise CameraError(f"{argument} must be a numeric vector: {exc}") from None
    if arr.ndim > 2 or (arr.ndim == 2 and min(arr.shape) > 1):
        raise CameraError(f"{argument} must be a vector, got shape {arr.shape}")
    arr = arr.reshape(-1)
    if length is not None and arr.shape != (length,):
        raise CameraError(
            f"{argument} must have {length} elements (shape ({length},), ({length}, 1) or (1, {length})), "
            f"got {arr.size}"
        )
    if not np.all(np.isfinite(arr)):
        raise CameraError(f"{argument} contains non-finite values (NaN or inf): {arr.tolist()}")
    return arr


def _as_int(value, argument: str, positive: bool = True) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise CameraError(f"{argument} must be an integer, got {value!r}")
    value = int(value)
    if positive and value <= 0:
        raise CameraError(f"{argument} must be positive, got {value}")
    return value


def _readonly(arr: np.ndarray) -> np.ndarray:
    arr.setflags(write=False)
    return arr


def _infer_model(n: int) -> str:
    if n == 0:
        return "none"
    if n <= 5:
        return "plumb_bob"
    if n == 8:
        return "rational_polynomial"
    raise CameraError(
        f"dist has {n} coefficients: cannot infer the distortion model, pass distortion_model "
        f"(supported: {_dist.DISTORTION_MODELS})"
    )


def check_rotation(R: np.ndarray, argument: str = "R") -> None:
    """Raise ``CameraError`` unless R (3, 3) is orthonormal with determinant +1."""
    err = np.abs(R @ R.T - np.eye(3)).max()
    if err > _ROTATION_TOL:
        raise CameraError(f"{argument} is not a rotation matrix: |R R^T - I| = {err:.3g} > {_ROTATION_TOL}")
    det = np.linalg.det(R)
    if det < 0:
        raise CameraError(f"{argument} is not a rotation matrix: det = {det:.6f} (a reflection; expected +1)")


def _t(a: np.ndarray) -> torch.Tensor:
    # A copy: the camera's arrays are read-only, which torch.from_numpy warns about.
    return torch.from_numpy(np.array(a, dtype=np.float64))


def _points(X, argument: str, dim: int) -> np.ndarray:
    arr = np.asarray(X, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[-1] != dim:
        raise ValueError(f"{argument} must have shape (..., {dim}), got {arr.shape}")
    return arr


@dataclasses.dataclass(frozen=True, eq=False, kw_only=True)
class Camera:
    """One calibrated view. Immutable: arrays are stored as read-only float64 copies.

    Args (keyword only):
        name: label, e.g. the camera's id or frame name.
        K: (3, 3) intrinsics, upper triangular with last row (0, 0, 1), positive focal lengths.
        R: (3, 3) world-to-camera rotation (identity by default).
        t: (3,) world-to-camera translation in ``unit`` ((3, 1) accepted; zeros by default).
        dist: distortion coefficients in the order of ``distortion_model``; stored zero padded to
            the model's full length (5, 8 or 4). Empty for ``"none"``.
        distortion_model: one of ``DISTORTION_MODELS``; by default inferred from ``len(dist)``
            (0: "none", up to 5: "plumb_bob", 8: "rational_polynomial"). Fisheye lenses must say
            "equidistant".
        width, height: image size in pixels.
        unit: "mm" or "m", the unit of ``t`` and of the world points given to the methods.
    """

    name: str = ""
    K: np.ndarray
    R: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(3))
    t: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    dist: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    distortion_model: str | None = None
    width: int
    height: int
    unit: str = "mm"

    def __post_init__(self):
        set_ = functools.partial(object.__setattr__, self)
        if not isinstance(self.name, str):
            raise CameraError(f"name must be a string, got {self.name!r}")
        if not isinstance(self.unit, str) or self.unit not in UNITS:
            raise CameraError(f"unit must be one of {UNITS}, got {self.unit!r}")
        set_("width", _as_int(self.width, "width"))
        set_("height", _as_int(self.height, "height"))

        K = _as_matrix(self.K, (3, 3), "K")
        scale = np.abs(K).max()
        lower = np.abs([K[1, 0], K[2, 0], K[2, 1]]).max()
        if lower > _K_STRUCTURE_TOL * scale or abs(K[2, 2] - 1.0) > _K_STRUCTURE_TOL:
            raise CameraError(f"K must be upper triangular with last row (0, 0, 1), got {K.tolist()}")
        K[1, 0] = K[2, 0] = K[2, 1] = 0.0
        K[2, 2] = 1.0
        if abs(K[0, 0] * K[1, 1]) <= 1e-12 * max(scale, 1.0) ** 2:
            raise CameraError(f"K is singular (fx * fy = 0): {K.tolist()}")
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise CameraError(f"K must have positive focal lengths, got fx={K[0, 0]}, fy={K[1, 1]}")
        set_("K", _readonly(K))

        R = _as_matrix(self.R, (3, 3), "R")
        check_rotation(R)
        set_("R", _readonly(R))
        set_("t", _readonly(_as_vector(self.t, "t", 3)))

        dist = _as_vector(self.dist, "dist")
        model = self.distortion_model
        if model is None:
            model = _infer_model(dist.size)
        elif not isinstance(model, str) or model not in _dist.DISTORTION_MODELS:
            raise CameraError(f"distortion_model must be one of {_dist.DISTORTION_MODELS}, got {model!r}")
        if model == "none":
            if np.any(dist != 0):
                raise CameraError(f"distortion_model 'none' takes no coefficients, got dist={dist.tolist()}")
            dist = np.zeros(0)
        else:
            most = _dist.MAX_COEFFICIENTS[model]
            if dist.size > most:
                raise CameraError(
                    f"dist: distortion model {model!r} takes at most {most} coefficients, got {dist.size}"
                )
            dist = np.concatenate([dist, np.zeros(most - dist.size)])
        set_("dist", _readonly(dist))
        set_("distortion_model", model)

    # --- value semantics -------------------------------------------------------------------
    def _fields(self) -> dict:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def __eq__(self, other):
        if not isinstance(other, Camera):
            return NotImplemented
        a, b = self._fields(), other._fields()
        return all(np.array_equal(a[k], b[k]) if isinstance(a[k], np.ndarray) else a[k] == b[k] for k in a)

    def __hash__(self):
        return hash(tuple(v.tobytes() if isinstance(v, np.ndarray) else v for v in self._fields().values()))

    def __reduce__(self):
        # Rebuild through the constructor: it re-validates and restores the read-only arrays, and
        # cached maps are not pickled along (data loader workers pickle cameras per sample).
        return (_rebuild_camera, (self._fields(),))

    def __repr__(self):
        return (
            f"Camera(name={self.name!r}, {self.width}x{self.height}, fx={self.fx:.6g}, fy={self.fy:.6g}, "
            f"cx={self.cx:.6g}, cy={self.cy:.6g}, distortion_model={self.distortion_model!r}, "
            f"center={np.round(self.center, 6).tolist()} {self.unit})"
        )

    def replace(self, **fields) -> Camera:
        """A copy with some fields changed (validated like a new camera)."""
        return dataclasses.replace(self, **fields)

    def _derived(self, **fields) -> Camera:
        """A copy with fields that this class's own methods derived from valid ones (a crop or a
        resize of K, no distortion): valid by construction, so not validated again. The live
        pipeline derives a few cameras per view and frame; re-validating each cost milliseconds.
        Arrays must be given read-only; cached maps are not carried over."""
        new = object.__new__(Camera)
        for f in dataclasses.fields(self):
            object.__setattr__(new, f.name, fields[f.name] if f.name in fields else getattr(self, f.name))
        return new

    # --- properties ------------------------------------------------------------------------
    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height)."""
        return self.width, self.height

    @property
    def has_distortion(self) -> bool:
        return self.distortion_model != "none" and bool(np.any(self.dist != 0))

    @functools.cached_property
    def projection_matrix(self) -> np.ndarray:
        """(3, 4) ``K [R | t]`` (ignores distortion: exact for the undistorted image)."""
        return _readonly(self.K @ np.concatenate([self.R, self.t[:, None]], axis=1))

    @functools.cached_property
    def center(self) -> np.ndarray:
        """(3,) camera centre in world coordinates, ``-R^T t``."""
        return _readonly(-self.R.T @ self.t)

    # --- geometry --------------------------------------------------------------------------
    def world_to_camera(self, X) -> np.ndarray:
        """(..., 3) world points -> (..., 3) camera-frame points ``R X + t``."""
        X = _points(X, "X", 3)
        return X @ self.R.T + self.t

    def depth(self, X) -> np.ndarray:
        """(..., 3) world points -> (...,) depth along the optical axis (negative behind the camera)."""
        return self.world_to_camera(X)[..., 2]

    def project(self, X, distort: bool = True) -> np.ndarray:
        """(..., 3) world points -> (..., 2) pixels.

        Points with depth <= 0 (behind or in the plane of the camera) get NaN pixels; use
        ``depth`` to tell them apart. ``distort=False`` gives pixels of the undistorted
        (pinhole) image with the same K.
        """
        Xc = _t(self.world_to_camera(X))
        if distort:
            uv, _ = _dist.project_camera_frame(Xc, _t(self.K), _t(self.dist), self.distortion_model)
        else:
            uv, _ = _dist.project_camera_frame(Xc, _t(self.K))
        return uv.numpy()

    def undistort_points(self, uv) -> np.ndarray:
        """(..., 2) pixels of this camera -> pixels of the pinhole camera with the same K.

        NaN where the distortion model cannot be inverted (see ``distortion.undistort``).
        """
        uv = _points(uv, "uv", 2)
        return _dist.undistort_pixels(_t(uv), _t(self.K), _t(self.dist), self.distortion_model).numpy()

    def distort_points(self, uv_pinhole) -> np.ndarray:
        """(..., 2) pixels of the pinhole camera with the same K -> pixels of this camera."""
        uv = _points(uv_pinhole, "uv_pinhole", 2)
        return _dist.distort_pixels(_t(uv), _t(self.K), _t(self.dist), self.distortion_model).numpy()

    # --- images ----------------------------------------------------------------------------
    @functools.cached_property
    def _undistortion_maps(self):
        return tuple(_readonly(m) for m in self.remap_to(self.undistorted()))

    def undistortion_maps(self) -> tuple[np.ndarray, np.ndarray]:
        """(map_x, map_y), float32 (height, width), for ``cv2.remap`` of this camera's image to
        the pinhole camera with the same K and size (``undistorted()``). Computed once per camera
        object and returned read-only."""
        return self._undistortion_maps

    def undistort_image(
        self,
        img: np.ndarray,
        interpolation: int = cv2.INTER_LINEAR,
        border_mode: int = cv2.BORDER_CONSTANT,
        border_value=0,
    ) -> np.ndarray:
        """The image as the pinhole camera ``undistorted()`` would see it."""
        self._check_image(img, "img")
        map_x, map_y = self.undistortion_maps()
        return cv2.remap(img, map_x, map_y, interpolation, borderMode=border_mode, borderValue=border_value)

    def remap_to(self, target: Camera, step: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """Maps for ``cv2.remap`` that render, from this camera's image, the view of ``target``.

        ``target`` must share this camera's centre (any K, size, distortion and rotation about the
        centre: a crop, resize, undistortion and rotation in one ``cv2.remap`` call). Target pixels
        whose ray this camera cannot see (behind it, or outside its distortion model's range) get
        ``REMAP_OUTSIDE``, so that the border mode decides their value.

        ``step`` > 1 computes the maps exactly on a grid of about every ``step``-th target pixel
        (first and last rows and columns included) and interpolates bilinearly in between: lens
        maps are smooth, so for a few pixels' step the error is far below the resampling's own
        (the live pipeline's 128x128 crops use 4: at most 0.04 source pixels, 0.005 crop pixels,
        on the Human3.6M lenses, for a tenth of the time).
        Where a grid node falls outside this camera's view the maps are computed exactly.

        Returns:
            map_x, map_y: float32 (target.height, target.width) source pixel coordinates.
        """
        if not isinstance(target, Camera):
            raise TypeError(f"target must be a Camera, got {type(target).__name__}")
        if isinstance(step, bool) or not isinstance(step, (int, np.integer)) or step < 1:
            raise ValueError(f"step must be a positive integer, got {step!r}")
        target_center = convert(target.center, target.unit, self.unit)
        gap = np.linalg.norm(target_center - self.center)
        if gap > 1e-6 * max(1.0, float(np.linalg.norm(self.center))):
            raise CameraError(
                f"target camera {target.name!r} is {gap:.6g} {self.unit} away from this camera's centre: "
                "a remap is only exact for cameras that share their centre"
            )
        if step > 1 and min(target.width, target.height) > step:
            nodes_w = -(-(target.width - 1) // step) + 1
            nodes_h = -(-(target.height - 1) // step) + 1
            uv = self._remap_nodes(
                target,
                torch.linspace(0, target.width - 1, nodes_w, dtype=torch.float64),
                torch.linspace(0, target.height - 1, nodes_h, dtype=torch.float64),
            )
            if bool(torch.isfinite(uv).all()):
                # align_corners: output pixel i samples node i * (nodes - 1) / (size - 1), which is
                # where linspace put the nodes.
                dense = torch.nn.functional.interpolate(
                    uv.permute(2, 0, 1)[None],
                    size=(target.height, target.width),
                    mode="bilinear",
                    align_corners=True,
                )[0]
                dense = dense.to(torch.float32).numpy()
                return np.ascontiguousarray(dense[0]), np.ascontiguousarray(dense[1])
        u = torch.arange(target.width, dtype=torch.float64)
        v = torch.arange(target.height, dtype=torch.float64)
        uv = torch.nan_to_num(
            self._remap_nodes(target, u, v), nan=REMAP_OUTSIDE, posinf=REMAP_OUTSIDE, neginf=REMAP_OUTSIDE
        )
        uv = uv.to(torch.float32).numpy()
        return np.ascontiguousarray(uv[..., 0]), np.ascontiguousarray(uv[..., 1])

    def _remap_nodes(self, target: Camera, u, v):
        """(len(v), len(u), 2) float64 source pixels (NaN: unseen) of the target pixels u x v."""
        grid = torch.stack(torch.meshgrid(u, v, indexing="xy"), dim=-1)  # (H, W, 2) as (u, v)
        xy_target = _dist.pixels_to_normalised(grid, _t(target.K))
        if target.distortion_model != "none":
            xy_target = _dist.undistort(xy_target, _t(target.dist), target.distortion_model)
        rays = torch.cat([xy_target, torch.ones_like(xy_target[..., :1])], dim=-1)
        rotation = _t(self.R @ target.R.T)
        rays = rays @ rotation.T
        uv, _ = _dist.project_camera_frame(rays, _t(self.K), _t(self.dist), self.distortion_model)
        return uv

    def render_view(
        self,
        img: np.ndarray,
        target: Camera,
        interpolation: int = cv2.INTER_LINEAR,
        border_mode: int = cv2.BORDER_CONSTANT,
        border_value=0,
    ) -> np.ndarray:
        """``cv2.remap`` of this camera's image ``img`` to the view of ``target`` (see ``remap_to``)."""
        self._check_image(img, "img")
        map_x, map_y = self.remap_to(target)
        return cv2.remap(img, map_x, map_y, interpolation, borderMode=border_mode, borderValue=border_value)

    def _check_image(self, img, argument: str) -> None:
        if not isinstance(img, np.ndarray) or img.ndim not in (2, 3):
            raise ValueError(
                f"{argument} must be a (H, W) or (H, W, C) numpy array, got "
                f"{getattr(img, 'shape', type(img).__name__)}"
            )
        if img.shape[:2] != (self.height, self.width):
            raise ValueError(
                f"{argument} has size {img.shape[1]}x{img.shape[0]} but camera {self.name!r} is "
                f"{self.width}x{self.height}"
            )

    # --- derived cameras -------------------------------------------------------------------
    def cropped(self, left, top, right, bottom) -> Camera:
        """The camera of the image crop ``img[top:bottom, left:right]``.

        The box may extend outside the image (the pixels there are padding). Integer box
        coordinates only: a sub-pixel crop is a remap, build its K with ``replace``.
        """
        box = []
        for name, value in (("left", left), ("top", top), ("right", right), ("bottom", bottom)):
            if (
                isinstance(value, bool)
                or not isinstance(value, numbers.Real)
                or not math.isfinite(value)
                or value != int(value)
            ):
                raise CameraError(f"cropped: {name} must be an integer pixel coordinate, got {value!r}")
            box.append(int(value))
        left, top, right, bottom = box
        if right <= left or bottom <= top:
            raise CameraError(f"cropped: empty box (left={left}, top={top}, right={right}, bottom={bottom})")
        K = self.K.copy()
        K[0, 2] -= left
        K[1, 2] -= top
        return self._derived(K=_readonly(K), width=right - left, height=bottom - top)

    def resized(self, width: int, height: int, convention: str = "exact") -> Camera:
        """The camera of this image resized to ``width`` x ``height``.

        ``convention`` as in ``lt_core.geometry.projection.pixel_rescale_matrix``: "exact" matches
        ``cv2.resize``; "published" is the (u * s) convention the published checkpoints used.
        """
        width, height = _as_int(width, "width"), _as_int(height, "height")
        S = pixel_rescale_matrix(width / self.width, height / self.height, convention).numpy()
        return self._derived(K=_readonly(S @ self.K), width=width, height=height)

    def reduced(self, factor: int) -> Camera:
        """The camera of this image decoded at ``1 / factor`` of its size, as JPEG decoders
        reduce (libjpeg's DCT scaling, OpenCV's ``IMREAD_REDUCED_*``): ``ceil(W / factor)`` x
        ``ceil(H / factor)``, reduced pixel k covering source pixels [k f, (k + 1) f), its centre
        at k f + (f - 1) / 2 (the "exact" convention). Distortion is unchanged (it acts on
        normalised coordinates)."""
        factor = _as_int(factor, "reduced: factor")
        if factor == 1:
            return self
        S = pixel_rescale_matrix(1.0 / factor, 1.0 / factor, "exact").numpy()
        return self._derived(
            K=_readonly(S @ self.K), width=-(-self.width // factor), height=-(-self.height // factor)
        )

    def undistorted(self) -> Camera:
        """The ideal pinhole camera with the same K, R, t and size."""
        return self._derived(dist=_readonly(np.zeros(0)), distortion_model="none")

    def with_unit(self, unit: str) -> Camera:
        """The same camera with ``t`` (and the world it expects) in ``unit``."""
        try:
            t = convert(self.t, self.unit, unit)
        except UnitError as exc:
            raise CameraError(str(exc)) from None
        return self.replace(t=t, unit=unit)

    def with_pose(self, R, t) -> Camera:
        """The same intrinsics at another pose (``t`` in this camera's unit)."""
        return self.replace(R=R, t=t)

    # --- ROS CameraInfo --------------------------------------------------------------------
    def to_camera_info(self) -> dict:
        """A plain dict with the fields of ROS ``sensor_msgs/CameraInfo`` (ROS 2 lower-case names).

        The pose (R, t) is not part of CameraInfo (it travels as TF): ``r`` is the identity and
        ``p = [K | 0]``, i.e. the rectified image is the undistorted image with the same K, as
        in ``undistortion_maps``. Model "none" is written as "plumb_bob" with five zeros, which
        every ROS consumer understands.
        """
        model = self.distortion_model
        d = self.dist.tolist()
        if model == "none":
            model, d = "plumb_bob", [0.0] * 5
        P = np.concatenate([self.K, np.zeros((3, 1))], axis=1)
        return {
            "width": self.width,
            "height": self.height,
            "distortion_model": model,
            "d": d,
            "k": self.K.reshape(-1).tolist(),
            "r": np.eye(3).reshape(-1).tolist(),
            "p": P.reshape(-1).tolist(),
            "binning_x": 0,
            "binning_y": 0,
            "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False},
        }

    @classmethod
    def from_camera_info(
        cls,
        info: Mapping,
        *,
        R=None,
        t=None,
        name: str = "",
        unit: str = "m",
        use_rectified: bool = False,
        binning_convention: str = "exact",
    ) -> Camera:
        """Build the camera of the images that come with a ROS ``CameraInfo`` (as a mapping).

        Keys may be ROS 2 (``k, d, r, p``) or ROS 1 (``K, D, R, P``) spelling.

        Args:
            info: the CameraInfo fields.
            R, t: this camera's world-to-camera pose (its raw optical frame; default: the world is
                that frame), ``t`` in ``unit``.
            use_rectified: describe the rectified image (``image_rect``) instead of the raw one:
                K = P[:, :3], no distortion, pose rotated by the rectification matrix ``r``. The
                fourth column of P (``-fx' * baseline`` for the second camera of a stereo pair)
                expresses the first camera's frame in this one; it is ignored because R, t already
                give this camera's own pose.
            binning_convention: how binning maps pixel centres ("exact": ``(u + 0.5) / b - 0.5``,
                true for sensor binning; "published": ``u / b``, what ROS image_geometry does).

        Binning (values 0 and 1 mean none) divides focal lengths, principal point and size; a
        non-zero ``roi`` shifts the principal point by its offset (before binning) and gives the
        size (a zero roi width/height means up to the image border). ``r`` all zeros (drivers
        without calibration) is read as the identity. An empty ``distortion_model`` or all-zero
        ``d`` means no distortion (except for "equidistant", where zero coefficients still
        describe a fisheye projection).

        Only the fields of the chosen image are read and validated: for the raw image
        ``width, height, k, d, distortion_model`` (``r`` and ``p`` are ignored entirely, even NaN,
        missing or of the wrong length), for the rectified one ``width, height, r`` and the 3x3
        part of ``p`` (``k, d, distortion_model`` and P's fourth column are ignored). The
        intrinsics used must be plausible for the calibrated ``width`` x ``height``
        (:func:`check_intrinsics_plausible`), before roi and binning.

        Raises:
            CameraError: a used field is missing, malformed, non-finite or implausible.
        """

        def get(key, default=None):
            for k in (key, key.upper()):
                if k in info:
                    return info[k]
            if default is None:
                raise CameraError(f"camera info is missing field {key!r}")
            return default

        width = _info_int(get("width"), "width")
        height = _info_int(get("height"), "height")
        R = np.eye(3) if R is None else _as_matrix(R, (3, 3), "R")
        t = np.zeros(3) if t is None else _as_vector(t, "t", 3)

        # Only the fields that describe the chosen image are read: a driver's garbage in the
        # other ones (NaN in P of a raw camera, say) must not cost the camera.
        if use_rectified:
            field = "p"
            # P's fourth column is not used (see use_rectified): only its 3x3 part must be finite.
            P = _info_array(get("p", [0.0] * 12), 12, "p", finite=False).reshape(3, 4)
            if not np.all(np.isfinite(P[:, :3])):
                raise CameraError(f"info['p'] contains NaN or inf in its first three columns: {P.tolist()}")
            if not np.any(P[:, :3]):
                raise CameraError(
                    "info['p'] is all zeros: the camera info has no rectified projection matrix"
                )
            r = _info_array(get("r", [0.0] * 9), 9, "r").reshape(3, 3)
            if not np.any(r):
                r = np.eye(3)
            check_rotation(r, "info['r']")
            intrinsics, dist, dist_model = P[:, :3].copy(), np.zeros(0), "none"
            R, t = r @ R, r @ t
        else:
            field = "k"
            model = get("distortion_model", "")
            if not isinstance(model, str):
                raise CameraError(f"info['distortion_model'] must be a string, got {model!r}")
            intrinsics = _info_array(get("k"), 9, "k").reshape(3, 3)
            d = _info_array(get("d", []), None, "d")
            # Zero polynomial coefficients are exactly the pinhole camera; a zero-coefficient
            # equidistant lens is not (it still maps angles linearly), so it keeps its model.
            if not np.any(d) and model != "equidistant":
                dist, dist_model = np.zeros(0), "none"
            elif model == "":
                raise CameraError(
                    f"info['distortion_model'] is empty but info['d'] is not all zero: {d.tolist()}"
                )
            elif model not in _dist.DISTORTION_MODELS or model == "none":
                raise CameraError(
                    f"info['distortion_model'] {model!r} is not supported "
                    f"(supported: plumb_bob, rational_polynomial, equidistant)"
                )
            elif d.size > _dist.MAX_COEFFICIENTS[model]:
                raise CameraError(
                    f"info['d'] has {d.size} coefficients, distortion model {model!r} takes at most "
                    f"{_dist.MAX_COEFFICIENTS[model]}"
                )
            else:
                dist, dist_model = d, model
        if intrinsics[0, 0] == 0 or intrinsics[1, 1] == 0:
            raise CameraError(
                f"info[{field!r}] has a zero focal length (fx={intrinsics[0, 0]}, fy={intrinsics[1, 1]}): "
                "is the camera calibrated?"
            )
        # Against the calibrated size, before roi and binning: a small roi of a long lens has a
        # focal length many times its size and may have its principal point far outside it.
        check_intrinsics_plausible(intrinsics, width, height, f"info[{field!r}]")

        roi = get("roi", {})
        if not isinstance(roi, Mapping):
            # A message object converted shallowly: read its attributes.
            roi = {k: getattr(roi, k) for k in ("x_offset", "y_offset", "height", "width") if hasattr(roi, k)}
        x_off = _info_int(roi.get("x_offset", 0), "roi.x_offset", positive=False)
        y_off = _info_int(roi.get("y_offset", 0), "roi.y_offset", positive=False)
        roi_w = _info_int(roi.get("width", 0), "roi.width", positive=False)
        roi_h = _info_int(roi.get("height", 0), "roi.height", positive=False)
        if x_off or y_off or roi_w or roi_h:
            if use_rectified:
                raise CameraError(
                    "use_rectified with a non-zero roi is not supported: the rectified image's roi is "
                    "not the raw roi; rectify the full image or crop with Camera.cropped"
                )
            intrinsics[0, 2] -= x_off
            intrinsics[1, 2] -= y_off
            width = roi_w if roi_w else width - x_off
            height = roi_h if roi_h else height - y_off
            if width <= 0 or height <= 0:
                raise CameraError(f"info['roi'] lies outside the image (offset {x_off}, {y_off})")

        bx = max(_info_int(get("binning_x", 0), "binning_x", positive=False), 1)
        by = max(_info_int(get("binning_y", 0), "binning_y", positive=False), 1)
        if bx > 1 or by > 1:
            S = pixel_rescale_matrix(1.0 / bx, 1.0 / by, binning_convention).numpy()
            intrinsics = S @ intrinsics
            width, height = width // bx, height // by
        return cls(
            name=name,
            K=intrinsics,
            R=R,
            t=t,
            dist=dist,
            distortion_model=dist_model,
            width=width,
            height=height,
            unit=unit,
        )


def _info_int(value, field: str, positive: bool = True) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise CameraError(f"info[{field!r}] must be an integer, got {value!r}")
    value = int(value)
    if value < 0 or (positive and value == 0):
        raise CameraError(
            f"info[{field!r}] must be {'positive' if positive else 'non-negative'}, got {value}"
        )
    return value


def _info_array(value, length: int | None, field: str, finite: bool = True) -> np.ndarray:
    """A CameraInfo list field as a flat float64 array of ``length`` elements (any if None),
    all finite unless ``finite`` is False (the caller checks the part it uses)."""
    try:
        raw = np.asarray(value)
        # Numbers only: float64 conversion would also turn strings ("1e3") and None (NaN) into
        # floats, and booleans into 0 / 1. numpy makes a list that mixes booleans with numbers a
        # numeric array, so a list's elements are looked at themselves.
        if raw.dtype.kind not in "iuf" or (not isinstance(value, np.ndarray) and _has_bool(value)):
            raise TypeError(f"got {value!r}")
        arr = raw.astype(np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise CameraError(f"info[{field!r}] must be a list of numbers: {exc}") from None
    if length is not None and arr.size != length:
        raise CameraError(f"info[{field!r}] must have {length} elements, got {arr.size}")
    if finite and not np.all(np.isfinite(arr)):
        raise CameraError(f"info[{field!r}] contains NaN or inf: {arr.tolist()}")
    return arr


def _has_bool(value) -> bool:
    return any(isinstance(x, (bool, np.bool_)) for x in np.asarray(value, dtype=object).reshape(-1))


# Plausible intrinsics, relative to the calibrated image size. Generous: they are meant to catch
# garbage (a fuzzed 1e30, focal lengths in mm or um instead of pixels), not to judge a lens.
# Focal length over the larger image side: a 220-degree circular fisheye inside the short side of
# a 16:9 frame has about 0.15, a full-frame fisheye about 0.35; an 800 mm lens on a 36 mm sensor 22,
# the longest superzoom (539 mm on a 6.2 mm wide sensor) 87. A focal length in mm (4 for 1400 px)
# falls below, one scaled x1000 far above.
FOCAL_RANGE_PER_SIDE = (0.05, 100.0)
# The principal point within the image enlarged by this fraction of its size on every side: off-
# centre crops of a calibrated frame and shift lenses move it, not by half an image.
PRINCIPAL_POINT_MARGIN = 0.5
# |skew| / fx: pixel axes 5.7 degrees from perpendicular; real sensors have 0 (a calibration
# estimates it within a few 1e-3).
MAX_SKEW_PER_FX = 0.1


def check_intrinsics_plausible(K, width: int, height: int, argument: str = "K") -> None:
    """Raise ``CameraError`` unless the (3, 3) intrinsics ``K`` are finite and plausible for a
    ``width`` x ``height`` image: fx and fy within ``FOCAL_RANGE_PER_SIDE`` times the larger
    image side, the principal point within the image enlarged by ``PRINCIPAL_POINT_MARGIN`` of
    its size on each side, |skew| at most ``MAX_SKEW_PER_FX`` x fx. ``argument`` names K in the
    message.

    Meant for calibrations read from outside (``Camera.from_camera_info`` calls it); the
    ``Camera`` constructor does not, so cameras derived from a valid one (crops, whose principal
    point may lie anywhere relative to the crop) stay valid.
    """
    width, height = _as_int(width, "width"), _as_int(height, "height")
    K = _as_matrix(K, (3, 3), argument)
    side = max(width, height)
    lo, hi = (r * side for r in FOCAL_RANGE_PER_SIDE)
    for name, f in (("fx", K[0, 0]), ("fy", K[1, 1])):
        if not lo <= f <= hi:
            raise CameraError(
                f"{argument}: {name} = {f:.6g} px is implausible for a {width}x{height} image "
                f"(expected {lo:.6g} .. {hi:.6g} px, {FOCAL_RANGE_PER_SIDE[0]:g} .. "
                f"{FOCAL_RANGE_PER_SIDE[1]:g} x its larger side)"
            )
    for name, c, size in (("cx", K[0, 2], width), ("cy", K[1, 2], height)):
        margin = PRINCIPAL_POINT_MARGIN * size
        if not -margin <= c <= size + margin:
            raise CameraError(
                f"{argument}: {name} = {c:.6g} px is implausible for a {width}x{height} image "
                f"(expected {-margin:.6g} .. {size + margin:.6g} px: the principal point within "
                f"{PRINCIPAL_POINT_MARGIN:g} image sizes of the image)"
            )
    skew = K[0, 1]
    if abs(skew) > MAX_SKEW_PER_FX * K[0, 0]:
        raise CameraError(
            f"{argument}: skew = {skew:.6g} px is implausible for fx = {K[0, 0]:.6g} px "
            f"(expected |skew| <= {MAX_SKEW_PER_FX:g} x fx)"
        )


def _rebuild_camera(fields: dict) -> Camera:
    return Camera(**fields)


# Video encoders store frames in 16-pixel blocks and may crop the calibrated frame to them (Pose2Sim's
# demo: 1080-wide videos of cameras calibrated at 1088, their content unscaled).
MAX_ENCODER_CROP_PX = 16


def encoder_crop_padding(
    camera: Camera, width: int, height: int, max_pad: int = MAX_ENCODER_CROP_PX
) -> tuple[int, int] | None:
    """(pad_right, pad_bottom) that restores a ``width`` x ``height`` image to ``camera``'s size
    when it is the calibrated frame cropped by at most ``max_pad`` pixels on its right and/or
    bottom (pixel coordinates unchanged: pad with black there and use the calibration as it is);
    None when it is not such a crop (then no geometric reading of the image is safe).

    Checked on Pose2Sim's demo, whose 1080-wide videos are calibrated at 1088: OpenPose's 2D
    reprojects best read so (median 12.34 px, against 12.69 px with the intrinsics scaled by
    1088/1080 and 12.82 px centred), and the 1088-wide videos carry content in their last columns.
    """
    pad = (camera.width - int(width), camera.height - int(height))
    return pad if 0 <= pad[0] <= max_pad and 0 <= pad[1] <= max_pad else None


def pad_right_bottom(image: np.ndarray, pad: tuple[int, int]) -> np.ndarray:
    """``image`` with ``pad = (columns, rows)`` of black added on its right and bottom."""
    if pad == (0, 0):
        return image
    return cv2.copyMakeBorder(image, 0, int(pad[1]), 0, int(pad[0]), cv2.BORDER_CONSTANT, value=0)


def pad_to_camera(image: np.ndarray, camera: Camera, max_pad: int = MAX_ENCODER_CROP_PX) -> np.ndarray | None:
    """``image`` at ``camera``'s size: as it is, padded back when it is an encoder's crop of the
    calibrated frame (:func:`encoder_crop_padding`), else None (no safe reading of it)."""
    pad = encoder_crop_padding(camera, image.shape[1], image.shape[0], max_pad)
    return None if pad is None else pad_right_bottom(image, pad)


def check_camera_list(cameras: Iterable[Camera]) -> list[Camera]:
    """``cameras`` as a list, checked to be non-empty Cameras that share one unit."""
    cameras = list(cameras)
    if not cameras:
        raise ValueError("cameras is empty")
    for i, cam in enumerate(cameras):
        if not isinstance(cam, Camera):
            raise TypeError(f"cameras[{i}] must be a Camera, got {type(cam).__name__}")
    units = {cam.unit for cam in cameras}
    if len(units) > 1:
        raise CameraError(f"cameras mix units {sorted(units)}: convert them with Camera.with_unit first")
    return cameras


def stack_projection_matrices(cameras: Iterable[Camera]) -> np.ndarray:
    """(V, 3, 4) projection matrices of ``cameras`` (which must share one unit)."""
    return np.stack([cam.projection_matrix for cam in check_camera_list(cameras)])
