"""Inference pipeline: synchronised images + cameras -> every person's 3D skeleton (see pipeline.py)."""

from .pipeline import PipelineConfig, PosePipeline
from .plausibility import REJECTION_REASONS, PlausibilityLimits, check_plausibility
from .preprocess import (
    box_around_points,
    boxes_from_3d,
    crop_view,
    full_image_box,
    normalize_patches,
    square_box,
)
from .result import PersonPose, PoseResult
from .status import ViewStatus
from .tracking import PersonTracker, TrackerConfig

__all__ = [
    "PersonPose",
    "PersonTracker",
    "PipelineConfig",
    "TrackerConfig",
    "PoseResult",
    "PosePipeline",
    "PlausibilityLimits",
    "REJECTION_REASONS",
    "check_plausibility",
    "box_around_points",
    "boxes_from_3d",
    "crop_view",
    "full_image_box",
    "normalize_patches",
    "square_box",
    "ViewStatus",
]
