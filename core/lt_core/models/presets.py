"""Named model configurations and ``build_model``.

``paper_h36m_*`` reproduce the published architecture and conventions exactly (ResNet-152 at
384x384, 64^3 cube of 2500 mm, millimetres, the published pixel conventions), so that the released
checkpoints load with ``strict=True`` and give their numbers. ``live_*`` are small CPU presets for
the ROS node (geometrically exact conventions, to be trained with this project); ``tiny_*`` are for
tests and smoke runs. Measured speeds: ``python -m lt_core.benchmarks.models``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from torch import nn

from ..skeleton import NUM_JOINTS, PELVIS
from .blazepose_nets import BlazePoseAlgebraicNet, BlazePoseRansacNet, BlazePoseVolumetricNet
from .heatmap_volumetric import load_heatmap_volumetric
from .resnet import RESNET_LAYOUTS, PoseResNet
from .triangulation_nets import AlgebraicTriangulationNet, RansacTriangulationNet, VolumetricTriangulationNet
from .v2v import PAPER_V2V_CHANNELS, V2VNet

__all__ = [
    "ModelConfig",
    "PRESETS",
    "get_config",
    "build_model",
    "list_presets",
    "preset_family",
    "resolve_preset",
    "METHODS",
    "METHOD_SPECS",
    "MethodSpec",
    "method_spec",
    "AGGREGATIONS",
]

# Every preset name is ``<family>_<suffix>`` with one of these suffixes.
_PRESET_SUFFIXES = ("alg_noconf", "alg", "ransac", "vol_softmax", "vol_sum", "vol_conf")
AGGREGATIONS = ("sum", "max", "softmax", "conf")
PIXEL_CONVENTIONS = ("exact", "published")
# 2D stages: "resnet", the paper's "simple baselines" backbone (trained by lt-train); "blazepose",
# BlazePose GHUM on real images (weights from the mediapipe wheel, see models.blazepose_nets).
BACKBONES = ("resnet", "blazepose")
CHANNEL_ORDERS = ("RGB", "BGR")

IMAGENET_MEAN_RGB = (0.485, 0.456, 0.406)
IMAGENET_STD_RGB = (0.229, 0.224, 0.225)


@dataclass(frozen=True)
class ModelConfig:
    """Everything needed to build a model and to feed it (input normalisation, units).

    Input normalisation, for an image whose channels are in ``input_channel_order``::

        x[c] = (image[c] / input_max_value - input_mean[c]) / input_std[c]    for c = 0, 1, 2

    i.e. ``input_mean``/``input_std`` apply position by position to the channels as stored. The
    paper presets record the published quirk: images read as BGR and normalised with the ImageNet
    mean/std given in RGB order, without swapping channels (so B gets the R statistics). Their
    checkpoints were trained that way, so the pipeline must reproduce it for them.
    """

    name: str = "custom"
    method: str = "algebraic"
    backbone: str = "resnet"  # one of BACKBONES
    # 2D backbone
    backbone_depth: int = 152
    backbone_width: int = 64  # stem / first-stage channels (64: the standard ResNet)
    num_deconv: int = 3
    deconv_channels: int = 256
    num_joints: int = NUM_JOINTS
    image_size: tuple[int, int] = (384, 384)  # (H, W) of the network input (the crops)
    use_confidences: bool = True  # algebraic confidence head (alg_confidences)
    confidence_conv_channels: tuple[int, int] = (512, 256)
    confidence_fc_channels: tuple[int, int] = (512, 256)
    inverse_temperature: float = 100.0  # 2D soft-argmax multiplier
    pixel_convention: str = "published"  # heatmap<->image pixels, camera rescaling, volume sampling
    # volumetric
    volume_aggregation: str = "softmax"
    volume_size: int = 64  # voxels per side
    cube_side: float = 2500.0  # in `unit`
    volume_features: int = 32  # K, channels unprojected into the cube
    v2v_front_channels: int = 16
    v2v_channels: tuple[int, ...] = PAPER_V2V_CHANNELS
    v2v_front_kernel: int = 7
    volume_inverse_temperature: float = 1.0  # 3D soft-argmax multiplier
    vertical_axis: int = 2  # world axis of the cube's random training rotation (z-up Human3.6M)
    pelvis_index: int = PELVIS
    # BlazePose backbone: a view's joint below this 2D confidence takes no part in that joint;
    # views read mirrored (left for right) repaired by the others (geometry.fix_left_right_swaps)
    min_view_confidence: float = 0.2
    fix_left_right_swaps: bool = True
    # BlazePose volumetric: each joint read again in a fine cube of its own around the V2V's answer
    # (side in `unit`, 0: none; voxels per axis; the 2D joints' error in crop pixels)
    fine_cube_side: float = 400.0
    fine_cube_voxels: int = 12
    fine_sigma_px: float = 4.0
    # RANSAC baseline (image pixels)
    ransac_inlier_threshold_px: float = 15.0
    ransac_huber_delta_px: float = 5.0
    ransac_refine_iterations: int = 10
    # input and units
    input_channel_order: str = "BGR"
    input_mean: tuple[float, float, float] = IMAGENET_MEAN_RGB
    input_std: tuple[float, float, float] = IMAGENET_STD_RGB
    input_max_value: float = 255.0
    unit: str = "mm"

    def __post_init__(self):
        # Accept lists (YAML, JSON, CLI overrides) but store tuples so configs stay hashable.
        for f in (
            "image_size",
            "confidence_conv_channels",
            "confidence_fc_channels",
            "v2v_channels",
            "input_mean",
            "input_std",
        ):
            object.__setattr__(self, f, tuple(getattr(self, f)))
        self._validate()

    def _validate(self) -> None:
        def bad(field_name: str, why: str):
            raise ValueError(
                f"ModelConfig {self.name!r}: {field_name} {why}, got {getattr(self, field_name)!r}"
            )

        if self.method not in METHODS:
            bad("method", f"must be one of {METHODS}")
        if self.backbone not in BACKBONES:
            bad("backbone", f"must be one of {BACKBONES}")
        if self.backbone == "blazepose":
            if tuple(self.image_size) != (256, 256):
                bad("image_size", "of the blazepose backbone must be (256, 256), its crop size")
        if not 0.0 <= self.min_view_confidence < 1.0:
            bad("min_view_confidence", "must be in [0, 1)")
        if self.fine_cube_side < 0:
            bad("fine_cube_side", "must be >= 0 (0: no fine stage)")
        if self.fine_cube_voxels < 2:
            bad("fine_cube_voxels", "must be >= 2")
        if not self.fine_sigma_px > 0:
            bad("fine_sigma_px", "must be > 0")
        if self.backbone_depth not in RESNET_LAYOUTS:
            bad("backbone_depth", f"must be one of {sorted(RESNET_LAYOUTS)}")
        if not 0 <= self.num_deconv <= 5:
            bad("num_deconv", "must be in 0..5")
        if (
            isinstance(self.backbone_width, bool)
            or int(self.backbone_width) != self.backbone_width
            or self.backbone_width < 1
        ):
            bad("backbone_width", "must be a positive integer")
        if self.deconv_channels < 1 or self.num_joints < 1:
            bad("deconv_channels" if self.deconv_channels < 1 else "num_joints", "must be positive")
        if len(self.image_size) != 2 or any(int(s) != s or s <= 0 or s % 32 for s in self.image_size):
            bad("image_size", "must be (H, W), positive multiples of 32 (the trunk's stride)")
        if len(self.confidence_conv_channels) != 2 or len(self.confidence_fc_channels) != 2:
            bad("confidence_conv_channels", "and confidence_fc_channels must have two widths each")
        if self.inverse_temperature <= 0 or self.volume_inverse_temperature <= 0:
            bad("inverse_temperature", "and volume_inverse_temperature must be positive")
        if self.pixel_convention not in PIXEL_CONVENTIONS:
            bad("pixel_convention", f"must be one of {PIXEL_CONVENTIONS}")
        if self.volume_aggregation not in AGGREGATIONS:
            bad("volume_aggregation", f"must be one of {AGGREGATIONS}")
        if len(self.v2v_channels) < 2 or min(self.v2v_channels) < 1:
            bad("v2v_channels", "needs at least two positive widths")
        levels = len(self.v2v_channels) - 1
        if self.volume_size < 2 or self.volume_size % (2**levels):
            bad("volume_size", f"must be divisible by 2**{levels} (the V2V levels)")
        if self.v2v_front_kernel < 1 or self.v2v_front_kernel % 2 == 0:
            bad("v2v_front_kernel", "must be a positive odd number")
        if self.cube_side <= 0 or self.volume_features < 1 or self.v2v_front_channels < 1:
            bad("cube_side", "volume_features and v2v_front_channels must be positive")
        if self.vertical_axis not in (0, 1, 2):
            bad("vertical_axis", "must be 0, 1 or 2")
        if not 0 <= self.pelvis_index < self.num_joints:
            bad("pelvis_index", f"must index one of the {self.num_joints} joints")
        if self.input_channel_order not in CHANNEL_ORDERS:
            bad("input_channel_order", f"must be one of {CHANNEL_ORDERS}")
        if len(self.input_mean) != 3 or len(self.input_std) != 3 or min(self.input_std) <= 0:
            bad("input_std", "and input_mean must have 3 values (std > 0)")
        if self.input_max_value <= 0:
            bad("input_max_value", "must be positive")

    @property
    def bf16_accurate(self) -> bool:
        """bf16 autocast keeps this model's outputs close to fp32 (so precision "auto" may pick it).
        Not BlazePose's: its landmarks move by up to 7 % of the crop (README, Real-image 2D stage)."""
        return self.backbone != "blazepose"

    @property
    def builtin_weights(self) -> bool:
        """The net is built with trained weights (BlazePose's): no weights file is needed."""
        return self.backbone == "blazepose"

    @property
    def output_stride(self) -> int:
        """Input pixels per heatmap pixel."""
        return 2 ** (5 - self.num_deconv)

    @property
    def heatmap_size(self) -> tuple[int, int]:
        """(h, w) of the heatmaps and of the unprojected feature maps."""
        return (self.image_size[0] // self.output_stride, self.image_size[1] // self.output_stride)

    @property
    def voxel_size(self) -> float:
        """Distance between neighbouring voxel centres, in ``unit``."""
        return self.cube_side / (self.volume_size - 1)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> ModelConfig:
        _check_fields(values)
        return cls(**values)


def _check_fields(values: Mapping[str, Any]) -> None:
    names = {f.name for f in dataclasses.fields(ModelConfig)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ValueError(f"unknown ModelConfig field(s) {unknown}; valid fields: {sorted(names)}")


def _backbone(config: ModelConfig) -> PoseResNet:
    return PoseResNet(
        depth=config.backbone_depth,
        num_joints=config.num_joints,
        num_deconv=config.num_deconv,
        deconv_channels=config.deconv_channels,
        alg_confidence_outputs=config.num_joints if config.use_confidences else 0,
        vol_confidence_outputs=(
            config.volume_features
            if net_spec(config).uses_cube and config.volume_aggregation == "conf"
            else 0
        ),
        confidence_conv_channels=config.confidence_conv_channels,
        confidence_fc_channels=config.confidence_fc_channels,
        width=config.backbone_width,
    )


def _build_blazepose_algebraic(config: ModelConfig) -> nn.Module:
    return BlazePoseAlgebraicNet(
        min_confidence=config.min_view_confidence,
        fix_swaps=config.fix_left_right_swaps,
        use_confidences=config.use_confidences,
    )


def _build_blazepose_ransac(config: ModelConfig) -> nn.Module:
    return BlazePoseRansacNet(
        min_confidence=config.min_view_confidence,
        inlier_threshold_px=config.ransac_inlier_threshold_px,
        huber_delta_px=config.ransac_huber_delta_px,
        refine_iterations=config.ransac_refine_iterations,
        fix_swaps=config.fix_left_right_swaps,
    )


def _build_blazepose_volumetric(config: ModelConfig) -> nn.Module:
    # The V2V of the evidence maps ships trained (its file records its own architecture).
    return BlazePoseVolumetricNet(
        load_heatmap_volumetric(aggregation=config.volume_aggregation),
        min_confidence=config.min_view_confidence,
        fix_swaps=config.fix_left_right_swaps,
        fine_cube_side=config.fine_cube_side,
        fine_cube_voxels=config.fine_cube_voxels,
        fine_sigma_px=config.fine_sigma_px,
    )


def _build_algebraic(config: ModelConfig) -> nn.Module:
    return AlgebraicTriangulationNet(
        _backbone(config),
        inverse_temperature=config.inverse_temperature,
        pixel_convention=config.pixel_convention,
    )


def _build_ransac(config: ModelConfig) -> nn.Module:
    return RansacTriangulationNet(
        _backbone(config),
        inverse_temperature=config.inverse_temperature,
        pixel_convention=config.pixel_convention,
        inlier_threshold_px=config.ransac_inlier_threshold_px,
        huber_delta_px=config.ransac_huber_delta_px,
        refine_iterations=config.ransac_refine_iterations,
    )


def _build_volumetric(config: ModelConfig) -> nn.Module:
    volume_net = V2VNet(
        in_channels=config.volume_features,
        out_channels=config.num_joints,
        front_channels=config.v2v_front_channels,
        channels=config.v2v_channels,
        front_kernel=config.v2v_front_kernel,
    )
    return VolumetricTriangulationNet(
        _backbone(config),
        volume_net,
        volume_features=config.volume_features,
        volume_aggregation=config.volume_aggregation,
        volume_size=config.volume_size,
        cube_side=config.cube_side,
        vertical_axis=config.vertical_axis,
        pelvis_index=config.pelvis_index,
        inverse_temperature=config.inverse_temperature,
        volume_inverse_temperature=config.volume_inverse_temperature,
        pixel_convention=config.pixel_convention,
    )


@dataclass(frozen=True)
class MethodSpec:
    """What differs between the triangulation methods whatever the backbone, in one place.

    Callers read a method's spec (or the net's own ``uses_cube``) instead of comparing method
    names, so adding a method means adding one entry here and its nets to :data:`NET_SPECS`.

    Attributes:
        training_loss: key of the 3D training loss in
            ``lt_core.training.trainer.TRIANGULATION_LOSSES`` ("soft_mse": the algebraic soft MSE;
            "l1_volume_ce": L1 + beta x cross-entropy of the volume at the true joints); None when
            the method has nothing to train (the RANSAC baseline).
        preset_suffix: the preset chosen within a family (``live``, ``tiny``, ``paper_h36m``).
    """

    training_loss: str | None
    preset_suffix: str


METHOD_SPECS: dict[str, MethodSpec] = {
    "algebraic": MethodSpec("soft_mse", "alg"),
    "volumetric": MethodSpec("l1_volume_ce", "vol_softmax"),
    "ransac": MethodSpec(None, "ransac"),
}
METHODS = tuple(METHOD_SPECS)
METHOD_SUFFIX = {method: spec.preset_suffix for method, spec in METHOD_SPECS.items()}


@dataclass(frozen=True)
class NetSpec:
    """The network of a (backbone, method): its class (all share one ``forward`` signature, see
    ``triangulation_nets``) and its builder (``ModelConfig -> net``, randomly initialised but for
    what ships trained with BlazePose)."""

    net_class: type[nn.Module]
    build: Callable[[ModelConfig], nn.Module]

    @property
    def uses_cube(self) -> bool:
        """The net centres a cube on a pelvis (and takes ``cube_rotation`` augmentation)."""
        return self.net_class.uses_cube


NET_SPECS: dict[tuple[str, str], NetSpec] = {
    ("resnet", "algebraic"): NetSpec(AlgebraicTriangulationNet, _build_algebraic),
    ("resnet", "volumetric"): NetSpec(VolumetricTriangulationNet, _build_volumetric),
    ("resnet", "ransac"): NetSpec(RansacTriangulationNet, _build_ransac),
    ("blazepose", "algebraic"): NetSpec(BlazePoseAlgebraicNet, _build_blazepose_algebraic),
    ("blazepose", "volumetric"): NetSpec(BlazePoseVolumetricNet, _build_blazepose_volumetric),
    ("blazepose", "ransac"): NetSpec(BlazePoseRansacNet, _build_blazepose_ransac),
}


def net_spec(config: ModelConfig) -> NetSpec:
    """The :class:`NetSpec` of a config's backbone and method."""
    method_spec(config.method)  # a clear error for an unknown method
    return NET_SPECS[(config.backbone, config.method)]


def method_spec(method: str) -> MethodSpec:
    """The :class:`MethodSpec` of ``method`` (ValueError for an unknown one)."""
    if method not in METHOD_SPECS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    return METHOD_SPECS[method]


_PAPER = ModelConfig(name="paper", pixel_convention="published")

# Live (CPU) presets: a half-width ResNet-18 trunk (32-64-128-256 channels: a quarter of the
# compute and parameters), 3 deconvs of 128 channels, narrow confidence heads, exact conventions
# and plain RGB ImageNet normalisation (we train these ourselves, from scratch). 128x128 crops
# (32x32 heatmaps) for every method. Chosen for 2 CPU cores: 4 views in a few tens of ms, a
# training step 4x cheaper than the full-width trunk, and three shipped models in < 30 MB (fp16).
_LIVE = dataclasses.replace(
    _PAPER,
    name="live",
    backbone_depth=18,
    backbone_width=32,
    deconv_channels=128,
    image_size=(128, 128),
    confidence_conv_channels=(256, 128),
    confidence_fc_channels=(256, 128),
    pixel_convention="exact",
    input_channel_order="RGB",
)
# The live volume, chosen by measurement on 2 CPU cores (see lt_core.benchmarks.models): 128 px
# crops (32x32 feature maps), a 32^3 cube over the same 2500 mm (81 mm voxel spacing, about the
# feature maps' resolution on a person-sized crop; the 3D soft-argmax is sub-voxel), K = 16
# unprojected channels and a 3-level V2V of widths 16-32-64-64 with a 3^3 input block: 7 GFLOP
# per cube instead of the paper's 296. Measured against alternatives in the same runs: the
# paper's widths (32 at full resolution) on a 24^3 cube cost slightly more (11 GFLOP) for coarser
# voxels, and 32^3 with 32-wide full-resolution layers would not fit in ~100 ms per 4-view frame.
_LIVE_VOL = dataclasses.replace(
    _LIVE,
    method="volumetric",
    use_confidences=False,
    volume_size=32,
    volume_features=16,
    v2v_front_channels=16,
    v2v_front_kernel=3,
    v2v_channels=(16, 32, 64, 64),
)
# Test-sized presets: a full ResNet-18 trunk on 64x64 inputs (16x16 heatmaps), 32-channel deconvs,
# a 16^3 cube with a 2-level V2V: a forward + backward of a few views takes well under a second.
_TINY = dataclasses.replace(
    _LIVE,
    name="tiny",
    backbone_width=64,
    deconv_channels=32,
    image_size=(64, 64),
    confidence_conv_channels=(32, 32),
    confidence_fc_channels=(32, 32),
)
_TINY_VOL = dataclasses.replace(
    _TINY,
    method="volumetric",
    use_confidences=False,
    volume_size=16,
    volume_features=8,
    v2v_front_channels=8,
    v2v_front_kernel=3,
    v2v_channels=(8, 16, 16),
)


# Real images: BlazePose GHUM's landmark model on 256 x 256 rotated person crops (RGB in [0, 1]),
# its 17 joints triangulated (see lt_core.models.blazepose_nets). Its thresholds are in crop pixels:
# a person fills about 200 of the 256, so RANSAC's 15 px inlier threshold is about 7 % of the body.
_BLAZEPOSE = dataclasses.replace(
    _PAPER,
    name="blazepose",
    backbone="blazepose",
    image_size=(256, 256),
    pixel_convention="exact",
    input_channel_order="RGB",
    input_mean=(0.0, 0.0, 0.0),
    input_std=(1.0, 1.0, 1.0),
)


def _named(base: ModelConfig, name: str, **changes) -> ModelConfig:
    return dataclasses.replace(base, name=name, **changes)


PRESETS: dict[str, ModelConfig] = {
    c.name: c
    for c in (
        _named(_PAPER, "paper_h36m_alg"),
        _named(_PAPER, "paper_h36m_alg_noconf", use_confidences=False),
        _named(
            _PAPER,
            "paper_h36m_vol_softmax",
            method="volumetric",
            use_confidences=False,
            volume_aggregation="softmax",
        ),
        _named(
            _PAPER, "paper_h36m_vol_sum", method="volumetric", use_confidences=False, volume_aggregation="sum"
        ),
        _named(
            _PAPER,
            "paper_h36m_vol_conf",
            method="volumetric",
            use_confidences=False,
            volume_aggregation="conf",
        ),
        _named(_PAPER, "paper_h36m_ransac", method="ransac", use_confidences=False),
        _named(_LIVE, "live_alg"),
        _named(_LIVE, "live_alg_noconf", use_confidences=False),
        _named(_LIVE, "live_ransac", method="ransac", use_confidences=False),
        _named(_LIVE_VOL, "live_vol_softmax", volume_aggregation="softmax"),
        _named(_LIVE_VOL, "live_vol_sum", volume_aggregation="sum"),
        _named(_LIVE_VOL, "live_vol_conf", volume_aggregation="conf"),
        _named(_TINY, "tiny_alg"),
        _named(_TINY, "tiny_alg_noconf", use_confidences=False),
        _named(_TINY, "tiny_ransac", method="ransac", use_confidences=False),
        _named(_TINY_VOL, "tiny_vol_softmax", volume_aggregation="softmax"),
        _named(_TINY_VOL, "tiny_vol_sum", volume_aggregation="sum"),
        _named(_TINY_VOL, "tiny_vol_conf", volume_aggregation="conf"),
        _named(_BLAZEPOSE, "blazepose_alg"),
        _named(_BLAZEPOSE, "blazepose_ransac", method="ransac", use_confidences=False),
        _named(_BLAZEPOSE, "blazepose_vol_softmax", method="volumetric", volume_aggregation="softmax"),
    )
}


def list_presets() -> list[str]:
    return list(PRESETS)


def preset_family(preset: str) -> str:
    """``live_vol_sum`` -> ``live``; ``paper_h36m_alg`` -> ``paper_h36m``."""
    for suffix in _PRESET_SUFFIXES:
        if preset.endswith("_" + suffix):
            return preset[: -len(suffix) - 1]
    return preset


def resolve_preset(model: str, method: str = "") -> str:
    """The preset to run for a ``model`` preset and a ``method`` ('' = the preset's own).

    Rule: ``method`` empty -> ``model`` itself. Otherwise, if ``model`` already uses that method
    it is kept (so ``live_vol_sum`` + ``volumetric`` stays ``live_vol_sum``); else the preset of
    the same family for the method: ``<family>_alg``, ``<family>_ransac`` or
    ``<family>_vol_softmax`` (``live_vol_softmax`` + ``ransac`` -> ``live_ransac``).

    Raises:
        ValueError: unknown preset or method, or no preset of that family for the method.
    """
    if model not in PRESETS:
        raise ValueError(f"model: unknown preset {model!r}; valid presets: {sorted(PRESETS)}")
    if not method:
        return model
    if method not in METHODS:
        raise ValueError(f"method must be '' (the preset's own) or one of {METHODS}, got {method!r}")
    if PRESETS[model].method == method:
        return model
    candidate = f"{preset_family(model)}_{METHOD_SUFFIX[method]}"
    if candidate not in PRESETS:
        raise ValueError(
            f"method {method!r}: the family of preset {model!r} has no {method} preset "
            f"(looked for {candidate!r}); choose the model preset directly"
        )
    return candidate


def get_config(name: str | ModelConfig, **overrides) -> ModelConfig:
    """The preset ``name`` (or a given config) with ``overrides`` applied.

    Raises ValueError for an unknown preset or field name (listing the valid ones) and for
    invalid values.
    """
    if isinstance(name, ModelConfig):
        config = name
    else:
        if name not in PRESETS:
            raise ValueError(f"unknown model preset {name!r}; valid presets: {list_presets()}")
        config = PRESETS[name]
    if overrides:
        _check_fields(overrides)
        config = dataclasses.replace(config, **overrides)
    return config


def build_model(name: str | ModelConfig, **overrides) -> nn.Module:
    """Build the network of a preset (randomly initialised; load weights with ``load_weights``).

    The returned module carries its :class:`ModelConfig` as ``model.config``.
    """
    config = get_config(name, **overrides)
    model = net_spec(config).build(config)
    model.config = config
    return model
