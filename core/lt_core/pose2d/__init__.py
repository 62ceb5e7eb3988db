"""BlazePose pre- and post-processing as MediaPipe defines it, in small batched torch functions.

The models themselves (the TFLite person detector and landmark model converted to PyTorch) live
elsewhere; this package turns images into their inputs and their raw outputs into people:

1. :func:`letterbox_roi` + :func:`crop_rois` (border "zero") + :func:`image_to_input` ([-1, 1]):
   the 224 x 224 detector input.
2. :func:`ssd_anchors`, :func:`postprocess_detections` (:func:`decode_detections`,
   :func:`weighted_nms`, :func:`remove_letterbox`): every person in the view, sorted by score.
3. :func:`detection_to_roi` (or :func:`landmarks_to_roi` from the previous frame), :func:`crop_rois`
   (border "replicate") + :func:`image_to_input` ([0, 1]): the 256 x 256 landmark input per person.
4. :func:`decode_landmarks`, :func:`refine_landmarks_from_heatmap`, :func:`project_landmarks`: the 39
   landmarks in image pixels; :func:`blazepose_to_h36m`: the 17 Human3.6M joints.

Modules: :mod:`.anchors`, :mod:`.detection`, :mod:`.roi`, :mod:`.landmarks`, :mod:`.joints`. Each
constant names the MediaPipe calculator option it comes from.
"""

from lt_core.pose2d.anchors import POSE_DETECTOR_NUM_ANCHORS, anchor_layer_counts, ssd_anchors
from lt_core.pose2d.detection import (
    DETECTOR_INPUT_RANGE,
    DETECTOR_MIN_SCORE,
    DETECTOR_NMS_THRESHOLD,
    LANDMARK_INPUT_RANGE,
    Detections,
    box_iou,
    decode_detections,
    detections_to_rois,
    image_to_input,
    postprocess_detections,
    remove_letterbox,
    weighted_nms,
)
from lt_core.pose2d.evidence import CROP_TO_HEATMAP, joint_evidence
from lt_core.pose2d.joints import (
    BLAZEPOSE_LANDMARK_NAMES,
    BLAZEPOSE_MIRROR,
    BLAZEPOSE_TO_H36M,
    blazepose_to_h36m,
)
from lt_core.pose2d.landmarks import (
    NUM_BODY_LANDMARKS,
    NUM_LANDMARKS,
    POSE_PRESENCE_THRESHOLD,
    decode_landmarks,
    project_landmarks,
    refine_landmarks_from_heatmap,
)
from lt_core.pose2d.roi import (
    DETECTOR_INPUT_SIZE,
    LANDMARK_INPUT_SIZE,
    alignment_rect,
    crop_rois,
    detection_to_roi,
    image_roi,
    landmarks_to_roi,
    letterbox_padding,
    letterbox_roi,
    normalize_radians,
    pad_roi,
    roi_affine,
    transform_points,
    transform_rect,
)

__all__ = [
    "CROP_TO_HEATMAP",
    "joint_evidence",
    "BLAZEPOSE_LANDMARK_NAMES",
    "BLAZEPOSE_MIRROR",
    "BLAZEPOSE_TO_H36M",
    "DETECTOR_INPUT_RANGE",
    "DETECTOR_INPUT_SIZE",
    "DETECTOR_MIN_SCORE",
    "DETECTOR_NMS_THRESHOLD",
    "LANDMARK_INPUT_RANGE",
    "LANDMARK_INPUT_SIZE",
    "NUM_BODY_LANDMARKS",
    "NUM_LANDMARKS",
    "POSE_DETECTOR_NUM_ANCHORS",
    "POSE_PRESENCE_THRESHOLD",
    "Detections",
    "alignment_rect",
    "anchor_layer_counts",
    "blazepose_to_h36m",
    "box_iou",
    "crop_rois",
    "decode_detections",
    "decode_landmarks",
    "detection_to_roi",
    "detections_to_rois",
    "image_roi",
    "image_to_input",
    "landmarks_to_roi",
    "letterbox_padding",
    "letterbox_roi",
    "normalize_radians",
    "pad_roi",
    "postprocess_detections",
    "project_landmarks",
    "refine_landmarks_from_heatmap",
    "remove_letterbox",
    "roi_affine",
    "ssd_anchors",
    "transform_points",
    "transform_rect",
    "weighted_nms",
]
