"""Motion data for the project: BVH motion capture files and the vendored CMU captures.

``bvh`` reads BVH files and computes global joint positions (forward kinematics); ``mocap`` turns
the CMU captures into grounded 17-joint Human3.6M motions in the z-up world, split into a training
and a held-out test capture. Both need numpy only.

``h36m_format`` writes and reads Human3.6M as prepared for the published implementation (labels
file, image layout; numpy only). The torch datasets are imported on first use of their names:
``human36m`` (``Human36MMultiView``), ``panoptic`` (``PanopticMultiView``), ``multiview`` (the
sample dict, ``collate_multiview``) and ``augment`` (training augmentation).

Real footage: ``pose2sim`` (the vendored Pose2Sim demo trials, ``demo_trial``; OpenPose BODY_25B
JSON readers and the BODY_25B -> Human3.6M mapping), ``video`` (``VideoReader``) and ``markers``
(TRC and npz reference 3D tracks); also loaded on first use.
"""

import importlib

from .bvh import BvhError, BvhFileNotFoundError, BvhMotion, forward_kinematics, load_bvh
from .h36m_format import (
    CAMERA_DTYPE,
    DAMAGED_ACTIONS,
    H36M_ACTION_NAMES,
    LABELS_FILENAME,
    TABLE_DTYPE,
    LabelsFileError,
    LabelsFileNotFoundError,
    build_labels,
    image_path,
    load_labels,
    save_labels,
    table_dtype,
)
from .mocap import (
    BVH_TO_WORLD,
    CMU_TO_H36M,
    CMU_UNIT_M,
    MOTIONS,
    MotionClip,
    cmu_to_h36m,
    load_cmu_motion,
    motion_split,
    place_motion,
)

# name -> submodule, for the names that need torch (loaded by ``__getattr__`` on first use).
_LAZY = {
    "Human36MMultiView": "human36m",
    "H36M_TRAIN_SUBJECTS": "human36m",
    "H36M_TEST_SUBJECTS": "human36m",
    "PanopticMultiView": "panoptic",
    "PanopticFormatError": "panoptic",
    "PANOPTIC_TO_COCO17": "panoptic",
    "COCO17_JOINT_NAMES": "panoptic",
    "load_panoptic_calibration": "panoptic",
    "InputSpec": "multiview",
    "MissingImageError": "multiview",
    "collate_multiview": "multiview",
    "Augmentation": "augment",
    "jitter_box": "augment",
    "random_cube_rotation": "augment",
    "random_view_subset": "augment",
    "whole_frame_box": "augment",
    "DemoTrial": "pose2sim",
    "demo_trial": "pose2sim",
    "BODY_25B_NAMES": "pose2sim",
    "BODY_25B_TO_H36M": "pose2sim",
    "OpenPoseFormatError": "pose2sim",
    "load_openpose_json": "pose2sim",
    "load_openpose_folder": "pose2sim",
    "openpose_to_h36m": "pose2sim",
    "VideoReader": "video",
    "VideoFileError": "video",
    "video_info": "video",
    "MarkerFileError": "markers",
    "MarkerTrack": "markers",
    "POSE2SIM_TO_H36M": "markers",
    "load_trc": "markers",
    "save_trc": "markers",
    "to_h36m": "markers",
    "load_reference_npz": "markers",
    "save_reference_npz": "markers",
}


def __getattr__(name):
    if name in _LAZY:
        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    *_LAZY,
    "CAMERA_DTYPE",
    "DAMAGED_ACTIONS",
    "H36M_ACTION_NAMES",
    "LABELS_FILENAME",
    "TABLE_DTYPE",
    "LabelsFileError",
    "LabelsFileNotFoundError",
    "build_labels",
    "image_path",
    "load_labels",
    "save_labels",
    "table_dtype",
    "BVH_TO_WORLD",
    "CMU_TO_H36M",
    "CMU_UNIT_M",
    "MOTIONS",
    "BvhError",
    "BvhFileNotFoundError",
    "BvhMotion",
    "MotionClip",
    "cmu_to_h36m",
    "forward_kinematics",
    "load_bvh",
    "load_cmu_motion",
    "motion_split",
    "place_motion",
]
