"""Write synthetic multi-view datasets in the Human3.6M-as-prepared format.

A dataset is a set of sequences. Each sequence is one "subject" (``S1`` .. ``Sk``) filmed by one
rig: a window of the chosen CMU motion, placed at a random position and heading in the rig's
capture volume, worn by a person with random proportions and clothing, under a random light,
over random backdrops and an optional checkered floor; a share of the frames gets random boxes
and cylinders standing between a camera and the person. The action name is the motion's name
(``"01_01"``), so ``<out>/S1/01_01/imageSequence/<camera>/img_000001.jpg``.

Written files (``out_dir``):

- ``human36m-multiview-labels-GTbboxes.npy`` through ``h36m_format`` (``cameras``, ``table``):
  keypoints are the placed joints in mm, boxes the tight box of the person in the undistorted
  image (the format's plane); ``frame_idx`` is the frame's index in the motion resampled at
  ``rate_hz`` (so file numbers are motion time);
- raw (distorted) JPEG images in ``imageSequence`` (what a camera delivers; readers undistort),
  and with ``undistorted_copies`` also ``imageSequence-undistorted``;
- ``lt-synth.json``: the motion, its split, the seed and the settings (``SynthConfig``), and
  which Human3.6M calibration or random rig each subject got.

What is rendered is a ``SynthConfig`` (``config``); the random ranges of the scenes are the
constants of ``scene`` (light, floor, occluders, camera effects), ``body`` (proportions,
clothing), ``backdrop`` and ``rigs``.

Decisions:

- **Splits.** A dataset holds one motion split only: the training capture ``01_01`` or the
  held-out ``01_03`` (``lt_core.datasets.MOTIONS``). Asking for both raises ``ValueError``.
- **Camera count.** Every rig of a dataset has the file's camera count M. With
  ``num_cameras=(lo, hi)`` (random rigs only) M = hi and each sequence uses a random subset of
  ``lo``..``hi`` of its cameras; the others are calibrated cameras of the rig that recorded
  nothing: their boxes are all zeros (the format's "view missing") and they have no images.
- **Visibility.** The placement is redrawn until the person (every joint with a 150 mm margin)
  is inside at least two of the used cameras in every frame of the window; boxes are zeros in
  the views where no body pixel lands in the image.
- **Determinism.** Everything is drawn from ``numpy`` generators seeded with (seed, sequence)
  and (seed, sequence, frame): the same settings give identical files.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from .. import skeleton as sk
from ..datasets import h36m_format as fmt
from ..datasets.mocap import load_cmu_motion, motion_split, place_motion
from .backdrop import random_background
from .body import body_items, random_appearance, random_body_shape
from .config import RANDOM_RIG_IMAGE_SIZE, RIGS, SynthConfig, check_motions
from .poses import mirror_pose, perturb_pose
from .postprocess import NoiseField, finish_image
from .render import ViewRenderer
from .rigs import Rig, h36m_rig, random_rig
from .scene import (
    random_camera_effects,
    random_floor,
    random_lens_pool,
    random_light,
    random_occluder_count,
    random_occluders,
)

__all__ = [
    "MANIFEST_NAME",
    "RIGS",
    "GenerateSummary",
    "SynthConfig",
    "check_motions",
    "generate_dataset",
    "place_in_rig",
    "random_occluders",
    "visible_views",
]

MANIFEST_NAME = "lt-synth.json"
H36M_CALIBRATIONS = ("S1", "S2", "S3", "S4", "S5", "S6", "S7", "S8", "S9", "S10", "S11")
_VISIBILITY_MARGIN_MM = 150.0  # body surface beyond the joints (hands, feet, hair)


@dataclass(frozen=True)
class GenerateSummary:
    out_dir: Path
    labels_path: Path
    motion: str
    split: str
    num_sequences: int
    num_frames: int
    camera_names: tuple
    images_written: int
    seconds_total: float
    seconds_rendering: float

    @property
    def frames_per_second(self) -> float:
        """Multi-view frames per second of rendering and writing (with the rays of each camera, which
        are computed the first time the person covers a part of its image; backdrops excluded)."""
        return self.num_frames / self.seconds_rendering if self.seconds_rendering > 0 else float("inf")


def visible_views(joints: np.ndarray, cameras, margin_mm: float = _VISIBILITY_MARGIN_MM) -> np.ndarray:
    """(F, V) bool: every joint of the frame is in front of the camera and inside its image,
    ``margin_mm`` (projected at the joint's depth) away from the border.

    Args:
        joints: (F, J, 3) world mm.
    """
    f, j, _ = joints.shape
    out = np.zeros((f, len(cameras)), dtype=bool)
    pts = joints.reshape(-1, 3)
    for v, cam in enumerate(cameras):
        depth = cam.depth(pts)
        uv = cam.project(pts)
        with np.errstate(invalid="ignore", divide="ignore"):
            margin = cam.fx * margin_mm / depth
        inside = (
            (depth > margin_mm)
            & (uv[:, 0] >= margin)
            & (uv[:, 0] <= cam.width - 1 - margin)
            & (uv[:, 1] >= margin)
            & (uv[:, 1] <= cam.height - 1 - margin)
        )
        out[:, v] = inside.reshape(f, j).all(axis=1)
    return out


def place_in_rig(
    clip,
    rig: Rig,
    active,
    rng: np.random.Generator,
    *,
    min_views: int = 2,
    offset_mm: float = 800.0,
    tries: int = 300,
):
    """A random (translation_xy, heading_rad) that keeps the clip inside ``min_views`` used cameras.

    The heading is uniform; the trajectory's centre lands within ``offset_mm`` of the rig's
    centre (the radius shrinks over the tries, towards the centre where most views overlap).
    Raises ``ValueError`` when no placement works (window too long for the rig's views).
    """
    cams = [c for c, a in zip(rig.cameras, active) if a]
    for attempt in range(tries):
        heading = rng.uniform(-np.pi, np.pi)
        c, s = math.cos(heading), math.sin(heading)
        rotated = clip.joints[:, sk.PELVIS, :2] @ np.array([[c, -s], [s, c]]).T
        mid = 0.5 * (rotated.min(axis=0) + rotated.max(axis=0))
        radius = offset_mm * (1.0 - attempt / tries) * math.sqrt(rng.uniform())
        angle = rng.uniform(0, 2 * np.pi)
        shift = rig.center[:2] - mid + radius * np.array([math.cos(angle), math.sin(angle)])
        placed = place_motion(clip, shift, heading)
        if visible_views(placed.joints, cams).sum(axis=1).min() >= min_views:
            return shift, heading
    raise ValueError(
        f"could not place {clip.num_frames} frames of motion {clip.name!r} inside {min_views} cameras "
        f"of rig {rig.name!r} in {tries} tries: use fewer frames (or a larger every_nth) or more cameras"
    )


@functools.lru_cache(maxsize=4)
def _motion(name: str, rate_hz: float):
    # Parsing a BVH file takes a second or more; datasets made in one process share the clip
    # (it is never modified: placement makes new arrays).
    return load_cmu_motion(name, rate_hz=rate_hz, unit="mm")


def _prepare_out_dir(out: Path, overwrite: bool) -> None:
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"{out}: exists and is not a directory")
    if out.is_dir() and any(out.iterdir()):
        if not overwrite:
            raise FileExistsError(
                f"{out}: directory is not empty; pass overwrite=True (--overwrite) to replace it"
            )
        manifest = out / MANIFEST_NAME
        if manifest.is_file():
            # Remove what the earlier run wrote, so no stale frame of another motion stays behind;
            # files the tool did not write are left alone.
            old = json.loads(manifest.read_text(encoding="utf-8"))
            for subject in old.get("subjects", {}):
                target = out / str(subject)
                if target.is_dir() and target.parent == out:
                    shutil.rmtree(target)
            (out / fmt.LABELS_FILENAME).unlink(missing_ok=True)
            manifest.unlink()
    out.mkdir(parents=True, exist_ok=True)


def _write_jpeg(path: Path, rgb: np.ndarray, quality: int) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    # cv2 encodes BGR: our images are RGB.
    ok = cv2.imwrite(
        os.fspath(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, int(quality)]
    )
    if not ok:
        raise OSError(f"{path}: cv2 could not write the image")


def _stride_frames(clip, config: SynthConfig) -> tuple[list[int], int]:
    """The motion's frames at the config's stride, and the frames per sequence (checked to fit)."""
    name, every_nth, frames = config.motion_name, config.every_nth, config.frames
    stride_frames = list(range(0, clip.num_frames, every_nth))
    count = len(stride_frames) if frames is None else frames
    if count > len(stride_frames):
        raise ValueError(
            f"frames={frames} with every_nth={every_nth} needs {(frames - 1) * every_nth + 1} frames; "
            f"motion {name!r} has {clip.num_frames} at {config.rate_hz} Hz"
        )
    if clip.num_frames > np.iinfo(np.int16).max:
        raise ValueError(
            f"motion {name!r} has {clip.num_frames} frames at {config.rate_hz} Hz: frame_idx must fit int16"
        )
    return stride_frames, count


def _rig_image_size(config: SynthConfig):
    """(width, height) the rigs' cameras get; None: the real sizes (h36m) or one drawn per rig or lens."""
    size = config.image_size_wh
    if size == "random":
        return None
    if config.rig == "h36m":
        return size
    return size or RANDOM_RIG_IMAGE_SIZE


def _sequence_rig(config: SynthConfig, k: int, subject: str, rng, image_size, lenses):
    """(calibration name, rig, used-camera mask) of sequence ``k``."""
    if config.rig == "h36m":
        calibration = H36M_CALIBRATIONS[k % len(H36M_CALIBRATIONS)]
        rig = h36m_rig(calibration)
        if image_size is not None:
            rig = Rig(rig.name, tuple(c.resized(*image_size) for c in rig.cameras), rig.center)
        return calibration, rig, np.ones(len(rig.cameras), dtype=bool)
    lo, hi = config.camera_range
    rig = random_rig(hi, rng, image_size=image_size, lenses=lenses, name=f"random-{subject}")
    used = int(rng.integers(lo, hi + 1))
    active = np.zeros(hi, dtype=bool)
    active[rng.choice(hi, size=used, replace=False)] = True
    return "random", rig, active


def _motion_window(clip, stride_frames: list[int], count: int, every_nth: int, rng):
    """A random window of ``count`` strided frames: (their motion frame indices, the clip of them)."""
    start = int(rng.integers(0, len(stride_frames) - count + 1))
    frame_ids = np.array(stride_frames[start : start + count])
    window = dataclasses.replace(
        clip,
        joints=clip.joints[frame_ids],
        rate_hz=clip.rate_hz / every_nth,
        source_frames=clip.source_frames[frame_ids],
    )
    return frame_ids, window


def _view_renderers(rig: Rig, active, rng, floor_prob: float) -> tuple[dict, dict]:
    """Per used camera name: its renderer (random backdrop, the sequence's floor and light) and
    its sensor noise field."""
    light = random_light(rng)
    floor = random_floor(rng, rig.center[:2]) if rng.random() < floor_prob else None
    renderers, noises = {}, {}
    for cam, on in zip(rig.cameras, active):
        if on:
            backdrop = random_background(cam.height, cam.width, rng)
            renderers[cam.name] = ViewRenderer(cam, background=backdrop, floor=floor, light=light)
            noises[cam.name] = NoiseField(cam.height, cam.width, rng)
    return renderers, noises


def _frame_pose(captured: np.ndarray, prng, config: SynthConfig) -> np.ndarray:
    """The pose a frame renders: the captured one, jittered and (a share of frames) mirrored."""
    pose = perturb_pose(captured, prng, config.pose_jitter_deg)
    if prng.random() < config.mirror_prob:
        pose = mirror_pose(pose)
    return pose


def _manifest(config: SynthConfig, count: int, camera_names: list, subjects: dict) -> dict:
    lo_cams, hi_cams = config.camera_range
    random_lenses = config.rig == "random" and config.lens_pool is not None
    return {
        "tool": "lt-synth",
        "motion": config.motion_name,
        "split": motion_split(config.motion_name),
        "seed": int(config.seed),
        "rig": config.rig,
        "rate_hz": config.rate_hz,
        "every_nth": int(config.every_nth),
        "frames_per_sequence": count,
        "num_cameras": [lo_cams, hi_cams],
        "image_size": config.image_size_wh,
        "lens_pool": int(config.lens_pool) if random_lenses else None,
        "occluder_prob": config.occluder_prob,
        "floor_prob": config.floor_prob,
        "mirror_prob": config.mirror_prob,
        "pose_jitter_deg": config.pose_jitter_deg,
        "jpeg_quality": int(config.jpeg_quality),
        "camera_names": camera_names,
        "subjects": subjects,
    }


def generate_dataset(
    out_dir,
    config: SynthConfig | None = None,
    *,
    overwrite: bool = False,
    progress: bool = True,
    **settings,
) -> GenerateSummary:
    """Render the dataset ``config`` describes to ``out_dir`` (see the module notes).

    Args:
        out_dir: output folder (created; must be empty unless ``overwrite``).
        config: what to render (default: ``SynthConfig()``).
        overwrite: write into a non-empty folder, replacing an earlier ``lt-synth`` dataset there.
        progress: show a tqdm bar.
        **settings: ``SynthConfig`` fields replacing the config's, for callers that build none
            (``generate_dataset(root, frames=3, image_size=(160, 160))``).

    Raises:
        ValueError: an invalid setting (named), or a window longer than the motion.
        FileExistsError: ``out_dir`` is not empty and not ``overwrite``.
    """
    t_start = time.perf_counter()
    config = dataclasses.replace(config or SynthConfig(), **settings)
    config.validate()
    name, split, seed = config.motion_name, motion_split(config.motion_name), int(config.seed)
    num_rigs, every_nth = int(config.num_rigs), int(config.every_nth)
    _, hi_cams = config.camera_range
    clip = _motion(name, float(config.rate_hz))
    stride_frames, count = _stride_frames(clip, config)

    out = Path(os.fspath(out_dir))
    _prepare_out_dir(out, overwrite)

    subjects = [f"S{k + 1}" for k in range(num_rigs)]
    h36m = config.rig == "h36m"
    camera_names = list(h36m_rig().camera_names) if h36m else [f"cam{i}" for i in range(hi_cams)]
    table = np.zeros(num_rigs * count, dtype=fmt.table_dtype(len(camera_names)))
    cameras_by_subject: dict = {}
    manifest_subjects: dict = {}
    images = 0
    render_seconds = 0.0
    bar = tqdm(total=num_rigs * count, disable=not progress, unit="frame", desc=f"lt-synth {name}")
    rig_image_size = _rig_image_size(config)
    lenses = None
    if not h36m and config.lens_pool is not None:
        lenses = random_lens_pool(np.random.default_rng([seed, 2]), int(config.lens_pool), rig_image_size)
    row = 0
    for k, subject in enumerate(subjects):
        rng = np.random.default_rng([seed, 0, k])
        calibration, rig, active = _sequence_rig(config, k, subject, rng, rig_image_size, lenses)
        cameras_by_subject[subject] = {c.name: c for c in rig.cameras}
        used_cams = [c for c, on in zip(rig.cameras, active) if on]
        frame_ids, window = _motion_window(clip, stride_frames, count, every_nth, rng)
        shift, heading = place_in_rig(window, rig, active, rng)
        joints = place_motion(window, shift, heading).joints
        shape, look = random_body_shape(rng), random_appearance(rng)
        renderers, noises = _view_renderers(rig, active, rng, config.floor_prob)
        manifest_subjects[subject] = {
            "calibration": calibration,
            "frames": [int(frame_ids[0]), int(frame_ids[-1])],
            "translation_xy_mm": [float(v) for v in shift],
            "heading_rad": float(heading),
            "used_cameras": [c.name for c in used_cams],
        }

        for f, frame_idx in enumerate(frame_ids):
            t0 = time.perf_counter()
            frng = np.random.default_rng([seed, 1, k, int(frame_idx)])
            # Pose changes draw from their own stream: the same seed renders the same scenes
            # (placement, clothes, occluders, noise) with or without them.
            pose = _frame_pose(joints[f], np.random.default_rng([seed, 3, k, int(frame_idx)]), config)
            items = body_items(pose, shape, look)
            if frng.random() < config.occluder_prob:
                items += random_occluders(frng, pose, used_cams, count=random_occluder_count(frng))
            boxes = np.zeros((len(camera_names), 4), dtype=np.int16)
            for v, cam in enumerate(rig.cameras):
                if not active[v]:
                    continue
                view = renderers[cam.name].render(items, maps=False)
                fx = random_camera_effects(frng)
                rgb = finish_image(
                    view.rgb,
                    frng,
                    noise_sigma=fx.noise_sigma,
                    blur_sigma=fx.blur_sigma,
                    gain=fx.gain,
                    noise=noises[cam.name],
                )
                boxes[v] = view.box
                path = fmt.image_path(out, subject, name, cam.name, int(frame_idx))
                _write_jpeg(path, rgb, config.jpeg_quality)
                if config.undistorted_copies:
                    _write_jpeg(
                        fmt.image_path(out, subject, name, cam.name, int(frame_idx), undistorted=True),
                        cam.undistort_image(rgb),
                        config.jpeg_quality,
                    )
                images += 1
            table[row] = (k, 0, int(frame_idx), pose.astype(np.float32), boxes)
            row += 1
            render_seconds += time.perf_counter() - t0
            bar.update(1)
    bar.close()

    labels = fmt.build_labels(subjects, camera_names, [name], cameras_by_subject, table)
    labels_path = fmt.save_labels(labels, out / fmt.LABELS_FILENAME, overwrite=True)
    manifest = _manifest(config, count, camera_names, manifest_subjects)
    (out / MANIFEST_NAME).write_text(json.dumps(manifest, indent=2) + "\n", encoding="utf-8")
    return GenerateSummary(
        out_dir=out,
        labels_path=labels_path,
        motion=name,
        split=split,
        num_sequences=num_rigs,
        num_frames=row,
        camera_names=tuple(camera_names),
        images_written=images,
        seconds_total=time.perf_counter() - t_start,
        seconds_rendering=render_seconds,
    )
