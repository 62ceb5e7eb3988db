"""Inference pipeline: synchronised images + cameras -> 3D skeleton (see pipeline.py)."""

from .pipeline import PipelineConfig, PosePipeline, PoseResult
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
    "box_around_points",
    "boxes_from_3d",
    "crop_view",
    "full_image_box",
    "normalize_patches",
    "square_box",
    "ViewStatus",
]
