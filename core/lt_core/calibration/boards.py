"""Calibration boards: checkerboards and ChArUco boards, their 3D corners and their detection.

Board frame (both kinds): x along a row of corners, y along a column, z = x cross y, which points
INTO the board, away from a camera that sees its printed face (the OpenCV convention). Units are
those of ``square`` (metres on the command line).

- Checkerboard ``cols x rows`` INNER corners (``--board-size 4x7``: 4 corners per row, 7 rows;
  OpenCV's ``patternSize``). Origin at the first inner corner. OpenCV may return the corners
  starting from any of the four ends of the grid; ``detect`` puts them in one order so that every
  camera names a corner alike: first the handedness (z into the board, as seen), then, when
  ``cols + rows`` is odd, the 180 degree turn, from the colour of the first square (the square
  between corners (0, 0) and (1, 1) is the dark one). With ``cols + rows`` even a checkerboard
  looks the same turned by 180 degrees: fine for intrinsics, refused for extrinsics (two cameras
  could number it from opposite ends), see ``orientation_ambiguous``.
- ChArUco ``cols x rows`` SQUARES, ``square`` and ``marker`` side lengths, an ArUco dictionary
  (``DICT_4X4_50`` ...): corners carry ids, so partial views are fine and orientation is never
  ambiguous. Origin at the board's outer corner (OpenCV's ``CharucoBoard`` object points).
"""

from __future__ import annotations

import dataclasses
import math
import re

import cv2
import numpy as np

from lt_core.calibration.errors import CalibrationError

BOARD_KINDS = ("checkerboard", "charuco")
# A view with fewer detected corners than this is not used (ChArUco partial views; 6 points on a
# plane fix a homography with some redundancy).
MIN_CORNERS = 6
_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 100, 1e-4)


@dataclasses.dataclass(frozen=True)
class Detection:
    """The board corners found in one image.

    Attributes:
        ids: (N,) indices into ``Board.object_points()``.
        points: (N, 2) float64 sub-pixel image positions (u, v) of those corners.
    """

    ids: np.ndarray
    points: np.ndarray

    def __len__(self) -> int:
        return len(self.ids)


def parse_size(text: str, what: str = "--board-size") -> tuple[int, int]:
    """``"4x7"`` -> (4, 7)."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX*,]\s*(\d+)\s*", str(text))
    if not m:
        raise CalibrationError(f"{what} must look like COLSxROWS (e.g. 4x7), got {text!r}")
    return int(m.group(1)), int(m.group(2))


@dataclasses.dataclass(frozen=True)
class Board:
    """A calibration board (see the module docstring for the conventions).

    Args:
        kind: "checkerboard" or "charuco".
        cols, rows: checkerboard: inner corners per row and per column; ChArUco: squares.
        square: side of a square (the unit of the calibration's translations).
        marker: ChArUco marker side (same unit), smaller than ``square``.
        dictionary: ChArUco ArUco dictionary name, e.g. "DICT_4X4_50".
        legacy: ChArUco boards printed with OpenCV < 4.6 (even row counts differ).
    """

    kind: str
    cols: int
    rows: int
    square: float
    marker: float | None = None
    dictionary: str | None = None
    legacy: bool = False

    def __post_init__(self):
        if self.kind not in BOARD_KINDS:
            raise CalibrationError(f"board must be one of {BOARD_KINDS}, got {self.kind!r}")
        least = 2 if self.kind == "checkerboard" else 3
        for name in ("cols", "rows"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < least:
                what = "inner corners" if self.kind == "checkerboard" else "squares"
                raise CalibrationError(f"board {name} ({what}) must be an integer >= {least}, got {value!r}")
        if not (isinstance(self.square, (int, float)) and math.isfinite(self.square) and self.square > 0):
            raise CalibrationError(f"--square must be a positive length, got {self.square!r}")
        if self.kind == "charuco":
            if self.marker is None or not (0 < self.marker < self.square):
                raise CalibrationError(
                    f"a ChArUco board needs --marker between 0 and --square ({self.square}), "
                    f"got {self.marker!r}"
                )
            if not self.dictionary or not hasattr(cv2.aruco, self.dictionary):
                known = sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_"))
                raise CalibrationError(
                    f"unknown ArUco --dictionary {self.dictionary!r} (known: {', '.join(known)})"
                )
            needed = (self.cols * self.rows + 1) // 2
            count = re.search(r"_(\d+)$", self.dictionary)  # DICT_4X4_50 has 50 markers
            size = int(count.group(1)) if count else None
            if size is not None and size < needed:
                raise CalibrationError(
                    f"a {self.cols}x{self.rows} ChArUco board has {needed} markers but {self.dictionary} "
                    f"only {size}: use a larger dictionary"
                )

    # --- geometry -------------------------------------------------------------------------
    @property
    def corner_grid(self) -> tuple[int, int]:
        """(cols, rows) of the corner grid (ChArUco: inner corners, one fewer than squares)."""
        return (self.cols, self.rows) if self.kind == "checkerboard" else (self.cols - 1, self.rows - 1)

    @property
    def num_corners(self) -> int:
        c, r = self.corner_grid
        return c * r

    @property
    def orientation_ambiguous(self) -> bool:
        """True for a checkerboard that looks the same turned by 180 degrees (cols + rows even)."""
        return self.kind == "checkerboard" and (self.cols + self.rows) % 2 == 0

    @property
    def extent(self) -> tuple[float, float]:
        """(width, height) of the printed squares in the board's unit."""
        if self.kind == "checkerboard":
            return (self.cols + 1) * self.square, (self.rows + 1) * self.square
        return self.cols * self.square, self.rows * self.square

    @property
    def outline(self) -> np.ndarray:
        """(4, 3) corners of the printed area in the board frame (for drawings)."""
        w, h = self.extent
        x0 = -self.square if self.kind == "checkerboard" else 0.0
        return np.array(
            [[x0, x0, 0], [x0 + w, x0, 0], [x0 + w, x0 + h, 0], [x0, x0 + h, 0]], dtype=np.float64
        )

    def object_points(self) -> np.ndarray:
        """(num_corners, 3) float64 corner positions in the board frame, row after row."""
        c, r = self.corner_grid
        grid = np.mgrid[0:c, 0:r].T.reshape(-1, 2).astype(np.float64)
        offset = 0.0 if self.kind == "checkerboard" else 1.0
        pts = np.zeros((c * r, 3))
        pts[:, :2] = (grid + offset) * self.square
        return pts

    def describe(self) -> str:
        if self.kind == "checkerboard":
            return f"checkerboard {self.cols}x{self.rows} inner corners, {self.square:g} squares"
        return (
            f"ChArUco {self.cols}x{self.rows} squares, {self.square:g} squares, {self.marker:g} markers, "
            f"{self.dictionary}{' (legacy pattern)' if self.legacy else ''}"
        )

    # --- OpenCV objects -------------------------------------------------------------------
    def _charuco(self):
        cache = self.__dict__.get("_cv_board")
        if cache is None:
            dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
            board = cv2.aruco.CharucoBoard((self.cols, self.rows), self.square, self.marker, dictionary)
            board.setLegacyPattern(bool(self.legacy))
            detector = cv2.aruco.CharucoDetector(board)
            cache = (board, detector)
            object.__setattr__(self, "_cv_board", cache)
        return cache

    # --- detection ------------------------------------------------------------------------
    def detect(self, gray: np.ndarray, thorough: bool = True) -> Detection | None:
        """The board in a grayscale uint8 image, or None when it is not found (or too little of it).

        ``thorough``: where OpenCV's classic checkerboard detector fails, try the sector-based
        one (``findChessboardCornersSB``), which finds boards the classic one misses (blur, glare;
        on the Pose2Sim lab's images 26 of 28 instead of 24) but takes about 0.7 s per 1088x1920
        image even without a board; video frames, mostly without one, leave it out.
        """
        if gray.ndim == 3:
            gray = cv2.cvtColor(gray, cv2.COLOR_BGR2GRAY)
        if self.kind == "checkerboard":
            pts = self._detect_checkerboard(gray, thorough)
            if pts is None:
                return None
            return Detection(ids=np.arange(len(pts)), points=pts)
        _, detector = self._charuco()
        corners, ids, _, _ = detector.detectBoard(gray)
        if ids is None or len(ids) < MIN_CORNERS:
            return None
        ids = ids.reshape(-1).astype(np.int64)
        pts = corners.reshape(-1, 2).astype(np.float64)
        order = np.argsort(ids)
        ids, pts = ids[order], pts[order]
        if _collinear(self.object_points()[ids, :2]):
            return None
        return Detection(ids=ids, points=self._refine_charuco(gray, ids, pts))

    def _refine_charuco(self, gray: np.ndarray, ids: np.ndarray, pts: np.ndarray) -> np.ndarray:
        """Corners refined again with windows that stay clear of the markers.

        OpenCV's ChArUco corners come from the markers' homography refined with a window that may
        reach the markers' edges when the board is small in the image. Here each corner's window
        half size is its gap to the nearest marker as seen (its smallest spacing to a neighbouring
        corner times (1 - marker / square) / 2) less a pixel; corners with less than 3 pixels of
        gap keep OpenCV's position (a 3x3 window is too small for blur and noise). On synthetic
        views this halves the corner error of small boards (0.16 -> 0.09 px RMS).
        """
        c, _ = self.corner_grid
        col, row = ids % c, ids // c
        share = (1.0 - self.marker / self.square) / 2.0
        windows = np.zeros(len(ids), dtype=int)
        for j in range(len(ids)):
            near = (np.abs(col - col[j]) + np.abs(row - row[j])) == 1
            if near.any():
                gap = share * float(np.linalg.norm(pts[near] - pts[j], axis=1).min())
                windows[j] = int(min(np.floor(gap) - 1, 11)) if gap >= 3.0 else 0
        out = pts.copy()
        for win in np.unique(windows[windows > 0]):
            sel = windows == win
            refined = cv2.cornerSubPix(
                gray,
                pts[sel].astype(np.float32).reshape(-1, 1, 2),
                (int(win), int(win)),
                (-1, -1),
                _SUBPIX_CRITERIA,
            )
            out[sel] = refined.reshape(-1, 2)
        return out

    def _detect_checkerboard(self, gray: np.ndarray, thorough: bool = True) -> np.ndarray | None:
        size = (self.cols, self.rows)
        flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
        found, corners = cv2.findChessboardCorners(gray, size, flags=flags)
        if found:
            pts = corners.reshape(-1, 2)
            grid = pts.reshape(self.rows, self.cols, 2)
            spacing = min(
                np.linalg.norm(np.diff(grid, axis=1), axis=-1).min(),
                np.linalg.norm(np.diff(grid, axis=0), axis=-1).min(),
            )
            # The search window must stay within a square, or a neighbouring corner pulls it.
            win = int(np.clip(round(spacing / 4), 2, 11))
            corners = cv2.cornerSubPix(gray, corners, (win, win), (-1, -1), _SUBPIX_CRITERIA)
        elif thorough:
            # The sector-based detector finds boards the classic one misses (blur, glare) and is
            # sub-pixel accurate by itself.
            found, corners = cv2.findChessboardCornersSB(
                gray,
                size,
                flags=cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY,
            )
            if not found:
                return None
        else:
            return None
        grid = corners.reshape(self.rows, self.cols, 2).astype(np.float64)
        return self._canonical_order(gray, grid).reshape(-1, 2)

    def _canonical_order(self, gray: np.ndarray, grid: np.ndarray) -> np.ndarray:
        """(rows, cols, 2) corners in the order of the module docstring."""
        x_dir = (grid[:, -1] - grid[:, 0]).mean(axis=0)
        y_dir = (grid[-1, :] - grid[0, :]).mean(axis=0)
        if x_dir[0] * y_dir[1] - x_dir[1] * y_dir[0] < 0:
            grid = grid[:, ::-1]  # seen mirrored: number the columns from the other end
        if not self.orientation_ambiguous:
            first = _square_brightness(gray, grid, 0, 0)
            second = _square_brightness(gray, grid, 0, 1)
            if first > second:
                grid = grid[::-1, ::-1]
        return np.ascontiguousarray(grid)

    # --- pictures (synthetic views, printing) -----------------------------------------------
    def texture(self, px_per_square: int = 40, margin_px: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """A picture of the board and the (3, 3) homography board (x, y, 1) -> picture pixel.

        Pixel centres are at integer coordinates: a square of ``px_per_square`` pixels starting
        at pixel m spans m - 0.5 .. m + px_per_square - 0.5.
        """
        pps = int(px_per_square)
        margin = pps // 2 if margin_px is None else int(margin_px)
        if self.kind == "checkerboard":
            nx, ny = self.cols + 1, self.rows + 1
            img = np.full((ny * pps + 2 * margin, nx * pps + 2 * margin), 255, np.uint8)
            for j in range(ny):
                for i in range(nx):
                    # Square (1, 1), the first between inner corners, is dark.
                    if (i + j) % 2 == 0:
                        img[
                            margin + j * pps : margin + (j + 1) * pps,
                            margin + i * pps : margin + (i + 1) * pps,
                        ] = 0
            origin = margin + pps - 0.5  # the first inner corner
        else:
            board, _ = self._charuco()
            size = (self.cols * pps + 2 * margin, self.rows * pps + 2 * margin)
            img = board.generateImage(size, marginSize=margin, borderBits=1)
            origin = margin - 0.5
        s = pps / self.square
        H = np.array([[s, 0.0, origin], [0.0, s, origin], [0.0, 0.0, 1.0]])
        return img, H


def _square_brightness(gray: np.ndarray, grid: np.ndarray, r: int, c: int) -> float:
    """Mean grey level near the centre of the square between corners (r, c) and (r + 1, c + 1)."""
    quad = np.array([grid[r, c], grid[r, c + 1], grid[r + 1, c + 1], grid[r + 1, c]])
    centre = quad.mean(axis=0)
    # A quadrilateral half the square's size around its centre.
    inner = (centre + 0.5 * (quad - centre)).astype(np.int32)
    mask = np.zeros(gray.shape, np.uint8)
    cv2.fillConvexPoly(mask, inner, 1)
    values = gray[mask.astype(bool)]
    if values.size == 0:
        u, v = np.clip(np.round(centre).astype(int), 0, [gray.shape[1] - 1, gray.shape[0] - 1])
        return float(gray[v, u])
    return float(values.mean())


def _collinear(xy: np.ndarray) -> bool:
    """Whether the points (N, 2) lie on one line (no homography from them)."""
    centred = xy - xy.mean(axis=0)
    s = np.linalg.svd(centred, compute_uv=False)
    return s.size < 2 or s[1] < 1e-6 * max(s[0], 1e-12)
