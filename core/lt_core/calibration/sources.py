"""Where a camera's calibration frames come from (images or a video) and the board found in them.

A source is given as ``NAME=PATH`` or ``PATH``; PATH is a folder (every image in it), a glob
(``'calib/cam01_*.jpg'``, quoted so that the shell does not expand it), one image or one video.
Without ``NAME=`` the camera is named after the folder, the video's stem or the glob's literal
prefix (``cam01_*_int.jpg`` -> ``cam01``).

Frames: the images in natural order (``img2`` before ``img10``), or the video's frames (every
``step``-th). For extrinsics, frame i of every camera must show the same instant:
``check_synchronised`` refuses sources with different frame counts or frame rates.
"""

from __future__ import annotations

import dataclasses
import glob
import math
import os
import re
from collections.abc import Callable, Iterator
from pathlib import Path

import cv2
import numpy as np

from lt_core.calibration.boards import Board, Detection
from lt_core.calibration.errors import CalibrationError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".pgm", ".ppm", ".pnm")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg", ".wmv", ".mts")
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.\-]*")
# Frame rates of synchronised videos agree to this share (containers round them).
_FPS_TOLERANCE = 1e-3


def _natural_key(text: str):
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", text)]


@dataclasses.dataclass
class CameraSource:
    """The frames of one camera.

    Attributes:
        name: camera name (used for the output files and the rig).
        spec: the source as given.
        kind: "images" or "video".
        paths: the image files in order, or the one video.
        frame_count: number of frames (images, or the video's frame count).
        fps: the video's frame rate (None for images).
        video_size: the video's (width, height) (None for images).
    """

    name: str
    spec: str
    kind: str
    paths: list[Path]
    frame_count: int
    fps: float | None = None
    video_size: tuple[int, int] | None = None

    def frame_label(self, index: int) -> str:
        """How a frame is named in messages: the image's file name or ``video.mp4#frame``."""
        if self.kind == "images":
            return self.paths[index].name
        return f"{self.paths[0].name}#{index}"

    def frame_indices(self, step: int = 1, max_frames: int | None = None) -> list[int]:
        """The frames examined: every ``step``-th, thinned further to at most ``max_frames``."""
        if step < 1:
            raise CalibrationError(f"--step must be at least 1, got {step}")
        indices = list(range(0, self.frame_count, step))
        if max_frames is not None and len(indices) > max_frames:
            keep = np.linspace(0, len(indices) - 1, max_frames).round().astype(int)
            indices = [indices[i] for i in np.unique(keep)]
        return indices

    def frames(self, indices: list[int], color: bool = False) -> Iterator[tuple[int, np.ndarray]]:
        """(index, uint8 image: grayscale, or BGR with ``color``) for the given frame indices, in order."""
        if self.kind == "images":
            for i in indices:
                path = self.paths[i]
                img = cv2.imread(str(path), cv2.IMREAD_COLOR if color else cv2.IMREAD_GRAYSCALE)
                if img is None:
                    raise CalibrationError(
                        f"{self.name}: cannot read image {path} (not an image, or damaged)"
                    )
                yield i, img
            return
        from lt_core.datasets.video import VideoFileError, VideoReader

        wanted = set(indices)
        last = max(indices) if indices else -1
        try:
            with VideoReader(self.paths[0]) as reader:
                for i in range(last + 1):
                    frame = reader.read()
                    if frame is None:
                        break
                    if i in wanted:
                        yield i, frame if color else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        except VideoFileError as exc:
            raise CalibrationError(str(exc)) from None


def parse_source(spec: str) -> CameraSource:
    """A ``CameraSource`` from ``NAME=PATH`` or ``PATH`` (see the module docstring)."""
    spec = str(spec)
    name = None
    m = re.fullmatch(r"([^=/\\]+)=(.+)", spec)
    if m and not Path(spec).exists():
        name, path_text = m.group(1), m.group(2)
        if not _NAME.fullmatch(name):
            raise CalibrationError(
                f"camera name {name!r} (in {spec!r}) may only hold letters, digits, '_', '-' and '.'"
            )
    else:
        path_text = spec
    path = Path(os.path.expanduser(path_text))
    if any(ch in path_text for ch in "*?[") and not path.exists():
        matches = sorted(
            (Path(p) for p in glob.glob(os.path.expanduser(path_text))), key=lambda p: _natural_key(p.name)
        )
        files = [p for p in matches if p.is_file()]
        if not files:
            raise CalibrationError(f"{spec}: no files match the pattern {path_text!r}")
        default_name = _glob_name(path)
    elif path.is_dir():
        files = sorted(
            (p for p in path.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES),
            key=lambda p: _natural_key(p.name),
        )
        if not files:
            raise CalibrationError(f"{spec}: folder {path} holds no images ({', '.join(IMAGE_SUFFIXES)})")
        default_name = path.resolve().name
    elif path.is_file():
        files = [path]
        default_name = path.stem
    else:
        raise CalibrationError(f"{spec}: no such file or folder: {path}")
    name = name or _safe_name(default_name)
    videos = [p for p in files if p.suffix.lower() in VIDEO_SUFFIXES]
    images = [p for p in files if p.suffix.lower() in IMAGE_SUFFIXES]
    if videos and (images or len(videos) > 1):
        raise CalibrationError(
            f"{spec}: give one video per camera, or images: it matches {len(videos)} video(s) and "
            f"{len(images)} image(s)"
        )
    if videos:
        return _video_source(name, spec, videos[0])
    if not images:
        raise CalibrationError(
            f"{spec}: no images ({', '.join(IMAGE_SUFFIXES)}) or video ({', '.join(VIDEO_SUFFIXES)}) in "
            f"{[p.name for p in files[:5]]}"
        )
    return CameraSource(name=name, spec=spec, kind="images", paths=images, frame_count=len(images))


def _video_source(name: str, spec: str, path: Path) -> CameraSource:
    from lt_core.datasets.video import VideoFileError, VideoReader

    try:
        with VideoReader(path) as reader:
            count, fps, size = reader.frame_count, reader.fps, reader.size
    except VideoFileError as exc:
        raise CalibrationError(f"{spec}: {exc}") from None
    if count <= 0:
        raise CalibrationError(f"{spec}: the video reports no frames")
    return CameraSource(
        name=name, spec=spec, kind="video", paths=[path], frame_count=count, fps=fps or None, video_size=size
    )


def _glob_name(pattern: Path) -> str:
    literal = re.split(r"[*?\[]", pattern.name)[0].strip("_-. ")
    return literal or pattern.parent.name or "camera"


def _safe_name(text: str) -> str:
    name = re.sub(r"[^A-Za-z0-9_.\-]+", "_", text).strip("_.-")
    return name or "camera"


def parse_sources(specs: list[str]) -> list[CameraSource]:
    """Sources of several cameras, with distinct names."""
    if not specs:
        raise CalibrationError("give at least one camera source (NAME=FOLDER, NAME=GLOB or NAME=VIDEO)")
    sources = [parse_source(s) for s in specs]
    seen: dict[str, str] = {}
    for src in sources:
        if src.name in seen:
            raise CalibrationError(
                f"two sources are both named {src.name!r} ({seen[src.name]!r} and {src.spec!r}): "
                "name them, NAME=PATH"
            )
        seen[src.name] = src.spec
    return sources


def check_synchronised(sources: list[CameraSource]) -> None:
    """Refuse sources whose frame i cannot be the same instant in every camera."""
    kinds = {s.kind for s in sources}
    if len(kinds) > 1:
        listing = ", ".join(f"{s.name}: {s.kind}" for s in sources)
        raise CalibrationError(f"unsynchronised sources: mix of videos and image sets ({listing})")
    counts = {s.frame_count for s in sources}
    if len(counts) > 1:
        listing = ", ".join(f"{s.name}: {s.frame_count}" for s in sources)
        what = "frames" if kinds == {"video"} else "images"
        raise CalibrationError(
            f"unsynchronised sources: different numbers of {what} ({listing}); extrinsics need frame i of "
            "every camera taken at the same instant (trim the videos to a common start and length, or "
            "keep the same images in every folder)"
        )
    if kinds == {"video"}:
        rates = [s.fps for s in sources]
        if any(r is None for r in rates) or max(rates) - min(rates) > _FPS_TOLERANCE * max(rates):
            listing = ", ".join(f"{s.name}: {s.fps if s.fps else 'unknown'} fps" for s in sources)
            raise CalibrationError(f"unsynchronised videos: different frame rates ({listing})")


@dataclasses.dataclass
class CameraDetections:
    """The board in the examined frames of one camera.

    Attributes:
        name: the camera.
        image_size: (width, height) of its frames.
        frames: the frame indices examined (the same for all cameras of a synchronised set).
        labels: each examined frame's name (file name or ``video#frame``).
        detections: per examined frame the ``Detection``, or None where the board was not found.
    """

    name: str
    image_size: tuple[int, int]
    frames: list[int]
    labels: list[str]
    detections: list[Detection | None]

    @property
    def found(self) -> list[int]:
        """Positions (into ``frames``) of the frames with the board."""
        return [k for k, d in enumerate(self.detections) if d is not None]

    @property
    def missing_labels(self) -> list[str]:
        return [self.labels[k] for k, d in enumerate(self.detections) if d is None]


def detect_board(
    source: CameraSource,
    board: Board,
    indices: list[int] | None = None,
    log: Callable[[str], None] | None = None,
    thorough: bool | None = None,
) -> CameraDetections:
    """Find ``board`` in the frames ``indices`` (default all) of ``source``.

    ``thorough`` (see ``Board.detect``): default True for images, False for video frames.

    Raises:
        CalibrationError: an unreadable image, or images of different sizes in this camera.
    """
    indices = list(range(source.frame_count)) if indices is None else list(indices)
    if thorough is None:
        thorough = source.kind == "images"
    sizes: dict[tuple[int, int], list[str]] = {}
    detections: list[Detection | None] = []
    labels: list[str] = []
    for i, gray in source.frames(indices):
        label = source.frame_label(i)
        size = (gray.shape[1], gray.shape[0])
        sizes.setdefault(size, []).append(label)
        labels.append(label)
        detections.append(board.detect(gray, thorough) if len(sizes) == 1 else None)
    if len(labels) < len(indices):
        missing = len(indices) - len(labels)
        if log:
            log(
                f"warning: {source.name}: {missing} frame(s) did not decode "
                "(the video is shorter than it says)"
            )
        indices = indices[: len(labels)]
    if len(sizes) > 1:
        parts = []
        for (w, h), names in sorted(sizes.items(), key=lambda kv: -len(kv[1])):
            shown = ", ".join(names[:3]) + (", ..." if len(names) > 3 else "")
            parts.append(f"{w}x{h} ({len(names)}: {shown})")
        raise CalibrationError(
            f"{source.name}: images of different sizes in one camera: {'; '.join(parts)}. One calibration "
            "holds for one image size: keep the images of one size (or calibrate each size as its own camera)"
        )
    if not labels:
        raise CalibrationError(f"{source.name}: no frames could be read from {source.spec}")
    (size,) = sizes
    return CameraDetections(source.name, size, indices, labels, detections)


def default_step(frame_count: int, max_frames: int | None) -> int:
    """The step that examines at most ``max_frames`` of ``frame_count`` frames."""
    if not max_frames or frame_count <= max_frames:
        return 1
    return math.ceil(frame_count / max_frames)
