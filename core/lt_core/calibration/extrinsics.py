"""Extrinsics from a board seen by several cameras at once: ``cv2.calibrateMultiview``, then a
bundle adjustment.

Input: per camera the board detections of the SAME frames (synchronised images or videos,
``sources.check_synchronised``), and either the cameras' intrinsics (any rig file the project
reads; kept fixed unless ``refine_intrinsics``) or none: then each camera is first calibrated on
its own views of these frames (``calibrate_intrinsics``) and its intrinsics are refined with the
rig. Boards that stay small in a camera's frames constrain its focal length poorly (weak
perspective): separate close-up intrinsics give a much better rig (measured in the README).

Steps: ``cv2.calibrateMultiview`` (OpenCV 5.1: poses only, one corner set per frame) gives the
start; per camera, frames whose RMS exceeds ``max(outlier_factor x median, outlier_px)`` are
dropped for that camera (while every camera stays linked) and it is solved again; then
``bundle.refine_rig`` adjusts camera and board poses (and the intrinsics when estimated) on every
detected corner.

World frame: the board in the origin frame (default: the frame seen by the most cameras, the
earliest of those), x and y along its rows and columns, z into the board. ``floor=True``: the
board lies face up on the floor; world Z is up (x along the rows, y = -board y, z = -board z),
origin at the board's origin corner.
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

from lt_core.calibration.boards import MIN_CORNERS, Board, _collinear
from lt_core.calibration.bundle import Observation, RigState, refine_rig
from lt_core.calibration.checks import MIN_FRAMES_PER_CAMERA, Verdict, reprojection_verdict
from lt_core.calibration.errors import CalibrationError
from lt_core.calibration.intrinsics import (
    MIN_SOLVE_VIEWS,
    OUTLIER_FACTOR,
    OUTLIER_PX,
    angular_errors,
    calibrate_intrinsics,
    cv_distortion,
    make_camera,
    model_flags,
)
from lt_core.calibration.rig import BoardPose, CameraReport, RigCalibration, stable_rotation
from lt_core.calibration.sources import CameraDetections
from lt_core.camera import Camera, encoder_crop_padding

# World axes from board axes when the board lies face up on the floor: X = x, Y = -y, Z = -z.
FLOOR_FROM_BOARD = np.diag([1.0, -1.0, -1.0])
_INVALID = -1.0  # image coordinate of a corner a camera did not see (calibrateMultiview's convention)


def _components(mask: np.ndarray) -> list[list[int]]:
    """Cameras linked by frames they share (connected components of the co-visibility graph)."""
    n = mask.shape[0]
    shared = (mask.astype(int) @ mask.T.astype(int)) > 0
    seen, comps = set(), []
    for start in range(n):
        if start in seen or not mask[start].any():
            continue
        stack, comp = [start], []
        seen.add(start)
        while stack:
            i = stack.pop()
            comp.append(i)
            for j in range(n):
                if j != i and shared[i, j] and j not in seen:
                    seen.add(j)
                    stack.append(j)
        comps.append(sorted(comp))
    return comps


def _check_links(names: list[str], mask: np.ndarray, labels: list[str]) -> None:
    """Refuse rigs that the board does not link: cameras without it, or seen only alone."""
    never = [names[i] for i in range(len(names)) if not mask[i].any()]
    if never:
        raise CalibrationError(
            f"the board was not found in any frame of camera(s) {', '.join(never)}: they cannot be placed "
            "(check that they saw the board, and --board / --board-size)"
        )
    others = mask.sum(axis=0)
    lonely = [
        i for i in range(len(names)) if not any(mask[i, f] and others[f] >= 2 for f in range(mask.shape[1]))
    ]
    if lonely:
        parts = []
        for i in lonely:
            seen = [labels[f] for f in np.flatnonzero(mask[i])]
            parts.append(
                f"{names[i]} (board in {len(seen)} frame(s): "
                f"{', '.join(seen[:3])}{', ...' if len(seen) > 3 else ''})"
            )
        raise CalibrationError(
            "the board must be seen by two cameras at the same time to link them, but "
            f"{'; '.join(parts)} never saw it while another camera did. Show the board to these "
            "cameras together with a neighbour"
        )
    comps = _components(mask)
    if len(comps) > 1:
        groups = " | ".join(", ".join(names[i] for i in c) for c in comps)
        raise CalibrationError(
            f"the cameras form {len(comps)} groups that never saw the board at the same time ({groups}): "
            "show the board to cameras of different groups together"
        )


def _common_corners(detections, mask, obj_all):
    """Per frame, the corner ids every camera that uses it saw, and the mask of those cameras.

    ``cv2.calibrateMultiview`` takes one set of object points per frame, and OpenCV 5.1 fails on
    corners some of the cameras did not see (ChArUco partial views; checkerboards are always
    whole). So each frame keeps the ids common to its cameras; while they are fewer than
    ``MIN_CORNERS`` (or collinear), the camera that saw the fewest leaves that frame (for this
    first solve only: the bundle adjustment uses every corner of every view).
    """
    num_frames = mask.shape[1]
    mask = mask.copy()
    common = []
    for f in range(num_frames):
        cams = [i for i in range(len(detections)) if mask[i, f]]
        while cams:
            sets = [set(detections[i].detections[f].ids.tolist()) for i in cams]
            ids = np.array(sorted(set.intersection(*sets)), dtype=np.int64)
            if len(ids) >= MIN_CORNERS and not _collinear(obj_all[ids, :2]):
                break
            weakest = min(cams, key=lambda i: len(detections[i].detections[f]))
            cams.remove(weakest)
            mask[weakest, f] = 0
        if not cams:
            ids = np.arange(len(obj_all))
        common.append(ids)
    return common, mask


def _as_rotation(value) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    return arr.reshape(3, 3) if arr.size == 9 else cv2.Rodrigues(arr.reshape(3, 1))[0]


def match_intrinsics(
    names: list[str], sizes: list[tuple[int, int]], intrinsics: list[Camera], log, max_pad_px: int = 0
) -> list[Camera]:
    """The camera of ``intrinsics`` for each source name (by name; in order when no name matches),
    checked against the sources' image sizes (an encoder's crop of up to ``max_pad_px`` on the
    right / bottom accepted, as the pipeline pads it back).

    Raises:
        CalibrationError: a camera missing, or images of another size than its intrinsics.
    """
    by_name = {c.name: c for c in intrinsics}
    if all(n in by_name for n in names):
        chosen = [by_name[n] for n in names]
    elif len(intrinsics) == len(names) and not any(n in by_name for n in names):
        chosen = list(intrinsics)
        if log:
            pairs = ", ".join(f"{n} <- {c.name or '?'}" for n, c in zip(names, chosen))
            log(f"warning: no camera names match the intrinsics file; taken in order: {pairs}")
    else:
        absent = [n for n in names if n not in by_name]
        raise CalibrationError(
            f"the intrinsics have no camera(s) {', '.join(absent)} (they have: {', '.join(by_name) or '-'}); "
            "name the sources like the cameras of the intrinsics file (NAME=PATH)"
        )
    for name, size, cam in zip(names, sizes, chosen):
        if encoder_crop_padding(cam, size[0], size[1], max_pad_px) is None:
            raise CalibrationError(
                f"{name}: the images are {size[0]}x{size[1]} but its intrinsics are for "
                f"{cam.width}x{cam.height}: calibrate the intrinsics at the size the camera records"
            )
    return chosen


def calibrate_board_extrinsics(
    detections: list[CameraDetections],
    board: Board,
    intrinsics: list[Camera] | None = None,
    *,
    model: str = "plumb_bob",
    refine_intrinsics: bool = False,
    floor: bool = False,
    origin_frame: int | None = None,
    outlier_factor: float = OUTLIER_FACTOR,
    outlier_px: float = OUTLIER_PX,
    unit: str = "m",
    intrinsics_source: str = "",
    log: Callable[[str], None] | None = None,
) -> RigCalibration:
    """The rig from synchronised board detections (see the module docstring).

    Args:
        detections: per camera, the same frames (``frames`` equal for all).
        board: the board (a checkerboard must not be orientation-ambiguous).
        intrinsics: cameras to take K and distortion from (matched by name, else in order).
        model: distortion model when the intrinsics are estimated here.
        origin_frame: the frame (index among the frames, as in ``frames``) whose board defines
            the world; default the one seen by the most cameras.

    Raises:
        CalibrationError: fewer than 2 cameras, unsynchronised detections, cameras the board
            does not link, an ambiguous board, unmatched intrinsics, or OpenCV failing.
    """
    if len(detections) < 2:
        raise CalibrationError(f"extrinsics need at least 2 cameras, got {len(detections)}")
    names = [d.name for d in detections]
    frames = detections[0].frames
    for d in detections[1:]:
        if d.frames != frames:
            raise CalibrationError(
                f"unsynchronised detections: {names[0]} and {d.name} were examined at different frames"
            )
    if board.orientation_ambiguous:
        raise CalibrationError(
            f"a {board.cols}x{board.rows} checkerboard looks the same turned by 180 degrees (inner corner "
            "counts whose sum is even), so two cameras may number its corners from opposite ends: use a "
            "board with one even and one odd count (e.g. 9x6, 4x7), or a ChArUco board"
        )
    labels = detections[0].labels
    num_cams, num_frames = len(detections), len(frames)
    mask = np.array(
        [[d.detections[f] is not None for f in range(num_frames)] for d in detections], dtype=np.uint8
    )
    _check_links(names, mask, labels)
    sizes = [d.image_size for d in detections]

    model_flags(model)  # an unknown model is refused before any work
    if intrinsics is not None:
        chosen = match_intrinsics(names, sizes, list(intrinsics), log)
        Ks = [np.array(c.K, dtype=np.float64) for c in chosen]
        dists = [cv_distortion(c) for c in chosen]
        per_camera = cv2.CALIB_FIX_INTRINSIC
        source = intrinsics_source or "given"
    else:
        chosen, Ks, dists = [], [], []
        for d in detections:
            if len(d.found) < MIN_SOLVE_VIEWS:
                raise CalibrationError(
                    f"{d.name}: the board is in only {len(d.found)} frame(s), too few to estimate its "
                    f"intrinsics ({MIN_SOLVE_VIEWS} at least): give them with --intrinsics"
                )
            result = calibrate_intrinsics(
                d, board, model=model, outlier_factor=outlier_factor, outlier_px=outlier_px, unit=unit
            )
            chosen.append(result.camera)
            Ks.append(np.array(result.camera.K))
            dists.append(cv_distortion(result.camera))
        per_camera = cv2.CALIB_FIX_INTRINSIC
        source = "estimated from these frames (each camera on its own views)"
    width = max(d.shape[1] for d in dists)
    dists = [np.concatenate([d, np.zeros((1, width - d.shape[1]))], axis=1) for d in dists]

    obj_all = board.object_points()
    detected = mask.copy()
    common, mask = _common_corners(detections, mask, obj_all)
    _check_links(names, mask, labels)
    # calibrateMultiview takes the same number of points in every frame: frames with fewer common
    # corners repeat theirs (which weighs every frame alike; all are real observations).
    num_points = max(len(ids) for ids in common)
    common = [np.resize(ids, num_points) for ids in common]
    obj = [obj_all[ids].astype(np.float32) for ids in common]
    img = []
    for d in detections:
        per_frame = []
        for f, det in enumerate(d.detections):
            ids = common[f]
            pts = np.full((len(ids), 2), _INVALID, np.float32)
            if det is not None and mask[len(img), f]:
                where = {int(k): j for j, k in enumerate(det.ids)}
                pts[:] = det.points[[where[int(k)] for k in ids]]
            per_frame.append(pts)
        img.append(per_frame)

    use = mask.copy()
    dropped: list[list[str]] = [[] for _ in range(num_cams)]
    for _round in range(10):
        sol = _solve(obj, img, sizes, use, Ks, dists, per_camera)
        errs = _residuals(obj_all, detections, use, _state_from_solution(sol, Ks, dists, use))
        new_use = use.copy()
        new_drops = []
        for i in range(num_cams):
            per_frame = {f: float(np.sqrt(np.mean(px**2))) for f, (px, _) in errs[i].items()}
            if len(per_frame) < 2:
                continue
            threshold = max(outlier_factor * float(np.median(list(per_frame.values()))), outlier_px)
            for f, e in per_frame.items():
                if e > threshold:
                    new_use[i, f] = 0
                    new_drops.append((i, f, e, threshold))
        if not new_drops:
            break
        try:
            _check_links(names, new_use, labels)
        except CalibrationError:
            break  # dropping would unlink a camera: keep those frames
        for i, f, e, thr in new_drops:
            dropped[i].append(f"{labels[f]} ({e:.2f} px > {thr:.2f} px)")
            detected[i, f] = 0
        use = new_use

    # Every detected corner, jointly (and the intrinsics when they are to be estimated): the views
    # left out of calibrateMultiview for want of common corners come back, the outliers do not.
    state = _state_from_solution(sol, Ks, dists, use)
    use = detected * np.isin(np.arange(num_frames), list(state.frame_r))[None, :].astype(np.uint8)
    observations = [
        Observation(i, f, obj_all[detections[i].detections[f].ids], detections[i].detections[f].points)
        for i in range(num_cams)
        for f in np.flatnonzero(use[i])
        if f in state.frame_r
    ]
    refine = intrinsics is None or refine_intrinsics
    state, rms_start, rms_refined = refine_rig(state, observations, refine_intrinsics=refine, model=model)
    if log and rms_refined > rms_start + 1e-9:
        log(
            "warning: the bundle adjustment did not lower the error "
            f"({rms_start:.3f} -> {rms_refined:.3f} px)"
        )
    errs = _residuals(obj_all, detections, use, state)

    visible = use.sum(axis=0)
    valid = [f for f in range(num_frames) if visible[f] > 0 and f in state.frame_r]
    if origin_frame is None:
        f0 = max(valid, key=lambda f: (visible[f], -f))
    else:
        if origin_frame not in frames:
            raise CalibrationError(f"--origin-frame {origin_frame} is not among the frames examined")
        f0 = frames.index(origin_frame)
        if f0 not in valid:
            raise CalibrationError(
                f"--origin-frame {origin_frame} ({labels[f0]}): no camera used the board there"
            )
    R_b, t_b = _as_rotation(state.frame_r[f0]), state.frame_t[f0].reshape(3)
    F = FLOOR_FROM_BOARD if floor else np.eye(3)

    cameras = []
    for i in range(num_cams):
        R_i, T_i = _as_rotation(state.cam_r[i]), state.cam_t[i].reshape(3)
        R_w = stable_rotation(R_i @ R_b @ F)
        t_w = R_i @ t_b + T_i
        if refine:
            cam_model = model if intrinsics is None else _model_of(chosen[i])
            cam = make_camera(names[i], state.Ks[i], state.dists[i], sizes[i], cam_model, unit, R=R_w, t=t_w)
        else:
            cam = chosen[i].replace(R=R_w, t=t_w, unit=unit, name=names[i])
        cameras.append(cam)

    board_poses = []
    for f in valid:
        A, a = _as_rotation(state.frame_r[f]), state.frame_t[f].reshape(3)
        board_poses.append(
            BoardPose(labels[f], frames[f], F.T @ R_b.T @ A, F.T @ R_b.T @ (a - t_b), int(visible[f]))
        )

    reports = []
    all_px = []
    for i in range(num_cams):
        px = np.concatenate([e[0] for e in errs[i].values()]) if errs[i] else np.zeros(0)
        rad = np.concatenate([e[1] for e in errs[i].values()]) if errs[i] else np.zeros(0)
        all_px.append(px)
        rms_px = float(np.sqrt(np.mean(px**2))) if px.size else float("nan")
        rms_mrad = float(1e3 * np.sqrt(np.mean(rad**2))) if rad.size else float("nan")
        verdict = reprojection_verdict(rms_px, rms_mrad)
        n = len(errs[i])
        if n < MIN_FRAMES_PER_CAMERA:
            verdict.add("warn", f"only {n} frame(s) with the board (>= {MIN_FRAMES_PER_CAMERA} advised)")
        reports.append(CameraReport(names[i], rms_px, rms_mrad, n, int(px.size), dropped[i], verdict))

    rig_verdict = Verdict()
    if floor:
        below = [c.name for c in cameras if c.center[2] < 0]
        if below:
            rig_verdict.add(
                "warn",
                f"camera(s) {', '.join(below)} are below the floor: was the board face up on the floor?",
            )
    world = f"board in frame {labels[f0]} (seen by {int(visible[f0])} cameras)"
    world += (
        ": floor, Z up, X along the board's rows" if floor else ": x, y along its rows and columns, z into it"
    )
    total = np.concatenate(all_px)
    return RigCalibration(
        method="board",
        cameras=cameras,
        reports=reports,
        world=world,
        board=board,
        board_poses=board_poses,
        origin=labels[f0],
        intrinsics_source=source,
        rms_px=float(np.sqrt(np.mean(total**2))) if total.size else float("nan"),
        verdict=rig_verdict,
    )


def _solve(obj, img, sizes, use, Ks, dists, per_camera_flags):
    num_cams = len(img)
    flags_per_camera = np.full((num_cams, 1), per_camera_flags, np.int32)
    try:
        out = cv2.calibrateMultiviewExtended(
            obj,
            img,
            [tuple(int(v) for v in s) for s in sizes],
            np.ascontiguousarray(use, dtype=np.uint8),
            np.zeros((num_cams, 1), np.uint8),  # cv2.CALIB_MODEL_PINHOLE for every camera
            [k.copy() for k in Ks],
            [d.copy() for d in dists],
            None,
            None,
            flagsForIntrinsics=flags_per_camera,
            flags=cv2.CALIB_USE_INTRINSIC_GUESS,
        )
    except cv2.error as exc:
        lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
        raise CalibrationError(f"cv2.calibrateMultiview failed: {lines[-1] if lines else exc}") from None
    _rms, Ks_out, dists_out, Rs, Ts, _pairs, rvecs0, tvecs0, _per_frame = out
    return list(Ks_out), list(dists_out), list(Rs), list(Ts), list(rvecs0), list(tvecs0)


def _state_from_solution(sol, Ks, dists, use) -> RigState:
    _, _, Rs, Ts, rvecs0, tvecs0 = sol
    frame_r, frame_t = {}, {}
    for f in range(use.shape[1]):
        if use[:, f].any() and rvecs0[f] is not None and np.size(rvecs0[f]) == 3:
            frame_r[f] = np.asarray(rvecs0[f], dtype=np.float64).reshape(3)
            frame_t[f] = np.asarray(tvecs0[f], dtype=np.float64).reshape(3)
    cam_r = [cv2.Rodrigues(_as_rotation(r))[0].reshape(3) for r in Rs]
    cam_t = [np.asarray(t, dtype=np.float64).reshape(3) for t in Ts]
    return RigState(
        [np.array(k, dtype=np.float64) for k in Ks],
        [np.asarray(d, dtype=np.float64).reshape(-1).copy() for d in dists],
        cam_r,
        cam_t,
        frame_r,
        frame_t,
    )


def _model_of(camera: Camera) -> str:
    return {"none": "none", "rational_polynomial": "rational_polynomial"}.get(
        camera.distortion_model, "plumb_bob"
    )


def _residuals(obj_all, detections, use, state):
    """Per camera {frame: (pixel errors (N,), angular errors (N,))} over the frames used."""
    out = []
    for i, d in enumerate(detections):
        R_i, T_i = _as_rotation(state.cam_r[i]), np.asarray(state.cam_t[i]).reshape(3)
        K, dist = state.Ks[i], state.dists[i]
        per = {}
        for f in np.flatnonzero(use[i]):
            if f not in state.frame_r:
                continue
            det = d.detections[f]
            A, a = _as_rotation(state.frame_r[f]), state.frame_t[f].reshape(3)
            X = obj_all[det.ids] @ (R_i @ A).T + (R_i @ a + T_i)
            proj, _ = cv2.projectPoints(X, np.zeros(3), np.zeros(3), K, dist)
            px = np.linalg.norm(proj.reshape(-1, 2) - det.points, axis=1)
            per[int(f)] = (px, angular_errors(K, dist, det.points, X))
        out.append(per)
    return out
