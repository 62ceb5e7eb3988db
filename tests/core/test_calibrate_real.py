"""Intrinsics from the Pose2Sim lab's real checkerboard images, against the lab's Qualisys calibration.

The vendored images (core/lt_core/data/pose2sim_demo/calibration/intrinsics/, 7 per camera, 4x7
inner corners, 60 mm squares, 1088x1920) are calibrated like ``lt-calibrate intrinsics`` does and
compared with ``Calib.qca.txt`` read through ``load_qualisys_calibration``.

Measured on all four cameras (``python tests/core/test_calibrate_real.py`` prints the table):
focal lengths within 0.45 % of Qualisys' (7.5 px), principal points 13 to 46 px from them, all
four cameras' principal points within 7 px of one another (the cameras are one model), RMS
0.21-0.22 px. 5-7 views of a board that never reached the image corners pin the focal length
well but the principal point only to tens of pixels, hence the bounds: 1 % and 60 px.
"""

from pathlib import Path

import pytest

from lt_core.calibration import Board, calibrate_intrinsics, detect_board, parse_source
from lt_core.camera import load_qualisys_calibration

DATA = Path(__file__).resolve().parents[2] / "core" / "lt_core" / "data" / "pose2sim_demo" / "calibration"
BOARD = Board("checkerboard", 4, 7, 0.06)
FOCAL_BOUND = 0.01
PRINCIPAL_POINT_BOUND_PX = 60.0


def _calibrate(camera: str, model: str = "plumb_bob"):
    source = parse_source(f"{camera}={DATA / 'intrinsics'}/{camera}_*_int.jpg")
    det = detect_board(source, BOARD)
    return det, calibrate_intrinsics(det, BOARD, model=model)


def _qualisys():
    return {c.name.replace("_", ""): c for c in load_qualisys_calibration(DATA / "Calib.qca.txt")}


def test_the_images_are_vendored_with_their_licence():
    images = sorted((DATA / "intrinsics").glob("cam0?_0?_int.jpg"))
    assert len(images) == 28
    source = (DATA.parent / "SOURCE.md").read_text()
    assert "calibration/intrinsics/" in source and "BSD 3-Clause" in source


@pytest.mark.parametrize("camera", ["cam01", "cam03"])
def test_real_intrinsics_agree_with_qualisys(camera):
    det, result = _calibrate(camera)
    ref = _qualisys()[camera]
    cam = result.camera
    assert (cam.width, cam.height) == (ref.width, ref.height) == (1088, 1920)
    assert len(det.found) == 7  # the classic detector finds 6 of cam01's, 7 of cam03's 7 without help
    assert abs(cam.fx / ref.fx - 1) < FOCAL_BOUND and abs(cam.fy / ref.fy - 1) < FOCAL_BOUND
    assert abs(cam.cx - ref.cx) < PRINCIPAL_POINT_BOUND_PX and abs(cam.cy - ref.cy) < PRINCIPAL_POINT_BOUND_PX
    assert result.rms_px < 0.4 and not result.dropped
    # The board never reached some image corners: the verdict says so (and names them).
    assert result.verdict.level == "warn"
    assert any("never covered the image corners" in r for r in result.verdict.reasons)


def table(model: str = "plumb_bob") -> str:
    refs = _qualisys()
    lines = [
        f"model {model}",
        "| camera | views (found/7) | fx | fx QTM | dfx | dfx % | fy | fy QTM | dfy % "
        "| cx | cx QTM | dcx | cy | cy QTM | dcy | RMS px |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name in ("cam01", "cam02", "cam03", "cam04"):
        det, res = _calibrate(name, model)
        c, r = res.camera, refs[name]
        lines.append(
            f"| {name} | {len(res.views)} ({len(det.found)}) | {c.fx:.1f} | {r.fx:.1f} | "
            f"{c.fx - r.fx:+.1f} | "
            f"{100 * (c.fx / r.fx - 1):+.2f} | {c.fy:.1f} | {r.fy:.1f} | {100 * (c.fy / r.fy - 1):+.2f} | "
            f"{c.cx:.1f} | {r.cx:.1f} | {c.cx - r.cx:+.1f} | {c.cy:.1f} | {r.cy:.1f} | {c.cy - r.cy:+.1f} | "
            f"{res.rms_px:.3f} |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    print(table("plumb_bob"))
    print()
    print(table("k1k2p1p2"))
