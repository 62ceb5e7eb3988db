"""Two people in the real lab: the vendored balancing trial with a second participant composited
into all four views (``balancing_two``).

    python -m lt_core.datasets.composite --out runs/composite/balancing_two

The only real footage the project vendors (Pose2Sim's balancing trial, :mod:`.pose2sim`) shows
one participant. This module makes a two-person version of it from its own pixels, geometrically
consistent across the four calibrated views:

- **Who**: the second participant is the same subject at another time of the trial, moved in the
  world by a fixed translation :data:`TRANSLATION_M`. Composited frame ``f`` shows the subject of
  frame ``f`` and, moved, the subject of frame :func:`source_frames` ``(f)``: ``f + 50`` while
  that is in the trial, then reflected at its end (frames 50, 51, ... 99, 98, ... 49): always
  half the trial away at first, continuous (no jump back to frame 0, which would teleport the
  second person by the subject's 0.8 m drift along the force plate).
- **Where**: :data:`TRANSLATION_M` = (-1.1, 0, 0) m (world frame of the calibration, z up: on
  the floor, no change of height; along the force plate, towards cam_03 and cam_04). Chosen by
  projecting the moved reference into the cameras over the trial (the JSON's ``placement``): the
  pelvises are 0.72-1.49 m apart (mean 0.95 m: the subject's own drift of 0.8 m along x adds to T
  or takes from it); the second person is wholly in view of cam_02 in every frame, of cam_03 in
  97 and of cam_01 in 85, and cut by the left edge of cam_04's portrait frame (wholly in 8); it
  stands behind the first in cam_01 and cam_02 (occluded by them), in front in cam_03 and cam_04
  (occluding them: their joint boxes overlap in 55 and 100 frames). The portrait views are
  narrow: no T of 1 m or more keeps the second person wholly in all four; sideways (world +-y) it
  leaves two of them. (-1.3, 0.5, 0) m stands them farther apart (mean 1.26 m) but leaves the
  second person in front and wholly seen in one view only (cam_03), where BlazePose's person
  detector, which finds one person per view in this footage, never proposes it in a second view
  at once: the pipeline never sees it. With (-1.1, 0, 0) it is proposed in cam_03 and cam_04.
- **How (pixels)**: drawn target pixel by target pixel. Each pixel near the moved body takes the
  depth of the bone it shows (:func:`body_depth`: the body as capsules around the reference's
  bones, the nearest covering one), and is read from the source frame where that point was
  before the move (:func:`moved_source_pixels`; undistorted pixels, the lens applied again with
  the camera's model). One plane through the source pelvis facing the camera
  (:func:`plane_homography`, ``H = K (I + R T n^T / d) K^-1``) was the first approximation but
  is not good enough here: the body's depth extent (arms out, +-0.4 m) times a 1.1 m move seen
  from 2.5-4 m puts the moved joints 2-24 px off in the median and up to 100 px for the
  cameras it comes near (:func:`homography_error`, the JSON's ``homography_error_px``). The
  bones' depths read the joints exactly (the 6-22 % of joints the moved body hides aside) and
  the skin the image shows 2-10 px off in the median (the body's thickness: the surface is a few
  cm in front of the bone's axis), up to 34 px.
- **Masks**: BlazePose's landmark model's segmentation (logits for its 256 x 256 crop; the crop
  from the reference 3D through :func:`lt_core.pipeline.blazepose.rois_from_3d`), made firmer
  (:data:`MASK_EDGES`), read back into the frame through the crop's camera and feathered
  (:data:`FEATHER_SIGMA_PX`).
- **Depth order**: per pixel, the person whose body (:func:`body_depth`) is nearer is in front:
  the moved person is pasted over the frame where it is nearer, elsewhere only where the frame's
  own subject (its mask, dilated by :data:`OCCLUDER_DILATE_PX`) is absent. Per camera the
  pelvises order the people the same way in every frame (the JSON's
  ``frames_person_2_pelvis_nearer``).

Written (:func:`composite_trial`, a no-op when the folder is current): ``videos/cam01.mp4`` ...
``cam04.mp4`` (the trial's names, sizes, 60 fps and 100 frames; two are 1080 wide as the trial's
are, padded back to the calibrated 1088 by the readers), ``calibration/`` (the trial's files,
copied unchanged), ``reference_two.npz`` (``points`` (F, 2, 17, 3) metres: person 0 the trial's
reference, person 1 the source frame's + T; ``source_frames``, ``translation_m``,
``camera_names``) and ``composite.json`` (T, the time mapping, the source, the placement, the
warps' errors, what the cache compares). Videos: MPEG-4 part 2 (``mp4v``, the encoder OpenCV's
wheels carry; 37-38 dB PSNR on these frames), the same bytes on every run on one machine.
``lt-bag from-video`` and ``lt_core.tools.evaluate_footage --trial balancing_two`` read them.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import shutil
from pathlib import Path

import cv2
import numpy as np

from lt_core.camera import Camera, load_rig, pad_to_camera
from lt_core.datasets.pose2sim import DemoTrial, demo_trial
from lt_core.skeleton import JOINT_NAMES, PELVIS

__all__ = [
    "NAME",
    "SOURCE_TRIAL",
    "TIME_OFFSET",
    "TRANSLATION_M",
    "Compositor",
    "body_depth",
    "cache_key",
    "composite_demo_trial",
    "composite_trial",
    "contact_sheet",
    "homography_error",
    "is_current",
    "load_composite_reference",
    "moved_source_pixels",
    "placement",
    "plane_homography",
    "source_frames",
    "warp_points",
]

NAME = "balancing_two"
SOURCE_TRIAL = "balancing"
TRANSLATION_M = (-1.1, 0.0, 0.0)
TIME_OFFSET = 50
DEFAULT_DIR = Path("runs") / "composite" / NAME
# Bumped when the output changes meaning; the cache also compares this file's own digest.
FORMAT_VERSION = 1
VIDEO_FOURCC = "mp4v"
MANIFEST = "composite.json"
REFERENCE_FILE = "reference_two.npz"
# Mask: BlazePose's segmentation probability, made a little firmer (a smoothstep between these),
# then blurred in the frame (the feather: the pasted edge blends over about 2 sigma each side).
MASK_EDGES = (0.25, 0.75)
FEATHER_SIGMA_PX = 1.5
# The frame's own subject as an occluder: its mask dilated by this (its edge pixels, hair and
# hands the segmentation misses by a pixel or two, stay the subject's).
OCCLUDER_DILATE_PX = 3
# Target pixels composited: those of the moved person's tracking crop (rois_from_3d, 2.75 x the
# body's projected radius, plus a margin) within REACH capsule radii of its bones (found on a grid
# of COARSE_STEP pixels, one grid cell added around): hands and feet reach about 5 radii of the
# forearms' and shanks' capsules beyond the wrists and ankles; the mask is zero farther out.
BOX_MARGIN_PX = 16
REACH = 6.0
COARSE_STEP = 8
# Remap coordinate of "no source" (as lt_core.camera.REMAP_OUTSIDE: far outside every image).
OUTSIDE = -1.0e4


def source_frames(num_frames: int, offset: int = TIME_OFFSET) -> np.ndarray:
    """(num_frames,) the source frame of the second person for each composited frame: ``f +
    offset`` reflected at the trial's end (``2 (F - 1) - (f + offset)`` past it), so the second
    person moves continuously (it turns back at the trial's end: no jump, no repeated frame)."""
    if num_frames < 1 or not 0 <= offset < num_frames:
        raise ValueError(f"need num_frames >= 1 and 0 <= offset < num_frames, got {num_frames}, {offset}")
    i = np.arange(num_frames) + offset
    last = num_frames - 1
    return np.where(i <= last, i, 2 * last - i).astype(np.int64)


def plane_normal(camera: Camera, anchor, plane: str = "vertical") -> np.ndarray:
    """(3,) world unit normal of the plane through ``anchor`` that faces ``camera``.

    ``"vertical"``: the horizontal direction from the anchor to the camera (world z up; a
    standing body is closest to a vertical plane: head and feet lie in it); ``"ray"``: the
    direction to the camera; ``"fronto"``: against the optical axis (fronto-parallel)."""
    anchor = np.asarray(anchor, dtype=np.float64)
    if plane == "fronto":
        n = -camera.R[2]
    else:
        n = camera.center - anchor
        if plane == "vertical":
            n = np.array([n[0], n[1], 0.0])
        elif plane != "ray":
            raise ValueError(f"plane must be 'vertical', 'ray' or 'fronto', got {plane!r}")
    return n / np.linalg.norm(n)


def plane_homography(camera: Camera, anchor, translation, plane: str = "vertical") -> np.ndarray:
    """(3, 3) homography of ``camera``'s undistorted (pinhole) pixels that moving the plane through
    ``anchor`` (world, facing the camera, see :func:`plane_normal`) by ``translation`` induces.

    A plane point x (camera frame) with ``n_c . x = d`` moves to ``x + R T = (I + R T n_c^T / d) x``,
    so its pixel moves by ``H = K (I + R T n_c^T / d) K^-1``: exact for points on the plane, off
    by the parallax of the others (``|R T| * depth offset / depth^2``, see :func:`homography_error`).
    """
    n_c = camera.R @ plane_normal(camera, anchor, plane)
    d = float(n_c @ camera.world_to_camera(np.asarray(anchor, dtype=np.float64)))
    move = camera.R @ np.asarray(translation, dtype=np.float64)
    return camera.K @ (np.eye(3) + np.outer(move, n_c) / d) @ np.linalg.inv(camera.K)


def _apply_h(H: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """(..., 2) points through the (3, 3) homography H."""
    u, v = uv[..., 0], uv[..., 1]
    w = H[2, 0] * u + H[2, 1] * v + H[2, 2]
    return np.stack(
        [(H[0, 0] * u + H[0, 1] * v + H[0, 2]) / w, (H[1, 0] * u + H[1, 1] * v + H[1, 2]) / w], axis=-1
    )


def warp_points(camera: Camera, H: np.ndarray, uv) -> np.ndarray:
    """(..., 2) pixels of ``camera``'s image -> where the plane warp ``H`` (pinhole pixels) puts
    them: undistort, apply H, distort."""
    return camera.distort_points(_apply_h(H, camera.undistort_points(np.asarray(uv, dtype=np.float64))))


# The body as capsules around the bones (joint pair, radius in metres): which bone a pixel of the
# person shows, and so its depth (the bone's centreline). Sizes of an adult: thigh 8 cm, shank
# 6 cm, upper arm 5 cm, forearm 4 cm, the trunk about its spine 14 cm and along its sides 7 cm.
BODY_CAPSULES: tuple[tuple[int, int, float], ...] = (
    (0, 1, 0.06),
    (1, 2, 0.08),
    (2, 6, 0.09),
    (5, 4, 0.06),
    (4, 3, 0.08),
    (3, 6, 0.09),
    (6, 7, 0.14),
    (7, 8, 0.14),
    (2, 12, 0.07),
    (3, 13, 0.07),
    (8, 16, 0.07),
    (9, 16, 0.09),
    (8, 12, 0.07),
    (8, 13, 0.07),
    (12, 11, 0.05),
    (13, 14, 0.05),
    (11, 10, 0.04),
    (14, 15, 0.04),
)


def body_depth(camera: Camera, points, uv_pinhole, *, with_reach: bool = False):
    """Depth (camera z, the points' unit) of the body of skeleton ``points`` (J, 3) at pinhole
    pixels ``uv_pinhole`` (..., 2): the centreline depth of the nearest of :data:`BODY_CAPSULES`
    covering the pixel (self-occlusion: an arm in front of the trunk wins), else of the capsule
    nearest relative to its projected radius (hands, feet, hair beyond the capsules). Depth along a
    bone is interpolated perspective-correctly (1 / z linear in the image). ``inf`` where no bone
    is in front of the camera.

    ``with_reach``: also return (...) the distance to the nearest capsule's axis over its
    projected radius where no capsule covers the pixel (0 where one does).
    """
    uv = np.asarray(uv_pinhole, dtype=np.float64)
    X = np.asarray(points, dtype=np.float64)
    Xc = camera.world_to_camera(np.nan_to_num(X))
    ok = np.isfinite(X).all(-1) & (Xc[:, 2] > 1e-6)
    proj = (Xc[:, :2] / np.where(ok, Xc[:, 2], 1.0)[:, None]) @ camera.K[:2, :2].T + camera.K[:2, 2]
    focal = math.sqrt(camera.fx * camera.fy)
    ux = uv[..., 0].reshape(-1).astype(np.float32)
    uy = uv[..., 1].reshape(-1).astype(np.float32)
    best_key = np.full(ux.shape, np.inf, dtype=np.float32)
    best_z = np.full(ux.shape, np.inf, dtype=np.float32)
    for a, b, radius in BODY_CAPSULES:
        if not (ok[a] and ok[b]):
            continue
        dx, dy = np.float32(proj[b, 0] - proj[a, 0]), np.float32(proj[b, 1] - proj[a, 1])
        rx, ry = ux - np.float32(proj[a, 0]), uy - np.float32(proj[a, 1])
        t = np.clip((rx * dx + ry * dy) * np.float32(1.0 / max(float(dx * dx + dy * dy), 1e-9)), 0.0, 1.0)
        ex, ey = rx - t * dx, ry - t * dy
        inv_z = np.float32(1.0 / Xc[a, 2]) + t * np.float32(1.0 / Xc[b, 2] - 1.0 / Xc[a, 2])
        r_px = np.float32(focal * radius) * inv_z
        reach2 = (ex * ex + ey * ey) / (r_px * r_px)
        # Covered pixels compete by depth (keys below 1000 m), the others by relative distance.
        key = np.where(reach2 < 1.0, 1.0 / inv_z, 1000.0 + reach2)
        better = key < best_key
        best_key[better] = key[better]
        best_z[better] = 1.0 / inv_z[better]
    z = best_z.reshape(uv.shape[:-1])
    if not with_reach:
        return z
    reach = np.sqrt(np.where(best_key >= 1000.0, best_key - 1000.0, 0.0)).reshape(uv.shape[:-1])
    return z, reach


def moved_source_pixels(camera: Camera, moved_points, translation, uv_pinhole, depth=None) -> np.ndarray:
    """Where the pixels ``uv_pinhole`` (..., 2, pinhole) of the moved body ``moved_points`` (J, 3,
    already moved by ``translation``) come from in the source frame (pinhole pixels): each pixel's
    point at :func:`body_depth`, moved back by -T and projected. Exact for the points on the bones'
    centrelines (the joints, the limbs' silhouettes' middles), off by the parallax of the body's
    thickness elsewhere (a few px). ``depth``: the body depth at the pixels, when known."""
    uv = np.asarray(uv_pinhole, dtype=np.float64)
    z = body_depth(camera, moved_points, uv) if depth is None else depth
    z = np.asarray(z, dtype=np.float64)
    K = camera.K
    # The pixel's point at depth z (camera frame), moved back by -T (R T in the camera frame).
    y = (uv[..., 1] - K[1, 2]) / K[1, 1]
    x = (uv[..., 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
    back = camera.R @ np.asarray(translation, dtype=np.float64)
    px, py, pz = x * z - back[0], y * z - back[1], z - back[2]
    with np.errstate(invalid="ignore", divide="ignore"):
        xs, ys = px / pz, py / pz
    return np.stack([K[0, 0] * xs + K[0, 1] * ys + K[0, 2], K[1, 1] * ys + K[1, 2]], axis=-1)


def _surface_samples(camera: Camera, points: np.ndarray, per_bone: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """Points on the capsules' surfaces facing ``camera`` (what the image shows of each bone) and
    their centreline points: (N, 3) each."""
    surface, centre = [], []
    for a, b, radius in BODY_CAPSULES:
        if not np.isfinite(points[[a, b]]).all():
            continue
        for t in (np.arange(per_bone) + 0.5) / per_bone:
            c = (1.0 - t) * points[a] + t * points[b]
            towards = camera.center - c
            surface.append(c + radius * towards / np.linalg.norm(towards))
            centre.append(c)
    return np.array(surface).reshape(-1, 3), np.array(centre).reshape(-1, 3)


def homography_error(cameras, points, translation, plane: str = "vertical") -> dict:
    """How far from the truth the warps put the moved person's pixels, per camera (pixels).

    Args:
        cameras: the views (world in metres, as ``points``).
        points: (F, J, 3) source skeletons (NaN where missing); frame f's plane is anchored at its
            pelvis.
        translation: (3,) the move T (metres).

    Compared, for points of the source body: the pixel ``project(X + T)`` where the truly moved
    point shows, and where each warp puts the source pixel ``project(X)``:

    - ``"plane"``: the single plane homography (:func:`plane_homography`), forward;
    - ``"body"``: the compositor's warp (:func:`moved_source_pixels`), which reads each target
      pixel from a source pixel: the distance between the source pixel read at ``project(X +
      T)`` and ``project(X)``, over the points the moved body does not hide from the camera.

    Points: ``"joints"``, the reference joints (on the bones: the body warp is exact there) and
    ``"surface"``, 5 points per bone on its capsule's side facing the camera (the skin the image
    shows: the body warp's error there is the parallax of the body's thickness). Returns
    ``{points: {warp: {camera: {"median", "p95", "max", "median_rel_height"}}}}`` (the last: over
    the moved person's projected height) and ``"hidden_share"`` per camera (joints the moved body
    hides, left out of the body warp's figures).
    """
    points = np.asarray(points, dtype=np.float64)
    translation = np.asarray(translation, dtype=np.float64)
    out = {"joints": {"plane": {}, "body": {}}, "surface": {"plane": {}, "body": {}}, "hidden_share": {}}
    for camera in cameras:
        errors = {(p, w): [] for p in ("joints", "surface") for w in ("plane", "body")}
        heights, hidden, seen = [], 0, 0
        for X in points:
            ok = np.isfinite(X).all(-1)
            if not np.isfinite(X[PELVIS]).all() or ok.sum() < 2:
                continue
            H = plane_homography(camera, X[PELVIS], translation, plane)
            moved = X + translation
            height = max(float(np.ptp(camera.project(moved[ok])[:, 1])), 1.0)
            surface, centre = _surface_samples(camera, X)
            for kind, P, C in (("joints", X[ok], X[ok]), ("surface", surface, centre)):
                true = camera.project(P + translation)
                source = camera.project(P)
                plane_e = np.linalg.norm(warp_points(camera, H, source) - true, axis=-1)
                true_pin = camera.undistort_points(true)
                read = camera.distort_points(moved_source_pixels(camera, moved, translation, true_pin))
                body_e = np.linalg.norm(read - source, axis=-1)
                # Hidden: the moved body shows a bone nearer than this point's own centreline.
                visible = body_depth(camera, moved, true_pin) > camera.depth(C + translation) - 0.02
                if kind == "joints":
                    hidden += int((~visible).sum())
                    seen += len(visible)
                errors[kind, "plane"].append(plane_e)
                errors[kind, "body"].append(body_e[visible])
            heights.append(height)
        for (kind, warp), per_frame in errors.items():
            e = np.concatenate(per_frame)
            rel = [np.median(x) / h for x, h in zip(per_frame, heights) if len(x)]
            out[kind][warp][camera.name] = {
                "median": float(np.median(e)),
                "p95": float(np.percentile(e, 95)),
                "max": float(e.max()),
                "median_rel_height": float(np.median(rel)),
            }
        out["hidden_share"][camera.name] = hidden / max(seen, 1)
    return out


def _smoothstep(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    t = np.clip((x - lo) / (hi - lo), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _to_crop(crop: Camera, camera: Camera, uv_pinhole: np.ndarray) -> np.ndarray:
    """Pinhole pixels of ``camera`` -> pixels of its crop camera ``crop`` (same centre: a homography)."""
    H = crop.K @ crop.R @ camera.R.T @ np.linalg.inv(camera.K)
    return _apply_h(H, uv_pinhole)


class Compositor:
    """Draws the moved second participant into the trial's frames (see the module docstring).

    Args:
        cameras: the views in video order, world in metres.
        reference: (F, J, 3) the trial's reference 3D, metres.
        translation: T, metres (default :data:`TRANSLATION_M`).
        offset: the time offset (:func:`source_frames`; default :data:`TIME_OFFSET`).
        landmarker: BlazePose's landmark model with its segmentation output (loaded when None).

    ``person_mask(v, f, image)`` is the subject's segmentation in frame ``f`` of view ``v`` (cached
    per view and frame: each frame is a target once and a source about once);
    ``compose(v, f, target, source)`` the composited frame.
    """

    def __init__(self, cameras, reference, translation=None, offset: int | None = None, landmarker=None):
        self.cameras = list(cameras)
        self.reference = np.asarray(reference, dtype=np.float64)
        self.translation = np.asarray(TRANSLATION_M if translation is None else translation, dtype=np.float64)
        self.sources = source_frames(len(self.reference), TIME_OFFSET if offset is None else offset)
        self.moved = self.reference[self.sources] + self.translation
        self._landmarker = landmarker
        self._masks: dict[tuple[int, int], tuple[np.ndarray, Camera]] = {}
        self._pinhole: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    @property
    def landmarker(self):
        if self._landmarker is None:
            from lt_core.models.blazepose import load_pose_landmarker

            self._landmarker = load_pose_landmarker(outputs=("segmentation",))
        return self._landmarker

    def forget(self, view: int | None = None) -> None:
        """Drop the cached masks and lens maps (of one view)."""
        self._masks = {k: m for k, m in self._masks.items() if view is not None and k[0] != view}
        self._pinhole = {k: m for k, m in self._pinhole.items() if view is not None and k != view}

    def person_mask(self, view: int, frame: int, image: np.ndarray) -> tuple[np.ndarray, Camera]:
        """(256, 256) float32 mask in [0, 1] of the subject of ``frame`` in its BlazePose crop (the
        reference's tracking crop) and the crop's pinhole camera."""
        key = (view, frame)
        if key not in self._masks:
            import torch

            from lt_core.models.blazepose import LANDMARK_OUTPUTS
            from lt_core.pipeline.blazepose import crop_patch, rois_from_3d

            camera = self.cameras[view]
            padded = pad_to_camera(image, camera)
            if padded is None:
                raise ValueError(f"{camera.name}: a {image.shape[1]}x{image.shape[0]} frame does not fit it")
            roi = rois_from_3d(self.reference[frame], PELVIS, [camera])[0]
            if not np.isfinite(roi).all():
                raise ValueError(f"{camera.name}: the reference of frame {frame} is not in front of it")
            patch, crop = crop_patch(padded, camera, roi)
            x = (
                torch.from_numpy(np.ascontiguousarray(patch[..., ::-1])).permute(2, 0, 1)[None].float()
                / 255.0
            )
            with torch.no_grad():
                logits = self.landmarker(x)[LANDMARK_OUTPUTS["segmentation"]][0, 0].double().numpy()
            mask = _smoothstep(0.5 + 0.5 * np.tanh(0.5 * logits), *MASK_EDGES).astype(np.float32)
            self._masks[key] = (mask, crop)
        return self._masks[key]

    def _lens_maps(self, view: int) -> tuple[np.ndarray, np.ndarray]:
        """The view's lens both ways over the whole frame, once: (H, W, 2) pinhole pixels of the
        frame's pixels, and (H, W, 2) float32 offsets ``distort(u) - u`` at the integer pinhole
        pixels u. Exact on a grid of COARSE_STEP pixels, bilinear in between (lens maps are smooth:
        far below a hundredth of a pixel off)."""
        if view not in self._pinhole:
            import torch

            camera = self.cameras[view]
            nodes_w = -(-(camera.width - 1) // COARSE_STEP) + 1
            nodes_h = -(-(camera.height - 1) // COARSE_STEP) + 1
            u, v = np.linspace(0, camera.width - 1, nodes_w), np.linspace(0, camera.height - 1, nodes_h)
            grid = np.stack(np.meshgrid(u, v), axis=-1)
            nodes = np.concatenate(
                [camera.undistort_points(grid), camera.distort_points(grid) - grid], axis=-1
            )
            dense = torch.nn.functional.interpolate(
                torch.from_numpy(nodes).permute(2, 0, 1)[None],
                size=(camera.height, camera.width),
                mode="bilinear",
                align_corners=True,
            )[0].permute(1, 2, 0)
            self._pinhole[view] = (
                np.ascontiguousarray(dense[..., :2].numpy()),
                np.ascontiguousarray(dense[..., 2:].numpy().astype(np.float32)),
            )
        return self._pinhole[view]

    def _pinhole_grid(self, view: int, box) -> np.ndarray:
        """(h, w, 2) pinhole pixels of the frame pixels of ``box`` (x0, y0, x1, y1)."""
        x0, y0, x1, y1 = box
        return self._lens_maps(view)[0][y0:y1, x0:x1]

    def _distort(self, view: int, uv_pinhole: np.ndarray) -> np.ndarray:
        """(N, 2) pinhole pixels -> (N, 2) float32 frame pixels (OUTSIDE beyond the frame)."""
        offsets = self._lens_maps(view)[1]
        n = len(uv_pinhole)
        rows = -(-n // 1024)  # cv2.remap takes maps below 32767 rows: as rows of 1024
        uv = np.full((rows * 1024, 2), OUTSIDE, dtype=np.float32)
        uv[:n] = uv_pinhole
        uv = uv.reshape(rows, 1024, 2)
        off = cv2.remap(
            offsets,
            uv[..., 0],
            uv[..., 1],
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=(np.nan, np.nan),
        )
        out = (uv + off).reshape(-1, 2)[:n]
        return np.where(np.isfinite(out), out, np.float32(OUTSIDE))

    def target_box(self, view: int, frame: int, width: int, height: int) -> tuple[int, int, int, int] | None:
        """The frame pixels (x0, y0, x1, y1) the moved person of ``frame`` may cover, None if none."""
        from lt_core.pipeline.blazepose import roi_box, rois_from_3d

        camera = self.cameras[view]
        roi = rois_from_3d(self.moved[frame], PELVIS, [camera])[0]
        if not np.isfinite(roi).all():
            return None
        corners = roi_box(roi)
        # The square in the pinhole plane, its corners distorted: the frame's box (lenses are mild).
        square = corners[[[0, 1], [2, 1], [0, 3], [2, 3]]]
        uv = camera.distort_points(square)
        x0, y0 = np.floor(uv.min(0) - BOX_MARGIN_PX).astype(int)
        x1, y1 = np.ceil(uv.max(0) + BOX_MARGIN_PX).astype(int)
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, width), min(y1, height)
        return (int(x0), int(y0), int(x1), int(y1)) if x1 > x0 and y1 > y0 else None

    def compose(
        self, view: int, frame: int, target: np.ndarray, source: np.ndarray
    ) -> tuple[np.ndarray, dict]:
        """Frame ``frame`` of view ``view`` with the moved second person drawn in.

        Args:
            target: the trial's frame ``frame`` (BGR uint8, the video's size).
            source: the trial's frame ``source_frames[frame]``.

        Returns the composited frame and ``{"box": (x0, y0, x1, y1) or None, "alpha": (h, w)
        float32 opacity of the second person in the box, "front": the second person's pelvis is
        nearer the camera}``.
        """
        camera = self.cameras[view]
        s = int(self.sources[frame])
        height, width = target.shape[:2]
        front = bool(camera.depth(self.moved[frame][PELVIS]) < camera.depth(self.reference[frame][PELVIS]))
        out = target.copy()
        box = self.target_box(view, frame, width, height)
        if box is None:
            return out, {"box": None, "alpha": np.zeros((0, 0), np.float32), "front": front}
        x0, y0, x1, y1 = box
        uv = self._pinhole_grid(view, box)
        moved, own_points = self.moved[frame], self.reference[frame]
        # The pixels near the moved body (coarse grid, one cell added around).
        _, reach = body_depth(camera, moved, uv[::COARSE_STEP, ::COARSE_STEP], with_reach=True)
        near = cv2.dilate((reach < REACH).astype(np.uint8), np.ones((3, 3), np.uint8))
        near = np.repeat(np.repeat(near, COARSE_STEP, 0), COARSE_STEP, 1)[: y1 - y0, : x1 - x0] > 0
        uv_near = uv[near]
        depth = body_depth(camera, moved, uv_near)
        src_pin = moved_source_pixels(camera, moved, self.translation, uv_near, depth=depth)
        src_pin = np.nan_to_num(src_pin, nan=OUTSIDE, posinf=OUTSIDE, neginf=OUTSIDE)
        maps = np.full((*near.shape, 2), OUTSIDE, dtype=np.float32)
        maps[near] = self._distort(view, src_pin)
        colour = cv2.remap(
            source, maps[..., 0], maps[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
        )
        inside = (
            (maps[..., 0] >= 0)
            & (maps[..., 1] >= 0)
            & (maps[..., 0] <= width - 1)
            & (maps[..., 1] <= height - 1)
        )
        mask_s, crop_s = self.person_mask(view, s, source)
        at = np.full_like(maps, OUTSIDE)
        at[near] = _to_crop(crop_s, camera, src_pin)
        alpha = cv2.remap(mask_s, at[..., 0], at[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        alpha = cv2.GaussianBlur(np.where(inside, alpha, 0.0).astype(np.float32), (0, 0), FEATHER_SIGMA_PX)
        # The frame's own subject: in front of the second person where its body is nearer.
        mask_t, crop_t = self.person_mask(view, frame, target)
        at = _to_crop(crop_t, camera, uv).astype(np.float32)
        own = cv2.remap(mask_t, at[..., 0], at[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        size = 2 * OCCLUDER_DILATE_PX + 1
        own = cv2.dilate(own, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size)))
        behind = np.zeros(near.shape, dtype=bool)
        behind[near] = body_depth(camera, own_points, uv_near) < depth
        alpha = alpha * np.where(behind, 1.0 - own, 1.0).astype(np.float32)
        region = out[y0:y1, x0:x1].astype(np.float32)
        a = alpha[..., None]
        blend = region * (1.0 - a) + colour.astype(np.float32) * a
        out[y0:y1, x0:x1] = np.clip(np.rint(blend), 0, 255).astype(np.uint8)
        return out, {"box": box, "alpha": alpha, "front": front}


# --- the composited trial on disk -----------------------------------------------------------------


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def cache_key() -> dict:
    """What the composited trial depends on: the source trial's videos and calibration, the code
    that makes it (this module, the reference's) and BlazePose's weights (the masks), the format
    and the parameters. :func:`composite_trial` rebuilds when it changes."""
    from lt_core.models.blazepose import blazepose_weights_path
    from lt_core.tools import reference3d

    info = demo_trial(SOURCE_TRIAL)
    files = [*info.videos.values(), info.calibration_toml, info.calibration_qca]
    return {
        "format_version": FORMAT_VERSION,
        "source_trial": SOURCE_TRIAL,
        "translation_m": [float(x) for x in TRANSLATION_M],
        "time_offset": TIME_OFFSET,
        "sources": {str(p.relative_to(info.root.parent)): _sha256(p) for p in files},
        "code": {Path(m.__file__).name: _sha256(Path(m.__file__)) for m in (_this_module(), reference3d)},
        "landmark_weights": _sha256(blazepose_weights_path("pose_landmark_full")),
    }


def _this_module():
    import sys

    return sys.modules[__name__]


def _outputs(out_dir: Path, info: DemoTrial) -> list[Path]:
    return [
        *(out_dir / "videos" / p.name for p in info.videos.values()),
        out_dir / "calibration" / info.calibration_toml.name,
        out_dir / "calibration" / info.calibration_qca.name,
        out_dir / REFERENCE_FILE,
    ]


def is_current(out_dir) -> bool:
    """The folder holds a complete composite made from the present sources, code and parameters."""
    out_dir = Path(os.fspath(out_dir))
    try:
        manifest = json.loads((out_dir / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    info = demo_trial(SOURCE_TRIAL)
    return manifest.get("cache_key") == cache_key() and all(p.is_file() for p in _outputs(out_dir, info))


def placement(cameras, reference, moved, sizes) -> dict:
    """Where the two people stand relative to each other and the views (metres, frames)."""
    separation = np.linalg.norm((moved[:, PELVIS] - reference[:, PELVIS])[:, :2], axis=-1)
    views = {}
    for camera, (width, height) in zip(cameras, sizes):
        fully, boxes = [], []
        for X in (reference, moved):
            uv = camera.project(np.nan_to_num(X))
            finite = np.isfinite(X).all(-1)
            inside = (uv[..., 0] >= 0) & (uv[..., 0] < width) & (uv[..., 1] >= 0) & (uv[..., 1] < height)
            fully.append(int(((inside | ~finite).all(-1)).sum()))
            masked = np.where(finite[..., None], uv, np.nan)
            boxes.append(np.concatenate([np.nanmin(masked, 1), np.nanmax(masked, 1)], axis=-1))
        (a, b) = boxes
        overlap = (np.minimum(a[:, 2], b[:, 2]) > np.maximum(a[:, 0], b[:, 0])) & (
            np.minimum(a[:, 3], b[:, 3]) > np.maximum(a[:, 1], b[:, 1])
        )
        views[camera.name] = {
            "frames_person_1_fully_in_view": fully[0],
            "frames_person_2_fully_in_view": fully[1],
            "frames_person_2_nearer": int(
                (camera.depth(moved[:, PELVIS]) < camera.depth(reference[:, PELVIS])).sum()
            ),
            "frames_joint_boxes_overlap": int(overlap.sum()),
        }
    return {
        "pelvis_separation_m": {
            "min": float(separation.min()),
            "mean": float(separation.mean()),
            "max": float(separation.max()),
        },
        "views": views,
    }


def composite_trial(out_dir=None, force: bool = False, log=print) -> Path:
    """Write the two-person trial into ``out_dir`` (default ``runs/composite/balancing_two``,
    relative to the working folder) unless it is already there and current (:func:`is_current`);
    returns ``out_dir``. A few minutes on two CPU cores.

    Deterministic: the same frames on every run; the same bytes too on one machine (OpenCV's MPEG-4
    encoder is; BlazePose runs single-threaded here, so that its masks do not depend on threading).
    """
    import torch

    from lt_core.datasets.video import VideoReader
    from lt_core.tools.reference3d import reference_for_trial

    out_dir = Path(os.fspath(out_dir or DEFAULT_DIR))
    if not force and is_current(out_dir):
        return out_dir
    key = cache_key()
    info = demo_trial(SOURCE_TRIAL)
    names = list(info.camera_names)
    (out_dir / MANIFEST).unlink(missing_ok=True)
    (out_dir / "videos").mkdir(parents=True, exist_ok=True)
    (out_dir / "calibration").mkdir(parents=True, exist_ok=True)
    for path in (info.calibration_toml, info.calibration_qca):
        shutil.copyfile(path, out_dir / "calibration" / path.name)
    by_name = {c.name: c for c in load_rig(info.calibration_toml, unit="m")}
    cameras = [by_name[n] for n in names]
    log(f"[composite] reference 3D of the {SOURCE_TRIAL} trial ...")
    reference = reference_for_trial(SOURCE_TRIAL)["points"]
    compositor = Compositor(cameras, reference, TRANSLATION_M, TIME_OFFSET)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    sizes, fps, front, pasted = [], None, {}, {}
    try:
        for v, name in enumerate(names):
            with VideoReader(info.videos[name]) as reader:
                frames = reader.read_all()
                fps = reader.fps
            if len(frames) < len(reference):
                raise ValueError(
                    f"{info.videos[name]}: {len(frames)} frames for {len(reference)} reference frames"
                )
            height, width = frames.shape[1:3]
            sizes.append((width, height))
            final = out_dir / "videos" / info.videos[name].name
            partial = final.with_name(final.stem + ".partial.mp4")
            writer = cv2.VideoWriter(
                str(partial), cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*VIDEO_FOURCC), fps, (width, height)
            )
            if not writer.isOpened():
                raise OSError(f"{partial}: OpenCV cannot write {VIDEO_FOURCC} video")
            front[name], pasted[name] = 0, []
            try:
                for f in range(len(reference)):
                    image, what = compositor.compose(v, f, frames[f], frames[compositor.sources[f]])
                    writer.write(image)
                    front[name] += what["front"]
                    pasted[name].append(int((what["alpha"] > 0.5).sum()))
            finally:
                writer.release()
            os.replace(partial, final)
            compositor.forget(v)
            log(f"[composite] {final} ({width}x{height}, {len(reference)} frames)")
    finally:
        torch.set_num_threads(threads)
    moved = compositor.moved
    np.savez(
        out_dir / REFERENCE_FILE,
        points=np.stack([reference, moved], axis=1),
        source_frames=compositor.sources,
        translation_m=np.asarray(TRANSLATION_M, dtype=np.float64),
        camera_names=np.array(names),
        joint_names=np.array(JOINT_NAMES),
        fps=np.float64(fps),
        unit=np.array("m"),
    )
    errors = homography_error(cameras, reference[compositor.sources], TRANSLATION_M)
    manifest = {
        "name": NAME,
        "description": (
            f"The vendored {SOURCE_TRIAL} trial's lab, with a second participant composited into all "
            "four views: the same subject at another time of the trial, moved in the world by T."
        ),
        "source": {
            "trial": SOURCE_TRIAL,
            "videos": {n: str(info.videos[n].relative_to(info.root.parent)) for n in names},
            "calibration": "calibration/ (copied unchanged)",
        },
        "translation_m": [float(x) for x in TRANSLATION_M],
        "time_offset": TIME_OFFSET,
        "time_mapping": "person 2 of frame f: the subject of frame f + offset, reflected at the trial's end",
        "source_frames": compositor.sources.tolist(),
        "people": {
            "0": "the trial's subject (reference_for_trial('balancing'))",
            "1": "the subject of source_frames[f], moved by T (its reference + T)",
        },
        "frames": len(reference),
        "fps": fps,
        "videos": {
            n: {"file": f"videos/{info.videos[n].name}", "width": w, "height": h}
            for n, (w, h) in zip(names, sizes)
        },
        "codec": VIDEO_FOURCC,
        "placement": placement(cameras, reference, moved, sizes),
        "frames_person_2_pelvis_nearer": front,
        "person_2_pasted_px_median": {n: float(np.median(p)) for n, p in pasted.items()},
        "homography_error_px": errors,
        "cache_key": key,
    }
    (out_dir / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n", encoding="utf-8")
    return out_dir


def composite_demo_trial(out_dir=None, build: bool = True) -> DemoTrial:
    """The composited trial's paths as a :class:`~lt_core.datasets.pose2sim.DemoTrial` (no OpenPose
    detections: ``openpose`` is empty), made first when ``build`` and not current."""
    out_dir = Path(os.fspath(out_dir or DEFAULT_DIR))
    if build:
        composite_trial(out_dir)
    info = demo_trial(SOURCE_TRIAL)
    return DemoTrial(
        name=NAME,
        root=out_dir,
        videos={n: out_dir / "videos" / p.name for n, p in info.videos.items()},
        openpose={},
        calibration_qca=out_dir / "calibration" / info.calibration_qca.name,
        calibration_toml=out_dir / "calibration" / info.calibration_toml.name,
        fps=info.fps,
    )


def load_composite_reference(out_dir=None) -> dict:
    """``reference_two.npz``: ``points`` (F, 2, 17, 3) metres (person 0 the trial's subject, person
    1 the moved one), ``source_frames`` (F,), ``translation_m`` (3,), ``camera_names``, ``fps``."""
    path = Path(os.fspath(out_dir or DEFAULT_DIR)) / REFERENCE_FILE
    with np.load(path, allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


def contact_sheet(out_dir, frame: int, path, scale: float = 0.5) -> Path:
    """A 2 x 2 PNG of the four composited views of ``frame`` with both references' joints and
    bones projected (person 1 green, person 2 red)."""
    from lt_core.datasets.video import VideoReader
    from lt_core.skeleton import BONES

    info = composite_demo_trial(out_dir, build=False)
    names = list(info.camera_names)
    by_name = {c.name: c for c in load_rig(info.calibration_toml, unit="m")}
    people = load_composite_reference(info.root)["points"][frame]
    tiles = []
    for name in names:
        with VideoReader(info.videos[name]) as reader:
            for _ in range(frame):
                reader.read()
            image = reader.read()
        if image is None:
            raise ValueError(f"{info.videos[name]}: no frame {frame}")
        camera = by_name[name]
        for X, colour in zip(people, ((60, 220, 60), (40, 40, 240))):
            uv = camera.project(np.nan_to_num(X))
            ok = np.isfinite(X).all(-1)
            for a, b in BONES:
                if ok[a] and ok[b]:
                    cv2.line(
                        image, tuple(np.rint(uv[a]).astype(int)), tuple(np.rint(uv[b]).astype(int)), colour, 3
                    )
            for u, ok_j in zip(uv, ok):
                if ok_j:
                    cv2.circle(image, tuple(np.rint(u).astype(int)), 7, colour, -1)
        cv2.putText(
            image, f"{name} frame {frame}", (20, 60), cv2.FONT_HERSHEY_SIMPLEX, 1.6, (255, 255, 255), 3
        )
        image = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        tiles.append(image)
    width = max(t.shape[1] for t in tiles)
    tiles = [cv2.copyMakeBorder(t, 0, 0, 0, width - t.shape[1], cv2.BORDER_CONSTANT, value=0) for t in tiles]
    sheet = np.concatenate([np.concatenate(tiles[:2], 1), np.concatenate(tiles[2:], 1)], 0)
    path = Path(os.fspath(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), sheet)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m lt_core.datasets.composite", description=__doc__.split("\n")[0]
    )
    ap.add_argument("--out", type=Path, default=DEFAULT_DIR, help=f"output folder (default {DEFAULT_DIR})")
    ap.add_argument("--force", action="store_true", help="rebuild even when the folder is current")
    ap.add_argument(
        "--picture", type=Path, help="also write a 2x2 PNG of one frame's views with both references"
    )
    ap.add_argument("--frame", type=int, default=30, help="the picture's frame (default 30)")
    args = ap.parse_args(argv)
    current = not args.force and is_current(args.out)
    out = composite_trial(args.out, force=args.force)
    print(f"[composite] {out} {'is current' if current else 'written'}")
    if args.picture:
        print(f"[composite] {contact_sheet(out, args.frame, args.picture)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
