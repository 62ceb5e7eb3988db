"""Reading BVH motion capture files and computing global joint positions from them.

A BVH file has a ``HIERARCHY`` section (a tree of joints, each with an ``OFFSET`` from its parent
and a list of ``CHANNELS``; leaves are ``End Site`` blocks with an offset only) and a ``MOTION``
section (``Frames:``, ``Frame Time:`` and one line of channel values per frame, in the order the
channels were declared while walking the tree depth first).

Conventions used by :func:`forward_kinematics` (those of the format, as written by the common
exporters, including the CMU conversion vendored in ``lt_core/data/cmu_mocap``):

- Angles are in degrees. A joint's local rotation is the product of its rotation channels in the
  order listed, ``R = R_c1 @ R_c2 @ R_c3`` (e.g. ``Zrotation Yrotation Xrotation`` gives
  ``Rz @ Ry @ Rx``): intrinsic rotations applied in the listed order, acting on column vectors.
- A joint's position channels are added to its ``OFFSET`` in the parent's frame (for the root this
  is its placement in the world); the rotation of the joint does not move the joint itself, only
  its children.
- ``global_R[j] = global_R[parent] @ R[j]`` and
  ``global_p[j] = global_p[parent] + global_R[parent] @ (offset[j] + position_channels[j])``.

End sites become joints without channels named ``"<parent>_End"`` so that forward kinematics
returns them too (the CMU head end site is the top of the head).
"""

from __future__ import annotations

import gzip
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = [
    "BvhError",
    "BvhFileNotFoundError",
    "BvhMotion",
    "load_bvh",
    "forward_kinematics",
    "local_rotations",
]

ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")
POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
_AXIS = {"X": 0, "Y": 1, "Z": 2}


class BvhError(ValueError):
    """A BVH file could not be read; the message names the file and the problem."""


class BvhFileNotFoundError(BvhError, FileNotFoundError):
    """The BVH file does not exist (both a ``ValueError`` and a ``FileNotFoundError``)."""


@dataclass(frozen=True)
class BvhMotion:
    """The contents of a BVH file.

    Attributes:
        joint_names: (J,) names in file order (parents before children); end sites included.
        parents: (J,) int index of each joint's parent, -1 for a root.
        offsets: (J, 3) float64 offset of each joint from its parent, in the file's unit.
        channels: (J,) tuple of channel names per joint (empty for end sites).
        channel_starts: (J,) int column of each joint's first channel in ``motion`` (-1 if none).
        is_end_site: (J,) bool.
        frame_time: seconds between frames.
        motion: (F, C) float64 channel values, one row per frame.
        source: where the motion was read from (for error messages).
    """

    joint_names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    channel_starts: np.ndarray
    is_end_site: np.ndarray
    frame_time: float
    motion: np.ndarray
    source: str = "<memory>"

    @property
    def num_frames(self) -> int:
        return int(self.motion.shape[0])

    @property
    def num_joints(self) -> int:
        """Number of joints including end sites."""
        return len(self.joint_names)

    @property
    def num_channels(self) -> int:
        return int(self.motion.shape[1])

    @property
    def rate_hz(self) -> float:
        return 1.0 / self.frame_time

    def joint_index(self, name: str) -> int:
        """Index of joint ``name``; raises ``BvhError`` naming the file if it is absent."""
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise BvhError(f"{self.source}: no joint named {name!r}; joints are {self.joint_names}") from None


def _read_text(path: Path) -> str:
    if not path.is_file():
        raise BvhFileNotFoundError(f"{path}: BVH file not found")
    raw = path.read_bytes()
    # Detect gzip by its magic number rather than the suffix, so a renamed file still reads.
    if raw[:2] == b"\x1f\x8b":
        try:
            raw = gzip.decompress(raw)
        except (OSError, EOFError) as exc:
            raise BvhError(f"{path}: corrupt gzip data ({exc})") from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        # Some exporters write Latin-1 joint names; every byte decodes there.
        return raw.decode("latin-1")


class _Tokens:
    """Whitespace-separated tokens of the hierarchy, each with its 1-based line number."""

    def __init__(self, lines: list[str], source: str):
        self.items = [(tok, n + 1) for n, line in enumerate(lines) for tok in line.split()]
        self.pos = 0
        self.source = source

    def fail(self, message: str):
        line = self.items[min(self.pos, len(self.items) - 1)][1] if self.items else 1
        raise BvhError(f"{self.source}: line {line}: {message}")

    def peek(self) -> str | None:
        return self.items[self.pos][0] if self.pos < len(self.items) else None

    def next(self, what: str) -> str:
        if self.pos >= len(self.items):
            self.fail(f"file ends in the HIERARCHY section while expecting {what}")
        tok = self.items[self.pos][0]
        self.pos += 1
        return tok

    def expect(self, word: str):
        tok = self.next(repr(word))
        if tok != word:
            self.pos -= 1
            self.fail(f"expected {word!r}, found {tok!r}")

    def number(self, what: str) -> float:
        tok = self.next(what)
        try:
            value = float(tok)
        except ValueError:
            self.pos -= 1
            self.fail(f"{what} must be a number, found {tok!r}")
        if not np.isfinite(value):
            self.pos -= 1
            self.fail(f"{what} must be finite, found {tok!r}")
        return value


def _parse_hierarchy(tokens: _Tokens):
    names: list[str] = []
    parents: list[int] = []
    offsets: list[tuple[float, float, float]] = []
    channels: list[tuple[str, ...]] = []
    end_sites: list[bool] = []

    def parse_offset():
        tokens.expect("OFFSET")
        offsets.append(tuple(tokens.number(f"OFFSET {axis}") for axis in "xyz"))

    def parse_joint(name: str, parent: int):
        index = len(names)
        names.append(name)
        parents.append(parent)
        end_sites.append(False)
        tokens.expect("{")
        parse_offset()
        if tokens.peek() == "CHANNELS":
            tokens.next("CHANNELS")
            count_tok = tokens.next("the channel count")
            if not count_tok.isdigit():
                tokens.pos -= 1
                tokens.fail(
                    f"channel count of joint {name!r} must be a non-negative integer, found {count_tok!r}"
                )
            listed = tuple(tokens.next(f"channel {i + 1} of joint {name!r}") for i in range(int(count_tok)))
            for ch in listed:
                if ch not in ROTATION_CHANNELS + POSITION_CHANNELS:
                    tokens.fail(f"joint {name!r} has unknown channel {ch!r}")
            if len(set(listed)) != len(listed):
                tokens.fail(f"joint {name!r} lists a channel twice: {listed}")
            channels.append(listed)
        else:
            channels.append(())
        children = 0
        while True:
            tok = tokens.next(f"JOINT, End Site or '}}' in joint {name!r}")
            if tok == "}":
                break
            if tok == "JOINT":
                parse_joint(tokens.next("a joint name"), index)
            elif tok == "End":
                tokens.expect("Site")
                names.append(f"{name}_End")
                parents.append(index)
                end_sites.append(True)
                channels.append(())
                tokens.expect("{")
                parse_offset()
                tokens.expect("}")
            else:
                tokens.pos -= 1
                tokens.fail(f"expected JOINT, End Site or '}}' in joint {name!r}, found {tok!r}")
            children += 1
        if children == 0:
            tokens.fail(f"joint {name!r} has neither child joints nor an End Site")

    tokens.expect("HIERARCHY")
    while tokens.peek() == "ROOT":
        tokens.next("ROOT")
        parse_joint(tokens.next("the root name"), -1)
    if not names:
        tokens.fail("no ROOT joint in the HIERARCHY section")
    if tokens.peek() is not None:
        tokens.fail(f"unexpected {tokens.peek()!r} after the hierarchy")
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise BvhError(f"{tokens.source}: joint names must be unique, repeated: {duplicates}")
    return names, parents, offsets, channels, end_sites


def _header_value(line: str, key: str, source: str, line_no: int) -> str:
    match = re.fullmatch(rf"\s*{key}\s*:?\s*(\S+)\s*", line) if line is not None else None
    if match is None:
        raise BvhError(f"{source}: line {line_no}: expected '{key}: <value>', found {line!r}")
    return match.group(1)


def _parse_motion(lines: list[str], first_line: int, num_channels: int, source: str):
    """Parse the lines after ``MOTION``; ``first_line`` is the 1-based number of ``lines[0]``."""
    if len(lines) < 2:
        raise BvhError(f"{source}: truncated MOTION section: 'Frames:' and 'Frame Time:' lines are missing")
    frames_tok = _header_value(lines[0], "Frames", source, first_line)
    if not frames_tok.isdigit():
        raise BvhError(
            f"{source}: line {first_line}: Frames must be a non-negative integer, found {frames_tok!r}"
        )
    num_frames = int(frames_tok)
    time_tok = _header_value(lines[1], "Frame Time", source, first_line + 1)
    try:
        frame_time = float(time_tok)
    except ValueError:
        frame_time = float("nan")
    if not (np.isfinite(frame_time) and frame_time > 0):
        raise BvhError(
            f"{source}: line {first_line + 1}: Frame Time must be a positive number, found {time_tok!r}"
        )

    data = [(n, line.split()) for n, line in enumerate(lines[2:], start=first_line + 2) if line.strip()]
    if len(data) < num_frames:
        raise BvhError(
            f"{source}: truncated motion: the header says {num_frames} frames, found {len(data)} frame lines"
        )
    if len(data) > num_frames:
        raise BvhError(
            f"{source}: line {data[num_frames][0]}: {len(data) - num_frames} frame lines beyond the "
            f"{num_frames} frames the header declares"
        )
    for line_no, values in data:
        if len(values) != num_channels:
            raise BvhError(
                f"{source}: line {line_no}: channel count mismatch: {len(values)} values, "
                f"the hierarchy declares {num_channels} channels"
            )
    try:
        motion = np.array([values for _, values in data], dtype=np.float64).reshape(num_frames, num_channels)
    except ValueError:
        motion = None
    if motion is None or not np.isfinite(motion).all():
        for line_no, values in data:
            for col, tok in enumerate(values):
                try:
                    ok = np.isfinite(float(tok))
                except ValueError:
                    ok = False
                if not ok:
                    raise BvhError(
                        f"{source}: line {line_no}: value {col + 1} is not a finite number: {tok!r}"
                    )
        raise BvhError(f"{source}: the motion values could not be read as numbers")
    return frame_time, motion


def load_bvh(path) -> BvhMotion:
    """Read a ``.bvh`` or gzip-compressed ``.bvh.gz`` file.

    Raises ``BvhFileNotFoundError`` for a missing file and ``BvhError`` (a ``ValueError``) naming
    the file and line for malformed content: missing sections, truncated motion, a frame whose
    number of values differs from the hierarchy's channel count, values that are not finite numbers.
    """
    path = Path(path)
    source = str(path)
    lines = _read_text(path).splitlines()
    motion_at = next((n for n, line in enumerate(lines) if line.strip() == "MOTION"), None)
    if motion_at is None:
        raise BvhError(f"{source}: no MOTION section (the file may be truncated)")
    tokens = _Tokens(lines[:motion_at], source)
    names, parents, offsets, channels, end_sites = _parse_hierarchy(tokens)

    counts = np.array([len(c) for c in channels], dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    starts = np.where(counts > 0, starts, -1)
    frame_time, motion = _parse_motion(lines[motion_at + 1 :], motion_at + 2, int(counts.sum()), source)
    return BvhMotion(
        joint_names=tuple(names),
        parents=np.array(parents, dtype=np.int64),
        offsets=np.array(offsets, dtype=np.float64).reshape(-1, 3),
        channels=tuple(channels),
        channel_starts=starts,
        is_end_site=np.array(end_sites, dtype=bool),
        frame_time=frame_time,
        motion=motion,
        source=source,
    )


def _axis_rotation(axis: int, degrees: np.ndarray) -> np.ndarray:
    """(F,) angles in degrees -> (F, 3, 3) right-handed rotations about one coordinate axis."""
    theta = np.deg2rad(degrees)
    c, s = np.cos(theta), np.sin(theta)
    rot = np.zeros(theta.shape + (3, 3))
    i, j = [a for a in range(3) if a != axis]
    # For axis x the plane is (y, z), for y it is (z, x), for z it is (x, y); y's pair is in the
    # opposite index order, so its sine terms swap sign.
    if axis == 1:
        i, j = j, i
    rot[..., axis, axis] = 1.0
    rot[..., i, i] = c
    rot[..., j, j] = c
    rot[..., i, j] = -s
    rot[..., j, i] = s
    return rot


def _select_frames(motion: BvhMotion, frames) -> np.ndarray:
    if frames is None:
        return motion.motion
    if isinstance(frames, slice):
        return motion.motion[frames]
    index = np.asarray(frames)
    if index.dtype.kind not in "iu":
        raise ValueError(f"frames must be None, a slice or integer indices, got dtype {index.dtype}")
    if index.size and (index.min() < -motion.num_frames or index.max() >= motion.num_frames):
        raise ValueError(f"frames: indices out of range for {motion.num_frames} frames of {motion.source}")
    return motion.motion[index.reshape(-1)]


def local_rotations(motion: BvhMotion, frames=None) -> np.ndarray:
    """(F, J, 3, 3) local rotation of every joint (identity for joints without rotation channels)."""
    values = _select_frames(motion, frames)
    rot = np.broadcast_to(np.eye(3), (values.shape[0], motion.num_joints, 3, 3)).copy()
    for j, chans in enumerate(motion.channels):
        for k, ch in enumerate(chans):
            if ch in ROTATION_CHANNELS:
                col = motion.channel_starts[j] + k
                rot[:, j] = rot[:, j] @ _axis_rotation(_AXIS[ch[0]], values[:, col])
    return rot


def forward_kinematics(motion: BvhMotion, frames=None) -> np.ndarray:
    """Global positions of all joints, end sites included.

    Args:
        motion: a loaded :class:`BvhMotion`.
        frames: ``None`` (all frames), a slice, or integer frame indices.
    Returns:
        (F, J, 3) float64 positions in the file's unit and coordinate frame (J = ``motion.num_joints``).
    """
    values = _select_frames(motion, frames)
    num = values.shape[0]
    local_rot = local_rotations(motion, frames)
    glob_rot = np.empty_like(local_rot)
    positions = np.empty((num, motion.num_joints, 3))
    # The file lists parents before children, so one pass over the tree (batched over frames)
    # sees every parent's global transform before its children need it.
    for j in range(motion.num_joints):
        translation = np.broadcast_to(motion.offsets[j], (num, 3)).copy()
        for k, ch in enumerate(motion.channels[j]):
            if ch in POSITION_CHANNELS:
                translation[:, _AXIS[ch[0]]] += values[:, motion.channel_starts[j] + k]
        parent = motion.parents[j]
        if parent < 0:
            positions[:, j] = translation
            glob_rot[:, j] = local_rot[:, j]
        else:
            positions[:, j] = positions[:, parent] + np.einsum("fab,fb->fa", glob_rot[:, parent], translation)
            glob_rot[:, j] = glob_rot[:, parent] @ local_rot[:, j]
    return positions
