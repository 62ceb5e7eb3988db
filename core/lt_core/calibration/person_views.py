"""One person's 2D joints in every camera's frames, read by the project's own 2D stage.

What :func:`lt_core.calibration.person.calibrate_person_extrinsics` calibrates from. Per camera
and frame, as MediaPipe follows a person through a video: BlazePose's person detector finds the
person where the view has no crop yet (its first person, the highest scoring); BlazePose's 33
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
from lt_core.pose2d import BLAZEPOSE_LANDMARK_NAMES, BLAZEPOSE_TO_H36M
from lt_core.skeleton import PELVIS

# Below this mean joint confidence a view's crop is not followed into the next frame.
LOST_CONFIDENCE = 0.3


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
) -> PersonObservations:
    """The person's joints in the frames ``indices`` of every source (one camera each, same order).

    Args:
        pipeline: a :class:`lt_core.pipeline.PosePipeline` with a BlazePose preset (default: the
            default pipeline's 2D stage).
        mirrored_too: also read every crop mirrored and average the two readings.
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
    rois = np.full((V, 4), np.nan)
    streams = [src.frames(list(indices), color=True) for src in sources]
    labels = []
    for f, frames in enumerate(zip(*streams)):
        images = [image for _, image in frames]
        labels.append(sources[0].frame_label(frames[0][0]))
        try:
            fresh = ~np.isfinite(rois).all(axis=1)
            joints, conf, _ = pipeline.read_2d(images, cameras, rois, "bgr", landmarks=True)
            if fresh.any():  # read again where the detector gave the crop
                again = _crops(joints)
                redo = np.flatnonzero(fresh & np.isfinite(again).all(axis=1))
                if len(redo):
                    joints[redo], conf[redo], _ = pipeline.read_2d(
                        [images[i] for i in redo],
                        [cameras[i] for i in redo],
                        again[redo],
                        "bgr",
                        landmarks=True,
                    )
        except ValueError as exc:
            raise CalibrationError(f"frame {labels[-1]}: {exc}") from None
        if mirrored_too:
            # The same crops read again mirrored left to right: the two readings averaged,
            # weighted by their confidences (their errors are partly independent: measured in
            # the README, the rig's rotations closer to the lab's by a tenth of a degree).
            crops = _crops(joints)
            seen = np.flatnonzero(np.isfinite(crops).all(axis=1))
            if len(seen):
                m_joints, m_conf, _ = pipeline.read_2d(
                    [images[i] for i in seen], [cameras[i] for i in seen], crops[seen], "bgr",
                    landmarks=True, mirrored=True,
                )  # fmt: skip
                w0, w1 = conf[seen][..., None], m_conf[..., None]
                mean = (np.nan_to_num(joints[seen]) * w0 + np.nan_to_num(m_joints) * w1) / np.maximum(
                    w0 + w1, 1e-9
                )
                joints[seen] = np.where(w0 + w1 > 0, mean, np.nan)
                conf[seen] = 0.5 * (conf[seen] + m_conf)
        points[:, f], confidences[:, f] = joints, conf
        rois = _crops(joints)
        rois[conf.mean(axis=1) < LOST_CONFIDENCE] = np.nan
        if log is not None and (f + 1) % 50 == 0:
            log(f"2D joints read in {f + 1} of {F} frames")
    if len(labels) < F:
        short = [s.name for s in sources]
        raise CalibrationError(
            f"only {len(labels)} of {F} frames could be read from every camera ({', '.join(short)}): "
            "a video is shorter than it says"
        )
    return PersonObservations(list(cameras), points, confidences, labels, BLAZEPOSE_LANDMARK_NAMES)
