"""Finding the subject's person crop in every view for the BlazePose 2D stage.

A crop is a rotated square ``roi = (cx, cy, side, angle)`` in a camera's *pinhole* image plane
(pixels, x right, y down; ``angle`` as in :func:`.preprocess.rotated_crop_camera`: the image
direction that becomes the crop's +x, so the person stands upright in the crop, as BlazePose's
crops do). Two ways to get one:

- tracking: :func:`rois_from_3d`, the previous frame's 3D skeleton projected into each camera
  (centre at the pelvis, side 2.5 x the body's projected radius as MediaPipe sizes its ROIs,
  turned upright along pelvis -> thorax);
- detection (:class:`SubjectFinder`, when tracking is lost): BlazePose's person detector on every
  whole frame (letterboxed to 224 x 224), ALL people of every view, each one's landmarks
  (one batch over every candidate of every view), then the subject chosen by cross-view
  consistency (:func:`lt_core.geometry.select_subject`): a person seen by one or two cameras
  only, or inconsistent with the others, never becomes the subject, and views where no candidate
  agrees get no crop (``no_person``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from ..camera import Camera
from ..geometry.association import select_subject
from ..models.blazepose import DETECTOR_OUTPUTS, load_pose_detector
from ..pose2d import (
    DETECTOR_INPUT_SIZE,
    LANDMARK_INPUT_SIZE,
    crop_rois,
    detection_to_roi,
    image_to_input,
    letterbox_roi,
    postprocess_detections,
    ssd_anchors,
)
from ..skeleton import JOINT_NAMES
from .preprocess import crop_rotated_view, upright_angle

THORAX = JOINT_NAMES.index("thorax")
ROI_SCALE = 1.25  # MediaPipe's rect transformation scale for the pose ROI (pose2d.roi.ROI_SCALE)
# The joints' radius about the pelvis misses the hair above the head-top joint and the feet below
# the ankles: about a tenth of the radius.
BODY_EXTENT = 1.1

__all__ = ["SubjectFinder", "crop_patch", "patch_to_pinhole", "roi_box", "rois_from_3d"]


def rois_from_3d(points: np.ndarray, pelvis_index: int, cameras: Sequence[Camera | None]) -> np.ndarray:
    """(N, 4) tracking ROIs of the (J, 3) skeleton (NaN rows: no camera, or < 2 joints in front).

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
        centre = uv[pelvis_index] if seen[pelvis_index] else uv[seen].mean(axis=0)
        radius = np.linalg.norm(uv[seen] - centre, axis=1).max()
        up = uv[THORAX] - centre if seen[THORAX] else np.array([0.0, -1.0])
        angle = upright_angle(up) if np.linalg.norm(up) > 1e-6 else 0.0
        rois[i] = (centre[0], centre[1], 2.0 * ROI_SCALE * BODY_EXTENT * max(radius, 1.0), angle)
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


class SubjectFinder:
    """Detection of every person in every view and the choice of the subject across views.

    Args:
        landmarks_2d: ``(N, 3, 256, 256) crops in [0, 1] -> (keypoints (N, 17, 2) crop pixels,
            confidences (N, 17))``, the 2D stage (``BlazePoseNet.detect_2d`` wrapped).
        device: where the detector runs.
        min_confidence: joints below this take no part in the choice.
    """

    def __init__(self, landmarks_2d, device: torch.device, min_confidence: float = 0.3):
        self.detector = load_pose_detector().to(device).eval()
        self.anchors = ssd_anchors().to(device)
        self.landmarks_2d = landmarks_2d
        self.device = device
        self.min_confidence = min_confidence

    def detect(
        self, images: Sequence[np.ndarray | None], cameras: Sequence[Camera | None], color_order: str
    ) -> list[np.ndarray]:
        """Per view, (P_v, 4) ROIs of every person found (pinhole plane; empty for None views).

        ``images`` (H, W, 3) uint8 in ``color_order`` ("rgb" or "bgr"; the detector wants RGB)."""
        rgb = images
        views = [i for i, image in enumerate(rgb) if image is not None]
        rois = [np.zeros((0, 4)) for _ in rgb]
        if not views:
            return rois
        inputs, paddings = [], []
        for i in views:
            letterbox, padding = letterbox_roi(rgb[i].shape[:2])
            inputs.append(crop_rois(rgb[i], letterbox[None], DETECTOR_INPUT_SIZE, border="zero")[0])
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

    def choose(
        self,
        rgb: Sequence[np.ndarray | None],
        cameras: Sequence[Camera | None],
        candidates: Sequence[np.ndarray],
        color_order: str,
        normalize,
    ) -> np.ndarray:
        """(N, 4) the subject's ROI per view (NaN where no candidate agrees with the others).

        ``normalize(patches (P, 256, 256, 3) uint8, color_order) -> (P, 3, 256, 256)`` model input.
        """
        n = len(rgb)
        chosen = np.full((n, 4), np.nan)
        owners = [(i, k) for i in range(n) for k in range(len(candidates[i]))]
        if len({i for i, _ in owners}) < 2:
            return chosen  # one view cannot tell the subject from a bystander
        patches, patch_cameras = [], []
        for i, k in owners:
            patch, patch_camera = crop_patch(rgb[i], cameras[i], candidates[i][k])
            patches.append(patch)
            patch_cameras.append(patch_camera)
        with torch.inference_mode():
            keypoints, confidences = self.landmarks_2d(normalize(np.stack(patches), color_order))
        keypoints, confidences = keypoints.double().cpu().numpy(), confidences.double().cpu().numpy()
        points = [np.zeros((0, keypoints.shape[1], 2)) for _ in range(n)]
        scores = [np.zeros((0, keypoints.shape[1])) for _ in range(n)]
        for (i, _), kp, conf, patch_camera in zip(owners, keypoints, confidences, patch_cameras):
            points[i] = np.concatenate([points[i], patch_to_pinhole(kp, patch_camera, cameras[i])[None]])
            scores[i] = np.concatenate([scores[i], conf[None]])
        usable = [i for i in range(n) if cameras[i] is not None]
        selection = select_subject(
            [points[i] for i in usable],
            [scores[i] for i in usable],
            [cameras[i] for i in usable],
            min_confidence=self.min_confidence,
            undistort=False,
        )
        for i, k in zip(usable, selection.indices):
            if k >= 0:
                chosen[i] = candidates[i][k]
        return chosen
