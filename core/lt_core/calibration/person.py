"""Extrinsics from a person moving through the rig: the body's joints are the calibration target.

Input: :class:`PersonObservations`, the 2D joints of ONE person in every camera and frame
(undistorted pinhole pixels with confidences; :mod:`lt_core.calibration.person_views` reads them
from videos with the project's own 2D stage, :func:`lt_core.calibration.synthetic.person_observations`
makes them from motion capture), and each camera's intrinsics. A joint seen in a frame is one
point of the scene, so a person walking for ten seconds gives thousands of correspondences.

:func:`calibrate_person_extrinsics`, in order:

1. **Motion.** A person standing still is 17 points: too few, too close together. The frames
   must hold at least ``MIN_DISTINCT_POSES`` poses that differ (:func:`distinct_poses`).
2. **Pairs.** Per camera pair, the joints both saw confidently -> the essential matrix with
   RANSAC (``cv2.findEssentialMat`` on normalised coordinates) -> the relative rotation and the
   direction of the translation (``cv2.recoverPose``, the points in front of both).
3. **The view graph, incrementally** (as COLMAP registers images): the pair with the most inlier
   joints starts, its joints are triangulated, and each further camera is placed by PnP with
   RANSAC on the joints already triangulated (the camera that sees the most of them first); the
   joints are triangulated again with every camera placed. Chaining through 3D points instead of
   composing pairwise translations fixes one scale for the whole rig.
4. **Bundle adjustment** (:func:`bundle_adjust`) of every camera but the first and of every
   joint of every frame, on the 2D joints: Levenberg-Marquardt with the points eliminated by the
   Schur complement (per-point 3x3 blocks, so a minute of video costs a few camera-sized
   solves), Huber loss, the 2D confidences as weights. Then readings far off their triangulated
   joint (a left/right swap in one view, a bystander read) are dropped and it runs again.
5. **Scale** (:func:`person_scale`): the chain of bones from ankle to head top (shank, thigh,
   pelvis-spine-thorax, thorax-nose-head top), whose summed length does not change with the pose,
   is ``CHAIN_PER_STATURE`` of the person's stature: ``stature`` when given, else
   ``DEFAULT_STATURE_M``, an adult's, so the scale is then as good as the guess of the height.
6. **World frame** (:func:`floor_frame`): Z up from the feet on the ground to the pelvis (the
   centre of mass stays over the support; averaged over the frames), made perpendicular to the
   floor where the feet on the ground spread over it; the
   floor ``ANKLE_HEIGHT_PER_STATURE`` of the stature below the stance ankle; the origin on the
   floor under the person's mean position; X along the first camera's view direction on the floor.

``refine`` (a rig given) starts step 4 from it and maps the result back onto it by a similarity
fitted to the cameras (centres and view directions), so its world frame and scale are kept.

Lengths are metres; the cameras are returned in ``unit``. All functions are numpy / OpenCV on
batched arrays; the only loops are over cameras (a handful) and iterations.
"""

from __future__ import annotations

import contextlib
import dataclasses
import warnings
from collections.abc import Callable, Sequence

import cv2
import numpy as np
import torch

from lt_core.calibration.checks import Verdict, level_of
from lt_core.calibration.errors import CalibrationError
from lt_core.calibration.rig import (
    CameraReport,
    RigCalibration,
    relative_rotation_errors,
    rig_similarity,
    stable_rotation,
    transform_rig,
)
from lt_core.camera import Camera
from lt_core.geometry import triangulate_dlt
from lt_core.pipeline.plausibility import REFERENCE_BONE_LENGTHS_MM
from lt_core.pose2d import BLAZEPOSE_LANDMARK_NAMES, BLAZEPOSE_MIRROR, BLAZEPOSE_TO_H36M
from lt_core.skeleton import BONES, JOINT_NAMES, MIRROR, PELVIS
from lt_core.units import unit_scale

# A joint takes part when its 2D confidence reaches this.
MIN_CONFIDENCE = 0.5
# Each camera needs this many confident joints (over all frames) to be placed, each pair this many
# in common to give an edge of the view graph.
MIN_CAMERA_POINTS = 60
MIN_PAIR_POINTS = 40
# Poses that differ: the joints moved by this share of the person's size in some view.
DISTINCT_POSE_SHARE = 0.05
MIN_DISTINCT_POSES = 8
# RANSAC thresholds and the Huber knee, pixels: body joints are found to a few pixels.
RANSAC_PX = 6.0
HUBER_PX = 4.0
# After the first adjustment, a reading this far off its joint (and 4x the camera's median) is dropped.
OUTLIER_PX = 15.0
OUTLIER_FACTOR = 4.0
# Verdict thresholds on a camera's RMS over the joints, (ok up to, warn up to): body joints, not
# board corners (lt_core.calibration.checks has the board's). A 2D detector finds joints to 5-10
# px in a full-HD frame: an RMS at that level is all a person calibration can show.
PERSON_RMS_PX = (10.0, 20.0)
PERSON_RMS_MRAD = (8.0, 16.0)
# The split-half check: the largest relative rotation between the rigs of the recording's two
# halves, degrees (ok up to; beyond, a warning, never a failure: each half has half the data, so
# halves of a good 10 s recording differ by a few degrees (3.5 on the real lab trial), those of
# 5 s renders by 9-40 deg while the whole is 1.4-3.3 deg off: README).
RIG_STABILITY_DEG = (10.0, float("inf"))

# Stature from bones. The chain ankle -> knee -> hip | pelvis -> spine -> thorax -> nose -> head top
# (legs averaged left and right); its length is the same whatever the pose. In the reference
# adult (REFERENCE_BONE_LENGTHS_MM: CMU subject 1) the chain is 1.47 m for a head top 1.54 m above
# the floor standing (lt_core.datasets.mocap's T-pose); the rest is the ankle's height and the
# hip joints' drop below the pelvis line.
_BONE_INDEX = {frozenset(b): k for k, b in enumerate(BONES)}


def _bone(a: str, b: str) -> int:
    return _BONE_INDEX[frozenset((JOINT_NAMES.index(a), JOINT_NAMES.index(b)))]


_LEG_BONES = (
    (_bone("right_ankle", "right_knee"), _bone("left_ankle", "left_knee")),
    (_bone("right_knee", "right_hip"), _bone("left_knee", "left_hip")),
)
_TRUNK_BONES = (
    _bone("pelvis", "spine"),
    _bone("spine", "thorax"),
    _bone("thorax", "nose"),
    _bone("nose", "head_top"),
)
REFERENCE_STATURE_M = 1.54
CHAIN_PER_STATURE = (
    sum(REFERENCE_BONE_LENGTHS_MM[list(pair)].mean() for pair in _LEG_BONES)
    + REFERENCE_BONE_LENGTHS_MM[list(_TRUNK_BONES)].sum()
) / (1000.0 * REFERENCE_STATURE_M)
# Without --stature: a mid adult stature (adult means are 1.60-1.78 m across countries, women and
# men; NCD-RisC 2016), so the scale is within about +-8 % for adults.
DEFAULT_STATURE_M = 1.70
# The ankle joint's height above the floor standing, as a share of stature (lateral malleolus at
# 0.039 H in Drillis & Contini's segment table; the joint centre a little higher).
ANKLE_HEIGHT_PER_STATURE = 0.045
# One ankle this much (share of stature) above the other: that foot is lifted.
LIFTED_FOOT_PER_STATURE = 0.03
# The lower ankle within this (share of stature) of its lowest heights: that foot is on the floor.
GROUNDED_PER_STATURE = 0.06
# A floor plane more than this off the body's vertical is not taken for the floor.
MAX_FLOOR_TILT_DEG = 10.0
# Feet on the ground that spread this far along a direction make it a floor direction.
FLOOR_SPREAD_M = 0.5

# The joints the geometry rests on: points of the body, not the 2D stage's constructions (the
# head top is extrapolated from the face in each view, pelvis / spine / thorax are 2D midpoints:
# neither is the image of one 3D point, and they bias the cameras; measured in the README).
CALIBRATION_JOINTS = tuple(n for n in JOINT_NAMES if n not in ("head_top", "spine", "thorax", "pelvis"))
# Of BlazePose's landmarks: the limbs' joint centres and the feet. Not the hips and shoulders
# (annotated on the body's outline, so each view sees another 3D point), nor the face (points a
# few centimetres apart, guessed when the head is turned away) or the hands (small and blurred).
# On the real lab trial this set is also the one closest to the lab's rotations (README).
CALIBRATION_LANDMARKS = tuple(
    n
    for n in BLAZEPOSE_LANDMARK_NAMES
    if n.endswith(("_elbow", "_wrist", "_knee", "_ankle", "_heel", "_foot_index"))
)

_ANKLES = (JOINT_NAMES.index("right_ankle"), JOINT_NAMES.index("left_ankle"))


@contextlib.contextmanager
def _quiet():
    """No warnings for NaN statistics of slices with nothing seen (their NaN is the answer)."""
    with warnings.catch_warnings(), np.errstate(invalid="ignore", divide="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        yield


@dataclasses.dataclass
class PersonObservations:
    """One person's 2D joints in every camera and frame.

    Attributes:
        cameras: (V,) the cameras, intrinsics used (their poses are ignored).
        points: (V, F, J, 2) undistorted (pinhole) pixels of each camera; NaN where not read.
        confidences: (V, F, J) in [0, 1]; 0 where not read.
        frame_labels: (F,) names of the frames (for messages).
        joint_names: (J,) the skeleton's joints (``lt_core.skeleton.JOINT_NAMES``) or BlazePose's
            33 landmarks (``lt_core.pose2d.BLAZEPOSE_LANDMARK_NAMES``).
    """

    cameras: list[Camera]
    points: np.ndarray
    confidences: np.ndarray
    frame_labels: list[str]
    joint_names: tuple[str, ...] = JOINT_NAMES

    def __post_init__(self):
        V, F, J = np.shape(self.confidences)
        if (
            np.shape(self.points) != (V, F, J, 2)
            or len(self.cameras) != V
            or len(self.frame_labels) != F
            or len(self.joint_names) != J
        ):
            raise ValueError(
                f"points {np.shape(self.points)}, confidences {np.shape(self.confidences)}, "
                f"{len(self.cameras)} cameras, {len(self.frame_labels)} frame labels and "
                f"{len(self.joint_names)} joint names do not agree"
            )
        if tuple(self.joint_names) not in (JOINT_NAMES, BLAZEPOSE_LANDMARK_NAMES):
            raise ValueError("joint_names must be lt_core.skeleton.JOINT_NAMES or BLAZEPOSE_LANDMARK_NAMES")

    @property
    def mirror(self) -> np.ndarray:
        """(J,) each joint's left/right counterpart (itself on the midline)."""
        return np.array(MIRROR if tuple(self.joint_names) == JOINT_NAMES else BLAZEPOSE_MIRROR)

    def skeletons(self, points_3d: np.ndarray) -> np.ndarray:
        """(F, J, 3) triangulated points of these joints -> (F, 17, 3) skeleton joints (BlazePose's
        landmarks combined as the 2D stage combines them, exact in 3D; NaN where a source is)."""
        if tuple(self.joint_names) == JOINT_NAMES:
            return points_3d
        known = np.isfinite(points_3d).all(axis=-1)  # (F, L)
        joints = np.einsum("jl,flc->fjc", BLAZEPOSE_TO_H36M, np.nan_to_num(points_3d))
        complete = ~((BLAZEPOSE_TO_H36M != 0)[None] & ~known[:, None, :]).any(axis=-1)  # (F, 17)
        joints[~complete] = np.nan
        return joints

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.cameras]

    def usable(self, min_confidence: float = MIN_CONFIDENCE) -> np.ndarray:
        """(V, F, J) bool: confident and finite."""
        return (self.confidences >= min_confidence) & np.isfinite(self.points).all(axis=-1)


# -- steps 1-3: motion, pairs, the incremental start ------------------------------------------------
def distinct_poses(points: np.ndarray, usable: np.ndarray, share: float = DISTINCT_POSE_SHARE) -> int:
    """How many of the frames hold poses that differ (greedy: a frame counts when, in some view,
    the median of its joints' moves from every frame counted before is over ``share`` of the
    person's size there).

    Args:
        points: (V, F, J, 2) pixels; usable: (V, F, J) bool.
    """
    V, F, J = usable.shape
    with _quiet():
        size = np.nanmax(np.where(usable[..., None], points, np.nan), axis=2) - np.nanmin(
            np.where(usable[..., None], points, np.nan), axis=2
        )  # (V, F, 2)
    with _quiet():
        size = np.nanmax(size, axis=-1)  # (V, F)
    kept: list[int] = []
    for f in range(F):  # frames in time order; vectorised over views, joints and earlier frames
        enough = usable[:, f].sum(axis=1) >= 6  # (V,)
        if not enough.any():
            continue
        if not kept:
            kept.append(f)
            continue
        both = usable[:, f][:, None, :] & usable[:, kept]  # (V, K, J)
        moves = np.linalg.norm(points[:, f][:, None] - points[:, kept], axis=-1)  # (V, K, J)
        with _quiet():
            med = np.nanmedian(np.where(both, moves, np.nan), axis=-1)  # (V, K)
            far = med > share * size[:, f][:, None]
        differs = np.where((both.sum(axis=-1) >= 6) & enough[:, None], far, False)
        if differs.any(axis=0).all():  # some view sees it differ from every kept frame
            kept.append(f)
    return len(kept)


def _normalised(points: np.ndarray, cameras: Sequence[Camera]) -> np.ndarray:
    """(V, ..., 2) pinhole pixels -> normalised image coordinates (x / z, y / z)."""
    K = np.stack([c.K for c in cameras])  # (V, 3, 3)
    shape = (len(cameras),) + (1,) * (points.ndim - 2)
    f = K[:, [0, 1], [0, 1]].reshape(*shape, 2)
    c = K[:, [0, 1], [2, 2]].reshape(*shape, 2)
    skew = K[:, 0, 1].reshape(shape)
    y = (points[..., 1] - c[..., 1]) / f[..., 1]
    x = (points[..., 0] - c[..., 0] - skew * y) / f[..., 0]
    return np.stack([x, y], axis=-1)


@dataclasses.dataclass
class PairPose:
    """The relative pose of camera ``b`` from camera ``a`` (``X_b = R X_a + t``, ``|t| = 1``)."""

    a: int
    b: int
    R: np.ndarray
    t: np.ndarray
    points: int  # joints both saw
    inliers: int  # of them, consistent with the essential matrix and in front of both


def pair_poses(obs: PersonObservations, usable: np.ndarray) -> list[PairPose]:
    """Step 2: the essential matrix of every camera pair with ``MIN_PAIR_POINTS`` joints in common
    among the (V, F, J) ``usable`` readings."""
    x = _normalised(np.nan_to_num(obs.points), obs.cameras)
    focal = np.mean([np.sqrt(c.fx * c.fy) for c in obs.cameras])
    pairs = []
    V = len(obs.cameras)
    for a in range(V):
        for b in range(a + 1, V):
            both = usable[a] & usable[b]
            n = int(both.sum())
            if n < MIN_PAIR_POINTS:
                continue
            xa, xb = x[a][both], x[b][both]
            E, mask = cv2.findEssentialMat(
                xa, xb, np.eye(3), method=cv2.RANSAC, prob=0.999, threshold=RANSAC_PX / focal
            )
            if E is None or E.shape != (3, 3):
                continue
            good, R, t, mask = cv2.recoverPose(E, xa, xb, np.eye(3), mask=mask)
            pairs.append(PairPose(a, b, R, t.reshape(3), n, int(good)))
    return pairs


def _projections(R: np.ndarray, t: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(V, 3, 3), (V, 3), (V, 3, 3) -> (V, 3, 4) pixel projection matrices."""
    return K @ np.concatenate([R, t[:, :, None]], axis=2)


def triangulate(points: np.ndarray, weights: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Confidence-weighted DLT of every (frame, joint) over the views with weight > 0.

    Args:
        points: (V, N, 2) pixels; weights: (V, N), 0 for views that did not see the point;
        P: (V, 3, 4). Returns (N, 3), NaN where fewer than 2 views saw it.
    """
    uv = torch.from_numpy(np.ascontiguousarray(np.nan_to_num(points).transpose(1, 0, 2)))
    w = torch.from_numpy(np.ascontiguousarray(weights.T.astype(np.float64)))
    tri = triangulate_dlt(uv, torch.from_numpy(P)[None], weights=w, view_mask=w > 0)
    X = tri.points.numpy().copy()
    X[~((weights > 0).sum(axis=0) >= 2)] = np.nan
    return X


def _place_cameras(obs: PersonObservations, pairs: list[PairPose], usable: np.ndarray, log):
    """Step 3: (R (V, 3, 3), t (V, 3), the first camera placed), in that camera's frame, the first
    pair's baseline 1."""
    V = len(obs.cameras)
    if not pairs:
        raise CalibrationError(
            "no two cameras saw the person's joints together often enough "
            f"(at least {MIN_PAIR_POINTS} confident joints in common): record with the person where "
            "the cameras' views overlap"
        )
    start = max(pairs, key=lambda p: p.inliers)
    R = np.full((V, 3, 3), np.nan)
    t = np.full((V, 3), np.nan)
    R[start.a], t[start.a] = np.eye(3), np.zeros(3)
    R[start.b], t[start.b] = start.R, start.t
    K = np.stack([c.K for c in obs.cameras])
    flat = obs.points.reshape(V, -1, 2)
    weights = np.where(usable, obs.confidences, 0.0).reshape(V, -1)
    x = _normalised(np.nan_to_num(obs.points), obs.cameras).reshape(V, -1, 2)
    placed = [start.a, start.b]
    while True:
        on = np.zeros(V, dtype=bool)
        on[placed] = True
        X = triangulate(flat[on], weights[on], _projections(R[on], t[on], K[on]))
        known = np.isfinite(X).all(axis=1)
        remaining = [c for c in range(V) if c not in placed]
        if not remaining:
            return R, t, start.a
        counts = [int((known & (weights[c] > 0)).sum()) for c in remaining]
        c = remaining[int(np.argmax(counts))]
        n = max(counts)
        if n < 6:
            raise CalibrationError(
                f"camera {obs.cameras[c].name} saw too few of the joints the other cameras "
                f"triangulated ({n}): record with the person in its view and another camera's"
            )
        sel = known & (weights[c] > 0)
        focal = np.sqrt(obs.cameras[c].fx * obs.cameras[c].fy)
        ok, rvec, tvec, inliers = cv2.solvePnPRansac(
            X[sel],
            x[c][sel],
            np.eye(3),
            None,
            reprojectionError=RANSAC_PX / focal,
            iterationsCount=500,
            confidence=0.999,
            flags=cv2.SOLVEPNP_EPNP,
        )
        if not ok or inliers is None or len(inliers) < 6:
            raise CalibrationError(
                f"camera {obs.cameras[c].name} could not be placed from the joints it saw "
                f"({n} in common with the others): the recording is too short or the person too "
                "small in its view"
            )
        idx = inliers.reshape(-1)
        ok, rvec, tvec = cv2.solvePnP(
            X[sel][idx], x[c][sel][idx], np.eye(3), None, rvec, tvec, True, cv2.SOLVEPNP_ITERATIVE
        )
        R[c], t[c] = cv2.Rodrigues(rvec)[0], tvec.reshape(3)
        placed.append(c)
        if log is not None:
            log(f"placed {obs.cameras[c].name} on {len(idx)} of {n} joints")


def unswap_views(
    obs: PersonObservations, usable: np.ndarray, R: np.ndarray, t: np.ndarray, ratio: float = 0.5
) -> int:
    """Mirror back, in place, the readings whose left and right are exchanged (BlazePose reads
    some side views mirrored): per camera and frame, the joints the OTHER cameras triangulate
    are projected into it; a reading that matches them mirrored with under ``ratio`` of its
    error as read is mirrored. Returns how many readings were mirrored.
    """
    V, F, J = usable.shape
    K = np.stack([c.K for c in obs.cameras])
    P = _projections(R, t, K)
    flat = obs.points.reshape(V, -1, 2)
    weights = np.where(usable, obs.confidences, 0.0).reshape(V, -1)
    mirror = obs.mirror
    swapped = 0
    for v in range(V):
        others = np.arange(V) != v
        X = triangulate(flat[others], weights[others], P[others])  # (F * J, 3)
        known = np.isfinite(X).all(axis=1)
        proj = np.full((len(X), 2), np.nan)
        h = np.c_[X[known], np.ones(known.sum())] @ P[v].T
        proj[known] = h[:, :2] / h[:, 2:]
        proj = proj.reshape(F, J, 2)
        seen = usable[v]
        with _quiet():
            as_read = np.linalg.norm(proj - obs.points[v], axis=-1)
            mirrored = np.linalg.norm(proj - obs.points[v][:, mirror], axis=-1)
        both = seen & seen[:, mirror] & np.isfinite(as_read) & np.isfinite(mirrored)
        with _quiet():
            e_read = np.nanmedian(np.where(both, as_read, np.nan), axis=1)
            e_mirror = np.nanmedian(np.where(both, mirrored, np.nan), axis=1)
        flip = (both.sum(axis=1) >= 6) & (e_mirror < ratio * e_read)
        if flip.any():
            obs.points[v, flip] = obs.points[v, flip][:, mirror]
            obs.confidences[v, flip] = obs.confidences[v, flip][:, mirror]
            usable[v, flip] = usable[v, flip][:, mirror]
            swapped += int(flip.sum())
    return swapped


# -- step 4: the bundle adjustment ------------------------------------------------------------------
def _skew(v: np.ndarray) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) cross-product matrices."""
    z = np.zeros(v.shape[:-1])
    return np.stack(
        [
            np.stack([z, -v[..., 2], v[..., 1]], -1),
            np.stack([v[..., 2], z, -v[..., 0]], -1),
            np.stack([-v[..., 1], v[..., 0], z], -1),
        ],
        -2,
    )


def _rotate(R: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """(V, 3, 3) rotations turned by (V, 3) axis-angle vectors on the left."""
    return np.stack([cv2.Rodrigues(d.reshape(3, 1))[0] @ r for r, d in zip(R, delta)])


def _residuals(R, t, X, K, cam, pt, uv):
    """(M, 2) pixel residuals, (M, 3) camera-frame points."""
    Xc = np.einsum("mij,mj->mi", R[cam], X[pt]) + t[cam]
    with np.errstate(invalid="ignore", divide="ignore"):  # a point behind: rejected by the caller
        proj = np.einsum("mij,mj->mi", K[cam][:, :2, :], Xc) / Xc[:, 2:3]
    return proj - uv, Xc


def _robust_weights(res: np.ndarray, w: np.ndarray, huber_px: float) -> np.ndarray:
    norms = np.linalg.norm(res, axis=1)
    return w * np.where(norms <= huber_px, 1.0, huber_px / np.maximum(norms, 1e-12))


def _cost(res: np.ndarray, w: np.ndarray, huber_px: float) -> float:
    norms = np.linalg.norm(res, axis=1)
    rho = np.where(norms <= huber_px, 0.5 * norms**2, huber_px * (norms - 0.5 * huber_px))
    return float(np.sum(w * rho))


def bundle_adjust(
    R: np.ndarray,
    t: np.ndarray,
    X: np.ndarray,
    K: np.ndarray,
    cam: np.ndarray,
    pt: np.ndarray,
    uv: np.ndarray,
    w: np.ndarray,
    *,
    fixed: int = 0,
    huber_px: float = HUBER_PX,
    max_iterations: int = 60,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Levenberg-Marquardt on camera poses and points, the points eliminated (Schur complement).

    Args:
        R, t: (V, 3, 3), (V, 3) world-to-camera poses (camera ``fixed`` is not moved).
        X: (P, 3) points; K: (V, 3, 3).
        cam, pt: (M,) the camera and point of each observation; uv: (M, 2) its pixels;
        w: (M,) its weight (the 2D confidence).
    Returns:
        the adjusted (R, t, X). A camera moves as ``X_c <- exp(dw) X_c + dt``; points with fewer
        than two cameras are not moved.
    """
    V, P = len(R), len(X)
    lam = 1e-3
    res, Xc = _residuals(R, t, X, K, cam, pt, uv)
    cost = _cost(res, w, huber_px)
    free = np.ones(V, dtype=bool)
    free[fixed] = False
    for _ in range(max_iterations):
        W = _robust_weights(res, w, huber_px)  # (M,)
        z = Xc[:, 2]
        fx, fy = K[cam, 0, 0], K[cam, 1, 1]
        J_proj = np.zeros((len(cam), 2, 3))
        J_proj[:, 0, 0] = fx / z
        J_proj[:, 0, 1] = K[cam, 0, 1] / z
        J_proj[:, 0, 2] = -(fx * Xc[:, 0] + K[cam, 0, 1] * Xc[:, 1]) / z**2
        J_proj[:, 1, 1] = fy / z
        J_proj[:, 1, 2] = -fy * Xc[:, 1] / z**2
        J_cam = np.concatenate([J_proj @ -_skew(Xc), J_proj], axis=2)  # (M, 2, 6)
        J_cam[~free[cam]] = 0.0
        J_pt = J_proj @ R[cam]  # (M, 2, 3)
        Wr = W[:, None] * res  # (M, 2)
        H_cc = np.zeros((V, 6, 6))
        np.add.at(H_cc, cam, np.einsum("mki,m,mkj->mij", J_cam, W, J_cam))
        H_pp = np.zeros((P, 3, 3))
        np.add.at(H_pp, pt, np.einsum("mki,m,mkj->mij", J_pt, W, J_pt))
        H_cp = np.zeros((V, P, 6, 3))
        np.add.at(H_cp, (cam, pt), np.einsum("mki,m,mkj->mij", J_cam, W, J_pt))
        g_c = np.zeros((V, 6))
        np.add.at(g_c, cam, np.einsum("mki,mk->mi", J_cam, Wr))
        g_p = np.zeros((P, 3))
        np.add.at(g_p, pt, np.einsum("mki,mk->mi", J_pt, Wr))
        improved = False
        for _attempt in range(10):
            Hc = H_cc + lam * np.eye(6) * np.maximum(np.diagonal(H_cc, axis1=1, axis2=2), 1e-9)[:, :, None]
            Hp = H_pp + lam * np.eye(3) * np.maximum(np.diagonal(H_pp, axis1=1, axis2=2), 1e-9)[:, :, None]
            Hp_inv = np.linalg.inv(Hp + 1e-12 * np.eye(3))
            T = np.einsum("cpij,pjk->cpik", H_cp, Hp_inv)  # (V, P, 6, 3)
            S = np.zeros((V, 6, V, 6))
            S[np.arange(V), :, np.arange(V), :] = Hc
            S -= np.einsum("cpik,dplk->cidl", T, H_cp)
            rhs = -g_c + np.einsum("cpik,pk->ci", T, g_p)
            idx = np.flatnonzero(free)
            S_free = S[idx][:, :, idx].reshape(6 * len(idx), 6 * len(idx))
            try:
                d_free = np.linalg.solve(S_free, rhs[idx].reshape(-1))
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            d_c = np.zeros((V, 6))
            d_c[idx] = d_free.reshape(-1, 6)
            d_p = -np.einsum("pij,pj->pi", Hp_inv, g_p + np.einsum("cpki,ck->pi", H_cp, d_c))
            R_new = _rotate(R, d_c[:, :3])
            t_new = np.einsum("cij,cj->ci", R_new @ np.transpose(R, (0, 2, 1)), t) + d_c[:, 3:]
            X_new = X + d_p
            res_new, Xc_new = _residuals(R_new, t_new, X_new, K, cam, pt, uv)
            ok = np.all(Xc_new[:, 2] > 0) and np.all(np.isfinite(res_new))
            cost_new = _cost(res_new, w, huber_px) if ok else np.inf
            if cost_new < cost:
                small = cost - cost_new < 1e-9 * cost
                R, t, X, res, Xc, cost = R_new, t_new, X_new, res_new, Xc_new, cost_new
                lam = max(lam / 3, 1e-9)
                improved = True
                break
            lam *= 10
        if not improved or small:
            break
    return R, t, X


# -- steps 5-6: scale and the world frame ------------------------------------------------------------
def _bone_lengths(X: np.ndarray) -> np.ndarray:
    """(F, J, 3) -> (F, bones) lengths (NaN where a joint is unknown)."""
    a = np.array([i for i, _ in BONES])
    b = np.array([j for _, j in BONES])
    return np.linalg.norm(X[:, a] - X[:, b], axis=-1)


def chain_length(X: np.ndarray) -> float:
    """The ankle-to-head-top chain of the (F, J, 3) skeletons: per bone the median over frames,
    legs averaged left and right (NaN when a bone was never seen)."""
    with _quiet():
        med = np.nanmedian(_bone_lengths(X), axis=0)
        legs = sum(np.nanmean(med[list(pair)]) for pair in _LEG_BONES)
    return float(legs + med[list(_TRUNK_BONES)].sum())


def person_scale(X: np.ndarray, stature_m: float | None = None) -> float:
    """Metres per unit of the (F, J, 3) skeletons (step 5)."""
    stature = DEFAULT_STATURE_M if stature_m is None else float(stature_m)
    chain = chain_length(X)
    if not np.isfinite(chain) or chain <= 0:
        raise CalibrationError(
            "the person's legs, trunk and head were never all seen by two cameras: no scale; "
            "record the whole body in view"
        )
    return CHAIN_PER_STATURE * stature / chain


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def floor_frame(X: np.ndarray, stature_m: float, forward: np.ndarray) -> tuple[np.ndarray, np.ndarray, str]:
    """Step 6: the world frame of the (F, J, 3) skeletons (metres, any frame).

    Args:
        forward: (3,) a direction that becomes +X once laid on the floor (the first camera's axis).
    Returns:
        (R, t, description) with ``X_world = R @ X + t``.
    """
    feet = X[:, list(_ANKLES)]  # (F, 2, 3)
    pelvis = X[:, PELVIS]
    both = np.isfinite(feet).all(axis=(1, 2)) & np.isfinite(pelvis).all(axis=1)
    if both.sum() < 2:
        raise CalibrationError("the person's feet and pelvis were never seen together: no floor")
    feet, pelvis = feet[both], pelvis[both]
    # A person keeps the centre of mass (about the pelvis) over the feet on the ground, so the
    # support -> pelvis direction, averaged over time, is vertical even when the trunk and head
    # lean (measured on the balancing trial: head to feet 17 deg off, support to pelvis 2-3 deg).
    # The support: the lower ankle when the other is lifted, else the two ankles' midpoint; which
    # is lower needs the up direction, so it is found twice.
    up = _unit((pelvis - feet.mean(axis=1)).mean(axis=0))
    for _ in range(3):
        height = feet @ up  # (F, 2)
        lower = np.argmin(height, axis=1)
        stance = feet[np.arange(len(feet)), lower]
        lifted = np.abs(height[:, 0] - height[:, 1]) > LIFTED_FOOT_PER_STATURE * stature_m
        support = np.where(lifted[:, None], stance, feet.mean(axis=1))
        # Frames with the feet off the floor (a jump, a step onto something) say nothing of it.
        ground = stance @ up
        grounded = ground <= np.percentile(ground, 10) + GROUNDED_PER_STATURE * stature_m
        up = _unit((pelvis - support)[grounded].mean(axis=0))
    # The feet on the ground lie on the floor: where they spread over it, the floor's plane fixes
    # the up direction (unless it tilts implausibly far from the body's: then not a floor).
    contacts = stance[grounded]
    _, s, vt = np.linalg.svd(contacts - contacts.mean(axis=0), full_matrices=False)
    spread = 2.0 * s / np.sqrt(len(contacts))  # two standard deviations per direction
    used = []
    floor_up = up
    for direction, extent in zip(vt[:2], spread[:2]):
        if extent >= FLOOR_SPREAD_M:
            direction = _unit(direction - sum((direction @ u) * u for u in used))
            floor_up = _unit(floor_up - (floor_up @ direction) * direction)
            used.append(direction)
    if used and np.degrees(np.arccos(np.clip(floor_up @ up, -1.0, 1.0))) <= MAX_FLOOR_TILT_DEG:
        up = floor_up
    else:
        used = []
    stance = contacts
    floor_height = float(np.median(stance @ up)) - ANKLE_HEIGHT_PER_STATURE * stature_m
    centre = np.nanmean(X[:, PELVIS], axis=0)
    origin = centre - (centre @ up - floor_height) * up
    x_axis = forward - (forward @ up) * up
    if np.linalg.norm(x_axis) < 1e-6:  # the first camera looks straight down
        x_axis = np.cross(up, [1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.cross(up, [0.0, 1.0, 0.0])
    x_axis /= np.linalg.norm(x_axis)
    y_axis = np.cross(up, x_axis)
    R = np.stack([x_axis, y_axis, up])
    how = (
        "the floor under the walking feet"
        if used
        else "the feet-to-pelvis axis (the feet hardly moved over the floor)"
    )
    description = (
        f"Z up from {how}; origin on the floor under the person's mean position; X along the "
        "first camera's view direction on the floor"
    )
    return R, -R @ origin, description


# -- the whole method -----------------------------------------------------------------------------
def _verdict_of(rms_px: float, rms_mrad: float) -> Verdict:
    verdict = Verdict()
    for value, limits, what in ((rms_px, PERSON_RMS_PX, "px"), (rms_mrad, PERSON_RMS_MRAD, "mrad")):
        level = level_of(value, limits)
        if level != "ok":
            verdict.add(
                level,
                f"reprojection RMS {value:.2f} {what} over the body joints (ok up to {limits[0]}, "
                f"usable up to {limits[1]})",
            )
    return verdict


def _observations(obs: PersonObservations, usable: np.ndarray):
    V, F, J = usable.shape
    cam, frame, joint = np.nonzero(usable)
    pt = frame * J + joint
    return cam, pt, obs.points[cam, frame, joint], obs.confidences[cam, frame, joint]


def _check_coverage(obs: PersonObservations, usable: np.ndarray) -> None:
    per_camera = usable.sum(axis=(1, 2))
    seen_frames = (usable.sum(axis=2) >= 6).sum(axis=1)
    blind = [f"{c.name} ({int(n)} joints)" for c, n in zip(obs.cameras, per_camera) if n < MIN_CAMERA_POINTS]
    if len(obs.cameras) - len(blind) < 2:
        raise CalibrationError(
            "the person was seen by fewer than 2 cameras "
            f"({', '.join(f'{c.name}: {int(s)} frames' for c, s in zip(obs.cameras, seen_frames))}): "
            "record a person that every camera sees, with the cameras' views overlapping"
        )
    if blind:
        raise CalibrationError(
            f"too few confident joints of the person in {', '.join(blind)} (at least "
            f"{MIN_CAMERA_POINTS} over the recording are needed): record with the person inside "
            "that camera's view, whole body, for longer"
        )
    poses = distinct_poses(obs.points, usable)
    if poses < MIN_DISTINCT_POSES:
        raise CalibrationError(
            f"the person hardly moves: {poses} distinct pose(s) in {len(obs.frame_labels)} frames "
            f"(at least {MIN_DISTINCT_POSES} are needed): record the person walking through the whole "
            "capture volume, arms moving, for 10 s or more"
        )


def _drop_outliers(res: np.ndarray, cam: np.ndarray, V: int) -> np.ndarray:
    """(M,) bool: readings to keep (see OUTLIER_PX)."""
    err = np.linalg.norm(res, axis=1)
    keep = np.ones(len(err), dtype=bool)
    for c in range(V):
        mine = cam == c
        if mine.any():
            limit = max(OUTLIER_PX, OUTLIER_FACTOR * float(np.median(err[mine])))
            keep[mine] = err[mine] <= limit
    return keep


def calibrate_person_extrinsics(
    obs: PersonObservations,
    *,
    joints: Sequence[str] | None = None,
    stature_m: float | None = None,
    refine: Sequence[Camera] | None = None,
    unit: str = "m",
    min_confidence: float = MIN_CONFIDENCE,
    intrinsics_source: str = "",
    log: Callable[[str], None] | None = None,
    check_halves: bool = True,
) -> RigCalibration:
    """The rig from one person's 2D joints (the module docstring's steps).

    Args:
        obs: the joints; ``obs.cameras`` give the intrinsics.
        joints: the joints (of ``obs.joint_names``) the geometry rests on (default
            ``CALIBRATION_JOINTS`` or ``CALIBRATION_LANDMARKS``); every joint is triangulated
            with the result for the scale and the floor.
        stature_m: the person's height (metres), else ``DEFAULT_STATURE_M`` is assumed.
        refine: an existing rig of the same cameras (same order) to start from; its world frame
            and scale are kept.
        unit: "m" or "mm", for the cameras returned.
        check_halves: add the split-half self-check to the verdict (:func:`_check_halves`).
    Raises:
        CalibrationError: what to record instead (a person in < 2 views, hardly moving, ...).
    """
    V, F, J = obs.confidences.shape
    if V < 2:
        raise CalibrationError(f"extrinsics need at least 2 cameras, got {V}")
    if stature_m is not None and not (0.5 <= float(stature_m) <= 2.6):
        raise CalibrationError(f"--stature is the person's height in metres (0.5-2.6), got {stature_m}")
    names = tuple(obs.joint_names)
    if joints is None:
        joints = CALIBRATION_JOINTS if names == JOINT_NAMES else CALIBRATION_LANDMARKS
    unknown = [n for n in joints if n not in names]
    if unknown:
        raise ValueError(f"unknown joints {unknown}; the observations have {names}")
    # A copy: mirrored readings are put back in it, the caller's arrays stay as they were.
    obs = dataclasses.replace(obs, points=obs.points.copy(), confidences=obs.confidences.copy())
    all_usable = obs.usable(min_confidence)
    in_geometry = np.isin(names, tuple(joints))[None, None, :]
    usable = all_usable & in_geometry
    _check_coverage(obs, usable)
    K = np.stack([c.K for c in obs.cameras])
    flat = obs.points.reshape(V, -1, 2)
    if refine is not None:
        if len(refine) != V:
            raise CalibrationError(f"--refine has {len(refine)} cameras, the recording {V}")
        given = [c.with_unit("m") for c in refine]
        R0, t0 = given[0].R, given[0].t
        R = np.stack([c.R @ R0.T for c in given])  # relative to the first camera
        t = np.stack([c.t - (c.R @ R0.T) @ t0 for c in given])
        fixed = 0
    else:
        R, t, fixed = _place_cameras(obs, pair_poses(obs, usable), usable, log)
    mirrored = 0
    for round_ in range(2):
        # Readings mirrored left / right are put back, against the cameras so far; then the joints
        # are triangulated again and the rig adjusted; the second round first drops the readings
        # far off their joint.
        mirrored += unswap_views(obs, all_usable, R, t)
        usable = all_usable & in_geometry
        weights = np.where(usable, obs.confidences, 0.0).reshape(V, -1)
        X = triangulate(flat, weights, _projections(R, t, K))
        cam, pt, uv, w = _observations(obs, usable)
        keep = np.isfinite(X[pt]).all(axis=1)
        if round_ == 1:
            res, _ = _residuals(R, t, np.nan_to_num(X), K, cam, pt, uv)
            keep &= _drop_outliers(res, cam, V)
        cam, pt, uv, w = cam[keep], pt[keep], uv[keep], w[keep]
        R, t, X = bundle_adjust(R, t, np.nan_to_num(X), K, cam, pt, uv, w, fixed=fixed)
    if log is not None and mirrored:
        log(f"{mirrored} reading(s) mirrored back (left and right exchanged by the 2D stage)")
    res, _ = _residuals(R, t, X, K, cam, pt, uv)
    # Every joint (those the geometry left out too), triangulated with the adjusted cameras.
    all_weights = np.where(all_usable, obs.confidences, 0.0).reshape(V, -1)
    skeletons = obs.skeletons(triangulate(flat, all_weights, _projections(R, t, K)).reshape(F, J, 3))

    adjusted = [c.replace(R=stable_rotation(R[i]), t=t[i], unit="m") for i, c in enumerate(obs.cameras)]
    if refine is None:
        scale = person_scale(skeletons, stature_m)
        stature = DEFAULT_STATURE_M if stature_m is None else float(stature_m)
        forward = R[0, 2]  # the first camera's optical axis, in the frame of the placed one
        R_w, t_w, world = floor_frame(skeletons * scale, stature, forward)
        where = "from --stature" if stature_m is not None else f"assuming a {DEFAULT_STATURE_M} m adult"
        world += f"; metric scale from the person's bones, {where}"
    else:
        scale, R_w, t_w = rig_similarity(adjusted, given)
        world = "the world frame and scale of the rig given to --refine"
        stature = None
    # X_world = scale R_w X + t_w: the cameras, the joints and the path in the world frame.
    cameras = [c.with_unit(unit) for c in transform_rig(adjusted, scale, R_w, t_w)]
    reports = []
    err = np.linalg.norm(res, axis=1)
    for c, src_cam in enumerate(obs.cameras):
        mine = err[cam == c]
        rms = float(np.sqrt(np.mean(mine**2))) if len(mine) else float("nan")
        focal = float(np.sqrt(src_cam.fx * src_cam.fy))
        frames = int(np.unique(pt[cam == c] // J).size)
        reports.append(
            CameraReport(
                name=src_cam.name,
                rms_px=rms,
                rms_mrad=1000.0 * rms / focal,
                frames=frames,
                points=int(len(mine)),
                verdict=_verdict_of(rms, 1000.0 * rms / focal),
            )
        )
    to_unit = unit_scale("m", unit)
    points_world = (scale * skeletons.reshape(-1, 3)) @ R_w.T + t_w
    path = (scale * skeletons[:, PELVIS]) @ R_w.T + t_w
    result = RigCalibration(
        method="person",
        cameras=cameras,
        reports=reports,
        world=world,
        points_world=points_world[np.isfinite(points_world).all(axis=1)] * to_unit,
        path_world=path * to_unit,
        stature_m=stature,
        intrinsics_source=intrinsics_source,
        rms_px=float(np.sqrt(np.mean(err**2))),
    )
    if check_halves:
        _check_halves(result, obs, joints, min_confidence)
    return result


def _check_halves(result: RigCalibration, obs: PersonObservations, joints, min_confidence: float) -> None:
    """The rig-wide self-check: the two halves of the recording, each adjusted alone from the
    rig, must agree on it. A reprojection error says how well the rig fits the joints, not
    whether the joints pin it: a short recording with little motion fits well and is wrong by
    degrees (measured on renders, README). The largest relative rotation between the halves'
    rigs is the verdict's ``RIG_STABILITY_DEG``."""
    F = len(obs.frame_labels)
    halves = []
    for part in (slice(0, F // 2), slice(F // 2, F)):
        half = dataclasses.replace(
            obs,
            points=obs.points[:, part],
            confidences=obs.confidences[:, part],
            frame_labels=obs.frame_labels[part],
        )
        try:
            rig = calibrate_person_extrinsics(
                half, joints=joints, refine=result.cameras, min_confidence=min_confidence, check_halves=False
            )
        except CalibrationError as exc:
            result.verdict.add("warn", f"the rig could not be checked on each half of the recording ({exc})")
            return
        halves.append(rig.cameras)
    spread = max(relative_rotation_errors(halves[0], halves[1]).values())
    result.stability_deg = spread
    level = level_of(spread, RIG_STABILITY_DEG)
    result.verdict.add(
        level,
        f"the two halves of the recording give rigs {spread:.2f} deg apart (ok up to "
        f"{RIG_STABILITY_DEG[0]:g}): the recording hardly pins the rig; record longer, the person "
        "walking through the whole volume",
    )
