"""One person's 2D joints in every camera's frames, read by the project's own 2D stage.

What :func:`lt_core.calibration.person.calibrate_person_extrinsics` calibrates from. Per camera
and frame, as MediaPipe follows a person through a video: BlazePose's person detector finds the
person where the view has no crop yet (of several people found, the one nearest where the view
last saw the person, else the highest scoring, with a warning; every ``SEARCH_EVERY`` frames it
also looks for anybody else, the followed person painted out); BlazePose's 33
landmarks (the points of the body it finds, rather than the 17 joints built from them) are
read in that crop and read again in the crop their joints give (the detector's crop is loose),
and read once more mirrored left to right (the two readings averaged);
the next frame starts from the joints' crop, until the reading's mean confidence falls below
``LOST_CONFIDENCE`` (then the detector looks again). All views of a frame go through one 2D call
(:meth:`lt_core.pipeline.PosePipeline.read_2d`).

Without extrinsics nothing ties the views together in 3D, so the recording must show ONE person.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from lt_core.calibration.errors import CalibrationError
from lt_core.calibration.person import PersonObservations
from lt_core.calibration.sources import CameraSource
from lt_core.camera import Camera
from lt_core.pipeline.blazepose import roi_from_joints
from lt_core.pipeline.pipeline import TRACKED_OVERLAP
from lt_core.pose2d import BLAZEPOSE_LANDMARK_NAMES, BLAZEPOSE_TO_H36M
from lt_core.skeleton import PELVIS

# Below this mean joint confidence a view's crop is not followed into the next frame.
LOST_CONFIDENCE = 0.3
# Every this many frames the detector looks for somebody else, the followed person painted out;
# a body read there with this mean confidence is somebody.
SEARCH_EVERY = 10
OTHER_CONFIDENCE = 0.5


def _choose(candidates: np.ndarray, last_seen: np.ndarray) -> np.ndarray:
    """(4,) the detected crop to follow: the one nearest where the view last saw the person,
    else the highest scoring; NaN when nobody was detected."""
    if not len(candidates):
        return np.full(4, np.nan)
    if np.isfinite(last_seen).all():
        return candidates[int(np.argmin(np.linalg.norm(candidates[:, :2] - last_seen, axis=1)))]
    return candidates[0]


def _someone_else(
    pipeline, images, cameras, joints: np.ndarray, conf: np.ndarray, followed: np.ndarray
) -> bool:
    """Whether some view holds another person: the detector, the followed one painted out, finds
    a crop away from it (painted out, a person can still be found where it stands, as the
    pipeline's search knows: ``TRACKED_OVERLAP``) whose landmarks read a confident body with its
    pelvis away from the followed one's (the detector alone also fires on the painted-out place).
    ``followed``: (V, 4) the crops the joints give (``_crops``)."""
    h36m = np.einsum("jl,vlc->vjc", BLAZEPOSE_TO_H36M, joints)
    known = conf.mean(axis=1) >= LOST_CONFIDENCE
    hide = [[cam.distort_points(j)] if k else [] for cam, j, k in zip(cameras, h36m, known)]
    views, crops = [], []
    for v, found in enumerate(pipeline.detect_people(images, cameras, "bgr", hide=hide)):
        if len(found) and known[v]:  # nobody, or the followed one lost here: nothing to compare
            away = np.linalg.norm(found[:, :2] - followed[v, :2], axis=1) >= TRACKED_OVERLAP * followed[v, 2]
            views += [v] * int(away.sum())
            crops += list(found[away])
    if not views:
        return False
    other, other_conf = pipeline.read_2d(
        [images[v] for v in views], [cameras[v] for v in views], np.stack(crops), "bgr"
    )
    apart = np.linalg.norm(other[:, PELVIS] - h36m[views, PELVIS], axis=1) >= 0.5 * followed[views, 2]
    return bool(((other_conf.mean(axis=1) >= OTHER_CONFIDENCE) & apart).any())


def _average_mirrored(pipeline, images, cameras, joints: np.ndarray, conf: np.ndarray) -> None:
    """Read the crops the joints give again, mirrored left to right, and average the two
    readings in place, weighted by their confidences (their errors are partly independent:
    measured in the README, the rig's rotations closer to the lab's by a tenth of a degree)."""
    crops = _crops(joints)
    seen = np.flatnonzero(np.isfinite(crops).all(axis=1))
    if not len(seen):
        return
    m_joints, m_conf = pipeline.read_2d(
        [images[i] for i in seen],
        [cameras[i] for i in seen],
        crops[seen],
        "bgr",
        landmarks=True,
        mirrored=True,
    )
    w0, w1 = conf[seen][..., None], m_conf[..., None]
    mean = (np.nan_to_num(joints[seen]) * w0 + np.nan_to_num(m_joints) * w1) / np.maximum(w0 + w1, 1e-9)
    joints[seen] = np.where(w0 + w1 > 0, mean, np.nan)
    conf[seen] = 0.5 * (conf[seen] + m_conf)


def _crops(landmarks: np.ndarray) -> np.ndarray:
    """(V, 33, 2) landmarks -> (V, 4) the crops their joints give (NaN rows: too few)."""
    joints = np.einsum("jl,vlc->vjc", BLAZEPOSE_TO_H36M, landmarks)
    return np.stack([roi_from_joints(j, PELVIS) for j in joints])


def read_person(
    sources: Sequence[CameraSource],
    cameras: Sequence[Camera],
    indices: Sequence[int],
    *,
    pipeline=None,
    mirrored_too: bool = True,
    log: Callable[[str], None] | None = None,
    warn: Callable[[str], None] | None = None,
) -> PersonObservations:
    """The person's joints in the frames ``indices`` of every source (one camera each, same order).

    Args:
        pipeline: a :class:`lt_core.pipeline.PosePipeline` with a BlazePose preset (default: the
            default pipeline's 2D stage).
        mirrored_too: also read every crop mirrored and average the two readings.
        log, warn: progress lines; the warning when several people were detected.
    Raises:
        CalibrationError: a frame whose size is not its camera's calibrated size, or an unreadable
            source.
    """
    from lt_core.pipeline import PipelineConfig, PosePipeline

    if pipeline is None:
        pipeline = PosePipeline(PipelineConfig(model="blazepose_alg", weights="shipped"))
    V, F = len(sources), len(indices)
    L = len(BLAZEPOSE_LANDMARK_NAMES)
    points = np.full((V, F, L, 2), np.nan)
    confidences = np.zeros((V, F, L))
    rois = np.full((V, 4), np.nan)  # the crop each view follows into the next frame
    last_seen = np.full((V, 2), np.nan)  # where each view last saw the person
    crowded = 0  # detections that found more than one person, searches that found somebody else
    streams = [src.frames(list(indices), color=True) for src in sources]
    labels = []
    for f, frames in enumerate(zip(*streams)):
        images = [image for _, image in frames]
        labels.append(sources[0].frame_label(frames[0][0]))
        try:
            fresh = ~np.isfinite(rois).all(axis=1)
            if fresh.any():
                found = pipeline.detect_people(
                    [images[i] for i in np.flatnonzero(fresh)],
                    [cameras[i] for i in np.flatnonzero(fresh)],
                    "bgr",
                )
                for i, candidates in zip(np.flatnonzero(fresh), found):
                    crowded += len(candidates) > 1
                    rois[i] = _choose(candidates, last_seen[i])
            joints, conf = pipeline.read_2d(images, cameras, rois, "bgr", landmarks=True)
            again = _crops(joints)
            redo = np.flatnonzero(fresh & np.isfinite(again).all(axis=1))
            if len(redo):  # read again in the crop the joints give (the detector's is loose)
                joints[redo], conf[redo] = pipeline.read_2d(
                    [images[i] for i in redo], [cameras[i] for i in redo], again[redo], "bgr", landmarks=True
                )
            if mirrored_too:
                _average_mirrored(pipeline, images, cameras, joints, conf)
        except ValueError as exc:
            raise CalibrationError(f"frame {labels[-1]}: {exc}") from None
        points[:, f], confidences[:, f] = joints, conf
        followed = _crops(joints)
        if f % SEARCH_EVERY == 0 and _someone_else(pipeline, images, cameras, joints, conf, followed):
            crowded += 1
        rois = np.where((conf.mean(axis=1) < LOST_CONFIDENCE)[:, None], np.nan, followed)
        seen = np.isfinite(rois).all(axis=1)
        last_seen[seen] = rois[seen, :2]
        if log is not None and (f + 1) % 50 == 0:
            log(f"2D joints read in {f + 1} of {F} frames")
    if crowded and warn is not None:
        warn(
            f"more than one person in view ({crowded} detection(s) found another): the calibration follows, "
            "in each camera, the person nearest where it last was (else the most prominent one), and the "
            "cameras may follow different people; record with ONE person in the capture volume"
        )
    if len(labels) < F:
        short = [s.name for s in sources]
        raise CalibrationError(
            f"only {len(labels)} of {F} frames could be read from every camera ({', '.join(short)}): "
            "a video is shorter than it says"
        )
    return PersonObservations(list(cameras), points, confidences, labels, BLAZEPOSE_LANDMARK_NAMES)
