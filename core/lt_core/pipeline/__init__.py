"""Inference pipeline: synchronised images + cameras -> 3D skeleton (see pipeline.py)."""

from .pipeline import PipelineConfig, PosePipeline, PoseResult
from .plausibility import REJECTION_REASONS, PlausibilityLimits, check_plausibility
from .preprocess import (
    box_around_points,
    boxes_from_3d,
    crop_view,
    full_image_box,
    normalize_patches,
    square_box,
)
from .status import ViewStatus

__all__ = [
    "PipelineConfig",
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
