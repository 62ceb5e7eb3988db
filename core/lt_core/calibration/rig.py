"""The result of an extrinsic calibration, whatever its method: the rig and how well it fits.

``RigCalibration`` is what ``lt-calibrate extrinsics`` writes (the TOML rig, the ROS YAML per
camera, ``report.json``, the picture): the cameras in the world frame, a ``CameraReport`` per
camera (reprojection RMS in px and mrad, how much data it rests on, its verdict) and what the
world frame is. The board method fills ``board_poses``; the person method
(:mod:`lt_core.calibration.person`) leaves them empty and gives ``points_world`` (the joints it
triangulated), ``path_world`` (the person's pelvis per frame) and ``stature_m`` instead, and the
rest is shared.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import cv2
import numpy as np

from lt_core.calibration.boards import Board
from lt_core.calibration.checks import Verdict, worst
from lt_core.camera import Camera


def stable_rotation(R) -> np.ndarray:
    """``R`` orthonormalised and moved (by round-off only) towards a fixed point of Rodrigues there
    and back, the way a TOML rig stores it: most rotations then read back bit for bit, the others
    within 1e-14 (the round trip has 2-cycles, not always a fixed point)."""
    u, _, vt = np.linalg.svd(np.asarray(R, dtype=np.float64))
    R = u @ vt
    for _ in range(10):
        again = cv2.Rodrigues(cv2.Rodrigues(R)[0])[0]
        if np.array_equal(again, R):
            break
        R = again
    return R


def rotation_angle_deg(R_a, R_b) -> float:
    """The angle (degrees) of the rotation taking ``R_a`` to ``R_b``."""
    c = (np.trace(np.asarray(R_a).T @ np.asarray(R_b)) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def relative_rotation_errors(cameras: Sequence[Camera], reference: Sequence[Camera]) -> dict[str, float]:
    """Per camera pair, the angle (degrees) between the relative rotations of the two rigs."""
    out = {}
    for a in range(len(cameras)):
        for b in range(a + 1, len(cameras)):
            mine = cameras[b].R @ cameras[a].R.T
            theirs = reference[b].R @ reference[a].R.T
            out[f"{cameras[a].name}-{cameras[b].name}"] = rotation_angle_deg(mine, theirs)
    return out


def rig_similarity(cameras, reference) -> tuple[float, np.ndarray, np.ndarray]:
    """The similarity ``X_ref = s R X + t`` that best lays the rig ``cameras`` onto ``reference``
    (the same cameras, same order): fitted to the camera centres (Umeyama), and, for a rig of
    two cameras (or all in a line), also to a point a rig-size ahead of each along its optical
    axis, which the centres alone leave undetermined.

    Returns:
        (s, R (3, 3), t (3,)).
    """
    from lt_core.metrics import fit_similarity

    centres = np.stack([c.center for c in cameras])
    given = np.stack([c.center for c in reference])
    spread = np.linalg.svd(given - given.mean(axis=0), compute_uv=False)
    if len(cameras) < 3 or spread[1] < 1e-3 * spread[0]:
        # A rig-size ahead, in each rig's own scale (the point pairs then correspond).
        ahead = float(np.ptp(centres, axis=0).max()) or 1.0
        size = float(np.ptp(given, axis=0).max()) or 1.0
        centres = np.concatenate([centres, centres + ahead * np.stack([c.R[2] for c in cameras])])
        given = np.concatenate([given, given + size * np.stack([c.R[2] for c in reference])])
    s, R, t, ok = fit_similarity(centres[None], given[None], np.ones((1, len(centres)), dtype=bool))
    if not ok[0]:
        raise ValueError("the rigs cannot be aligned (all cameras at one point)")
    return float(s[0]), R[0], t[0]


def transform_rig(cameras, s: float, R: np.ndarray, t: np.ndarray) -> list[Camera]:
    """The rig moved by the similarity ``X' = s R X + t`` (the cameras' images unchanged)."""
    out = []
    for cam in cameras:
        R_new = stable_rotation(cam.R @ R.T)
        out.append(cam.replace(R=R_new, t=s * cam.t - R_new @ t))
    return out


@dataclasses.dataclass
class CameraReport:
    """How well one camera of the rig fits its observations.

    Attributes:
        name: the camera.
        rms_px, rms_mrad: RMS reprojection error over all the points it saw.
        frames: frames (board poses, or people's frames) it contributed.
        points: 2D points those frames held.
        dropped: frames dropped as outliers for this camera.
        verdict: see ``lt_core.calibration.checks``.
    """

    name: str
    rms_px: float
    rms_mrad: float
    frames: int
    points: int
    dropped: list[str] = dataclasses.field(default_factory=list)
    verdict: Verdict = dataclasses.field(default_factory=Verdict)

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "rms_px": self.rms_px,
            "rms_mrad": self.rms_mrad,
            "frames": self.frames,
            "points": self.points,
            "dropped": list(self.dropped),
            "verdict": self.verdict.to_dict(),
        }


@dataclasses.dataclass
class BoardPose:
    """The board in one frame: board -> world, ``X_world = R @ X_board + t``."""

    label: str
    frame: int
    R: np.ndarray
    t: np.ndarray
    cameras: int  # how many cameras saw it


@dataclasses.dataclass
class RigCalibration:
    """An extrinsic calibration (see the module docstring).

    Attributes:
        method: "board" or "person".
        cameras: the calibrated cameras, world-to-camera poses, in ``unit``.
        reports: one per camera, same order.
        world: what the world frame is, in words.
        board: the board used (None without one).
        board_poses: the board in every frame used (world frame).
        origin: the label of the frame whose board defines the world (None without one).
        points_world: (N, 3) world points a board-free method used, or None.
        path_world: (F, 3) the person's pelvis per frame (NaN where unknown), or None.
        stature_m: the stature the person method's scale rests on (None: scale not from a person).
        stability_deg: the person method's split-half check (``lt_core.calibration.person``).
        intrinsics_source: where the intrinsics came from (a file, or "estimated jointly").
        rms_px: RMS over every camera's points.
        dropped: frames dropped for every camera (e.g. the board's pose could not be resolved).
        verdict: the worst camera verdict, and the rig-wide checks.
    """

    method: str
    cameras: list[Camera]
    reports: list[CameraReport]
    world: str
    board: Board | None = None
    board_poses: list[BoardPose] = dataclasses.field(default_factory=list)
    origin: str | None = None
    points_world: np.ndarray | None = None
    path_world: np.ndarray | None = None
    stature_m: float | None = None
    stability_deg: float | None = None
    intrinsics_source: str = ""
    rms_px: float = float("nan")
    verdict: Verdict = dataclasses.field(default_factory=Verdict)

    @property
    def unit(self) -> str:
        return self.cameras[0].unit

    def overall_verdict(self) -> str:
        return worst([self.verdict.level] + [r.verdict.level for r in self.reports])

    def to_dict(self) -> dict:
        return {
            "method": self.method,
            "unit": self.unit,
            "world": self.world,
            "intrinsics": self.intrinsics_source,
            "board": None if self.board is None else self.board.describe(),
            "origin_frame": self.origin,
            "stature_m": self.stature_m,
            "stability_deg": self.stability_deg,
            "rms_px": self.rms_px,
            "verdict": self.overall_verdict(),
            "rig_checks": self.verdict.to_dict(),
            "cameras": [
                {
                    **report.to_dict(),
                    "fx": cam.fx,
                    "fy": cam.fy,
                    "cx": cam.cx,
                    "cy": cam.cy,
                    "dist": cam.dist.tolist(),
                    "center": cam.center.tolist(),
                }
                for cam, report in zip(self.cameras, self.reports)
            ],
            "board_poses": [
                {
                    "label": p.label,
                    "frame": p.frame,
                    "cameras": p.cameras,
                    "R": p.R.tolist(),
                    "t": p.t.tolist(),
                }
                for p in self.board_poses
            ],
        }
