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
- ``lt-synth.json``: the motion, its split, the seed and the settings (``SynthConfig``, with
  ``num_people`` as [lo, hi] and ``paths``), and which Human3.6M calibration or random rig each
  subject got; in multi-person datasets also each subject's ``people``: per person its ``id``,
  motion ``frames`` [first, last], placement (``people.Placement.to_json``), ``shape``
  (``body.BodyShape``) and ``look`` (``body.Appearance``), enough to rebuild its body;
- multi-person datasets (``num_people`` anything but the integer 1) also get ``people.npz``
  (``people_file``; read it with ``lt_core.synth.load_people(out_dir) -> PeopleLabels``), with
  F rows (the labels file's rows, every sequence's frames), P people (the most per scene), C
  cameras (the labels file's) and J = 17 joints:

  - ``subject_names`` (S,) str and ``camera_names`` (C,) str: the labels file's;
  - ``subject_idx`` (F,) int32: the row's sequence; ``frame_idx`` (F,) int32: its image file
    number (the labels file's ``frame_idx``);
  - ``person_ids`` (P,) int32: 1..P, each the same person in every frame of a sequence;
  - ``present`` (F, P) bool: the person is in the scene (sequences may have fewer than P);
  - ``joints_mm`` (F, P, J, 3) float32: world mm, the rendered pose (NaN where absent);
  - ``motion_frames`` (F, P) int32: the frame of the motion the person plays (-1 where absent);
  - ``visible_views`` (F, P, C) bool: every joint inside the view with the 150 mm margin of
    ``visible_views`` (occlusion ignored), False for unused cameras;
  - ``boxes_tlbr`` (F, P, C, 4) int16: the person's own box, the labels file's box semantics
    with everyone else ignored (zeros where no pixel of the person is in the image);
  - ``pixel_person`` (F, P, C, J) int8: whose body the image shows at the pixel nearest to the
    joint's (distorted) projection: a person id (another one's: the joint is hidden by that
    person), 0 (background, floor or an occluding object) or -1 (outside the image, unused
    camera, absent person); ``PeopleLabels.joints_visible`` is where it is the person's own id.

  Their labels file holds person 1 (its keypoints and its own box), so single-person readers
  see one person among others.
- ``alone=k`` (``lt_core.synth.alone``, ``lt-synth --alone-of``) renders the same dataset with
  every person but person ``k`` removed: the same draws, so the same rigs, backdrops, floor,
  light, occluders, camera effects and noise, and person ``k``'s body, clothing, placement and
  motion; its labels file holds person ``k``, its people file has the P columns with only
  person ``k`` present (the others absent), its manifest the key ``"alone": k``. Sequences
  without a person ``k`` (``num_people`` a range) are left out (their subjects stay in the
  labels' names, with no rows).

What is rendered is a ``SynthConfig`` (``config``); the random ranges of the scenes are the
constants of ``scene`` (light, floor, occluders, camera effects), ``body`` (proportions,
clothing), ``backdrop`` and ``rigs``.

Decisions:

- **People.** ``num_people`` people per scene (1..4, or a random lo..hi per sequence), each a CMU
  body with its own proportions and clothing, playing its own window of the one motion (windows
  of a scene never overlap) at its own place and heading, pelvises 0.6 m apart in every frame;
  all are rendered in one scene, so they hide each other where they overlap in a view. With
  ``paths="crossing"`` each root also walks a straight line (0.5-1.2 m/s) and the paths of
  persons 1 and 2 (and 3 and 4) cross in the volume: their pelvises pass closer than 0.6 m on
  the ground, never closer than 0.3 m in 3D (``people`` has the rules). Image file numbers
  (``frame_idx``) are person 1's motion frames.
- **Splits.** A dataset holds one motion split only: the training capture ``01_01`` or the
  held-out ``01_03`` (``lt_core.datasets.MOTIONS``). Asking for both raises ``ValueError``.
- **Camera count.** Every rig of a dataset has the file's camera count M. With
  ``num_cameras=(lo, hi)`` (random rigs only) M = hi and each sequence uses a random subset of
  ``lo``..``hi`` of its cameras; the others are calibrated cameras of the rig that recorded
  nothing: their boxes are all zeros (the format's "view missing") and they have no images.
- **Visibility.** The placement is redrawn until each person (every joint with a 150 mm margin)
  is inside at least two of the used cameras in every frame of the window; boxes are zeros in
  the views where no body pixel lands in the image.
- **Determinism.** Everything is drawn from ``numpy`` generators seeded with (seed, sequence)
  and (seed, sequence, frame): the same settings give identical files. One person
  (``num_people=1``) draws what it drew before people came: its files are the same, byte for
  byte, but for the manifest's two new keys.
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
from .body import Appearance, BodyShape, body_items, random_appearance, random_body_shape
from .config import RANDOM_RIG_IMAGE_SIZE, RIGS, SynthConfig, check_motions
from .people import Placement, disjoint_windows, place_people, visible_views
from .people_file import NOBODY, NOT_SEEN, PEOPLE_FILENAME, PeopleLabels, save_people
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
    "PEOPLE_FILENAME",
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
    people_path: Path | None = None  # the people file of multi-person datasets

    @property
    def frames_per_second(self) -> float:
        """Multi-view frames per second of rendering and writing (with the rays of each camera, which
        are computed the first time the person covers a part of its image; backdrops excluded)."""
        return self.num_frames / self.seconds_rendering if self.seconds_rendering > 0 else float("inf")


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
            (out / PEOPLE_FILENAME).unlink(missing_ok=True)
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
    _, most_people = config.people_range
    if most_people * count > len(stride_frames):
        raise ValueError(
            f"num_people={config.num_people!r}: {most_people} people need {most_people} windows of "
            f"{count} frames (frames={frames}) that do not overlap; motion {name!r} has "
            f"{len(stride_frames)} at {config.rate_hz} Hz with every_nth={every_nth}: give fewer frames"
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
    return _window_at(clip, stride_frames, start, count, every_nth)


def _window_at(clip, stride_frames: list[int], start: int, count: int, every_nth: int):
    """The window of ``count`` strided frames from ``start``: (motion frame indices, the clip of them)."""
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


@dataclass(frozen=True)
class _Person:
    """One person of a sequence: motion frames (F,), placement, proportions and clothing."""

    frame_ids: np.ndarray
    placement: Placement
    shape: BodyShape
    look: Appearance


def _people_count(config: SynthConfig, k: int) -> int:
    """People in sequence ``k``: drawn from their own stream, so one person draws nothing."""
    lo, hi = config.people_range
    if lo == hi:
        return lo
    return int(np.random.default_rng([int(config.seed), 4, k]).integers(lo, hi + 1))


def _sequence_people(config: SynthConfig, k: int, clip, stride_frames, count: int, rig, active, rng):
    """The people of sequence ``k``: windows, placements, then each one's shape and clothing.

    A lone person draws exactly what the single-person writer drew (one window, ``place_in_rig``).
    """
    num, every_nth = _people_count(config, k), int(config.every_nth)
    if num == 1:
        frame_ids, window = _motion_window(clip, stride_frames, count, every_nth, rng)
        shift, heading = place_in_rig(window, rig, active, rng)
        joints = place_motion(window, shift, heading).joints
        frames, placements = [frame_ids], [Placement(shift, heading, np.zeros(2), 0, joints)]
    else:
        starts = disjoint_windows(len(stride_frames), count, num, rng)
        frames, windows = zip(*(_window_at(clip, stride_frames, int(s), count, every_nth) for s in starts))
        placements = place_people(windows, rig, active, rng, paths=config.paths)
    # Each person's shape, then clothing, in person order (one person: the draws it always had).
    return [
        _Person(frames[p], placements[p], random_body_shape(rng), random_appearance(rng)) for p in range(num)
    ]


def _alone_index(config: SynthConfig, alone) -> int:
    """The index of person ``alone`` (an id, 1-based) of a multi-person config; 0 for None."""
    if alone is None:
        return 0
    most = config.people_range[1]
    ok = isinstance(alone, (int, np.integer)) and not isinstance(alone, bool) and 1 <= alone <= most
    if not (config.multi_person and ok):
        raise ValueError(
            f"alone must be a person id 1..{most} of a multi-person dataset (num_people="
            f"{config.num_people!r}), got {alone!r}"
        )
    return int(alone) - 1


def _pose_rng(seed: int, k: int, p: int, motion_frame: int) -> np.random.Generator:
    """The stream of a person's pose changes in a frame (person 1's is the single-person one)."""
    key = [seed, 3, k, int(motion_frame)]
    return np.random.default_rng(key if p == 0 else key + [p])


def _scene_bodies(poses, people) -> tuple[list, list]:
    """Every person's body items of a frame, and the person index of each item."""
    items, groups = [], []
    for p, (pose, person) in enumerate(zip(poses, people)):
        body = body_items(pose, person.shape, person.look)
        items += body
        groups += [p] * len(body)
    return items, groups


def _pixel_people(view, cam, poses: np.ndarray, groups: list) -> np.ndarray:
    """(P, J) int8: the id (person index + 1) whose body ``view`` shows at the pixel nearest to
    each joint's projection; ``NOBODY`` for background, floor and objects, ``NOT_SEEN`` outside."""
    pts = poses.reshape(-1, 3)
    with np.errstate(invalid="ignore"):
        uv = np.rint(cam.project(pts))
    inside = (cam.depth(pts) > 0) & np.isfinite(uv).all(axis=1)
    inside &= (uv[:, 0] >= 0) & (uv[:, 0] < cam.width) & (uv[:, 1] >= 0) & (uv[:, 1] < cam.height)
    out = np.full(len(pts), NOT_SEEN, dtype=np.int8)
    u, v = uv[inside].astype(np.int64).T
    item = view.item_index[v, u].astype(np.int64)
    person = np.append(np.asarray(groups, dtype=np.int64), -1)[item]  # item -1: no item
    out[inside] = np.where(person >= 0, person + 1, NOBODY)
    return out.reshape(poses.shape[:2])


def _empty_people(rows: int, people: int, cameras: int) -> dict:
    """The people file's per-row arrays (see the module notes), all absent."""
    j = sk.NUM_JOINTS
    return {
        "present": np.zeros((rows, people), dtype=bool),
        "joints_mm": np.full((rows, people, j, 3), np.nan, dtype=np.float32),
        "motion_frames": np.full((rows, people), -1, dtype=np.int32),
        "visible_views": np.zeros((rows, people, cameras), dtype=bool),
        "boxes_tlbr": np.zeros((rows, people, cameras, 4), dtype=np.int16),
        "pixel_person": np.full((rows, people, cameras, j), NOT_SEEN, dtype=np.int8),
    }


def _record_people(rows: dict, row: int, people, f: int, poses: np.ndarray, cameras, active) -> None:
    """Fill row ``row`` of the people arrays (boxes and pixels are filled per view) for frame ``f``."""
    num = len(people)
    rows["present"][row, :num] = True
    rows["joints_mm"][row, :num] = poses.astype(np.float32)
    rows["motion_frames"][row, :num] = [int(person.frame_ids[f]) for person in people]
    rows["visible_views"][row, :num] = visible_views(poses, cameras) & np.asarray(active)[None]


def _keep_only(rows: dict, row: int, person: int) -> None:
    """Make every person of row ``row`` of the people arrays but ``person`` (an index) absent."""
    empty = _empty_people(1, 1, 1)
    for name, values in rows.items():
        keep = values[row, person].copy()
        values[row] = empty[name].reshape(-1)[0]
        values[row, person] = keep


def _person_json(p: int, person: _Person) -> dict:
    return {
        "id": p + 1,
        "frames": [int(person.frame_ids[0]), int(person.frame_ids[-1])],
        **person.placement.to_json(),
        "shape": dataclasses.asdict(person.shape),
        "look": dataclasses.asdict(person.look),
    }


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
        "num_people": list(config.people_range),
        "paths": config.paths,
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
    alone: int | None = None,
    **settings,
) -> GenerateSummary:
    """Render the dataset ``config`` describes to ``out_dir`` (see the module notes).

    Args:
        out_dir: output folder (created; must be empty unless ``overwrite``).
        config: what to render (default: ``SynthConfig()``).
        overwrite: write into a non-empty folder, replacing an earlier ``lt-synth`` dataset there.
        progress: show a tqdm bar.
        alone: a person id (1..the most people per scene) of a multi-person config: the same
            dataset with everyone else removed (see the module notes); None: everyone.
        **settings: ``SynthConfig`` fields replacing the config's, for callers that build none
            (``generate_dataset(root, frames=3, image_size=(160, 160))``).

    Raises:
        ValueError: an invalid setting (named), or a window longer than the motion; ``alone``
            not a person of the config (or no sequence has that person).
        FileExistsError: ``out_dir`` is not empty and not ``overwrite``.
    """
    t_start = time.perf_counter()
    config = dataclasses.replace(config or SynthConfig(), **settings)
    config.validate()
    name, split, seed = config.motion_name, motion_split(config.motion_name), int(config.seed)
    num_rigs = int(config.num_rigs)
    labelled = _alone_index(config, alone)  # the person of the labels file (an index)
    scenes = [k for k in range(num_rigs) if _people_count(config, k) > labelled]
    if not scenes:
        raise ValueError(f"alone={alone}: no sequence of this dataset has a person {alone}")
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
    bar = tqdm(total=len(scenes) * count, disable=not progress, unit="frame", desc=f"lt-synth {name}")
    rig_image_size = _rig_image_size(config)
    lenses = None
    if not h36m and config.lens_pool is not None:
        lenses = random_lens_pool(np.random.default_rng([seed, 2]), int(config.lens_pool), rig_image_size)
    multi = config.multi_person
    people_rows = None
    if multi:
        people_rows = _empty_people(num_rigs * count, config.people_range[1], len(camera_names))
    row = 0
    for k, subject in enumerate(subjects):
        rng = np.random.default_rng([seed, 0, k])
        calibration, rig, active = _sequence_rig(config, k, subject, rng, rig_image_size, lenses)
        cameras_by_subject[subject] = {c.name: c for c in rig.cameras}
        used_cams = [c for c, on in zip(rig.cameras, active) if on]
        people = _sequence_people(config, k, clip, stride_frames, count, rig, active, rng)
        frame_ids, first = people[0].frame_ids, people[0].placement
        renderers, noises = _view_renderers(rig, active, rng, config.floor_prob)
        manifest_subjects[subject] = {
            "calibration": calibration,
            "frames": [int(frame_ids[0]), int(frame_ids[-1])],
            "translation_xy_mm": [float(v) for v in first.translation_xy],
            "heading_rad": float(first.heading_rad),
            "used_cameras": [c.name for c in used_cams],
        }
        if multi:
            manifest_subjects[subject]["people"] = [_person_json(p, one) for p, one in enumerate(people)]
        if k not in scenes:
            continue  # alone: this scene has no such person

        for f, frame_idx in enumerate(frame_ids):
            t0 = time.perf_counter()
            frng = np.random.default_rng([seed, 1, k, int(frame_idx)])
            # Pose changes draw from their own stream: the same seed renders the same scenes
            # (placement, clothes, occluders, noise) with or without them.
            poses = np.stack(
                [
                    _frame_pose(one.placement.joints[f], _pose_rng(seed, k, p, one.frame_ids[f]), config)
                    for p, one in enumerate(people)
                ]
            )
            items, groups = _scene_bodies(poses, people)
            if alone is not None:  # the same scene without the others (occluders still see them)
                items = [item for item, g in zip(items, groups) if g == labelled]
                groups = [labelled] * len(items)
            if frng.random() < config.occluder_prob:
                items += random_occluders(frng, poses, used_cams, count=random_occluder_count(frng))
            groups += [-1] * (len(items) - len(groups))
            boxes = np.zeros((len(camera_names), 4), dtype=np.int16)
            for v, cam in enumerate(rig.cameras):
                if not active[v]:
                    continue
                view = renderers[cam.name].render(items, maps=multi, groups=groups if multi else None)
                fx = random_camera_effects(frng)
                rgb = finish_image(
                    view.rgb,
                    frng,
                    noise_sigma=fx.noise_sigma,
                    blur_sigma=fx.blur_sigma,
                    gain=fx.gain,
                    noise=noises[cam.name],
                )
                boxes[v] = view.group_boxes[labelled] if multi else view.box
                if multi:
                    seen = people_rows["pixel_person"]
                    people_rows["boxes_tlbr"][row, : len(view.group_boxes), v] = view.group_boxes
                    seen[row, : len(people), v] = _pixel_people(view, cam, poses, groups)
                path = fmt.image_path(out, subject, name, cam.name, int(frame_idx))
                _write_jpeg(path, rgb, config.jpeg_quality)
                if config.undistorted_copies:
                    _write_jpeg(
                        fmt.image_path(out, subject, name, cam.name, int(frame_idx), undistorted=True),
                        cam.undistort_image(rgb),
                        config.jpeg_quality,
                    )
                images += 1
            if multi:
                _record_people(people_rows, row, people, f, poses, rig.cameras, active)
                if alone is not None:
                    _keep_only(people_rows, row, labelled)
            table[row] = (k, 0, int(frame_idx), poses[labelled].astype(np.float32), boxes)
            row += 1
            render_seconds += time.perf_counter() - t0
            bar.update(1)
    bar.close()
    table = table[:row]  # alone: sequences without the person were left out
    if multi:
        people_rows = {name: values[:row] for name, values in people_rows.items()}

    labels = fmt.build_labels(subjects, camera_names, [name], cameras_by_subject, table)
    labels_path = fmt.save_labels(labels, out / fmt.LABELS_FILENAME, overwrite=True)
    people_path = None
    if multi:
        people_labels = PeopleLabels(
            subject_names=tuple(subjects),
            camera_names=tuple(camera_names),
            subject_idx=table["subject_idx"].astype(np.int32),
            frame_idx=table["frame_idx"].astype(np.int32),
            person_ids=np.arange(1, config.people_range[1] + 1, dtype=np.int32),
            **people_rows,
        )
        people_path = save_people(out / PEOPLE_FILENAME, people_labels)
    manifest = _manifest(config, count, camera_names, manifest_subjects)
    if alone is not None:
        manifest["alone"] = int(alone)
    (out / MANIFEST_NAME).write_text(json.dumps(manifest, indent=2) + "\n", encoding="utf-8")
    return GenerateSummary(
        out_dir=out,
        labels_path=labels_path,
        motion=name,
        split=split,
        num_sequences=len(scenes),
        num_frames=row,
        camera_names=tuple(camera_names),
        images_written=images,
        seconds_total=time.perf_counter() - t_start,
        seconds_rendering=render_seconds,
        people_path=people_path,
    )
