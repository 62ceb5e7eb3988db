"""Video files as frames: a thin ``cv2.VideoCapture`` reader with clear errors.

``VideoReader(path)`` opens a file (any container and codec the installed OpenCV / FFmpeg reads),
reports ``width``, ``height``, ``fps`` and ``frame_count`` and iterates over BGR uint8 frames
(H, W, 3), as OpenCV decodes them. ``frame_count`` is the container's figure; ``read_all``
and iteration stop at the first frame that does not decode, so a short read is visible
(``frames_read``) rather than silently padded.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np


class VideoFileError(OSError):
    """A video file is missing, not a file, or cannot be opened / decoded by OpenCV."""


class VideoReader:
    """Sequential reader of one video file. Use as an iterator or a context manager.

    Attributes:
        path: the file.
        width, height: frame size in pixels (as decoded).
        fps: frame rate from the container (0 when it has none).
        frame_count: number of frames the container reports (may be an estimate for some formats).
        frames_read: frames returned so far.
    """

    def __init__(self, path):
        self.path = Path(os.fspath(path))
        if not self.path.exists():
            raise VideoFileError(f"{self.path}: video file not found")
        if not self.path.is_file():
            raise VideoFileError(f"{self.path}: not a file")
        self._cap = cv2.VideoCapture(str(self.path))
        if not self._cap.isOpened():
            self._cap.release()
            raise VideoFileError(f"{self.path}: OpenCV cannot open it as a video (unknown format or codec?)")
        self.width = int(self._cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        self.height = int(self._cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        self.fps = float(self._cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self.frame_count = int(self._cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        self.frames_read = 0
        if self.width <= 0 or self.height <= 0:
            self.close()
            raise VideoFileError(f"{self.path}: the video reports no frame size")

    @property
    def size(self) -> tuple[int, int]:
        """(width, height)."""
        return self.width, self.height

    def read(self) -> np.ndarray | None:
        """The next frame, BGR uint8 (H, W, 3), or None at the end (or on a frame that fails to decode)."""
        if self._cap is None:
            raise VideoFileError(f"{self.path}: reader is closed")
        ok, frame = self._cap.read()
        if not ok or frame is None:
            return None
        self.frames_read += 1
        return frame

    def __iter__(self) -> Iterator[np.ndarray]:
        while (frame := self.read()) is not None:
            yield frame

    def read_all(self) -> np.ndarray:
        """All remaining frames as (F, H, W, 3) uint8."""
        frames = list(self)
        if not frames:
            raise VideoFileError(f"{self.path}: no frame could be decoded")
        return np.stack(frames)

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None

    def __enter__(self) -> VideoReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        cap = getattr(self, "_cap", None)
        if cap is not None:
            cap.release()

    def __repr__(self):
        return (
            f"VideoReader({str(self.path)!r}, {self.width}x{self.height}, {self.fps:g} fps, "
            f"{self.frame_count} frames)"
        )


def video_info(path) -> dict:
    """``{"width", "height", "fps", "frame_count"}`` of a video file (opens and closes it)."""
    with VideoReader(path) as reader:
        return {
            "width": reader.width,
            "height": reader.height,
            "fps": reader.fps,
            "frame_count": reader.frame_count,
        }
