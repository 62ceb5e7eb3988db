"""Camera calibration (``lt-calibrate``): intrinsics from views of a board, a rig's extrinsics from a
board seen by several cameras at once.

- ``boards``: checkerboard and ChArUco boards, their corners, their detection (sub-pixel).
- ``sources``: a camera's frames (images or a video), the synchronisation checks, detection.
- ``intrinsics``: ``cv2.calibrateCamera`` with named outlier views, coverage, a verdict.
- ``extrinsics``: ``cv2.calibrateMultiview`` -> ``RigCalibration`` (world on the board or floor).
- ``rig``: ``RigCalibration`` / ``CameraReport``, shared by every extrinsic method.
- ``checks``: the thresholds of the ok / warn / fail verdicts.
- ``plot``: the rig as a PNG; ``synthetic``: rendered board views in known cameras (tests).

Every bad input raises ``CalibrationError`` (a ``ValueError``) with a message for the user.
"""

from lt_core.calibration.boards import BOARD_KINDS, Board, Detection, parse_size
from lt_core.calibration.checks import Coverage, Verdict, image_coverage
from lt_core.calibration.errors import CalibrationError
from lt_core.calibration.extrinsics import calibrate_board_extrinsics
from lt_core.calibration.intrinsics import DISTORTION_MODELS, IntrinsicsResult, calibrate_intrinsics
from lt_core.calibration.rig import BoardPose, CameraReport, RigCalibration
from lt_core.calibration.sources import (
    CameraDetections,
    CameraSource,
    check_synchronised,
    detect_board,
    parse_source,
    parse_sources,
)

__all__ = [
    "BOARD_KINDS",
    "DISTORTION_MODELS",
    "Board",
    "BoardPose",
    "CalibrationError",
    "CameraDetections",
    "CameraReport",
    "CameraSource",
    "Coverage",
    "Detection",
    "IntrinsicsResult",
    "RigCalibration",
    "Verdict",
    "calibrate_board_extrinsics",
    "calibrate_intrinsics",
    "check_synchronised",
    "detect_board",
    "image_coverage",
    "parse_size",
    "parse_source",
    "parse_sources",
]
