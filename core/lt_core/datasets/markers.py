"""Reference 3D joint tracks: TRC marker files (OpenSim / Pose2Sim) and the project's npz files.

TRC (tab-separated text, as OpenSim and Pose2Sim write it)::

    PathFileType  4  (X/Y/Z)  <file name>
    DataRate  CameraRate  NumFrames  NumMarkers  Units  OrigDataRate  OrigDataStartFrame  OrigNumFrames
    60.0      60.0        100        17          m      60.0          1                   100
    Frame#  Time  <marker 1>  <tab>  <tab>  <marker 2> ...
                  X1  Y1  Z1  X2  Y2  Z2 ...
    <blank line>
    1  0.0  x  y  z ...

Units "mm" or "m" (also "cm"), read from the header. A missing marker is an empty cell (or
"nan"); it reads as NaN and is written as empty cells.

npz (``save_reference_npz``): ``points`` (F, J, 3) in ``unit``, ``joint_names`` (J,), ``unit``,
``fps``, ``frames`` (F,) and any extra per-frame arrays (reprojection errors, chosen people).

``to_h36m(names, points, mapping)`` maps named markers to the 17 Human3.6M joints
(``lt_core.skeleton.JOINT_NAMES``); ``POSE2SIM_TO_H36M`` is the mapping of Pose2Sim's BODY_25B
marker names (RHip, LShoulder, Head, ...), identity names are accepted as they are.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from lt_core.datasets.pose2sim import map_keypoints, mapping_matrix
from lt_core.skeleton import JOINT_NAMES

_TRC_UNITS = {"mm": 1.0, "cm": 10.0, "m": 1000.0}

# Pose2Sim's TRC marker names of BODY_25B -> the 17 Human3.6M joints (derived joints as in
# lt_core.datasets.pose2sim.BODY_25B_TO_H36M). Pose2Sim calls the head top "Head" (newer
# versions also "HeadTop") and the upper neck "Neck".
POSE2SIM_TO_H36M: dict[str, tuple[str, ...]] = {
    "right_ankle": ("RAnkle",),
    "right_knee": ("RKnee",),
    "right_hip": ("RHip",),
    "left_hip": ("LHip",),
    "left_knee": ("LKnee",),
    "left_ankle": ("LAnkle",),
    "pelvis": ("LHip", "RHip"),
    "spine": ("LHip", "RHip", "LShoulder", "RShoulder"),
    "thorax": ("LShoulder", "RShoulder"),
    "head_top": ("Head",),
    "right_wrist": ("RWrist",),
    "right_elbow": ("RElbow",),
    "right_shoulder": ("RShoulder",),
    "left_shoulder": ("LShoulder",),
    "left_elbow": ("LElbow",),
    "left_wrist": ("LWrist",),
    "nose": ("Nose",),
}


class MarkerFileError(ValueError):
    """A TRC or npz reference file is missing, unreadable or malformed."""


@dataclasses.dataclass
class MarkerTrack:
    """Named 3D markers over frames: ``points`` (F, M, 3) in ``unit``, NaN where missing."""

    names: tuple[str, ...]
    points: np.ndarray
    unit: str
    fps: float
    frames: np.ndarray  # (F,) frame numbers as in the file
    times: np.ndarray  # (F,) seconds

    def in_unit(self, unit: str) -> np.ndarray:
        """``points`` converted to "mm", "cm" or "m"."""
        if unit not in _TRC_UNITS:
            raise ValueError(f"unit must be one of {tuple(_TRC_UNITS)}, got {unit!r}")
        return self.points * (_TRC_UNITS[self.unit] / _TRC_UNITS[unit])


def _fmt(x: float) -> str:
    return "" if not np.isfinite(x) else f"{x:.6f}"


def save_trc(
    path,
    points,
    names: Sequence[str] = JOINT_NAMES,
    *,
    fps: float,
    unit: str = "m",
    frames=None,
    overwrite: bool = False,
) -> None:
    """Write (F, M, 3) ``points`` (in ``unit``) as a TRC file that OpenSim and ``load_trc`` read."""
    path = Path(os.fspath(path))
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; pass overwrite=True to replace it")
    points = np.asarray(points, dtype=np.float64)
    names = [str(n) for n in names]
    if points.ndim != 3 or points.shape[1:] != (len(names), 3):
        raise ValueError(f"points must have shape (F, {len(names)}, 3), got {points.shape}")
    if unit not in _TRC_UNITS:
        raise ValueError(f"unit must be one of {tuple(_TRC_UNITS)}, got {unit!r}")
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    num_frames = len(points)
    frames = np.arange(1, num_frames + 1) if frames is None else np.asarray(frames, dtype=np.int64)
    lines = [
        f"PathFileType\t4\t(X/Y/Z)\t{path.name}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
        f"{fps:g}\t{fps:g}\t{num_frames}\t{len(names)}\t{unit}\t{fps:g}\t"
        f"{int(frames[0]) if num_frames else 1}\t{num_frames}",
        "Frame#\tTime\t" + "\t".join(f"{n}\t\t" for n in names).rstrip("\t"),
        "\t\t" + "\t".join(f"X{i}\tY{i}\tZ{i}" for i in range(1, len(names) + 1)),
        "",
    ]
    for f in range(num_frames):
        cells = [str(int(frames[f])), f"{(frames[f] - frames[0]) / fps:.6f}"]
        cells += [_fmt(v) for v in points[f].reshape(-1)]
        lines.append("\t".join(cells))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def load_trc(path) -> MarkerTrack:
    """Read a TRC file: marker names, (F, M, 3) points in the file's unit, frame rate, frames."""
    path = Path(os.fspath(path))
    try:
        lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    except FileNotFoundError:
        raise MarkerFileError(f"{path}: file not found") from None
    except OSError as exc:
        raise MarkerFileError(f"{path}: cannot read: {exc}") from None
    if len(lines) < 5 or not lines[0].startswith("PathFileType"):
        raise MarkerFileError(f"{path}: not a TRC file (expected a 'PathFileType' header line)")
    keys = lines[1].split("\t")
    values = lines[2].split("\t")
    header = dict(zip((k.strip() for k in keys), (v.strip() for v in values), strict=False))
    for key in ("DataRate", "NumMarkers", "Units"):
        if key not in header:
            raise MarkerFileError(f"{path}: header has no {key!r} (line 2: {lines[1]!r})")
    unit = header["Units"].lower()
    if unit not in _TRC_UNITS:
        raise MarkerFileError(f"{path}: Units must be one of {tuple(_TRC_UNITS)}, got {header['Units']!r}")
    try:
        fps = float(header["DataRate"])
        num_markers = int(header["NumMarkers"])
    except ValueError:
        raise MarkerFileError(f"{path}: bad DataRate / NumMarkers in the header: {lines[2]!r}") from None
    cells = lines[3].split("\t")
    if len(cells) < 2 or cells[0].strip() != "Frame#":
        raise MarkerFileError(f"{path}: line 4 must start with 'Frame#', got {lines[3][:40]!r}")
    names = tuple(c.strip() for c in cells[2:] if c.strip())
    if len(names) != num_markers:
        raise MarkerFileError(f"{path}: NumMarkers is {num_markers} but line 4 names {len(names)} markers")
    rows = []
    for number, line in enumerate(lines[5:], start=6):
        if not line.strip():
            continue
        parts = line.split("\t")
        if len(parts) < 2 + 3 * num_markers:
            parts = parts + [""] * (2 + 3 * num_markers - len(parts))  # trailing missing markers
        try:
            rows.append([float(p) if p.strip() else np.nan for p in parts[: 2 + 3 * num_markers]])
        except ValueError:
            raise MarkerFileError(f"{path}: line {number}: not numbers: {line[:60]!r}") from None
    data = np.asarray(rows, dtype=np.float64).reshape(len(rows), 2 + 3 * num_markers)
    return MarkerTrack(
        names=names,
        points=data[:, 2:].reshape(len(rows), num_markers, 3),
        unit=unit,
        fps=fps,
        frames=data[:, 0].astype(np.int64),
        times=data[:, 1],
    )


def to_h36m(names: Sequence[str], points, mapping: Mapping[str, tuple[str, ...]] | None = None) -> np.ndarray:
    """(F, M, 3) named markers -> (F, 17, 3) Human3.6M joints (JOINT_NAMES order).

    ``mapping``: joint name -> marker names averaged; default: markers already named like
    JOINT_NAMES are taken as they are, else ``POSE2SIM_TO_H36M``. A joint is NaN in frames where
    one of its markers is.
    """
    names = list(names)
    if mapping is None:
        mapping = {n: (n,) for n in JOINT_NAMES} if set(JOINT_NAMES) <= set(names) else POSE2SIM_TO_H36M
    points = np.asarray(points, dtype=np.float64)
    try:
        matrix = mapping_matrix(names, dict(mapping))
    except KeyError as exc:
        raise MarkerFileError(f"cannot map the markers to the 17 joints: {exc.args[0]}") from None
    present = np.isfinite(points).all(-1).astype(np.float64)
    return map_keypoints(points, present, matrix)[0]


def save_reference_npz(
    path, points, *, unit: str, fps: float, frames=None, joint_names=JOINT_NAMES, **extra
) -> None:
    """Write a reference 3D track (F, J, 3) with its metadata and ``extra`` arrays as .npz."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 3 or points.shape[1:] != (len(joint_names), 3):
        raise ValueError(f"points must have shape (F, {len(joint_names)}, 3), got {points.shape}")
    if unit not in _TRC_UNITS:
        raise ValueError(f"unit must be one of {tuple(_TRC_UNITS)}, got {unit!r}")
    frames = np.arange(len(points)) if frames is None else np.asarray(frames)
    reserved = {"points", "unit", "fps", "frames", "joint_names"} & set(extra)
    if reserved:
        raise ValueError(f"extra arrays may not be named {sorted(reserved)}")
    np.savez(
        os.fspath(path),
        points=points,
        unit=np.array(unit),
        fps=np.array(float(fps)),
        frames=frames,
        joint_names=np.array(list(joint_names)),
        **{k: np.asarray(v) for k, v in extra.items()},
    )


def load_reference_npz(path) -> dict:
    """Read ``save_reference_npz`` output: a dict with ``points`` (F, J, 3), ``unit`` (str),
    ``fps`` (float), ``frames``, ``joint_names`` (tuple) and the extra arrays."""
    path = Path(os.fspath(path))
    if not path.is_file():
        raise MarkerFileError(f"{path}: file not found")
    try:
        with np.load(path, allow_pickle=False) as data:
            out = {k: data[k] for k in data.files}
    except (OSError, ValueError) as exc:
        raise MarkerFileError(f"{path}: cannot read as .npz: {exc}") from None
    for key in ("points", "unit", "fps", "joint_names"):
        if key not in out:
            raise MarkerFileError(f"{path}: missing array {key!r}")
    out["unit"] = str(out["unit"])
    out["fps"] = float(out["fps"])
    out["joint_names"] = tuple(str(n) for n in out["joint_names"])
    return out
