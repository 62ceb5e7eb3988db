"""Synthetic views of a calibration board in known cameras, for tests and measurements.

``render_board`` draws the board (``Board.texture``) as a camera with lens distortion sees it:
the board plane is warped into the pinhole image by its homography (supersampled, then box
filtered: no aliasing of the edges), the lens distortion is applied by a remap through OpenCV's
inverse of the lens model (``cv2.undistortPoints``, iterated to 1e-10 px), then optical blur and
sensor noise. The true corner positions are ``camera.project`` of the board's object points.

``intrinsic_board_poses`` gives board poses that fill a camera's image the way a careful
intrinsic calibration does (the corners and edges included, tilted up to 50 degrees);
``floor_board_poses`` boards lying roughly face up in a capture volume, as shown to a rig.

``person_observations`` is what the person method (:mod:`lt_core.calibration.person`) reads from
a rig filming motion capture: each camera's 2D joints, through its lens, with 2D noise, joints
missed, left/right swapped and out of the image as a 2D detector has them, undistorted back.

``python -m lt_core.calibration.synthetic`` prints the tables of the README's calibration section.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from lt_core.calibration.boards import Board
from lt_core.camera import Camera

_MAP_CACHE: dict = {}


def _rotation(axis, angle: float) -> np.ndarray:
    axis = np.asarray(axis, dtype=np.float64)
    return cv2.Rodrigues(axis / np.linalg.norm(axis) * angle)[0]


def _lens_maps(camera: Camera):
    """(map_x, map_y, pad): for every pixel of ``camera``'s distorted image, where it lies in a
    pinhole image with the same K enlarged by ``pad`` pixels on every side (a barrel lens sees
    more than the pinhole image of its size)."""
    key = (camera.K.tobytes(), camera.dist.tobytes(), camera.distortion_model, camera.width, camera.height)
    maps = _MAP_CACHE.get(key)
    if maps is None:
        u, v = np.meshgrid(
            np.arange(camera.width, dtype=np.float64), np.arange(camera.height, dtype=np.float64)
        )
        uv = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
        K = np.asarray(camera.K, dtype=np.float64)
        criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-10)
        pinhole = cv2.undistortPoints(uv, K, np.asarray(camera.dist), R=None, P=K, criteria=criteria)
        pinhole = pinhole.reshape(camera.height, camera.width, 2)
        over = max(
            0.0,
            float(-pinhole[..., 0].min()),
            float(-pinhole[..., 1].min()),
            float(pinhole[..., 0].max() - (camera.width - 1)),
            float(pinhole[..., 1].max() - (camera.height - 1)),
        )
        pad = int(math.ceil(min(over, max(camera.width, camera.height)))) + 2
        maps = (
            np.ascontiguousarray(pinhole[..., 0] + pad, dtype=np.float32),
            np.ascontiguousarray(pinhole[..., 1] + pad, dtype=np.float32),
            pad,
        )
        if len(_MAP_CACHE) > 32:
            _MAP_CACHE.clear()
        _MAP_CACHE[key] = maps
    return maps


def render_board(
    camera: Camera,
    board: Board,
    R_board: np.ndarray,
    t_board: np.ndarray,
    *,
    rng: np.random.Generator | None = None,
    noise: float = 2.0,
    blur: float = 0.6,
    background: int = 140,
    supersample: int = 2,
    px_per_square: int = 48,
) -> np.ndarray:
    """The grayscale uint8 image ``camera`` takes of ``board`` at the world pose
    ``X_world = R_board @ X_board + t_board`` (world = the camera's world, its unit).

    Args:
        noise: standard deviation of the additive sensor noise (grey levels).
        blur: standard deviation (px) of the optical blur.
        background: grey level around the board.
    """
    R_bc = camera.R @ np.asarray(R_board, dtype=np.float64)
    t_bc = camera.R @ np.asarray(t_board, dtype=np.float64).reshape(3) + camera.t
    outline = board.outline @ R_bc.T + t_bc
    if np.any(outline[:, 2] <= 1e-9):
        raise ValueError("render_board: the board is (partly) behind the camera")
    distorted = camera.distortion_model != "none"
    map_x, map_y, pad = _lens_maps(camera) if distorted else (None, None, 0)
    width, height = camera.width + 2 * pad, camera.height + 2 * pad
    s = int(supersample)
    # The pinhole canvas: pad pixels more on every side; supersampled centres u_s = s u + (s - 1) / 2.
    S = np.array([[s, 0.0, s * pad + (s - 1) / 2], [0.0, s, s * pad + (s - 1) / 2], [0.0, 0.0, 1.0]])
    H_img = S @ camera.K @ np.column_stack([R_bc[:, 0], R_bc[:, 1], t_bc])
    texture, H_tex = board.texture(px_per_square)
    H = H_img @ np.linalg.inv(H_tex)
    big = cv2.warpPerspective(
        texture,
        H,
        (width * s, height * s),
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=int(background),
    )
    pinhole = cv2.resize(big, (width, height), interpolation=cv2.INTER_AREA) if s > 1 else big
    if distorted:
        pinhole = cv2.remap(
            pinhole,
            map_x,
            map_y,
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=int(background),
        )
    img = pinhole.astype(np.float32)
    if blur > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    if noise > 0:
        rng = np.random.default_rng() if rng is None else rng
        img = img + rng.normal(0.0, noise, img.shape).astype(np.float32)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def corners_in_view(camera: Camera, board: Board, R_board, t_board, margin_px: float = 10.0) -> np.ndarray:
    """(N,) whether each corner projects inside the image (with a margin) in front of the camera."""
    X = board.object_points() @ np.asarray(R_board).T + np.asarray(t_board).reshape(3)
    uv = camera.project(X)
    z = camera.depth(X)
    w, h = camera.width, camera.height
    return (
        (z > 0)
        & (uv[:, 0] > margin_px)
        & (uv[:, 0] < w - 1 - margin_px)
        & (uv[:, 1] > margin_px)
        & (uv[:, 1] < h - 1 - margin_px)
    )


def faces(camera: Camera, R_board, t_board, max_angle_deg: float = 70.0) -> bool:
    """Whether ``camera`` sees the board's printed face, at most ``max_angle_deg`` from its normal."""
    normal_out = -np.asarray(R_board)[:, 2]  # board z points into the board
    centre_to_cam = camera.center - np.asarray(t_board).reshape(3)
    cos = normal_out @ centre_to_cam / np.linalg.norm(centre_to_cam)
    return bool(cos > math.cos(math.radians(max_angle_deg)))


def intrinsic_board_poses(
    camera: Camera,
    board: Board,
    n: int,
    rng: np.random.Generator,
    *,
    fill: tuple[float, float] = (0.35, 0.6),
    max_tilt_deg: float = 50.0,
    margin_px: float = 12.0,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` world poses (R, t) of the board fully inside ``camera``'s image, centres spread over
    a grid that includes the image corners, each covering ``fill`` of the shorter image side."""
    w, h = camera.width, camera.height
    grid = [(x, y) for y in (0.2, 0.5, 0.8) for x in (0.2, 0.5, 0.8)]
    order = [0, 2, 6, 8, 4, 1, 3, 5, 7]
    bw, bh = board.extent
    centre_board = board.outline.mean(axis=0)
    poses = []
    attempts = 0
    while len(poses) < n:
        attempts += 1
        if attempts > 200 * n:
            raise RuntimeError(
                "intrinsic_board_poses: could not place the board; make it smaller or the lens wider"
            )
        gx, gy = grid[order[len(poses) % len(order)]]
        target = np.array([gx * (w - 1), gy * (h - 1)]) + rng.uniform(-0.08, 0.08, 2) * [w, h]
        share = rng.uniform(*fill)
        depth = camera.fx * max(bw, bh) / (share * min(w, h))
        ray = np.linalg.solve(camera.K, [target[0], target[1], 1.0])
        centre_cam = ray / ray[2] * depth
        tilt_axis = np.array([rng.normal(), rng.normal(), 0.0])
        R_cam = _rotation(tilt_axis, math.radians(rng.uniform(10.0, max_tilt_deg)))
        R_cam = R_cam @ _rotation([0, 0, 1], math.radians(rng.uniform(-20, 20)))
        t_cam = centre_cam - R_cam @ centre_board
        # Board -> world through the camera's pose.
        R_w = camera.R.T @ R_cam
        t_w = camera.R.T @ (t_cam - camera.t)
        if corners_in_view(camera, board, R_w, t_w, margin_px).all():
            outline = board.outline @ R_w.T + t_w
            uv = camera.project(outline)
            if np.all(camera.depth(outline) > 0) and np.all((uv > 0) & (uv < [w - 1, h - 1])):
                poses.append((R_w, t_w))
    return poses


def floor_board_poses(
    board: Board,
    n: int,
    rng: np.random.Generator,
    *,
    centre=(0.0, 0.0, 0.8),
    spread=(0.4, 0.4, 0.3),
    max_tilt_deg: float = 30.0,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` world poses of the board lying roughly face up (z-up world) near ``centre``: random
    turn about the vertical, tilted up to ``max_tilt_deg`` (metres by default)."""
    centre = np.asarray(centre, dtype=np.float64)
    middle = board.outline.mean(axis=0)
    poses = []
    face_up = np.diag([1.0, -1.0, -1.0])  # board z (into it) points down: the face looks up
    for _ in range(n):
        yaw = _rotation([0, 0, 1], rng.uniform(0, 2 * math.pi))
        axis = np.array([rng.normal(), rng.normal(), 0.0])
        tilt = _rotation(axis, math.radians(rng.uniform(0, max_tilt_deg)))
        R = tilt @ yaw @ face_up
        c = centre + rng.uniform(-1, 1, 3) * np.asarray(spread)
        poses.append((R, c - R @ middle))
    return poses


# --- simulated calibrations (tests, and the measurements of ``python -m lt_core.calibration.synthetic``) ---


def simulate_views(camera: Camera, board: Board, poses, rng, thorough: bool = True, **render_kwargs):
    """``CameraDetections`` of ``board`` rendered at ``poses`` in ``camera`` (None where it is not
    found, or where the pose is (None, None))."""
    from lt_core.calibration.sources import CameraDetections

    detections = []
    for R, t in poses:
        if R is None:
            detections.append(None)
            continue
        detections.append(board.detect(render_board(camera, board, R, t, rng=rng, **render_kwargs), thorough))
    labels = [f"{camera.name}_{k:03d}" for k in range(len(poses))]
    return CameraDetections(
        camera.name, (camera.width, camera.height), list(range(len(poses))), labels, detections
    )


def rig_views(
    cameras, board: Board, poses, rng, *, min_share: float = 0.3, max_angle_deg: float = 75.0, **kw
):
    """Per camera the detections of ``board`` at the world ``poses``: a camera renders a pose when
    it sees the printed face (within ``max_angle_deg``) and the whole board (checkerboard) or
    ``min_share`` of its corners (ChArUco)."""
    out = []
    for cam in cameras:
        visible = []
        for R, t in poses:
            inside = corners_in_view(cam, board, R, t)
            ok = faces(cam, R, t, max_angle_deg) and (
                inside.all() if board.kind == "checkerboard" else inside.mean() >= min_share
            )
            visible.append((R, t) if ok else (None, None))
        det = simulate_views(cam, board, visible, rng, thorough=False, **kw)
        det.labels = [f"frame{k:03d}" for k in range(len(poses))]
        out.append(det)
    return out


def person_rig(num_cameras: int, rng) -> list:
    """A room rig for the person method: ``num_cameras`` 1280x720 cameras (with lens distortion)
    3-4.5 m around the origin, 1.5-2.6 m high, looking at 1 m height; metres."""
    from lt_core.synth.rigs import random_rig

    rig = random_rig(
        num_cameras,
        rng,
        image_size=(1280, 720),
        center=(0, 0, 1000),
        distance_mm=(3000, 4500),
        height_mm=(1500, 2600),
        half_view_mm=(1300, 1800),
    )
    return [c.with_unit("m") for c in rig.cameras]


def person_observations(
    cameras,
    joints,
    rng,
    *,
    noise_px: float = 2.0,
    missed: float = 0.05,
    swapped: float = 0.01,
):
    """One person's 2D joints in every camera, as a 2D detector reads them.

    Args:
        cameras: (V,) the rig (with lens distortion); joints: (F, J, 3) world joints, the
            cameras' unit.
        noise_px: std of the Gaussian 2D noise per coordinate (pixels of the raw image).
        missed: share of readings lost (confidence 0); swapped: share of (camera, frame) whose left
            and right joints are exchanged (the detector's typical gross error).
    Returns:
        :class:`lt_core.calibration.person.PersonObservations` (pinhole pixels, confidences 0.6-1).
    """
    from lt_core.calibration.person import PersonObservations
    from lt_core.skeleton import MIRROR

    joints = np.asarray(joints, dtype=np.float64)
    F, J = joints.shape[:2]
    V = len(cameras)
    points = np.full((V, F, J, 2), np.nan)
    conf = np.zeros((V, F, J))
    for v, cam in enumerate(cameras):
        flat = joints.reshape(-1, 3)
        front = cam.depth(flat) > 0
        uv = np.full((len(flat), 2), np.nan)
        uv[front] = cam.project(flat[front])
        uv = uv.reshape(F, J, 2) + rng.normal(0.0, noise_px, (F, J, 2))
        swap = rng.random(F) < swapped
        uv[swap] = uv[swap][:, list(MIRROR)]
        inside = (uv[..., 0] >= 0) & (uv[..., 0] < cam.width) & (uv[..., 1] >= 0) & (uv[..., 1] < cam.height)
        keep = inside & (rng.random((F, J)) >= missed)
        pinhole = np.full((F * J, 2), np.nan)
        pinhole[keep.reshape(-1)] = cam.undistort_points(uv.reshape(-1, 2)[keep.reshape(-1)])
        points[v] = pinhole.reshape(F, J, 2)
        conf[v] = np.where(keep, rng.uniform(0.6, 1.0, (F, J)), 0.0)
    return PersonObservations(
        cameras=list(cameras),
        points=points,
        confidences=conf,
        frame_labels=[f"frame{f:04d}" for f in range(F)],
    )


def _measure(argv=None) -> None:
    """Print the synthetic recoveries (intrinsics per lens; rigs of 3-8 cameras) as tables."""
    import argparse
    import time

    from lt_core.calibration.extrinsics import calibrate_board_extrinsics
    from lt_core.calibration.intrinsics import calibrate_intrinsics
    from lt_core.synth.rigs import random_lens, random_rig

    p = argparse.ArgumentParser(prog="python -m lt_core.calibration.synthetic")
    p.add_argument("--lenses", type=int, default=6)
    p.add_argument("--views", type=int, default=15)
    p.add_argument("--rigs", default="3,4,6,8")
    p.add_argument("--frames", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--tables", default="intrinsics,board,person", help="which tables (default all three)")
    p.add_argument(
        "--renders",
        nargs="*",
        default=[],
        help="lt-synth folders of ONE person each (e.g. an --alone-of output): the person method's "
        "whole path on their images, against their rigs",
    )
    p.add_argument("--stature", type=float, help="with --renders: lt-calibrate --stature")
    args = p.parse_args(argv)
    if args.renders:
        _measure_renders([Path(d) for d in args.renders], args.stature)
        return
    tables = set(args.tables.split(","))
    if "person" in tables:
        _measure_person([int(v) for v in args.rigs.split(",")], args.seed)
    if not tables & {"intrinsics", "board"}:
        return
    checker = Board("checkerboard", 9, 6, 0.03)
    charuco = Board("charuco", 8, 6, 0.03, 0.0225, "DICT_4X4_50")
    print("| lens | size | fx | board | views | fx err % | fy err % | cx err px | cy err px | RMS px |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for k in range(args.lenses):
        rng = np.random.default_rng(args.seed + k)
        cam = random_lens(rng, (800, 600), name=f"lens{k}").replace(unit="m")
        for board in (checker, charuco):
            det = simulate_views(cam, board, intrinsic_board_poses(cam, board, args.views, rng), rng)
            res = calibrate_intrinsics(det, board)
            c = res.camera
            print(
                f"| {k} | 800x600 | {cam.fx:.0f} | {board.kind} | {len(res.views)} | "
                f"{100 * (c.fx / cam.fx - 1):+.3f} | {100 * (c.fy / cam.fy - 1):+.3f} | "
                f"{c.cx - cam.cx:+.2f} | {c.cy - cam.cy:+.2f} | {res.rms_px:.3f} |"
            )
    print()
    print(
        "| cameras | seed | board | intrinsics | max rot err deg | max centre err mm | max rel rot deg "
        "| max rel centre mm | RMS px | s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    rig_board = {
        "checkerboard": Board("checkerboard", 9, 6, 0.08),
        "charuco": Board("charuco", 7, 5, 0.12, 0.09, "DICT_4X4_50"),
    }
    for n in [int(v) for v in args.rigs.split(",")]:
        rng = np.random.default_rng(args.seed + 100 + n)
        rig = random_rig(
            n,
            rng,
            image_size=(1024, 768),
            center=(0, 0, 800),
            distance_mm=(1800, 2800),
            height_mm=(1600, 2400),
            half_view_mm=(900, 1300),
        )
        cams = [c.with_unit("m") for c in rig.cameras]
        estimated = []
        for cam in cams:
            det = simulate_views(cam, checker, intrinsic_board_poses(cam, checker, args.views, rng), rng)
            estimated.append(calibrate_intrinsics(det, checker).camera)
        for kind, board in rig_board.items():
            poses = floor_board_poses(board, args.frames, rng, centre=(0, 0, 0.8), spread=(0.5, 0.5, 0.3))
            dets = rig_views(cams, board, poses, rng)
            for label, intr in (("true", cams), ("calibrated", estimated), ("from these frames", None)):
                t0 = time.time()
                try:
                    res = calibrate_board_extrinsics(dets, board, intr)
                except Exception as exc:  # a measurement table: report and go on
                    print(f"| {n} | {args.seed} | {kind} | {label} | failed: {exc} |")
                    continue
                errs = rig_errors(cams, res, poses)
                print(
                    f"| {n} | {args.seed} | {kind} | {label} | {errs['rot_deg']:.4f} | "
                    f"{errs['centre_mm']:.2f} | {errs['rel_rot_deg']:.4f} | {errs['rel_centre_mm']:.2f} | "
                    f"{res.rms_px:.3f} | {time.time() - t0:.1f} |"
                )


def _measure_person(rigs: list[int], seed: int) -> None:
    """The person method on rigs of ``rigs`` cameras filming the held-out CMU motion (01_03, a
    playground climb, 10 Hz, 37 s): 2D noise 2 and 5 px, 5 % of the readings missed, 1 % of the
    views mirrored; with the stature given and with the default adult's."""
    import time

    from lt_core.calibration.person import REFERENCE_STATURE_M, calibrate_person_extrinsics
    from lt_core.calibration.rig import relative_rotation_errors, rig_similarity, transform_rig
    from lt_core.datasets.mocap import load_cmu_motion

    joints = load_cmu_motion("01_03", rate_hz=10, unit="m").joints.copy()
    joints[..., :2] -= joints[:, 6, :2].mean(axis=0)
    print(
        "| cameras | seed | 2D noise px | stature | rel rot median / max deg | scale err % | centres mm "
        "(max) | up err deg | floor err mm | RMS px | s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for n in rigs:
        for noise in (2.0, 5.0):
            rng = np.random.default_rng(seed + 200 + n)
            cams = person_rig(n, rng)
            obs = person_observations(cams, joints, rng, noise_px=noise)
            for stature in (REFERENCE_STATURE_M, None):
                t0 = time.time()
                res = calibrate_person_extrinsics(obs, stature_m=stature)
                rel = list(relative_rotation_errors(res.cameras, cams).values())
                s, R, t = rig_similarity(res.cameras, cams)
                aligned = transform_rig(res.cameras, s, R, t)
                centres = max(1000 * np.linalg.norm(a.center - c.center) for a, c in zip(aligned, cams))
                up = np.degrees(np.arccos(np.clip((R @ [0.0, 0.0, 1.0])[2], -1.0, 1.0)))
                print(
                    f"| {n} | {seed} | {noise:g} | {'given' if stature else 'default 1.70'} | "
                    f"{np.median(rel):.3f} / {max(rel):.3f} | {100 * (1 / s - 1):+.2f} | {centres:.0f} | "
                    f"{up:.2f} | {1000 * t[2]:+.0f} | {res.rms_px:.2f} | {time.time() - t0:.1f} |"
                )
    print()


def _measure_renders(folders, stature: float | None) -> None:
    """``lt-calibrate extrinsics --method person`` on every sequence of rendered one-person
    folders (its 2D stage on the rendered images), against each sequence's true rig."""
    import json
    import tempfile

    from lt_core.calibration.rig import relative_rotation_errors, rig_similarity, transform_rig
    from lt_core.camera import load_rig, save_toml_rig
    from lt_core.datasets import h36m_format as fmt
    from lt_core.tools.calibrate import main as calibrate
    from lt_core.tools.evaluate_people import sequence_cameras

    print(
        "| renders | sequence | frames | verdict | rel rot median / max deg | scale err % | centres mm "
        "(max) |"
    )
    print("|---|---|---|---|---|---|---|")
    for data in folders:
        labels = fmt.load_labels(data / fmt.LABELS_FILENAME)
        table, action = labels["table"], labels["action_names"][0]
        for subject in labels["subject_names"]:
            rows = np.flatnonzero(table["subject_idx"] == labels["subject_names"].index(subject))
            cams = sequence_cameras(data, labels, subject, int(table["frame_idx"][rows].min()))
            cams = [c.with_unit("m") for c in cams]
            with tempfile.TemporaryDirectory() as tmp:
                save_toml_rig(cams, Path(tmp) / "intrinsics.toml")
                argv = [
                    "extrinsics",
                    "--method",
                    "person",
                    "--intrinsics",
                    str(Path(tmp) / "intrinsics.toml"),
                ]
                argv += ["--quiet", "--no-plot", "--out", str(Path(tmp) / "rig")]
                argv += [] if stature is None else ["--stature", str(stature)]
                argv += [f"{c.name}={data / subject / action / 'imageSequence' / c.name}" for c in cams]
                status = calibrate(argv)
                if status == 2:
                    print(f"| {data.name} | {subject} | {len(rows)} | refused (see above) | | | |")
                    continue
                report = json.loads((Path(tmp) / "rig" / "extrinsics_report.json").read_text())
                halves = report["stability_deg"]
                verdict = report["verdict"] + ("" if halves is None else f" (halves {halves:.1f} deg apart)")
                by_name = {c.name: c for c in load_rig(Path(tmp) / "rig" / "rig.toml", unit="m")}
            mine = [by_name[c.name] for c in cams]
            rel = list(relative_rotation_errors(mine, cams).values())
            s, R, t = rig_similarity(mine, cams)
            centres = [
                1000 * np.linalg.norm(a.center - c.center) for a, c in zip(transform_rig(mine, s, R, t), cams)
            ]
            print(
                f"| {data.name} | {subject} | {len(rows)} | {verdict} | "
                f"{np.median(rel):.2f} / {max(rel):.2f} | "
                f"{100 * (1 / s - 1):+.2f} | {np.median(centres):.0f} ({max(centres):.0f}) |",
                flush=True,
            )


def rig_errors(true_cameras, result, poses) -> dict:
    """Largest errors of a calibrated rig against the truth, in the world of the origin frame's
    board (absolute) and relative to the first camera (the rig's shape): degrees and mm."""
    from lt_core.calibration.rig import rotation_angle_deg

    f0 = int(result.origin.removeprefix("frame"))
    R_b, t_b = poses[f0]
    rot, centre, rel_rot, rel_centre = [], [], [], []
    scale = 1000.0 if result.unit == "m" else 1.0
    for ct, ce in zip(true_cameras, result.cameras):
        R_t = ct.R @ R_b
        t_t = ct.R @ t_b + ct.t
        rot.append(rotation_angle_deg(R_t, ce.R))
        centre.append(scale * np.linalg.norm(-R_t.T @ t_t - ce.center))
    c0t, c0e = true_cameras[0], result.cameras[0]
    for ct, ce in zip(true_cameras[1:], result.cameras[1:]):
        Rt, Re = ct.R @ c0t.R.T, ce.R @ c0e.R.T
        rel_rot.append(rotation_angle_deg(Rt, Re))
        # The centre in the first camera's frame.
        pt = c0t.R @ ct.center + c0t.t
        pe = c0e.R @ ce.center + c0e.t
        rel_centre.append(scale * np.linalg.norm(pt - pe))
    return {
        "rot_deg": max(rot),
        "centre_mm": max(centre),
        "rel_rot_deg": max(rel_rot),
        "rel_centre_mm": max(rel_centre),
    }


if __name__ == "__main__":
    _measure()
