"""BlazePose person detector: input tensor, decoding of the raw outputs and weighted NMS.

The graph is ``mediapipe/modules/pose_detection/pose_detection_cpu.pbtxt``:

1. ``ImageToTensorCalculator``: the RGB image letterboxed to 224 x 224 (``keep_aspect_ratio: true``,
   ``border_mode: BORDER_ZERO``), values mapped to ``output_tensor_float_range`` [-1, 1]
   (see :func:`image_to_input` and :func:`lt_core.pose2d.roi.letterbox_roi`).
2. The model: 2254 x 12 regressors and 2254 x 1 score logits.
3. ``TensorsToDetectionsCalculator`` (:func:`decode_detections`): ``num_coords: 12``,
   ``box_coord_offset: 0``, ``keypoint_coord_offset: 4``, ``num_keypoints: 4``,
   ``num_values_per_keypoint: 2``, ``reverse_output_order: true`` (box format XYWH, keypoints (x, y)),
   ``x/y/w/h_scale: 224``, ``sigmoid_score: true``, ``score_clipping_thresh: 100``,
   ``min_score_thresh: 0.5``; boxes with negative (or NaN) width / height are dropped.
4. ``NonMaxSuppressionCalculator`` (:func:`weighted_nms`): ``algorithm: WEIGHTED``,
   ``overlap_type: INTERSECTION_OVER_UNION``, ``min_suppression_threshold: 0.3``,
   ``max_num_detections`` unset (-1: all kept). The legacy ``PoseLandmarkCpu`` graph then keeps only
   the first detection; here every person is kept (several people in a view are normal). The Tasks
   ``PoseDetectorGraph`` has the same options except ``min_suppression_threshold``, whose Tasks
   default is 0.5.
5. ``DetectionLetterboxRemovalCalculator`` (:func:`remove_letterbox`): back to normalised image
   coordinates, x' = (x - left) / (1 - left - right).

What a detection is (``docs/solutions/pose.md``, "BlazePose Detector"): the box is the face's
bounding box (the detector is a BlazeFace-style face detector used as a person-detector proxy), and
two virtual keypoints describe the body as a circle: keypoint 0 the midpoint of the hips, keypoint 1
a point whose distance from keypoint 0 is the radius of the circle around the whole person and whose
direction gives the body's rotation. ``PoseDetectionToRoi`` uses only these two; keypoints 2 and 3
are not used anywhere in MediaPipe's pose graphs (the documentation does not name them).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from .anchors import POSE_DETECTOR_INPUT_SIZE
from .roi import detection_to_roi

# TensorsToDetectionsCalculatorOptions / NonMaxSuppressionCalculatorOptions of pose_detection_cpu.pbtxt.
DETECTOR_SCALE = float(POSE_DETECTOR_INPUT_SIZE)  # x_scale, y_scale, w_scale, h_scale
DETECTOR_NUM_KEYPOINTS = 4
DETECTOR_SCORE_CLIP = 100.0  # score_clipping_thresh
DETECTOR_MIN_SCORE = 0.5  # min_score_thresh
DETECTOR_NMS_THRESHOLD = 0.3  # min_suppression_threshold
# ImageToTensorCalculatorOptions.output_tensor_float_range of the two models.
DETECTOR_INPUT_RANGE = (-1.0, 1.0)  # pose_detection_cpu.pbtxt
LANDMARK_INPUT_RANGE = (0.0, 1.0)  # pose_landmark_by_roi_cpu.pbtxt

__all__ = [
    "DETECTOR_INPUT_RANGE",
    "DETECTOR_MIN_SCORE",
    "DETECTOR_NMS_THRESHOLD",
    "DETECTOR_NUM_KEYPOINTS",
    "DETECTOR_SCALE",
    "DETECTOR_SCORE_CLIP",
    "LANDMARK_INPUT_RANGE",
    "Detections",
    "box_iou",
    "decode_detections",
    "postprocess_detections",
    "image_to_input",
    "remove_letterbox",
    "weighted_nms",
]


@dataclass(frozen=True)
class Detections:
    """Person detections of one view, sorted by descending score.

    Attributes:
        boxes: (M, 4) as (xmin, ymin, xmax, ymax).
        keypoints: (M, K, 2) as (x, y).
        scores: (M,) in [0, 1].

    Coordinates are normalised ([0, 1] over the detector input or, after :func:`remove_letterbox`,
    over the image); multiply by the image's (W, H) for pixels.
    """

    boxes: Tensor
    keypoints: Tensor
    scores: Tensor

    def __len__(self) -> int:
        return int(self.scores.shape[0])


def image_to_input(
    images, value_range: tuple[float, float] = DETECTOR_INPUT_RANGE, channels_last: bool = False
):
    """uint8 images -> float32 model input, as ``ImageToTensorCalculator``'s float range does.

    value = pixel / 255 * (max - min) + min: [-1, 1] for the detector (``DETECTOR_INPUT_RANGE``),
    [0, 1] for the landmark model (``LANDMARK_INPUT_RANGE``). The models expect RGB.

    Args:
        images: (..., H, W, C) uint8 array or tensor (already letterboxed / cropped).
        channels_last: keep (..., H, W, C); by default return (..., C, H, W).

    Returns:
        float32 tensor.
    """
    t = torch.as_tensor(np.asarray(images) if not isinstance(images, Tensor) else images)
    lo, hi = value_range
    t = t.to(torch.float32) * ((hi - lo) / 255.0) + lo
    return t if channels_last else t.movedim(-1, -3)


def decode_detections(
    raw_boxes: Tensor,
    raw_scores: Tensor,
    anchors: Tensor,
    scale: float | tuple[float, float, float, float] = DETECTOR_SCALE,
    num_keypoints: int = DETECTOR_NUM_KEYPOINTS,
    score_clipping_thresh: float = DETECTOR_SCORE_CLIP,
):
    """Decode raw detector outputs, ``TensorsToDetectionsCalculator::DecodeBoxes`` in XYWH order.

    For anchor (ax, ay, aw, ah) and regressors r: cx = r0 / x_scale * aw + ax,
    cy = r1 / y_scale * ah + ay, w = r2 / w_scale * aw, h = r3 / h_scale * ah (no exponential),
    keypoint k = (r[4 + 2k] / x_scale * aw + ax, r[5 + 2k] / y_scale * ah + ay);
    score = sigmoid(clip(logit, -100, 100)).

    Args:
        raw_boxes: (B, N, 4 + 2K) regressors (N = 2254 for the pose detector).
        raw_scores: (B, N, 1) or (B, N) logits.
        anchors: (N, 4) from :func:`lt_core.pose2d.anchors.ssd_anchors`.
        scale: x_scale (or (x, y, w, h) scales).

    Returns:
        boxes (B, N, 4) as (xmin, ymin, xmax, ymax), keypoints (B, N, K, 2), scores (B, N), in
        normalised detector-input coordinates (nothing filtered: see :func:`weighted_nms`).
    """
    xs, ys, ws, hs = (scale,) * 4 if isinstance(scale, int | float) else scale
    anchors = anchors.to(raw_boxes)
    ax, ay, aw, ah = anchors.unbind(-1)
    cx = raw_boxes[..., 0] / xs * aw + ax
    cy = raw_boxes[..., 1] / ys * ah + ay
    w = raw_boxes[..., 2] / ws * aw
    h = raw_boxes[..., 3] / hs * ah
    boxes = torch.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], -1)
    kp = raw_boxes[..., 4 : 4 + 2 * num_keypoints].unflatten(-1, (num_keypoints, 2))
    kp = kp / kp.new_tensor([xs, ys]) * anchors[:, None, 2:] + anchors[:, None, :2]
    logits = raw_scores.squeeze(-1) if raw_scores.dim() == raw_boxes.dim() else raw_scores
    scores = torch.sigmoid(logits.clamp(-score_clipping_thresh, score_clipping_thresh))
    return boxes, kp, scores


def box_iou(box: Tensor, boxes: Tensor) -> Tensor:
    """IoU of (..., 4) ``box`` with (..., N, 4) ``boxes`` (xmin, ymin, xmax, ymax) -> (..., N).

    ``OverlapSimilarity`` with ``INTERSECTION_OVER_UNION``: intersection / (area1 + area2 -
    intersection), 0 where the boxes do not intersect or the union is empty.
    """
    box = box.unsqueeze(-2)
    iw = (torch.minimum(box[..., 2], boxes[..., 2]) - torch.maximum(box[..., 0], boxes[..., 0])).clamp(min=0)
    ih = (torch.minimum(box[..., 3], boxes[..., 3]) - torch.maximum(box[..., 1], boxes[..., 1])).clamp(min=0)
    inter = iw * ih
    area = (box[..., 2] - box[..., 0]) * (box[..., 3] - box[..., 1])
    areas = (boxes[..., 2] - boxes[..., 0]) * (boxes[..., 3] - boxes[..., 1])
    union = area + areas - inter
    iou = inter / union.clamp(min=torch.finfo(inter.dtype).tiny)
    return torch.where(union > 0, iou, torch.zeros_like(inter))


def weighted_nms(
    boxes: Tensor,
    keypoints: Tensor,
    scores: Tensor,
    min_suppression_threshold: float = DETECTOR_NMS_THRESHOLD,
    min_score_thresh: float | None = DETECTOR_MIN_SCORE,
    max_num_detections: int = -1,
) -> Detections:
    """MediaPipe's ``WEIGHTED`` non-maximum suppression of one view's detections.

    First the ``TensorsToDetectionsCalculator`` filter: scores below ``min_score_thresh`` (None: no
    filter) and boxes with negative or NaN width / height are dropped. Then, in descending score
    order (a stable sort; MediaPipe's std::sort leaves ties unordered): the best remaining detection
    and every remaining one whose IoU with it is > ``min_suppression_threshold`` (itself included)
    form a cluster; the output is the best detection with its box corners and keypoints replaced by
    the cluster's score-weighted means, and its own (the highest) score kept. The cluster is removed
    and the loop repeats. As in MediaPipe, the loop also stops if a detection fails to cluster with
    itself (a zero-area box: IoU 0), after outputting it unaveraged.

    Args:
        boxes: (N, 4) (xmin, ymin, xmax, ymax); keypoints: (N, K, 2); scores: (N,).
        max_num_detections: -1 keeps all (the pose graph's setting); a positive value stops after
            that many (MediaPipe's weighted loop receives the option but does not apply it).

    Returns:
        :class:`Detections` sorted by descending score.
    """
    w, h = boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]
    keep = (w >= 0) & (h >= 0)  # NaN compares false: dropped too
    if min_score_thresh is not None:
        keep &= scores >= min_score_thresh
    boxes, keypoints, scores = boxes[keep], keypoints[keep], scores[keep]
    order = torch.sort(scores, descending=True, stable=True).indices
    boxes, keypoints, scores = boxes[order], keypoints[order], scores[order]

    out_boxes, out_kps, out_scores = [], [], []
    remaining = torch.ones_like(scores, dtype=torch.bool)
    limit = len(scores) if max_num_detections < 0 else max_num_detections
    # One iteration per output person (few), each vectorised over all candidates.
    while bool(remaining.any()) and len(out_scores) < limit:
        top = int(torch.nonzero(remaining)[0])
        iou = box_iou(boxes[top], boxes)
        cluster = remaining & (iou > min_suppression_threshold)
        out_scores.append(scores[top])
        if not bool(cluster.any()):
            # MediaPipe outputs it as it is and stops ("the size of indexed scores doesn't change
            # after an iteration").
            out_boxes.append(boxes[top])
            out_kps.append(keypoints[top])
            break
        weights = scores * cluster
        total = weights.sum()
        out_boxes.append((boxes * weights[:, None]).sum(0) / total)
        out_kps.append((keypoints * weights[:, None, None]).sum(0) / total)
        remaining &= ~cluster
    if not out_scores:
        return Detections(boxes[:0], keypoints[:0], scores[:0])
    return Detections(torch.stack(out_boxes), torch.stack(out_kps), torch.stack(out_scores))


def remove_letterbox(detections: Detections, padding) -> Detections:
    """``DetectionLetterboxRemovalCalculator``: detector-input -> image normalised coordinates.

    Args:
        detections: in normalised detector-input coordinates.
        padding: (left, top, right, bottom) from :func:`lt_core.pose2d.roi.letterbox_roi`.

    Returns:
        The detections in normalised image coordinates (times (W, H) for pixels).
    """
    left, top, right, bottom = (float(p) for p in padding)
    offset = detections.boxes.new_tensor([left, top])
    span = detections.boxes.new_tensor([1 - left - right, 1 - top - bottom])
    boxes = ((detections.boxes.unflatten(-1, (2, 2)) - offset) / span).flatten(-2)
    keypoints = (detections.keypoints - offset) / span
    return Detections(boxes, keypoints, detections.scores)


def postprocess_detections(
    raw_boxes: Tensor,
    raw_scores: Tensor,
    anchors: Tensor,
    padding=None,
    min_score_thresh: float = DETECTOR_MIN_SCORE,
    min_suppression_threshold: float = DETECTOR_NMS_THRESHOLD,
) -> list[Detections]:
    """Decode, filter, weighted-NMS and (optionally) un-letterbox a batch of views.

    Args:
        raw_boxes: (B, N, 12); raw_scores: (B, N, 1) or (B, N); anchors: (N, 4).
        padding: None (stay in detector-input coordinates), one (left, top, right, bottom) for all
            views, or a (B, 4) sequence, one per view.

    Returns:
        B :class:`Detections`, each with all its persons, sorted by score.
    """
    boxes, keypoints, scores = decode_detections(raw_boxes, raw_scores, anchors)
    out = []
    for b in range(boxes.shape[0]):
        det = weighted_nms(boxes[b], keypoints[b], scores[b], min_suppression_threshold, min_score_thresh)
        if padding is not None:
            pad = torch.as_tensor(padding, dtype=torch.float64)
            det = remove_letterbox(det, pad[b] if pad.dim() == 2 else pad)
        out.append(det)
    return out


def detections_to_rois(detections: Detections, image_hw: tuple[int, int]) -> Tensor:
    """Person ROIs (M, 5) in image pixels from detections in normalised image coordinates.

    The keypoints are scaled by the image's (W, H), as ``AlignmentPointsRectsCalculator`` does with
    ``IMAGE_SIZE``, then :func:`lt_core.pose2d.roi.detection_to_roi` (keypoints 0 and 1, x 1.25).
    """
    h, w = image_hw
    return detection_to_roi(detections.keypoints * detections.keypoints.new_tensor([w, h]))
