"""Self-checks of a calibration: reprojection thresholds, image coverage, the verdict.

Verdict levels: "ok" < "warn" < "fail"; a camera's verdict is the worst of its checks, the
calibration's the worst of its cameras'. Thresholds (per camera, RMS over all its board corners):

=========================  =========  ==========  =========================================
check                      ok         warn        fail
=========================  =========  ==========  =========================================
reprojection RMS, px       <= 1.0     <= 3.0      > 3.0
reprojection RMS, mrad     <= 1.0     <= 3.0      > 3.0
views used (intrinsics)    >= 8       5 .. 7      < 5 (3 at the least are needed to solve)
views dropped as outliers  <= 1/3     > 1/3
image corners covered      all four   one missed  (warn only: a lens is still usable)
frames per camera (rig)    >= 3       1 .. 2
=========================  =========  ==========  =========================================

Why these numbers: a sharp board is located to 0.1-0.3 px, so a good lens model leaves an RMS of a
few tenths of a pixel; above 1 px the model (or a detection) is wrong somewhere. Body keypoints
are found to 5-10 px, so a calibration within 1 px (1 mrad: 1 mm at 1 m) adds nothing to the
triangulation error, one of 3 px starts to, one beyond is not fit to use. Distortion is only
constrained where the board has been: without the image corners, the model there is a guess.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

LEVELS = ("ok", "warn", "fail")
RMS_PX = (1.0, 3.0)  # (ok up to, warn up to)
RMS_MRAD = (1.0, 3.0)
MIN_VIEWS = (8, 5)  # intrinsics: (ok from, warn from)
MAX_DROPPED_SHARE = 1.0 / 3.0
MIN_FRAMES_PER_CAMERA = 3  # extrinsics: fewer is a warning
# A region of the image counts as covered when the board's outline has lain over this share of it.
MIN_REGION_COVERAGE = 0.10
REGION_NAMES = (
    ("top-left corner", "top edge", "top-right corner"),
    ("left edge", "centre", "right edge"),
    ("bottom-left corner", "bottom edge", "bottom-right corner"),
)
CORNER_REGIONS = ("top-left corner", "top-right corner", "bottom-left corner", "bottom-right corner")


def worst(levels) -> str:
    levels = list(levels)
    return max(levels, key=LEVELS.index) if levels else "ok"


def level_of(value: float, limits: tuple[float, float]) -> str:
    """ "ok" up to limits[0], "warn" up to limits[1], else "fail" (NaN fails)."""
    if not np.isfinite(value):
        return "fail"
    return "ok" if value <= limits[0] else "warn" if value <= limits[1] else "fail"


@dataclasses.dataclass
class Verdict:
    """A level and the reasons that are not "ok" (empty when all is well)."""

    level: str = "ok"
    reasons: list[str] = dataclasses.field(default_factory=list)

    def add(self, level: str, reason: str) -> None:
        if level != "ok":
            self.reasons.append(f"{level}: {reason}")
        self.level = worst([self.level, level])

    def to_dict(self) -> dict:
        return {"level": self.level, "reasons": list(self.reasons)}


def reprojection_verdict(rms_px: float, rms_mrad: float, verdict: Verdict | None = None) -> Verdict:
    verdict = verdict or Verdict()
    verdict.add(
        level_of(rms_px, RMS_PX),
        f"reprojection RMS {rms_px:.3f} px (ok <= {RMS_PX[0]:g}, warn <= {RMS_PX[1]:g})",
    )
    verdict.add(
        level_of(rms_mrad, RMS_MRAD),
        f"reprojection RMS {rms_mrad:.3f} mrad (ok <= {RMS_MRAD[0]:g}, warn <= {RMS_MRAD[1]:g})",
    )
    return verdict


@dataclasses.dataclass
class Coverage:
    """How much of the image the board covered, over all the views used.

    Attributes:
        fraction: covered share of the whole image.
        regions: share covered of each of the 3 x 3 regions, by name (``REGION_NAMES``).
    """

    fraction: float
    regions: dict[str, float]

    @property
    def uncovered(self) -> list[str]:
        """Regions (corners and edges; the centre too) the board never covered."""
        return [name for name, share in self.regions.items() if share < MIN_REGION_COVERAGE]

    def warning(self) -> str | None:
        missed = self.uncovered
        if not missed:
            return None
        corners = [m for m in missed if m in CORNER_REGIONS]
        head = (
            "the board never covered the image corners"
            if corners
            else "the board never covered parts of the image"
        )
        return (
            f"{head}: no corners detected in the {', '.join(missed)} (board over {100 * self.fraction:.0f}% "
            "of the image); the lens model is extrapolated there: add views with the board in those regions"
        )

    def to_dict(self) -> dict:
        return {"fraction": self.fraction, "regions": dict(self.regions), "uncovered": self.uncovered}


def image_coverage(point_sets, image_size: tuple[int, int], cell_px: int = 8) -> Coverage:
    """Coverage of a ``(width, height)`` image by the convex hulls of ``point_sets`` ((N, 2) each)."""
    width, height = image_size
    scale = 1.0 / cell_px
    mw, mh = max(1, int(np.ceil(width * scale))), max(1, int(np.ceil(height * scale)))
    mask = np.zeros((mh, mw), np.uint8)
    for pts in point_sets:
        pts = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
        if len(pts) < 3:
            continue
        hull = cv2.convexHull((pts * scale).astype(np.float32)).reshape(-1, 2)
        cv2.fillConvexPoly(mask, np.round(hull).astype(np.int32), 1)
    regions = {}
    xs = np.linspace(0, mw, 4).round().astype(int)
    ys = np.linspace(0, mh, 4).round().astype(int)
    for r in range(3):
        for c in range(3):
            cell = mask[ys[r] : ys[r + 1], xs[c] : xs[c + 1]]
            regions[REGION_NAMES[r][c]] = float(cell.mean()) if cell.size else 0.0
    return Coverage(fraction=float(mask.mean()), regions=regions)
