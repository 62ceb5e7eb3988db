"""The paper's networks, their presets and checkpoint I/O.

Typical use::

    from lt_core.models import build_model, load_weights
    model = load_weights(build_model("paper_h36m_alg"), "weights.pth").eval()
    out = model(images, proj_matrices)        # images (B, V, 3, H, W), proj (B, V, 3, 4)
    out.keypoints_3d                          # (B, J, 3), unit of proj (mm for paper presets)

Every net takes the same keyword-only extras (``pelvis``, ``view_mask``, ``cube_rotation``,
``generator``, ``prior``) and ignores those it has no use for; ``METHOD_SPECS`` holds what
differs by method, ``NET_SPECS`` the network (class and builder) of each backbone and method.
"""

from .blazepose import (
    BLAZEPOSE_FILES,
    DETECTOR_OUTPUTS,
    LANDMARK_OUTPUTS,
    blazepose_weights_path,
    load_pose_detector,
    load_pose_landmarker,
)
from .heads import ConfidenceHead, normalize_view_confidences
from .heatmap_volumetric import HeatmapVolumetricNet, load_heatmap_volumetric
from .inference import fuse_batch_norms
from .presets import (
    METHOD_SPECS,
    METHODS,
    NET_SPECS,
    PRESETS,
    MethodSpec,
    ModelConfig,
    NetSpec,
    build_model,
    get_config,
    list_presets,
    method_spec,
    net_spec,
    preset_family,
    resolve_preset,
)
from .resnet import BackboneOutput, PoseResNet
from .tflite import (
    TFLiteError,
    TFLiteModule,
    UnsupportedTFLiteError,
    build_tflite_module,
    load_tflite,
    read_tflite,
)
from .triangulation_nets import (
    AlgebraicTriangulationNet,
    RansacTriangulationNet,
    TriangulationOutput,
    VolumetricTriangulationNet,
)
from .v2v import V2VNet
from .weights import (
    WEIGHTS_RANDOM,
    WEIGHTS_SHIPPED,
    WeightsMismatchError,
    load_weights,
    read_checkpoint,
    resolve_weights,
    save_weights,
)

__all__ = [
    "BLAZEPOSE_FILES",
    "HeatmapVolumetricNet",
    "load_heatmap_volumetric",
    "DETECTOR_OUTPUTS",
    "LANDMARK_OUTPUTS",
    "TFLiteError",
    "TFLiteModule",
    "UnsupportedTFLiteError",
    "blazepose_weights_path",
    "build_tflite_module",
    "load_pose_detector",
    "load_pose_landmarker",
    "load_tflite",
    "read_tflite",
    "AlgebraicTriangulationNet",
    "BackboneOutput",
    "ConfidenceHead",
    "METHODS",
    "METHOD_SPECS",
    "MethodSpec",
    "NET_SPECS",
    "NetSpec",
    "ModelConfig",
    "PRESETS",
    "PoseResNet",
    "RansacTriangulationNet",
    "TriangulationOutput",
    "V2VNet",
    "VolumetricTriangulationNet",
    "WEIGHTS_RANDOM",
    "WEIGHTS_SHIPPED",
    "WeightsMismatchError",
    "build_model",
    "fuse_batch_norms",
    "get_config",
    "list_presets",
    "load_weights",
    "method_spec",
    "net_spec",
    "normalize_view_confidences",
    "preset_family",
    "resolve_preset",
    "read_checkpoint",
    "resolve_weights",
    "save_weights",
]
