"""Finding the subject's person crop in every view for the BlazePose 2D stage.

A crop is a rotated square ``roi = (cx, cy, side, angle)`` in a camera's *pinhole* image plane
(pixels, x right, y down; ``angle`` as in :func:`.preprocess.rotated_crop_camera`: the image
direction that becomes the crop's +x, so the person stands upright in the crop, as BlazePose's
crops do). Two ways to get one:

- tracking: :func:`rois_from_3d`, the previous frame's 3D skeleton projected into each camera
  (centre at the pelvis, side 2.5 x the body's projected radius as MediaPipe sizes its ROIs,
  turned upright along pelvis -> thorax);
- detection (:class:`PersonDetector`, on the pipeline's schedule): BlazePose's person detector on
  every whole frame (letterboxed to 224 x 224), ALL people of every view; the pipeline reads their
  landmarks in the same batch as the tracked crops and associates them across views
  (:func:`lt_core.geometry.associate_people`): a person seen by one camera only, or
  inconsistent with the others, never becomes a person.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
import torch

from ..camera import Camera
from ..models.blazepose import DETECTOR_OUTPUTS, load_pose_detector
from ..pose2d import (
    DETECTOR_INPUT_SIZE,
    DETECTOR_MIN_SCORE,
    LANDMARK_INPUT_SIZE,
    crop_rois,
    detection_to_roi,
    image_to_input,
    letterbox_roi,
    postprocess_detections,
    roi_affine,
    ssd_anchors,
)
from ..skeleton import BONES, JOINT_NAMES
from .preprocess import crop_rotated_view, upright_angle

THORAX = JOINT_NAMES.index("thorax")
ROI_SCALE = 1.25  # MediaPipe's rect transformation scale for the pose ROI (pose2d.roi.ROI_SCALE)
# The joints' radius about the pelvis misses the hair above the head-top joint and the feet below
# the ankles: about a tenth of the radius.
BODY_EXTENT = 1.1

__all__ = [
    "PersonDetector",
    "paint_out",
    "crop_patch",
    "patch_to_pinhole",
    "roi_box",
    "roi_from_joints",
    "rois_from_3d",
]


def roi_from_joints(uv: np.ndarray, pelvis_index: int) -> np.ndarray:
    """(4,) the tracking ROI of one view's (J, 2) pinhole joints (NaN where unknown; NaN when
    fewer than 2 are known): centre at the pelvis, side 2.5 x the body's radius about it (as
    MediaPipe sizes its ROIs), turned upright along pelvis -> thorax."""
    seen = np.isfinite(uv).all(axis=1)
    if seen.sum() < 2:
        return np.full(4, np.nan)
    centre = uv[pelvis_index] if seen[pelvis_index] else uv[seen].mean(axis=0)
    radius = np.linalg.norm(uv[seen] - centre, axis=1).max()
    up = uv[THORAX] - centre if seen[THORAX] else np.array([0.0, -1.0])
    angle = upright_angle(up) if np.linalg.norm(up) > 1e-6 else 0.0
    return np.array([centre[0], centre[1], 2.0 * ROI_SCALE * BODY_EXTENT * max(radius, 1.0), angle])


def rois_from_3d(points: np.ndarray, pelvis_index: int, cameras: Sequence[Camera | None]) -> np.ndarray:
    """(N, 4) tracking ROIs of the (J, 3) skeleton (NaN rows: no camera, or < 2 joints in front):
    :func:`roi_from_joints` of its projection into each camera.

    Args:
        points: (J, 3) world joints (NaN where invalid), the cameras' unit.
        pelvis_index: the pelvis joint (the ROI centre; the joints' mean when it is invalid).
    """
    rois = np.full((len(cameras), 4), np.nan)
    finite = np.isfinite(points).all(axis=1)
    for i, camera in enumerate(cameras):
        if camera is None:
            continue
        seen = finite & (camera.depth(np.where(finite[:, None], points, 0.0)) > 0)
        if seen.sum() < 2:
            continue
        uv = np.full((len(points), 2), np.nan)
        uv[seen] = camera.project(points[seen], distort=False)
        rois[i] = roi_from_joints(uv, pelvis_index)
    return rois


def roi_box(roi: np.ndarray) -> np.ndarray:
    """(..., 4) ROIs -> (..., 4) axis-aligned squares (left, top, right, bottom) of the same centre
    and side (what ``PoseResult.boxes`` reports)."""
    roi = np.asarray(roi, dtype=np.float64)
    half = 0.5 * roi[..., 2:3]
    return np.concatenate([roi[..., :2] - half, roi[..., :2] + half], axis=-1)


def crop_patch(image: np.ndarray, camera: Camera, roi: np.ndarray, size: int = LANDMARK_INPUT_SIZE):
    """The ``size`` x ``size`` crop of ``roi`` (undistorted, upright) and its pinhole camera."""
    return crop_rotated_view(image, camera, roi[:2], float(roi[2]), float(roi[3]), size)


def patch_to_pinhole(points: np.ndarray, patch_camera: Camera, camera: Camera) -> np.ndarray:
    """(..., 2) pixels of a crop -> pixels of ``camera``'s pinhole image plane. The crop's camera
    shares ``camera``'s centre (turned about the optical axis, other intrinsics): a homography."""
    H = camera.K @ camera.R @ patch_camera.R.T @ np.linalg.inv(patch_camera.K)
    h = np.concatenate([points, np.ones((*points.shape[:-1], 1))], axis=-1) @ H.T
    return h[..., :2] / h[..., 2:]


class PersonDetector:
    """BlazePose's person detector on whole frames: every person of every view.

    Args:
        device: where the detector runs.
        min_confidence: joints of the readings below this take no part in the association (the
            pipeline reads it).
        min_score: the detector's score threshold (MediaPipe's ``min_score_thresh``, 0.5).
    """

    def __init__(
        self, device: torch.device, min_confidence: float = 0.3, min_score: float = DETECTOR_MIN_SCORE
    ):
        self.detector = load_pose_detector().to(device).eval()
        self.anchors = ssd_anchors().to(device)
        self.device = device
        self.min_confidence = min_confidence
        self.min_score = float(min_score)

    def detect(
        self,
        images: Sequence[np.ndarray | None],
        cameras: Sequence[Camera | None],
        color_order: str,
        hide: Sequence[Sequence[np.ndarray]] | None = None,
    ) -> list[np.ndarray]:
        """Per view, (P_v, 4) ROIs of every person found (pinhole plane; empty for views whose image
        or camera is None).

        ``images`` (H, W, 3) uint8 in ``color_order`` ("rgb" or "bgr"; the detector wants RGB).
        ``hide``: per view, the (J, 2) joints (raw image pixels, NaN where unknown) of people
        already found, removed from the detector's input (:func:`paint_out`) so that it looks
        for the others: BlazePose's detector mostly reports one person per image however many
        there are (measured on the renders, see the README)."""
        rgb = images
        views = [
            i
            for i, (image, camera) in enumerate(zip(rgb, cameras))
            if image is not None and camera is not None
        ]
        rois = [np.zeros((0, 4)) for _ in rgb]
        if not views:
            return rois
        inputs, paddings = [], []
        for i in views:
            letterbox, padding = letterbox_roi(rgb[i].shape[:2])
            frame = crop_rois(rgb[i], letterbox[None], DETECTOR_INPUT_SIZE, border="zero")[0]
            if hide is not None and len(hide[i]):
                to_input = roi_affine(letterbox.double()[None], DETECTOR_INPUT_SIZE)[0][0].numpy()
                people = np.stack(hide[i]) @ to_input[:, :2].T + to_input[:, 2]
                frame = paint_out(frame, people)
            inputs.append(frame)
            paddings.append(padding)
        letterboxed = np.stack(inputs)
        if color_order == "bgr":
            letterboxed = letterboxed[..., ::-1]
        batch = image_to_input(np.ascontiguousarray(letterboxed), (0.0, 1.0)).to(self.device)
        with torch.inference_mode():
            out = self.detector(batch)
        detections = postprocess_detections(
            out[DETECTOR_OUTPUTS["regressors"]].float().cpu(),
            out[DETECTOR_OUTPUTS["scores"]].float().cpu(),
            self.anchors.cpu(),
            padding=torch.stack([torch.as_tensor(p) for p in paddings]),
            min_score_thresh=self.min_score,
        )
        for i, det in zip(views, detections):
            if len(det) == 0:
                continue
            h, w = rgb[i].shape[:2]
            # Detector keypoints 0 (hip centre) and 1 (body-circle point), raw pixels -> pinhole.
            keypoints = det.keypoints[:, :2].double().numpy() * (w, h)
            pinhole = cameras[i].undistort_points(keypoints.reshape(-1, 2)).reshape(-1, 2, 2)
            mp_rois = detection_to_roi(torch.as_tensor(pinhole)).numpy()  # (P, 5) cx cy w h rotation
            rois[i] = np.stack([mp_rois[:, 0], mp_rois[:, 1], mp_rois[:, 2], mp_rois[:, 4]], axis=1)
        return rois


# paint_out: a limb is covered this wide, the head this wide around its joints, as fractions of the
# person's size in the image (a body is about a fifth as wide as tall; the detector keys on the
# face, which must disappear whole).
LIMB_WIDTH = 0.16
HEAD_RADIUS = 0.11
HEAD_JOINTS = tuple(JOINT_NAMES.index(n) for n in ("head_top", "nose"))


def _body_mask(shape: tuple[int, int], people: np.ndarray) -> np.ndarray:
    """(H, W) uint8 mask (255) of the (P, J, 2) people's bones and heads (see ``paint_out``)."""
    mask = np.zeros(shape, dtype=np.uint8)
    for joints in np.asarray(people, dtype=np.float64).reshape(-1, *np.shape(people)[-2:]):
        known = np.isfinite(joints).all(axis=1)
        if known.sum() < 2:
            continue
        size = float(np.ptp(joints[known], axis=0).max())  # the longer side: lying people too
        width = max(2, int(round(LIMB_WIDTH * size)))
        pixels = np.round(np.clip(np.where(known[:, None], joints, 0.0), -1e5, 1e5)).astype(int)
        for a, b in BONES:
            if known[a] and known[b]:
                cv2.line(mask, tuple(pixels[a]), tuple(pixels[b]), 255, width)
        for j in HEAD_JOINTS:
            if known[j]:
                cv2.circle(mask, tuple(pixels[j]), max(2, int(HEAD_RADIUS * size)), 255, -1)
    return mask


def paint_out(image: np.ndarray, people: np.ndarray, keep: np.ndarray | None = None) -> np.ndarray:
    """A copy of ``image`` (H, W, 3) uint8 with the (P, J, 2) people (pixels of that image, NaN
    where unknown) removed: their bones and heads covered and filled from the surroundings
    (``cv2.inpaint``), so a detector or the 2D stage no longer sees them. Filled, not blacked out:
    BlazePose's detector reports a black human-shaped silhouette as a person (checked on the real
    footage). ``keep``: (K, J, 2) people whose own bodies stay untouched where they overlap.
    People with fewer than two known joints are left as they are."""
    mask = _body_mask(image.shape[:2], people)
    if keep is not None:
        mask[_body_mask(image.shape[:2], keep) > 0] = 0
    if not mask.any():
        return image.copy()
    return cv2.inpaint(np.ascontiguousarray(image), mask, 3, cv2.INPAINT_TELEA)
