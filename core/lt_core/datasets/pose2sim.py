"""Pose2Sim's demonstration data (vendored) and OpenPose BODY_25B detections.

The data (``lt_core/data/pose2sim_demo/``, BSD 3-Clause, David Pagnon et al., see its
``SOURCE.md`` and ``LICENSE-pose2sim.txt``): four calibrated portrait cameras (1088x1920), a
100-frame balancing trial and an 11-frame static trial (60 fps), the Qualisys calibration and
its Pose2Sim TOML conversion, and OpenPose BODY_25B 2D detections (one JSON per frame and
camera, all people in view). ``demo_trial(name)`` gives the paths.

OpenPose JSON: ``{"people": [{"pose_keypoints_2d": [x0, y0, c0, x1, y1, c1, ...]}, ...]}``,
pixels of the image OpenPose saw, ``c`` in [0, 1]; an undetected keypoint is ``0, 0, 0``.
``load_openpose_json`` returns all people as (P, K, 3); ``openpose_to_h36m`` maps BODY_25B to the
project's 17 Human3.6M joints.

BODY_25B keypoints (OpenPose's experimental BODY_25B model, openpose_train
``experimental_models/README.md``; COCO's 17 keypoints first, then upper neck, head top and
the feet). The indices are the ones Pose2Sim's ``skeletons.py`` gives its BODY_25B nodes
(Nose 0, LEye 1, REye 2, LEar 3, REar 4, ..., "Neck" 17, "Head" 18 (renamed HeadTop in later
versions), toes and heels 19-24), and the vendored detections agree: in every frame of the
subject keypoint 18 lies above the eyes and the nose, 17 between the nose and the shoulder
midpoint (tests/core/test_pose2sim.py checks it).
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import json
import os
import re
from pathlib import Path

import numpy as np

from lt_core.skeleton import JOINT_NAMES

BODY_25B_NAMES: tuple[str, ...] = (
    "nose",  # 0
    "left_eye",  # 1
    "right_eye",  # 2
    "left_ear",  # 3
    "right_ear",  # 4
    "left_shoulder",  # 5
    "right_shoulder",  # 6
    "left_elbow",  # 7
    "right_elbow",  # 8
    "left_wrist",  # 9
    "right_wrist",  # 10
    "left_hip",  # 11
    "right_hip",  # 12
    "left_knee",  # 13
    "right_knee",  # 14
    "left_ankle",  # 15
    "right_ankle",  # 16
    "upper_neck",  # 17
    "head_top",  # 18
    "left_big_toe",  # 19
    "left_small_toe",  # 20
    "left_heel",  # 21
    "right_big_toe",  # 22
    "right_small_toe",  # 23
    "right_heel",  # 24
)
NUM_BODY_25B = len(BODY_25B_NAMES)

# Each Human3.6M joint as the mean of BODY_25B keypoints (in JOINT_NAMES order). Derived joints:
# pelvis = hip midpoint; thorax = shoulder midpoint (Human3.6M's thorax sits between the
# shoulders, below the neck); spine = midpoint of pelvis and thorax (Human3.6M's spine joint is
# about halfway up the trunk); head_top = BODY_25B's head top; nose = BODY_25B's nose
# (Human3.6M's "nose" joint is a head-centre marker in front of the face: the nearest keypoint).
BODY_25B_TO_H36M: dict[str, tuple[str, ...]] = {
    "right_ankle": ("right_ankle",),
    "right_knee": ("right_knee",),
    "right_hip": ("right_hip",),
    "left_hip": ("left_hip",),
    "left_knee": ("left_knee",),
    "left_ankle": ("left_ankle",),
    "pelvis": ("left_hip", "right_hip"),
    "spine": ("left_hip", "right_hip", "left_shoulder", "right_shoulder"),
    "thorax": ("left_shoulder", "right_shoulder"),
    "head_top": ("head_top",),
    "right_wrist": ("right_wrist",),
    "right_elbow": ("right_elbow",),
    "right_shoulder": ("right_shoulder",),
    "left_shoulder": ("left_shoulder",),
    "left_elbow": ("left_elbow",),
    "left_wrist": ("left_wrist",),
    "nose": ("nose",),
}

TRIALS = ("balancing", "static")
DEMO_FPS = 60.0
_DATA_DIR = "pose2sim_demo"


class OpenPoseFormatError(ValueError):
    """An OpenPose JSON file is missing, unreadable or not in the OpenPose layout."""


def mapping_matrix(source_names, mapping: dict[str, tuple[str, ...]], target_names=JOINT_NAMES) -> np.ndarray:
    """(T, S) averaging matrix: target joint t = mean of the sources ``mapping[target_names[t]]``.

    Raises ``KeyError`` naming a target without a mapping or a source name not in ``source_names``.
    """
    source_names = list(source_names)
    out = np.zeros((len(target_names), len(source_names)))
    for t, name in enumerate(target_names):
        if name not in mapping:
            raise KeyError(f"no mapping for joint {name!r}")
        sources = mapping[name]
        for s in sources:
            if s not in source_names:
                raise KeyError(f"joint {name!r} maps from {s!r}, which is not a source name {source_names}")
            out[t, source_names.index(s)] = 1.0 / len(sources)
    return out


_BODY_25B_MATRIX = mapping_matrix(BODY_25B_NAMES, BODY_25B_TO_H36M)


def map_keypoints(points, confidences, matrix) -> tuple[np.ndarray, np.ndarray]:
    """Apply a (T, S) mapping matrix to keypoints.

    Args:
        points: (..., S, D) coordinates; NaN where missing.
        confidences: (..., S) confidences (0 where missing).
        matrix: (T, S) from ``mapping_matrix``.

    Returns:
        points (..., T, D), NaN unless every source of a target is present; confidences (..., T),
        the minimum over the sources (a derived joint is as reliable as its weakest source).
    """
    points = np.asarray(points, dtype=np.float64)
    conf = np.asarray(confidences, dtype=np.float64)
    uses = matrix > 0
    missing = ~np.isfinite(points).all(-1) | ~(conf > 0)  # (..., S)
    # A NaN source times a zero weight is still NaN: zero the missing ones, then mark targets.
    filled = np.where(missing[..., None], 0.0, points)
    out = np.einsum("ts,...sd->...td", matrix, filled)
    target_missing = (missing[..., None, :] & uses).any(-1)  # (..., T)
    out[target_missing] = np.nan
    out_conf = np.where(uses, np.where(missing, 0.0, conf)[..., None, :], np.inf).min(-1)
    return out, np.where(target_missing, 0.0, out_conf)


def openpose_to_h36m(keypoints) -> tuple[np.ndarray, np.ndarray]:
    """BODY_25B (..., 25, 3) x / y / confidence -> (..., 17, 2) pixels (NaN where a source is
    undetected) and (..., 17) confidences, in ``lt_core.skeleton.JOINT_NAMES`` order."""
    kp = np.asarray(keypoints, dtype=np.float64)
    if kp.shape[-2:] != (NUM_BODY_25B, 3):
        raise ValueError(f"keypoints must have shape (..., {NUM_BODY_25B}, 3), got {kp.shape}")
    xy = np.where((kp[..., 2:] > 0), kp[..., :2], np.nan)
    return map_keypoints(xy, kp[..., 2], _BODY_25B_MATRIX)


def load_openpose_json(path, num_keypoints: int = NUM_BODY_25B) -> np.ndarray:
    """All people of one OpenPose JSON file: (P, K, 3) float64 x, y, confidence (P may be 0).

    Undetected keypoints are (0, 0, 0) as OpenPose writes them. Raises ``OpenPoseFormatError``.
    """
    path = Path(os.fspath(path))
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise OpenPoseFormatError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise OpenPoseFormatError(f"{path}: cannot read: {exc}") from None
    except json.JSONDecodeError as exc:
        raise OpenPoseFormatError(f"{path}: bad JSON syntax: {exc}") from None
    people = data.get("people") if isinstance(data, dict) else None
    if not isinstance(people, list):
        raise OpenPoseFormatError(f"{path}: expected an object with a 'people' list")
    out = np.zeros((len(people), num_keypoints, 3))
    for p, person in enumerate(people):
        flat = person.get("pose_keypoints_2d") if isinstance(person, dict) else None
        try:
            arr = np.asarray(flat, dtype=np.float64)
        except (TypeError, ValueError):
            raise OpenPoseFormatError(
                f"{path}: people[{p}].pose_keypoints_2d is not a list of numbers"
            ) from None
        if arr.shape != (num_keypoints * 3,):
            raise OpenPoseFormatError(
                f"{path}: people[{p}].pose_keypoints_2d has {arr.size} numbers, expected "
                f"{num_keypoints} x 3 (BODY_25B: {NUM_BODY_25B} keypoints)"
            )
        out[p] = arr.reshape(num_keypoints, 3)
    return out


def _frame_number(path: Path) -> int:
    numbers = re.findall(r"\d+", path.stem)
    if not numbers:
        raise OpenPoseFormatError(f"{path}: no frame number in the file name")
    return int(numbers[-1])


def load_openpose_folder(folder, num_keypoints: int = NUM_BODY_25B) -> list[np.ndarray]:
    """One camera's detections: the JSON files of ``folder`` sorted by the last number in their
    names (OpenPose's frame counter), each (P_f, K, 3)."""
    folder = Path(os.fspath(folder))
    if not folder.is_dir():
        raise OpenPoseFormatError(f"{folder}: not a folder of OpenPose JSON files")
    files = sorted(folder.glob("*.json"), key=_frame_number)
    if not files:
        raise OpenPoseFormatError(f"{folder}: no .json files")
    return [load_openpose_json(f, num_keypoints) for f in files]


@dataclasses.dataclass(frozen=True)
class DemoTrial:
    """Paths of one vendored Pose2Sim trial. Dicts are keyed by the calibration's camera names
    (``cam_01`` ... ``cam_04``), in camera order."""

    name: str
    root: Path
    videos: dict[str, Path]
    openpose: dict[str, Path]
    calibration_qca: Path
    calibration_toml: Path
    fps: float = DEMO_FPS

    @property
    def camera_names(self) -> tuple[str, ...]:
        return tuple(self.videos)


def demo_root() -> Path:
    """The vendored data folder (``lt_core/data/pose2sim_demo``)."""
    root = Path(os.fspath(importlib.resources.files("lt_core") / "data" / _DATA_DIR))
    if not root.is_dir():
        raise FileNotFoundError(
            f"{root}: the Pose2Sim demo data is missing (is lt_core installed with its data?)"
        )
    return root


def demo_trial(name: str) -> DemoTrial:
    """Paths of the vendored trial ``"balancing"`` (100 frames) or ``"static"`` (11 frames)."""
    if name not in TRIALS:
        raise ValueError(f"unknown trial {name!r}; the demo has {TRIALS}")
    root = demo_root()
    videos, openpose = {}, {}
    for video in sorted((root / name / "videos").glob("cam*.mp4")):
        number = re.findall(r"\d+", video.stem)[-1]
        cam = f"cam_{number}"
        videos[cam] = video
        openpose[cam] = root / name / "openpose" / f"{video.stem}_json"
    return DemoTrial(
        name=name,
        root=root / name,
        videos=videos,
        openpose=openpose,
        calibration_qca=root / "calibration" / "Calib.qca.txt",
        calibration_toml=root / "calibration" / "Calib_pose2sim.toml",
    )
