"""One camera's intrinsics from views of a board: ``cv2.calibrateCamera`` with outlier views dropped.

Procedure (``calibrate_intrinsics``):

1. every view in which the board was found (``sources.detect_board``), sub-pixel corners;
2. ``cv2.calibrateCamera`` with the distortion model asked for (``DISTORTION_MODELS``);
3. per-view RMS reprojection error; views above ``max(outlier_factor x median, outlier_px)`` are
   dropped (and named), the rest recalibrated, until none is above (never below 3 views);
4. checks (``lt_core.calibration.checks``): RMS in px and mrad, views used, views dropped, the
   coverage of the image by the board (the lens model is extrapolated where it never was).

The camera comes out at the identity pose (its own frame is the world), ``unit`` as the board's.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from lt_core.calibration.boards import Board
from lt_core.calibration.checks import (
    MAX_DROPPED_SHARE,
    MIN_VIEWS,
    Coverage,
    Verdict,
    image_coverage,
    level_of,
    reprojection_verdict,
)
from lt_core.calibration.errors import CalibrationError
from lt_core.calibration.sources import CameraDetections
from lt_core.camera import Camera, CameraError, check_intrinsics_plausible

# --model: name -> (cv2.calibrateCamera flags, the coefficients estimated). All but "none" and
# "rational_polynomial" are written as plumb_bob (k1 k2 p1 p2 k3) with the others zero.
DISTORTION_MODELS = {
    "plumb_bob": (0, "k1 k2 p1 p2 k3"),
    "k1k2p1p2": (cv2.CALIB_FIX_K3, "k1 k2 p1 p2 (k3 = 0; the Pose2Sim / anipose layout)"),
    "k1k2": (cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST, "k1 k2 (no tangential terms)"),
    "k1": (cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST, "k1 only"),
    "none": (
        cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST,
        "pinhole, no distortion",
    ),
    "rational_polynomial": (cv2.CALIB_RATIONAL_MODEL, "k1 k2 p1 p2 k3 k4 k5 k6"),
}
MIN_SOLVE_VIEWS = 3  # fewer views do not determine a camera from a planar board
OUTLIER_FACTOR = 3.0
OUTLIER_PX = 1.0
_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)


def model_flags(model: str) -> int:
    if model not in DISTORTION_MODELS:
        raise CalibrationError(f"--model must be one of {tuple(DISTORTION_MODELS)}, got {model!r}")
    return DISTORTION_MODELS[model][0]


def make_camera(name: str, K, dist, image_size, model: str, unit: str = "m", R=None, t=None) -> Camera:
    """A ``Camera`` from OpenCV's K and distortion vector under ``--model``."""
    dist = np.asarray(dist, dtype=np.float64).reshape(-1)
    if model == "none":
        coeffs, cam_model = np.zeros(0), "none"
    elif model == "rational_polynomial":
        coeffs, cam_model = np.concatenate([dist, np.zeros(8)])[:8], "rational_polynomial"
    else:
        coeffs, cam_model = np.concatenate([dist, np.zeros(5)])[:5], "plumb_bob"
    K = np.array(K, dtype=np.float64)
    K[0, 1] = 0.0  # calibrateCamera fixes skew at zero; clear round-off
    kwargs = {} if R is None else {"R": R, "t": t}
    try:
        return Camera(
            name=name,
            K=K,
            dist=coeffs,
            distortion_model=cam_model,
            width=int(image_size[0]),
            height=int(image_size[1]),
            unit=unit,
            **kwargs,
        )
    except CameraError as exc:
        raise CalibrationError(f"{name}: the calibration gave an invalid camera: {exc}") from None


def cv_distortion(camera: Camera) -> np.ndarray:
    """The camera's coefficients as OpenCV takes them (zeros for "none")."""
    return np.array(camera.dist if camera.dist.size else np.zeros(5), dtype=np.float64).reshape(1, -1)


def angular_errors(camera_K, dist, observed_uv, points_cam) -> np.ndarray:
    """(N,) angles (rad) between the rays through the observed pixels and the rays to the points
    (N, 3) in the camera frame: the reprojection error as the camera sees it, independent of its
    focal length (1 mrad = 1 mm at 1 m)."""
    uv = np.asarray(observed_uv, dtype=np.float64).reshape(-1, 1, 2)
    xy = cv2.undistortPoints(
        uv,
        np.asarray(camera_K, dtype=np.float64),
        np.asarray(dist, dtype=np.float64),
        criteria=(cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-10),
    ).reshape(-1, 2)
    a = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
    b = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
    cross = np.linalg.norm(np.cross(a, b), axis=1)
    return np.arctan2(cross, np.einsum("ij,ij->i", a, b))


@dataclasses.dataclass
class ViewError:
    label: str
    points: int
    rms_px: float


@dataclasses.dataclass
class DroppedView:
    label: str
    rms_px: float
    threshold_px: float
    round: int


@dataclasses.dataclass
class IntrinsicsResult:
    """The calibrated camera and how well it fits.

    Attributes:
        camera: the camera (identity pose).
        model: the ``--model`` used.
        rms_px, rms_mrad: RMS reprojection error over every corner of the views kept.
        views: per view kept, its RMS (the final calibration's).
        dropped: the views dropped as outliers, with their RMS and the threshold of their round.
        not_found: the frames without the board.
        coverage: the image area the kept views' boards covered.
        verdict: see ``lt_core.calibration.checks``.
    """

    camera: Camera
    model: str
    rms_px: float
    rms_mrad: float
    views: list[ViewError]
    dropped: list[DroppedView]
    not_found: list[str]
    coverage: Coverage
    verdict: Verdict

    def to_dict(self) -> dict:
        c = self.camera
        return {
            "camera": c.name,
            "image_size": [c.width, c.height],
            "model": self.model,
            "fx": c.fx,
            "fy": c.fy,
            "cx": c.cx,
            "cy": c.cy,
            "dist": c.dist.tolist(),
            "rms_px": self.rms_px,
            "rms_mrad": self.rms_mrad,
            "views": [dataclasses.asdict(v) for v in self.views],
            "dropped": [dataclasses.asdict(d) for d in self.dropped],
            "not_found": list(self.not_found),
            "coverage": self.coverage.to_dict(),
            "verdict": self.verdict.to_dict(),
        }


def _calibrate(obj, img, size, flags):
    try:
        rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(
            obj, img, size, None, None, flags=flags, criteria=_CRITERIA
        )
    except cv2.error as exc:
        lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
        raise CalibrationError(f"cv2.calibrateCamera failed: {lines[-1] if lines else exc}") from None
    return K, dist, rvecs, tvecs


def _view_errors(obj, img, K, dist, rvecs, tvecs):
    """Per view: (pixel residual norms (N,), angular errors (N,))."""
    out = []
    for o, uv, rv, tv in zip(obj, img, rvecs, tvecs):
        proj, _ = cv2.projectPoints(o, rv, tv, K, dist)
        px = np.linalg.norm(proj.reshape(-1, 2) - uv.reshape(-1, 2), axis=1)
        R = cv2.Rodrigues(rv)[0]
        X = o.reshape(-1, 3).astype(np.float64) @ R.T + tv.reshape(1, 3)
        out.append((px, angular_errors(K, dist, uv, X)))
    return out


def calibrate_intrinsics(
    detections: CameraDetections,
    board: Board,
    *,
    model: str = "plumb_bob",
    outlier_factor: float = OUTLIER_FACTOR,
    outlier_px: float = OUTLIER_PX,
    fix_principal_point: bool = False,
    fix_aspect_ratio: bool = False,
    unit: str = "m",
) -> IntrinsicsResult:
    """Calibrate one camera (see the module docstring).

    Raises:
        CalibrationError: the board is in fewer than 3 frames, or OpenCV cannot solve.
    """
    flags = model_flags(model)
    if fix_principal_point:
        flags |= cv2.CALIB_FIX_PRINCIPAL_POINT
    if fix_aspect_ratio:
        flags |= cv2.CALIB_FIX_ASPECT_RATIO
    if not outlier_factor > 0 or not outlier_px >= 0:
        raise CalibrationError("--outlier-factor must be > 0 and --outlier-px >= 0")
    name = detections.name
    found = detections.found
    if not found:
        shown = ", ".join(detections.labels[:4]) + (", ..." if len(detections.labels) > 4 else "")
        raise CalibrationError(
            f"{name}: no board found in any of its {len(detections.labels)} frame(s) ({shown}). Looked for a "
            f"{board.describe()}: check --board, --board-size (a checkerboard counts INNER corners, "
            "e.g. 9x6 for a board of 10x7 squares), the lighting and focus"
        )
    if len(found) < MIN_SOLVE_VIEWS:
        raise CalibrationError(
            f"{name}: the board was found in only {len(found)} of {len(detections.labels)} frame(s) "
            f"({', '.join(detections.labels[k] for k in found)}); at least {MIN_SOLVE_VIEWS} views are "
            "needed (10-20 spread over the image are better)"
        )
    object_points = board.object_points().astype(np.float32)
    labels = [detections.labels[k] for k in found]
    obj = [object_points[detections.detections[k].ids].reshape(-1, 1, 3) for k in found]
    img = [detections.detections[k].points.astype(np.float32).reshape(-1, 1, 2) for k in found]
    size = detections.image_size
    keep = list(range(len(found)))
    dropped: list[DroppedView] = []
    for round_ in range(1, 20):
        K, dist, rvecs, tvecs = _calibrate([obj[i] for i in keep], [img[i] for i in keep], size, flags)
        errors = _view_errors([obj[i] for i in keep], [img[i] for i in keep], K, dist, rvecs, tvecs)
        rms = np.array([np.sqrt(np.mean(px**2)) for px, _ in errors])
        threshold = max(outlier_factor * float(np.median(rms)), outlier_px)
        bad = [j for j, e in enumerate(rms) if e > threshold]
        if not bad or len(keep) - len(bad) < MIN_SOLVE_VIEWS:
            break
        dropped += [DroppedView(labels[keep[j]], float(rms[j]), threshold, round_) for j in bad]
        keep = [v for j, v in enumerate(keep) if j not in bad]
    camera = make_camera(name, K, dist, size, model, unit)
    all_px = np.concatenate([px for px, _ in errors])
    all_rad = np.concatenate([rad for _, rad in errors])
    rms_px = float(np.sqrt(np.mean(all_px**2)))
    rms_mrad = float(1e3 * np.sqrt(np.mean(all_rad**2)))
    views = [ViewError(labels[v], len(errors[j][0]), float(rms[j])) for j, v in enumerate(keep)]
    coverage = image_coverage([img[v].reshape(-1, 2) for v in keep], size)

    verdict = reprojection_verdict(rms_px, rms_mrad)
    verdict.add(
        level_of(-len(keep), (-MIN_VIEWS[0], -MIN_VIEWS[1])),
        f"{len(keep)} views used (ok >= {MIN_VIEWS[0]}, warn >= {MIN_VIEWS[1]})",
    )
    if len(dropped) > MAX_DROPPED_SHARE * len(found):
        verdict.add("warn", f"{len(dropped)} of {len(found)} views dropped as outliers")
    cover_warning = coverage.warning()
    if cover_warning:
        verdict.add("warn", cover_warning)
    try:
        check_intrinsics_plausible(camera.K, camera.width, camera.height)
    except CameraError as exc:
        verdict.add("fail", f"implausible intrinsics: {exc}")
    return IntrinsicsResult(
        camera=camera,
        model=model,
        rms_px=rms_px,
        rms_mrad=rms_mrad,
        views=views,
        dropped=dropped,
        not_found=detections.missing_labels,
        coverage=coverage,
        verdict=verdict,
    )
