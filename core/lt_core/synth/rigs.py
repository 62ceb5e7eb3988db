"""Camera rigs for synthetic data: the real Human3.6M cameras and random calibrated rigs.

All rigs are in millimetres in a z-up world with the floor at z = 0 (the world of
``lt_core.datasets.mocap``). ``Rig.center`` is the point the cameras look at (the centre of the
capture volume, at about pelvis height); people are placed around it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..camera import H36M_CAMERA_NAMES, Camera, load_h36m_camera_parameters

__all__ = [
    "CAMERA_DISTANCE_MM",
    "CAMERA_HEIGHT_MM",
    "DISTORTION_RANGES",
    "HALF_VIEW_MM",
    "IMAGE_SIZES",
    "Rig",
    "h36m_rig",
    "look_at",
    "optical_axes_center",
    "random_distortion",
    "random_lens",
    "random_rig",
]


@dataclass(frozen=True)
class Rig:
    """Calibrated cameras (mm, z-up world) and the centre of the volume they look at."""

    name: str
    cameras: tuple
    center: np.ndarray

    @property
    def camera_names(self) -> list[str]:
        return [c.name for c in self.cameras]


def optical_axes_center(cameras) -> np.ndarray:
    """(3,) the point nearest (least squares) to the optical axes of the cameras."""
    A = np.zeros((3, 3))
    b = np.zeros(3)
    for cam in cameras:
        d = cam.R[2]  # optical axis in world coordinates
        P = np.eye(3) - np.outer(d, d)
        A += P
        b += P @ cam.center
    return np.linalg.solve(A, b)


_H36M_CACHE: dict = {}


def h36m_rig(subject: str = "S1") -> Rig:
    """The four real Human3.6M cameras of ``subject`` ("S1" .. "S11"), real sizes and distortion."""
    if not _H36M_CACHE:
        _H36M_CACHE.update(load_h36m_camera_parameters())
    if subject not in _H36M_CACHE:
        raise ValueError(
            f"subject must be one of the Human3.6M calibrations {sorted(_H36M_CACHE)}, got {subject!r}"
        )
    cams = tuple(_H36M_CACHE[subject][name] for name in H36M_CAMERA_NAMES)
    return Rig(f"h36m-{subject}", cams, optical_axes_center(cams))


def look_at(center, target, roll_rad: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) of a camera at ``center`` looking at ``target`` (z-up world, image y down).

    ``roll_rad`` turns the camera about its optical axis.
    """
    center = np.asarray(center, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - center
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("look_at: the camera looks straight up or down; the image's x axis is undefined")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c, s = math.cos(roll_rad), math.sin(roll_rad)
    x, y = c * x + s * y, -s * x + c * y
    R = np.stack([x, y, z])
    return R, -R @ center


def _distortion_ok(camera: Camera, max_change: float) -> bool:
    """Whether the lens is one-to-one over the image and changes radii by at most ``max_change``."""
    w, h = camera.width - 1.0, camera.height - 1.0
    s = np.linspace(0, 1, 41)
    border = np.concatenate(
        [
            np.stack([s * w, 0 * s], -1),
            np.stack([s * w, 0 * s + h], -1),
            np.stack([0 * s, s * h], -1),
            np.stack([0 * s + w, s * h], -1),
        ]
    )
    pinhole = camera.undistort_points(border)
    if not np.isfinite(pinhole).all():
        return False
    K = camera.K
    rd = np.hypot((border[:, 0] - K[0, 2]) / K[0, 0], (border[:, 1] - K[1, 2]) / K[1, 1])
    ru = np.hypot((pinhole[:, 0] - K[0, 2]) / K[0, 0], (pinhole[:, 1] - K[1, 2]) / K[1, 1])
    keep = ru > 1e-6
    if np.abs(rd[keep] / ru[keep] - 1).max() > max_change:
        return False
    # Radial part stays increasing a fifth beyond the image, so the lens model has no fold near it.
    k1, k2, _, _, k3 = camera.dist[:5]
    r = np.linspace(0, 1.2 * ru.max(), 200)
    return bool(np.all(1 + 3 * k1 * r**2 + 5 * k2 * r**4 + 7 * k3 * r**6 > 0.05))


# (lo, hi) of the plumb-bob coefficients k1 k2 p1 p2 k3: the range of real calibrated lenses.
DISTORTION_RANGES = ((-0.3, 0.05), (-0.05, 0.2), (-0.002, 0.002), (-0.002, 0.002), (-0.02, 0.02))


def random_distortion(rng: np.random.Generator) -> np.ndarray:
    """Plumb-bob coefficients k1 k2 p1 p2 k3 in the range of real calibrated lenses."""
    return np.array([rng.uniform(lo, hi) for lo, hi in DISTORTION_RANGES])


IMAGE_SIZES = ((1000, 1000), (1000, 1002), (1280, 720), (1024, 768), (960, 960), (800, 800), (1280, 960))
_HALF_FOV_RANGE = (math.radians(15), math.radians(50))  # of the longer image side: 30 to 100 degrees
PRINCIPAL_POINT_SHIFT = 0.02  # largest offset of the principal point from the centre, share of the side
PIXEL_ASPECT_RANGE = (0.99, 1.01)  # fy / fx
# Placement of random rigs' cameras (see random_rig), also the framing of a dataset's lens pool.
CAMERA_DISTANCE_MM = (2500.0, 6000.0)  # horizontal distance from the volume's centre
CAMERA_HEIGHT_MM = (500.0, 2500.0)  # above the floor
HALF_VIEW_MM = (1400.0, 2200.0)  # half the extent of the shorter image side at the centre's distance


def _image_size(image_size, rng) -> tuple[int, int]:
    if image_size is None:
        return IMAGE_SIZES[int(rng.integers(len(IMAGE_SIZES)))]
    width, height = (int(v) for v in image_size)
    if width < 16 or height < 16:
        raise ValueError(f"image_size must be at least 16x16, got {width}x{height}")
    return width, height


def random_lens(
    rng: np.random.Generator,
    image_size=(1000, 1000),
    focal_px: float | None = None,
    *,
    distortion: bool = True,
    name: str = "",
) -> Camera:
    """A camera at the world origin with random intrinsics: square pixels up to 1%, principal point
    within 2% of the centre, plumb-bob distortion of real lenses kept one-to-one over the image.

    Args:
        image_size: (width, height), or None to draw one from ``IMAGE_SIZES``.
        focal_px: focal length; by default one for a field of view of 30-100 degrees (longer side).
        distortion: draw lens distortion, or none.
    """
    width, height = _image_size(image_size, rng)
    if focal_px is None:
        focal_px = 0.5 * max(width, height) / math.tan(rng.uniform(*_HALF_FOV_RANGE))
    # Keep the field of view of the longer side between 30 and 100 degrees.
    half_fov = min(
        max(math.atan(0.5 * max(width, height) / focal_px), _HALF_FOV_RANGE[0]), _HALF_FOV_RANGE[1]
    )
    f = 0.5 * max(width, height) / math.tan(half_fov)
    shift = PRINCIPAL_POINT_SHIFT
    cx = (width - 1) / 2 + rng.uniform(-shift, shift) * width
    fy = f * rng.uniform(*PIXEL_ASPECT_RANGE)
    cy = (height - 1) / 2 + rng.uniform(-shift, shift) * height
    K = np.array([[f, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    cam = Camera(name=name, K=K, width=width, height=height, unit="mm")
    if distortion:
        for attempt in range(50):
            # Weaker lenses after failed draws: a usable one always exists (zero distortion).
            coeffs = random_distortion(rng) * (1.0 - attempt / 50)
            candidate = cam.replace(dist=coeffs, distortion_model="plumb_bob")
            if _distortion_ok(candidate, max_change=0.2):
                return candidate
    return cam


def random_rig(
    num_cameras: int = 4,
    rng: np.random.Generator | None = None,
    *,
    image_size=(1000, 1000),
    center=(0.0, 0.0, 1000.0),
    distance_mm=CAMERA_DISTANCE_MM,
    height_mm=CAMERA_HEIGHT_MM,
    half_view_mm=HALF_VIEW_MM,
    look_jitter_mm: float = 200.0,
    roll_deg: float = 3.0,
    distortion: bool = True,
    lenses=None,
    name: str = "random",
) -> Rig:
    """Calibrated cameras on a rough ellipse around ``center``, looking at it.

    Args:
        num_cameras: 2 .. 8.
        rng: numpy Generator (required for reproducibility; a fresh one if None).
        image_size: (width, height), or None to draw one per rig from ``IMAGE_SIZES``.
        center: (3,) world point the rig looks at (mm).
        distance_mm: range of the horizontal camera distance from ``center``.
        height_mm: range of camera heights above the floor.
        half_view_mm: half of the extent the shorter image side covers at ``center``'s distance:
            with a drawn lens it sets the focal length; with ``lenses`` it sets the distance.
        look_jitter_mm: cameras aim at ``center`` plus a uniform offset of this size per axis.
        roll_deg: largest roll about the optical axis.
        distortion: draw plumb-bob lens distortion (kept one-to-one over the image) or none.
        lenses: optional cameras (``random_lens``) whose intrinsics the rig's cameras pick from
            (then ``image_size`` and ``distortion`` are the lenses'); a dataset that reuses a few
            lenses computes each one's pixel rays once (``raygrid.ray_grid``).
    """
    if (
        isinstance(num_cameras, bool)
        or not isinstance(num_cameras, (int, np.integer))
        or not 2 <= num_cameras <= 8
    ):
        raise ValueError(f"num_cameras must be an integer in 2..8, got {num_cameras!r}")
    rng = np.random.default_rng() if rng is None else rng
    center = np.asarray(center, dtype=np.float64).reshape(3)
    lenses = None if lenses is None else list(lenses)
    if lenses is not None and not lenses:
        raise ValueError("lenses must hold at least one camera")
    size = None if lenses is not None else _image_size(image_size, rng)
    semi = rng.uniform(*distance_mm, size=2)
    phase = rng.uniform(0, 2 * np.pi)
    # Evenly spread around the volume with jitter, as rigs are set up to cover all sides.
    angles = (
        phase + 2 * np.pi * (np.arange(num_cameras) + rng.uniform(-0.25, 0.25, num_cameras)) / num_cameras
    )
    cams = []
    for i, a in enumerate(angles):
        direction = np.array([math.cos(a), math.sin(a)])
        height = rng.uniform(*height_mm)
        target = center + rng.uniform(-look_jitter_mm, look_jitter_mm, 3)
        half_view = rng.uniform(*half_view_mm)
        if lenses is None:
            radial = np.linalg.norm(semi * direction) * rng.uniform(0.95, 1.05)
        else:
            lens = lenses[int(rng.integers(len(lenses)))]
            # The camera stands where its lens frames the volume (the horizontal distance of a
            # camera at ``height`` whose optical axis length gives that framing).
            along = lens.fx * half_view / (0.5 * min(lens.width, lens.height))
            radial = math.sqrt(max(along**2 - (height - target[2]) ** 2, 1.0))
        radial = float(np.clip(radial, *distance_mm))
        position = np.array([center[0] + radial * direction[0], center[1] + radial * direction[1], height])
        R, t = look_at(position, target, math.radians(rng.uniform(-roll_deg, roll_deg)))
        if lenses is None:
            focal = 0.5 * min(size) * np.linalg.norm(target - position) / half_view
            cam = random_lens(rng, size, focal, distortion=distortion)
        else:
            cam = lens
        cams.append(cam.replace(name=f"cam{i}", R=R, t=t))
    return Rig(name, tuple(cams), center)
