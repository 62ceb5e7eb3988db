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
- ``lt-synth.json``: the motion, its split, the seed and the settings, and which Human3.6M
  calibration or random rig each subject got.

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
  and (seed, sequence, frame): the same arguments give identical files.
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
from ..datasets.mocap import MOTIONS, load_cmu_motion, motion_split, place_motion
from .body import body_items, random_appearance, random_body_shape
from .poses import mirror_pose, perturb_pose
from .render import (Box, Cylinder, Floor, Item, Light, Material, NoiseField, ViewRenderer, finish_image,
                     random_background)
from .rigs import IMAGE_SIZES, Rig, h36m_rig, random_lens, random_rig

__all__ = ["MANIFEST_NAME", "GenerateSummary", "check_motions", "generate_dataset", "place_in_rig",
           "random_occluders", "visible_views"]

MANIFEST_NAME = "lt-synth.json"
H36M_CALIBRATIONS = ("S1", "S2", "S3", "S4", "S5", "S6", "S7", "S8", "S9", "S10", "S11")
RIGS = ("h36m", "random")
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


def check_motions(motion) -> str:
    """The one motion name of a dataset; ``ValueError`` if ``motion`` mixes splits or is unknown.

    ``motion`` is a capture name or a sequence of them; all must be the same capture (only
    ``MOTIONS`` are allowed: their split is known).
    """
    names = [motion] if isinstance(motion, str) else list(motion)
    if not names:
        raise ValueError("motion must name a capture, got an empty list")
    splits = {}
    for name in names:
        if not isinstance(name, str):
            raise ValueError(f"motion must be capture names, got {name!r}")
        splits[name] = motion_split(name)  # raises for captures of unknown split
    if len(set(splits.values())) > 1:
        raise ValueError(f"motion mixes the training and the held-out test captures {splits}: a dataset holds one "
                         f"split ({MOTIONS}); generate them into separate folders")
    if len(splits) > 1:
        raise ValueError(f"motion names several captures {sorted(splits)}; give one")
    return names[0]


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
        inside = ((depth > margin_mm) & (uv[:, 0] >= margin) & (uv[:, 0] <= cam.width - 1 - margin)
                  & (uv[:, 1] >= margin) & (uv[:, 1] <= cam.height - 1 - margin))
        out[:, v] = inside.reshape(f, j).all(axis=1)
    return out


def place_in_rig(clip, rig: Rig, active, rng: np.random.Generator, *, min_views: int = 2, offset_mm: float = 800.0,
                 tries: int = 300):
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
    raise ValueError(f"could not place {clip.num_frames} frames of motion {clip.name!r} inside {min_views} cameras "
                     f"of rig {rig.name!r} in {tries} tries: use fewer frames (or a larger every_nth) or more cameras")


def random_occluders(rng: np.random.Generator, joints: np.ndarray, cameras, *, count: int = 1) -> list[Item]:
    """Boxes or cylinders standing on the floor between a random camera and the person.

    Each object is put on the line from a camera to the pelvis, at least 0.9 m from the person
    and 1.2 m from the camera (horizontally), and kept away from every camera of the rig so that
    all views see it from the outside; draws that fit nowhere are skipped.
    """
    items = []
    pelvis = joints[sk.PELVIS]
    centres = np.array([c.center for c in cameras])
    for _ in range(count):
        for _attempt in range(20):
            cam = cameras[int(rng.integers(len(cameras)))]
            to_cam = cam.center[:2] - pelvis[:2]
            dist = np.linalg.norm(to_cam)
            if dist < 2200.0:
                break
            along = rng.uniform(900.0, dist - 1200.0)
            side = np.array([-to_cam[1], to_cam[0]]) / dist
            xy = pelvis[:2] + to_cam / dist * along + side * rng.uniform(-300.0, 300.0)
            height = rng.uniform(400.0, 1800.0)
            if rng.random() < 0.5:
                half = np.array([rng.uniform(150, 450), rng.uniform(150, 450), height / 2])
                yaw = rng.uniform(0, np.pi)
                axes = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
                prim = Box(np.array([xy[0], xy[1], height / 2]), axes, half)
                reach = float(np.hypot(half[0], half[1]))
            else:
                radius = rng.uniform(100.0, 300.0)
                prim = Cylinder(np.array([xy[0], xy[1], 0.0]), np.array([xy[0], xy[1], height]), radius)
                reach = radius
            body_gap = np.linalg.norm(joints[:, :2] - xy, axis=1).min() - reach
            cam_gap = np.linalg.norm(centres[:, :2] - xy, axis=1).min() - reach
            if body_gap < 250.0 or cam_gap < 600.0:
                continue
            colour = rng.uniform(0.05, 0.95, 3)
            if rng.random() < 0.5:
                mat = Material(colour, rng.uniform(0.05, 0.95, 3), "checker", rng.uniform(80, 300))
            else:
                mat = Material(colour)
            items.append(Item(prim, mat, is_body=False))
            break
    return items


@functools.lru_cache(maxsize=4)
def _motion(name: str, rate_hz: float):
    # Parsing a BVH file takes a second or more; datasets made in one process share the clip
    # (it is never modified: placement makes new arrays).
    return load_cmu_motion(name, rate_hz=rate_hz, unit="mm")


def _random_light(rng) -> Light:
    elevation, azimuth = rng.uniform(math.radians(30), math.radians(80)), rng.uniform(0, 2 * np.pi)
    direction = (math.cos(elevation) * math.cos(azimuth), math.cos(elevation) * math.sin(azimuth), math.sin(elevation))
    return Light(direction, ambient=rng.uniform(0.25, 0.5), diffuse=rng.uniform(0.5, 0.8), fill=rng.uniform(0.05, 0.2))


def _random_floor(rng, center_xy) -> Floor:
    base = rng.uniform(0.15, 0.85, 3)
    other = np.clip(base * rng.uniform(0.6, 0.9) + rng.uniform(-0.05, 0.05, 3), 0, 1)
    return Floor(tuple(base), tuple(other), tile=float(rng.uniform(300, 1000)),
                 texture_amplitude=float(rng.uniform(0.0, 0.12)), extent=float(rng.uniform(3000, 9000)),
                 center_xy=tuple(float(v) for v in center_xy), texture_seed=int(rng.integers(2 ** 31)))


def _check_positive_int(value, name):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def _camera_count(rig: str, num_cameras) -> tuple[int, int]:
    """(lo, hi) used cameras per sequence."""
    if rig == "h36m":
        if num_cameras not in (None, 4):
            raise ValueError(f"num_cameras: the Human3.6M rig has 4 cameras, got {num_cameras!r}")
        return 4, 4
    if num_cameras is None:
        return 4, 4
    if isinstance(num_cameras, (int, np.integer)) and not isinstance(num_cameras, bool):
        lo = hi = int(num_cameras)
    else:
        try:
            lo, hi = (int(v) for v in num_cameras)
        except (TypeError, ValueError):
            raise ValueError(f"num_cameras must be an integer or (lo, hi), got {num_cameras!r}") from None
    if not 2 <= lo <= hi <= 8:
        raise ValueError(f"num_cameras must lie in 2..8 with lo <= hi, got {num_cameras!r}")
    return lo, hi


def _prepare_out_dir(out: Path, overwrite: bool) -> None:
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"{out}: exists and is not a directory")
    if out.is_dir() and any(out.iterdir()):
        if not overwrite:
            raise FileExistsError(f"{out}: directory is not empty; pass overwrite=True (--overwrite) to replace it")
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
    ok = cv2.imwrite(os.fspath(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise OSError(f"{path}: cv2 could not write the image")


def generate_dataset(out_dir, *, motion="01_01", frames: int | None = None, rate_hz: float = 50.0,
                     every_nth: int = 1, rig: str = "h36m", num_rigs: int = 1, num_cameras=None, seed: int = 0,
                     image_size=None, occluder_prob: float = 0.3, floor_prob: float = 0.7,
                     lens_pool: int | None = 8, jpeg_quality: int = 92, undistorted_copies: bool = False,
                     mirror_prob: float = 0.0, pose_jitter_deg: float = 0.0,
                     overwrite: bool = False, progress: bool = True) -> GenerateSummary:
    """Render a dataset of ``num_rigs`` sequences to ``out_dir`` (see the module notes).

    Args:
        out_dir: output folder (created; must be empty unless ``overwrite``).
        motion: ``"01_01"`` (training) or ``"01_03"`` (held-out test); a list naming both raises.
        frames: frames per sequence (a random window of the motion); None: the whole motion.
        rate_hz: rate the motion is resampled to; ``every_nth``: stride between rendered frames.
        rig: ``"h36m"``: sequence k uses Human3.6M subject S<k>'s real calibration (S1..S11,
            cycled), ``"random"``: a new ``random_rig`` per sequence.
        num_rigs: number of sequences (subjects ``S1`` .. ``S<num_rigs>``), at most 128.
        num_cameras: random rigs: cameras per rig (2..8, default 4) or (lo, hi), see the notes.
        seed: the seed of everything random.
        image_size: (width, height). Random rigs: their image size (default 1000x1000; the string
            ``"random"`` draws one per rig); Human3.6M rig: the real cameras rescaled to this
            size (default: the real 1000x1002 / 1000x1000).
        occluder_prob: share of frames with occluding objects (1 or 2).
        floor_prob: share of sequences with a checkered floor.
        lens_pool: random rigs: their cameras pick from this many random lenses (intrinsics and
            distortion), drawn once per dataset, so each lens's pixel rays are computed once
            (seconds per lens at 1000x1000); None: a new lens for every camera.
        jpeg_quality: 1..100.
        undistorted_copies: also write ``imageSequence-undistorted`` (undistorted with the same K).
        mirror_prob: share of frames whose pose is mirrored with left and right swapped
            (:func:`lt_core.synth.poses.mirror_pose`): pose diversity for training sets.
        pose_jitter_deg: standard deviation of random limb rotations applied to every frame's
            pose (:func:`lt_core.synth.poses.perturb_pose`); 0 renders the captured poses.
        overwrite: write into a non-empty folder, replacing an earlier ``lt-synth`` dataset there.
        progress: show a tqdm bar.
    """
    t_start = time.perf_counter()
    name = check_motions(motion)
    split = motion_split(name)
    if rig not in RIGS:
        raise ValueError(f"rig must be one of {RIGS}, got {rig!r}")
    num_rigs = _check_positive_int(num_rigs, "num_rigs")
    if num_rigs > 128:
        raise ValueError(f"num_rigs must be at most 128 (subject indices are int8), got {num_rigs}")
    every_nth = _check_positive_int(every_nth, "every_nth")
    if isinstance(rate_hz, bool) or not isinstance(rate_hz, (int, float)) \
            or not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"rate_hz must be a positive number, got {rate_hz!r}")
    if lens_pool is not None:
        lens_pool = _check_positive_int(lens_pool, "lens_pool")
    if frames is not None:
        frames = _check_positive_int(frames, "frames")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    seed = int(seed)
    lo_cams, hi_cams = _camera_count(rig, num_cameras)
    if not (0 <= occluder_prob <= 1 and 0 <= floor_prob <= 1):
        raise ValueError(f"occluder_prob and floor_prob must lie in [0, 1], got {occluder_prob}, {floor_prob}")
    if not 0 <= mirror_prob <= 1:
        raise ValueError(f"mirror_prob must lie in [0, 1], got {mirror_prob!r}")
    if not (math.isfinite(pose_jitter_deg) and 0 <= pose_jitter_deg <= 90):
        raise ValueError(f"pose_jitter_deg must lie in [0, 90], got {pose_jitter_deg!r}")
    if not 1 <= int(jpeg_quality) <= 100:
        raise ValueError(f"jpeg_quality must be in 1..100, got {jpeg_quality!r}")
    random_size = isinstance(image_size, str)
    if random_size and image_size != "random":
        raise ValueError(f"image_size must be (width, height), None or 'random', got {image_size!r}")
    if random_size and rig == "h36m":
        raise ValueError("image_size='random' applies to random rigs only")
    if image_size is not None and not random_size:
        try:
            image_size = tuple(int(v) for v in image_size)
        except (TypeError, ValueError):
            raise ValueError(f"image_size must be (width, height), got {image_size!r}") from None
        if len(image_size) != 2 or min(image_size) < 16:
            raise ValueError(f"image_size must be (width, height) of at least 16x16, got {image_size!r}")

    clip = _motion(name, float(rate_hz))
    stride_frames = list(range(0, clip.num_frames, every_nth))
    count = len(stride_frames) if frames is None else frames
    if count > len(stride_frames):
        raise ValueError(f"frames={frames} with every_nth={every_nth} needs {(frames - 1) * every_nth + 1} frames; "
                         f"motion {name!r} has {clip.num_frames} at {rate_hz} Hz")
    if clip.num_frames > np.iinfo(np.int16).max:
        raise ValueError(f"motion {name!r} has {clip.num_frames} frames at {rate_hz} Hz: frame_idx must fit int16")

    out = Path(os.fspath(out_dir))
    _prepare_out_dir(out, overwrite)

    subjects = [f"S{k + 1}" for k in range(num_rigs)]
    camera_names = list(h36m_rig().camera_names) if rig == "h36m" else [f"cam{i}" for i in range(hi_cams)]
    table = np.zeros(num_rigs * count, dtype=fmt.table_dtype(len(camera_names)))
    cameras_by_subject: dict = {}
    manifest_subjects: dict = {}
    images = 0
    render_seconds = 0.0
    bar = tqdm(total=num_rigs * count, disable=not progress, unit="frame", desc=f"lt-synth {name}")
    lenses = None
    if rig == "random" and lens_pool is not None:
        lrng = np.random.default_rng([seed, 2])
        lenses = []
        for _ in range(lens_pool):
            size = None if random_size else (image_size or (1000, 1000))
            size = size or IMAGE_SIZES[int(lrng.integers(len(IMAGE_SIZES)))]
            # Lenses that frame 1.4-2.2 m (half of the shorter side) from 2.5-6 m.
            focal = 0.5 * min(size) * lrng.uniform(2500.0, 6000.0) / lrng.uniform(1400.0, 2200.0)
            lenses.append(random_lens(lrng, size, focal))
    row = 0
    for k, subject in enumerate(subjects):
        rng = np.random.default_rng([seed, 0, k])
        if rig == "h36m":
            calibration = H36M_CALIBRATIONS[k % len(H36M_CALIBRATIONS)]
            the_rig = h36m_rig(calibration)
            if image_size is not None:
                the_rig = Rig(the_rig.name, tuple(c.resized(*image_size) for c in the_rig.cameras), the_rig.center)
            active = np.ones(4, dtype=bool)
        else:
            calibration = "random"
            size = None if random_size else (image_size or (1000, 1000))
            the_rig = random_rig(hi_cams, rng, image_size=size, lenses=lenses, name=f"random-{subject}")
            used = int(rng.integers(lo_cams, hi_cams + 1))
            active = np.zeros(hi_cams, dtype=bool)
            active[rng.choice(hi_cams, size=used, replace=False)] = True
        cameras_by_subject[subject] = {c.name: c for c in the_rig.cameras}

        start = int(rng.integers(0, len(stride_frames) - count + 1))
        frame_ids = np.array(stride_frames[start:start + count])
        window = dataclasses.replace(clip, joints=clip.joints[frame_ids], rate_hz=clip.rate_hz / every_nth,
                                     source_frames=clip.source_frames[frame_ids])
        shift, heading = place_in_rig(window, the_rig, active, rng)
        joints = place_motion(window, shift, heading).joints

        shape, look = random_body_shape(rng), random_appearance(rng)
        light = _random_light(rng)
        floor = _random_floor(rng, the_rig.center[:2]) if rng.random() < floor_prob else None
        renderers, noises = {}, {}
        for cam, on in zip(the_rig.cameras, active):
            if on:
                renderers[cam.name] = ViewRenderer(cam, background=random_background(cam.height, cam.width, rng),
                                                   floor=floor, light=light)
                noises[cam.name] = NoiseField(cam.height, cam.width, rng)
        manifest_subjects[subject] = {
            "calibration": calibration, "frames": [int(frame_ids[0]), int(frame_ids[-1])],
            "translation_xy_mm": [float(v) for v in shift], "heading_rad": float(heading),
            "used_cameras": [c.name for c, on in zip(the_rig.cameras, active) if on],
        }

        for f, frame_idx in enumerate(frame_ids):
            t0 = time.perf_counter()
            frng = np.random.default_rng([seed, 1, k, int(frame_idx)])
            # Pose changes draw from their own stream: the same seed renders the same scenes
            # (placement, clothes, occluders, noise) with or without them.
            prng = np.random.default_rng([seed, 3, k, int(frame_idx)])
            pose = perturb_pose(joints[f], prng, pose_jitter_deg)
            if prng.random() < mirror_prob:
                pose = mirror_pose(pose)
            items = body_items(pose, shape, look)
            used_cams = [c for c, on in zip(the_rig.cameras, active) if on]
            if frng.random() < occluder_prob:
                items += random_occluders(frng, pose, used_cams, count=int(frng.integers(1, 3)))
            boxes = np.zeros((len(camera_names), 4), dtype=np.int16)
            for v, cam in enumerate(the_rig.cameras):
                if not active[v]:
                    continue
                view = renderers[cam.name].render(items, maps=False)
                blur = frng.uniform(0.3, 1.5) if frng.random() < 0.5 else 0.0
                rgb = finish_image(view.rgb, frng, noise_sigma=frng.uniform(0.0, 0.025), blur_sigma=blur,
                                   gain=frng.uniform(0.85, 1.15), noise=noises[cam.name])
                boxes[v] = view.box
                _write_jpeg(fmt.image_path(out, subject, name, cam.name, int(frame_idx)), rgb, jpeg_quality)
                if undistorted_copies:
                    _write_jpeg(fmt.image_path(out, subject, name, cam.name, int(frame_idx), undistorted=True),
                                cam.undistort_image(rgb), jpeg_quality)
                images += 1
            table[row] = (k, 0, int(frame_idx), pose.astype(np.float32), boxes)
            row += 1
            render_seconds += time.perf_counter() - t0
            bar.update(1)
    bar.close()

    labels = fmt.build_labels(subjects, camera_names, [name], cameras_by_subject, table)
    labels_path = fmt.save_labels(labels, out / fmt.LABELS_FILENAME, overwrite=True)
    manifest = {
        "tool": "lt-synth", "motion": name, "split": split, "seed": seed, "rig": rig, "rate_hz": rate_hz,
        "every_nth": every_nth, "frames_per_sequence": count, "num_cameras": [lo_cams, hi_cams],
        "image_size": image_size, "lens_pool": lens_pool if rig == "random" else None,
        "occluder_prob": occluder_prob, "floor_prob": floor_prob,
        "mirror_prob": mirror_prob, "pose_jitter_deg": pose_jitter_deg,
        "jpeg_quality": int(jpeg_quality), "camera_names": camera_names, "subjects": manifest_subjects,
    }
    (out / MANIFEST_NAME).write_text(json.dumps(manifest, indent=2) + "\n", encoding="utf-8")
    return GenerateSummary(out_dir=out, labels_path=labels_path, motion=name, split=split, num_sequences=num_rigs,
                           num_frames=row, camera_names=tuple(camera_names), images_written=images,
                           seconds_total=time.perf_counter() - t_start, seconds_rendering=render_seconds)
