"""Bundle adjustment of a board rig: camera poses, board poses and (optionally) intrinsics.

``cv2.calibrateMultiview`` (OpenCV 5.1) gives a good start but adjusts the poses only, uses one
set of corners per frame (those all its cameras saw) and a robust loss. ``refine_rig`` then
minimises the reprojection error of every detected corner with Levenberg-Marquardt, jointly over

- the pose of every camera but the first (relative to it, as calibrateMultiview's),
- the board's pose in every frame used (in the first camera's frame),
- when asked, each camera's fx, fy, cx, cy and the distortion coefficients of its model,

with analytic Jacobians (``cv2.projectPoints`` and ``cv2.composeRT``) and a dense normal matrix:
a rig of 8 cameras and 40 frames has about 300 unknowns. Residuals beyond ``huber_px`` are
down-weighted (Huber), so one bad corner does not bend the rig.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

# Distortion coefficients (indices into k1 k2 p1 p2 k3 [k4 k5 k6]) each --model lets move.
FREE_DISTORTION = {
    "plumb_bob": (0, 1, 2, 3, 4),
    "k1k2p1p2": (0, 1, 2, 3),
    "k1k2": (0, 1),
    "k1": (0,),
    "none": (),
    "rational_polynomial": (0, 1, 2, 3, 4, 5, 6, 7),
}


@dataclasses.dataclass
class Observation:
    camera: int
    frame: int
    object_points: np.ndarray  # (N, 3)
    image_points: np.ndarray  # (N, 2)


@dataclasses.dataclass
class RigState:
    """Everything the adjustment moves. Poses are Rodrigues vectors and translations."""

    Ks: list[np.ndarray]
    dists: list[np.ndarray]  # (n,) each, same n for all cameras
    cam_r: list[np.ndarray]  # camera i from camera 0 (cam_r[0] = 0)
    cam_t: list[np.ndarray]
    frame_r: dict[int, np.ndarray]  # board -> camera 0, per frame
    frame_t: dict[int, np.ndarray]

    def copy(self) -> RigState:
        return RigState(
            [k.copy() for k in self.Ks],
            [d.copy() for d in self.dists],
            [r.copy() for r in self.cam_r],
            [t.copy() for t in self.cam_t],
            {f: r.copy() for f, r in self.frame_r.items()},
            {f: t.copy() for f, t in self.frame_t.items()},
        )


def _layout(state: RigState, refine_intrinsics: bool, free_dist):
    num_cams = len(state.Ks)
    frames = sorted(state.frame_r)
    offsets = {}
    n = 0
    for i in range(1, num_cams):
        offsets[("cam", i)] = n
        n += 6
    for f in frames:
        offsets[("frame", f)] = n
        n += 6
    if refine_intrinsics:
        for i in range(num_cams):
            offsets[("intr", i)] = n
            n += 4 + len(free_dist)
    return offsets, n, frames


def _apply(state: RigState, delta, offsets, refine_intrinsics: bool, free_dist) -> RigState:
    new = state.copy()
    for key, o in offsets.items():
        kind, idx = key
        if kind == "cam":
            new.cam_r[idx] = new.cam_r[idx] + delta[o : o + 3]
            new.cam_t[idx] = new.cam_t[idx] + delta[o + 3 : o + 6]
        elif kind == "frame":
            new.frame_r[idx] = new.frame_r[idx] + delta[o : o + 3]
            new.frame_t[idx] = new.frame_t[idx] + delta[o + 3 : o + 6]
        elif refine_intrinsics:
            K = new.Ks[idx]
            K[0, 0] += delta[o]
            K[1, 1] += delta[o + 1]
            K[0, 2] += delta[o + 2]
            K[1, 2] += delta[o + 3]
            for j, c in enumerate(free_dist):
                new.dists[idx][c] += delta[o + 4 + j]
    return new


def _evaluate(state: RigState, observations, offsets, n_params, refine_intrinsics, free_dist, jacobian=True):
    """(residuals (M,), Jacobian (M, n_params) or None)."""
    res_parts, jac_parts = [], []
    for ob in observations:
        r1, t1 = state.frame_r[ob.frame], state.frame_t[ob.frame]
        K, dist = state.Ks[ob.camera], state.dists[ob.camera]
        if ob.camera == 0:
            r3, t3 = r1, t1
            d = None
        else:
            r2, t2 = state.cam_r[ob.camera], state.cam_t[ob.camera]
            r3, t3, *d = cv2.composeRT(r1.reshape(3, 1), t1.reshape(3, 1), r2.reshape(3, 1), t2.reshape(3, 1))
        proj, J = cv2.projectPoints(
            ob.object_points, np.asarray(r3).reshape(3, 1), np.asarray(t3).reshape(3, 1), K, dist
        )
        res_parts.append((proj.reshape(-1, 2) - ob.image_points).reshape(-1))
        if not jacobian:
            continue
        rows = np.zeros((2 * len(ob.object_points), n_params))
        J_r3, J_t3 = J[:, 0:3], J[:, 3:6]
        o = offsets[("frame", ob.frame)]
        if d is None:
            rows[:, o : o + 3] = J_r3
            rows[:, o + 3 : o + 6] = J_t3
        else:
            dr3dr1, dr3dt1, dr3dr2, dr3dt2, dt3dr1, dt3dt1, dt3dr2, dt3dt2 = d
            rows[:, o : o + 3] = J_r3 @ dr3dr1 + J_t3 @ dt3dr1
            rows[:, o + 3 : o + 6] = J_r3 @ dr3dt1 + J_t3 @ dt3dt1
            oc = offsets[("cam", ob.camera)]
            rows[:, oc : oc + 3] = J_r3 @ dr3dr2 + J_t3 @ dt3dr2
            rows[:, oc + 3 : oc + 6] = J_r3 @ dr3dt2 + J_t3 @ dt3dt2
        if refine_intrinsics:
            oi = offsets[("intr", ob.camera)]
            rows[:, oi : oi + 2] = J[:, 6:8]  # fx, fy
            rows[:, oi + 2 : oi + 4] = J[:, 8:10]  # cx, cy
            for j, c in enumerate(free_dist):
                rows[:, oi + 4 + j] = J[:, 10 + c]
        jac_parts.append(rows)
    residuals = np.concatenate(res_parts)
    return residuals, (np.concatenate(jac_parts) if jacobian else None)


def _huber_weights(residuals: np.ndarray, huber_px: float) -> np.ndarray:
    """Per residual component, weights from the point's residual norm (IRLS Huber)."""
    norms = np.linalg.norm(residuals.reshape(-1, 2), axis=1)
    w = np.where(norms <= huber_px, 1.0, huber_px / np.maximum(norms, 1e-12))
    return np.repeat(w, 2)


def _cost(residuals, huber_px):
    norms = np.linalg.norm(residuals.reshape(-1, 2), axis=1)
    quad = norms <= huber_px
    return float(np.sum(np.where(quad, 0.5 * norms**2, huber_px * (norms - 0.5 * huber_px))))


def refine_rig(
    state: RigState,
    observations: list[Observation],
    *,
    refine_intrinsics: bool = False,
    model: str = "plumb_bob",
    huber_px: float = 2.0,
    max_iterations: int = 100,
) -> tuple[RigState, float, float]:
    """Levenberg-Marquardt on the rig (see the module docstring).

    Returns:
        (the adjusted state, RMS px before, RMS px after); the state given back unchanged when
        the adjustment did not lower the cost.
    """
    free_dist = FREE_DISTORTION[model] if refine_intrinsics else ()
    free_dist = tuple(c for c in free_dist if c < len(state.dists[0]))
    offsets, n_params, _ = _layout(state, refine_intrinsics, free_dist)
    res, J = _evaluate(state, observations, offsets, n_params, refine_intrinsics, free_dist)
    rms_before = float(np.sqrt(np.mean(res.reshape(-1, 2) ** 2) * 2))
    cost = _cost(res, huber_px)
    lam = 1e-3
    current = state
    for _ in range(max_iterations):
        w = _huber_weights(res, huber_px)
        Jw = J * w[:, None]
        A = J.T @ Jw
        g = Jw.T @ res
        diag = np.diag(A).copy()
        diag[diag <= 0] = 1.0
        improved = False
        for _attempt in range(12):
            try:
                delta = -np.linalg.solve(A + lam * np.diag(diag), g)
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            candidate = _apply(current, delta, offsets, refine_intrinsics, free_dist)
            res_c, _ = _evaluate(
                candidate, observations, offsets, n_params, refine_intrinsics, free_dist, False
            )
            cost_c = _cost(res_c, huber_px) if np.all(np.isfinite(res_c)) else np.inf
            if cost_c < cost:
                improved = True
                step_small = cost - cost_c < 1e-10 * max(cost, 1e-12)
                current, cost = candidate, cost_c
                lam = max(lam / 3, 1e-9)
                break
            lam *= 10
        if not improved:
            break
        res, J = _evaluate(current, observations, offsets, n_params, refine_intrinsics, free_dist)
        if step_small:
            break
    rms_after = float(np.sqrt(np.mean(res.reshape(-1, 2) ** 2) * 2))
    return current, rms_before, rms_after
