"""Pictures of skeletons: reprojected onto camera images, tiled, in 3D, and as an animated GIF.

Used by the demos and by anyone who wants to look at a result. Everything takes plain numpy
arrays in the cameras' world unit (mm for the Human3.6M-format data); nothing here needs ROS.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from ..skeleton import BONES, JOINT_NAMES

# BGR-free: every colour here is RGB, the images are RGB.
TRUTH_RGB = (235, 235, 235)
ESTIMATE_RGB = (255, 140, 0)
_LEFT = tuple(i for i, name in enumerate(JOINT_NAMES) if name.startswith("left_"))


def draw_skeleton(
    image: np.ndarray,
    uv: np.ndarray,
    valid: np.ndarray | None = None,
    *,
    color=ESTIMATE_RGB,
    thickness: int = 2,
) -> np.ndarray:
    """Draw the bones and joints of one skeleton on an RGB ``image`` (H, W, 3) uint8, in place.

    uv: (J, 2) pixel coordinates; valid: (J,) bool (bones with an invalid or non-finite end are
    skipped). Left-side joints are drawn filled, right-side ones hollow, so sides can be told apart.
    """
    uv = np.asarray(uv, dtype=np.float64)
    ok = (
        np.isfinite(uv).all(axis=1)
        if valid is None
        else (np.asarray(valid, bool) & np.isfinite(uv).all(axis=1))
    )
    limit = 4 * max(image.shape[:2])  # keep OpenCV's integer coordinates sane for wild points
    pts = np.clip(np.nan_to_num(uv), -limit, limit).round().astype(np.int32)
    for a, b in BONES:
        if ok[a] and ok[b]:
            cv2.line(image, tuple(pts[a]), tuple(pts[b]), color, thickness, cv2.LINE_AA)
    radius = max(2, thickness + 1)
    for j in np.flatnonzero(ok):
        cv2.circle(image, tuple(pts[j]), radius, color, -1 if j in _LEFT else 1, cv2.LINE_AA)
    return image


def overlay_views(
    images: Sequence[np.ndarray],
    cameras,
    estimate: np.ndarray | None,
    truth: np.ndarray | None = None,
    *,
    valid: np.ndarray | None = None,
    tile_width: int = 320,
    labels: Sequence[str] | None = None,
) -> np.ndarray:
    """The skeleton(s) reprojected onto each view, views tiled in a grid (2 columns from 4 views).

    images: per camera RGB (H, W, 3) uint8; cameras: lt_core Cameras (with distortion) of those
    images; estimate, truth: (J, 3) world points or None; valid: (J,) of the estimate.
    Returns an RGB uint8 image.
    """
    tiles = []
    for k, (img, cam) in enumerate(zip(images, cameras)):
        canvas = np.ascontiguousarray(img.copy())
        thick = max(2, round(canvas.shape[1] / tile_width * 1.5))
        if truth is not None:
            draw_skeleton(canvas, cam.project(np.asarray(truth, float)), color=TRUTH_RGB, thickness=thick + 2)
        if estimate is not None:
            draw_skeleton(
                canvas, cam.project(np.asarray(estimate, float)), valid, color=ESTIMATE_RGB, thickness=thick
            )
        scale = tile_width / canvas.shape[1]
        tile = cv2.resize(canvas, (tile_width, round(canvas.shape[0] * scale)), interpolation=cv2.INTER_AREA)
        if labels is not None:
            cv2.putText(
                tile, str(labels[k]), (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA
            )
        tiles.append(tile)
    if not tiles:
        raise ValueError("overlay_views needs at least one image")
    return _tile_grid(tiles)


def save_gif(frames: Sequence[np.ndarray], path, fps: float = 10.0) -> Path:
    """Write RGB uint8 frames as a looping animated GIF (Pillow, which matplotlib brings)."""
    from PIL import Image

    if not frames:
        raise ValueError("save_gif needs at least one frame")
    path = Path(path)
    images = [
        Image.fromarray(np.asarray(f, dtype=np.uint8)).convert(
            "P", palette=Image.Palette.ADAPTIVE, colors=128
        )
        for f in frames
    ]
    images[0].save(
        path, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0, optimize=True
    )
    return path


def save_figure(
    path,
    views: np.ndarray,
    estimate: np.ndarray | None,
    truth: np.ndarray | None,
    *,
    title: str = "",
    valid: np.ndarray | None = None,
) -> Path:
    """A PNG with the tiled camera views (``overlay_views``) beside a 3D view of both skeletons."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(13, 6))
    ax = fig.add_axes([0.0, 0.0, 0.58, 0.92])
    ax.imshow(views)
    ax.set_axis_off()
    ax3 = fig.add_axes([0.60, 0.05, 0.39, 0.85], projection="3d")
    for pose, color, width, name in ((truth, "0.45", 4, "truth"), (estimate, "tab:orange", 2, "estimate")):
        if pose is None:
            continue
        pose = np.asarray(pose, float)
        ok = np.isfinite(pose).all(axis=1) & (
            np.ones(len(pose), bool) if valid is None or name == "truth" else np.asarray(valid, bool)
        )
        for a, b in BONES:
            if ok[a] and ok[b]:
                ax3.plot(*pose[[a, b]].T, color=color, lw=width)
        ax3.plot([], [], color=color, lw=width, label=name)
    ref = truth if truth is not None else estimate
    if ref is not None and np.isfinite(ref).any():
        centre = np.nanmean(np.asarray(ref, float), axis=0)
        half = 1000.0
        ax3.set_xlim(centre[0] - half, centre[0] + half)
        ax3.set_ylim(centre[1] - half, centre[1] + half)
        ax3.set_zlim(centre[2] - half, centre[2] + half)
    return _finish_figure(plt, fig, ax3, title, path)


def _finish_figure(plt, fig, ax3, title: str | None, path) -> Path:
    """Label the 3D view (mm), add its legend and the title, save ``fig`` to ``path`` and close it."""
    ax3.set_xlabel("x (mm)")
    ax3.set_ylabel("y (mm)")
    ax3.set_zlabel("z (mm)")
    ax3.legend(loc="upper left", fontsize=9)
    if title:
        fig.suptitle(title, fontsize=11)
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


# --- several people: a colour and a label per track id ----------------------------------------

# One colour per track id (RGB), cycling; none is white or grey (the truth's colours). Track 1 is
# the single estimate's orange.
TRACK_RGB = (
    (255, 140, 0),
    (0, 190, 255),
    (235, 50, 200),
    (70, 215, 70),
    (255, 60, 60),
    (150, 100, 255),
    (255, 230, 0),
    (0, 165, 145),
)
_HEAD = tuple(JOINT_NAMES.index(n) for n in ("head_top", "nose") if n in JOINT_NAMES)


def track_color(track_id: int) -> tuple[int, int, int]:
    """The RGB colour of a track id (ids start at 1; the palette cycles)."""
    return TRACK_RGB[(int(track_id) - 1) % len(TRACK_RGB)]


def label_anchor(uv: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray | None:
    """Where a person's label goes in an image: its head (head top, else nose), else its highest
    valid joint (smallest v); None when no joint is valid and finite. uv: (J, 2) pixels."""
    uv = np.asarray(uv, dtype=np.float64)
    ok = np.isfinite(uv).all(axis=1)
    if valid is not None:
        ok &= np.asarray(valid, bool)
    for j in _HEAD:
        if j < len(uv) and ok[j]:
            return uv[j]
    if not ok.any():
        return None
    idx = np.flatnonzero(ok)
    return uv[idx[np.argmin(uv[idx, 1])]]


def draw_label(image: np.ndarray, text: str, anchor, color, scale: float = 0.5) -> np.ndarray:
    """``text`` centred just above ``anchor`` (x, y pixels) on an RGB image, in place: ``color`` on
    a dark outline, kept inside the image."""
    font, thick = cv2.FONT_HERSHEY_SIMPLEX, max(1, round(2 * scale))
    (w, h), _ = cv2.getTextSize(text, font, scale, thick)
    x = int(np.clip(float(anchor[0]) - w / 2, 2, max(2, image.shape[1] - w - 2)))
    y = int(np.clip(float(anchor[1]) - 0.6 * h - 4, h + 2, max(h + 2, image.shape[0] - 2)))
    cv2.putText(image, text, (x, y), font, scale, (0, 0, 0), thick + 2, cv2.LINE_AA)
    cv2.putText(image, text, (x, y), font, scale, tuple(int(c) for c in color), thick, cv2.LINE_AA)
    return image


def _tile_grid(tiles: list[np.ndarray]) -> np.ndarray:
    """Tiles in a grid (2 columns from 2 or 4, else up to 3), padded to one height."""
    if not tiles:
        raise ValueError("needs at least one image")
    height = max(t.shape[0] for t in tiles)
    tiles = [np.pad(t, ((0, height - t.shape[0]), (0, 0), (0, 0))) for t in tiles]
    cols = 2 if len(tiles) in (2, 4) else min(len(tiles), 3)
    rows = -(-len(tiles) // cols)
    tiles += [np.zeros_like(tiles[0])] * (rows * cols - len(tiles))
    return np.concatenate(
        [np.concatenate(tiles[r * cols : (r + 1) * cols], axis=1) for r in range(rows)], axis=0
    )


def overlay_people(
    images: Sequence[np.ndarray],
    cameras,
    people: Sequence[tuple[int, np.ndarray, np.ndarray | None]],
    truth: np.ndarray | None = None,
    *,
    tile_width: int = 320,
    labels: Sequence[str] | None = None,
) -> np.ndarray:
    """Every person reprojected onto each view in its track's colour, its id above its head.

    people: (track_id, (J, 3) world points, (J,) valid or None) per person; truth: (J, 3) or None
    (drawn white under them); the rest as :func:`overlay_views`. Returns an RGB uint8 image.
    """
    tiles = []
    for k, (img, cam) in enumerate(zip(images, cameras)):
        canvas = np.ascontiguousarray(img.copy())
        thick = max(2, round(canvas.shape[1] / tile_width * 1.5))
        if truth is not None:
            draw_skeleton(canvas, cam.project(np.asarray(truth, float)), color=TRUTH_RGB, thickness=thick + 2)
        anchors = []
        for track_id, points, valid in people:
            uv = cam.project(np.asarray(points, float))
            draw_skeleton(canvas, uv, valid, color=track_color(track_id), thickness=thick)
            anchors.append((track_id, label_anchor(uv, valid)))
        scale = tile_width / canvas.shape[1]
        tile = cv2.resize(canvas, (tile_width, round(canvas.shape[0] * scale)), interpolation=cv2.INTER_AREA)
        # After the resize: labels of one size in every tile, about 4 % of its height (a Hershey
        # simplex digit is ~22 px tall at scale 1), legible where the tiles are shown small.
        text_scale = max(0.5, 0.04 * tile.shape[0] / 22.0)
        for track_id, anchor in anchors:
            inside = (
                anchor is not None and 0 <= anchor[0] < canvas.shape[1] and 0 <= anchor[1] < canvas.shape[0]
            )
            if inside:
                draw_label(tile, str(track_id), np.asarray(anchor) * scale, track_color(track_id), text_scale)
        if labels is not None:
            cv2.putText(
                tile, str(labels[k]), (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA
            )
        tiles.append(tile)
    if not tiles:
        raise ValueError("overlay_people needs at least one image")
    return _tile_grid(tiles)


def save_people_figure(
    path,
    views: np.ndarray,
    people: Sequence[tuple[int, np.ndarray, np.ndarray | None]],
    truth: np.ndarray | None,
    *,
    title: str = "",
    truth_name: str = "truth",
) -> Path:
    """A PNG with the tiled views (:func:`overlay_people`) beside a 3D view of every person in its
    track's colour (legend "id N") and the truth (or reference) in grey; the 3D box holds them all."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # The figure fits the views' shape: taller for portrait cameras, the 3D view beside them.
    aspect = views.shape[1] / max(1, views.shape[0])
    height = 6.0 if aspect >= 1 else 9.0
    views_w, side_w = 0.92 * height * aspect, 6.0
    width = views_w + side_w
    fig = plt.figure(figsize=(width, height))
    ax = fig.add_axes([0.0, 0.0, views_w / width, 0.92])
    ax.imshow(views)
    ax.set_axis_off()
    ax3 = fig.add_axes([views_w / width + 0.01, 0.05, side_w / width - 0.02, 0.85], projection="3d")
    shown = []
    poses = [(truth, None, "0.45", 4, truth_name)] if truth is not None else []
    poses += [(p, v, np.array(track_color(t)) / 255.0, 2, f"id {t}") for t, p, v in people]
    for pose, valid, color, width, name in poses:
        pose = np.asarray(pose, float)
        ok = np.isfinite(pose).all(axis=1)
        if valid is not None:
            ok &= np.asarray(valid, bool)
        for a, b in BONES:
            if ok[a] and ok[b]:
                ax3.plot(*pose[[a, b]].T, color=color, lw=width)
        ax3.plot([], [], color=color, lw=width, label=name)
        shown.append(pose[ok])
    points = np.concatenate(shown) if shown else np.zeros((0, 3))
    if len(points):
        lo, hi = points.min(axis=0), points.max(axis=0)
        centre, half = (lo + hi) / 2, max(1000.0, 0.55 * float(np.max(hi - lo)))
        for setter, c in zip((ax3.set_xlim, ax3.set_ylim, ax3.set_zlim), centre):
            setter(c - half, c + half)
    return _finish_figure(plt, fig, ax3, title, path)
