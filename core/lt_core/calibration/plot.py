"""A picture of a calibrated rig: camera frusta, their names and errors, the board poses (PNG)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lt_core.calibration.rig import RigCalibration

_LEVEL_COLOURS = {"ok": "tab:green", "warn": "tab:orange", "fail": "tab:red"}


def plot_rig(result: RigCalibration, path, *, title: str | None = None, dpi: int = 110) -> Path:
    """Write the rig as a PNG at ``path`` (3D view and top view); returns the path.

    Frusta are drawn to a depth of a quarter of the rig's size, coloured by each camera's verdict;
    board poses as outlines (the world-defining one thicker) or, without a board, the world points.

    Raises:
        ImportError: matplotlib is not installed (``pip install matplotlib``).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    path = Path(path)
    cams = result.cameras
    centres = np.array([c.center for c in cams])
    extra = []
    if result.board_poses and result.board is not None:
        for pose in result.board_poses:
            extra.append(result.board.outline @ pose.R.T + pose.t)
    if result.points_world is not None and len(result.points_world):
        extra.append(np.asarray(result.points_world, dtype=np.float64).reshape(-1, 3))
    everything = np.concatenate([centres] + extra) if extra else centres
    size = float(np.ptp(everything, axis=0).max()) or 1.0
    depth = 0.25 * size

    fig = plt.figure(figsize=(13, 6.2))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    for cam, report in zip(cams, result.reports):
        colour = _LEVEL_COLOURS.get(report.verdict.level, "tab:blue")
        w, h = cam.width - 1, cam.height - 1
        corners_px = np.array([[0, 0], [w, 0], [w, h], [0, h]], dtype=np.float64)
        rays = np.linalg.solve(cam.K, np.concatenate([corners_px, np.ones((4, 1))], axis=1).T).T
        far = cam.center + (rays * depth) @ cam.R  # camera -> world: R^T x
        c = cam.center
        for a in (ax3, ax2):
            dims = slice(0, 3) if a is ax3 else slice(0, 2)
            for p in far:
                a.plot(*np.stack([c, p])[:, dims].T, color=colour, lw=0.8)
            loop = np.concatenate([far, far[:1]])
            a.plot(*loop[:, dims].T, color=colour, lw=1.2)
        label = f"{cam.name}\n{report.rms_px:.2f} px / {report.rms_mrad:.2f} mrad"
        ax3.text(*c, cam.name, fontsize=8)
        ax2.annotate(label, c[:2], fontsize=7, xytext=(3, 3), textcoords="offset points")
    if result.board_poses and result.board is not None:
        for pose in result.board_poses:
            outline = result.board.outline @ pose.R.T + pose.t
            loop = np.concatenate([outline, outline[:1]])
            main = pose.label == result.origin
            kw = {"color": "k" if main else "0.55", "lw": 2.0 if main else 0.6}
            ax3.plot(*loop.T, **kw)
            ax2.plot(*loop[:, :2].T, **kw)
    if result.points_world is not None and len(result.points_world):
        pts = np.asarray(result.points_world).reshape(-1, 3)
        ax3.scatter(*pts.T, s=1, color="0.4")
        ax2.scatter(*pts[:, :2].T, s=1, color="0.4")
    if result.path_world is not None and np.isfinite(result.path_world).any():
        # The person's path and, the world being on the floor, the floor under the rig.
        trail = np.asarray(result.path_world)
        for a, dims in ((ax3, slice(0, 3)), (ax2, slice(0, 2))):
            a.plot(*trail[:, dims].T, color="tab:purple", lw=1.5, label="the person's path (pelvis)")
        lo, hi = centres[:, :2].min(axis=0), centres[:, :2].max(axis=0)
        floor = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]], [lo[0], lo[1]]])
        ax3.plot(floor[:, 0], floor[:, 1], np.zeros(len(floor)), color="tab:brown", lw=0.8, label="floor")
        ax2.legend(fontsize=7, loc="lower right")
    # World axes at the origin.
    for axis, colour in zip(np.eye(3) * 0.15 * size, ("r", "g", "b")):
        ax3.plot(*np.stack([np.zeros(3), axis]).T, color=colour, lw=2)
        ax2.plot(*np.stack([np.zeros(2), axis[:2]]).T, color=colour, lw=2)
    lo, hi = everything.min(axis=0), everything.max(axis=0)
    mid, half = (lo + hi) / 2, 0.6 * size
    ax3.set_xlim(mid[0] - half, mid[0] + half)
    ax3.set_ylim(mid[1] - half, mid[1] + half)
    ax3.set_zlim(mid[2] - half, mid[2] + half)
    unit = result.unit
    ax3.set_xlabel(f"X ({unit})")
    ax3.set_ylabel(f"Y ({unit})")
    ax3.set_zlabel(f"Z ({unit})")
    ax2.set_aspect("equal", adjustable="datalim")
    ax2.set_xlabel(f"X ({unit})")
    ax2.set_ylabel(f"Y ({unit})")
    ax2.set_title("top view (X-Y)", fontsize=9)
    ax2.grid(alpha=0.3)
    fig.suptitle(
        title
        or f"{result.method} calibration: {len(cams)} cameras, RMS {result.rms_px:.2f} px, "
        f"verdict {result.overall_verdict()}\nworld: {result.world}",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
