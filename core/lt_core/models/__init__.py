"""The paper's networks, their presets and checkpoint I/O.

Typical use::

    from lt_core.models import build_model, load_weights
    model = load_weights(build_model("paper_h36m_alg"), "weights.pth").eval()
    out = model(images, proj_matrices)        # images (B, V, 3, H, W), proj (B, V, 3, 4)
    out.keypoints_3d                          # (B, 17, 3), unit of proj (mm for paper presets)
"""

from .heads import ConfidenceHead, normalize_view_confidences
from .inference import fuse_batch_norms
from .presets import PRESETS, ModelConfig, build_model, get_config, list_presets
from .resnet import BackboneOutput, PoseResNet
from .triangulation_nets import (
    AlgebraicTriangulationNet,
    RansacTriangulationNet,
    TriangulationOutput,
    VolumetricTriangulationNet,
)
from .v2v import V2VNet
from .weights import WeightsMismatchError, load_weights, read_checkpoint, save_weights

__all__ = [
    "AlgebraicTriangulationNet",
    "BackboneOutput",
    "ConfidenceHead",
    "ModelConfig",
    "PRESETS",
    "PoseResNet",
    "RansacTriangulationNet",
    "TriangulationOutput",
    "V2VNet",
    "VolumetricTriangulationNet",
    "WeightsMismatchError",
    "build_model",
    "fuse_batch_norms",
    "get_config",
    "list_presets",
    "load_weights",
    "normalize_view_confidences",
    "read_checkpoint",
    "save_weights",
]
