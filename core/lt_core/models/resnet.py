"""The 2D backbone: a "simple baselines" pose ResNet (Xiao et al., 2018).

A ResNet trunk (stride 32), ``num_deconv`` transposed convolutions that bring it back up (each
doubles the resolution), and a 1x1 convolution to one heatmap per joint. Optional confidence
heads read the trunk's last stage (``layer4``), as in the paper.

Module names follow the published checkpoints (``conv1``, ``bn1``, ``layer1..4`` with
``downsample.0/1``, ``deconv_layers.{0,1,3,4,...}``, ``final_layer``, ``alg_confidences``), so
their state dicts load unchanged under the ``backbone.`` prefix of the triangulation nets.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import torch
from torch import Tensor, nn

from ..skeleton import NUM_JOINTS
from .heads import ConfidenceHead

__all__ = ["BasicBlock", "Bottleneck", "PoseResNet", "BackboneOutput", "RESNET_LAYOUTS"]


class BasicBlock(nn.Module):
    """Two 3x3 convolutions with an identity (or 1x1 projection) shortcut (ResNet-18/34)."""

    expansion = 1

    def __init__(self, in_channels: int, planes: int, stride: int = 1):
        super().__init__()
        out_channels = planes * self.expansion
        self.conv1 = nn.Conv2d(in_channels, planes, 3, stride=stride, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = _shortcut(in_channels, out_channels, stride)

    def forward(self, x: Tensor) -> Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)


class Bottleneck(nn.Module):
    """1x1 reduce, 3x3, 1x1 expand (x4) with a shortcut (ResNet-50/101/152).

    The stride sits on the 3x3 convolution, as in the simple-baselines backbone whose weights the
    published checkpoints hold (putting it on the first 1x1 would change what those weights mean).
    """

    expansion = 4

    def __init__(self, in_channels: int, planes: int, stride: int = 1):
        super().__init__()
        out_channels = planes * self.expansion
        self.conv1 = nn.Conv2d(in_channels, planes, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, stride=stride, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.conv3 = nn.Conv2d(planes, out_channels, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(out_channels)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = _shortcut(in_channels, out_channels, stride)

    def forward(self, x: Tensor) -> Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.relu(self.bn2(self.conv2(out)))
        out = self.bn3(self.conv3(out))
        return self.relu(out + identity)


def _shortcut(in_channels: int, out_channels: int, stride: int) -> nn.Sequential | None:
    if stride == 1 and in_channels == out_channels:
        return None
    return nn.Sequential(
        nn.Conv2d(in_channels, out_channels, 1, stride=stride, bias=False),
        nn.BatchNorm2d(out_channels),
    )


# depth -> (block type, blocks per stage): the usual ResNet layouts.
RESNET_LAYOUTS: dict[int, tuple[type, tuple[int, int, int, int]]] = {
    18: (BasicBlock, (2, 2, 2, 2)),
    34: (BasicBlock, (3, 4, 6, 3)),
    50: (Bottleneck, (3, 4, 6, 3)),
    101: (Bottleneck, (3, 4, 23, 3)),
    152: (Bottleneck, (3, 8, 36, 3)),
}


class BackboneOutput(NamedTuple):
    """What one backbone pass over N = B*V images gives.

    heatmaps: (N, J, h, w) joint heatmap logits. features: (N, C, h, w) output of the last deconv
    block (input of ``final_layer``). alg_confidences: (N, J) in (0, 1), or None without that head.
    vol_confidences: (N, K) in (0, 1), or None.
    """

    heatmaps: Tensor
    features: Tensor
    alg_confidences: Tensor | None
    vol_confidences: Tensor | None


class PoseResNet(nn.Module):
    """ResNet trunk + transposed-conv upsampling + 1x1 heatmap layer, with optional confidence heads.

    Args:
        depth: 18, 34, 50, 101 or 152.
        num_joints: J, heatmap channels.
        num_deconv: transposed convs (kernel 4, stride 2, padding 1), each doubling the size:
            heatmaps are ``H / 2**(5 - num_deconv)`` (1/4 of the input for the paper's 3).
        deconv_channels: filters of each transposed conv (C of ``features``).
        alg_confidence_outputs: J for the algebraic confidence head (``alg_confidences``), 0 for none.
        vol_confidence_outputs: K for the volumetric "conf" aggregation head (``vol_confidences``),
            0 for none.
        confidence_conv_channels, confidence_fc_channels: widths of both heads; the paper's (512, 256)
            and (512, 256) read a 2048-channel layer4, smaller backbones want narrower heads.
        width: channels of the stem and of the first stage (the stages have width x 1, 2, 4, 8):
            64 is the standard ResNet (and the only width that published weights fit); 32 gives a
            quarter of the trunk's compute and parameters.
    """

    def __init__(
        self,
        depth: int = 152,
        num_joints: int = NUM_JOINTS,
        num_deconv: int = 3,
        deconv_channels: int = 256,
        alg_confidence_outputs: int = 0,
        vol_confidence_outputs: int = 0,
        confidence_conv_channels: Sequence[int] = (512, 256),
        confidence_fc_channels: Sequence[int] = (512, 256),
        width: int = 64,
    ):
        super().__init__()
        if depth not in RESNET_LAYOUTS:
            raise ValueError(f"depth must be one of {sorted(RESNET_LAYOUTS)}, got {depth!r}")
        if not 0 <= num_deconv <= 5:
            raise ValueError(f"num_deconv must be in 0..5 (the trunk has stride 32), got {num_deconv!r}")
        if width < 1:
            raise ValueError(f"width must be positive, got {width!r}")
        if num_joints < 1 or deconv_channels < 1:
            raise ValueError(
                f"num_joints and deconv_channels must be positive, got {num_joints}, {deconv_channels}"
            )
        block, layout = RESNET_LAYOUTS[depth]
        self.depth = depth
        self.num_joints = num_joints
        self.num_deconv = num_deconv

        self.conv1 = nn.Conv2d(3, width, 7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, stride=2, padding=1)
        channels = width
        stages = []
        for i, (planes, blocks) in enumerate(zip((width, 2 * width, 4 * width, 8 * width), layout)):
            stride = 1 if i == 0 else 2
            layers = []
            for b in range(blocks):
                layers.append(block(channels, planes, stride if b == 0 else 1))
                channels = planes * block.expansion
            stages.append(nn.Sequential(*layers))
        self.layer1, self.layer2, self.layer3, self.layer4 = stages
        self.trunk_channels = channels  # 8 x width (basic) or 32 x width (bottleneck)
        # Heads registered before the upsampling layers: the published state dict lists them there.
        self.alg_confidences = (
            ConfidenceHead(channels, alg_confidence_outputs, confidence_conv_channels, confidence_fc_channels)
            if alg_confidence_outputs
            else None
        )
        self.vol_confidences = (
            ConfidenceHead(channels, vol_confidence_outputs, confidence_conv_channels, confidence_fc_channels)
            if vol_confidence_outputs
            else None
        )

        deconv = []
        c = channels
        for _ in range(num_deconv):
            # Index layout 0,1,2 / 3,4,5 / ... (conv, BN, ReLU) is what the published keys expect.
            deconv += [
                nn.ConvTranspose2d(c, deconv_channels, 4, stride=2, padding=1, bias=False),
                nn.BatchNorm2d(deconv_channels),
                nn.ReLU(inplace=True),
            ]
            c = deconv_channels
        self.deconv_layers = nn.Sequential(*deconv)
        self.feature_channels = c
        self.final_layer = nn.Conv2d(c, num_joints, 1)

        self._init_weights()

    def _init_weights(self) -> None:
        # The simple-baselines recipe: small-normal upsampling and heatmap layers so the initial
        # heatmaps are near zero; He init for the trunk (which is normally overwritten by ImageNet
        # or checkpoint weights anyway).
        for name, m in self.named_modules():
            if name.startswith(("alg_confidences", "vol_confidences")):
                continue  # the heads initialise themselves
            if isinstance(m, nn.ConvTranspose2d):
                nn.init.normal_(m.weight, std=0.001)
            elif isinstance(m, nn.Conv2d):
                if m is self.final_layer:
                    nn.init.normal_(m.weight, std=0.001)
                    nn.init.zeros_(m.bias)
                else:
                    nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    @property
    def output_stride(self) -> int:
        """Input pixels per heatmap pixel (4 for the paper's 3 deconvs)."""
        return 2 ** (5 - self.num_deconv)

    def forward_trunk(self, images: Tensor) -> Tensor:
        """(N, 3, H, W) -> layer4 output (N, trunk_channels, H/32, W/32)."""
        x = self.maxpool(self.relu(self.bn1(self.conv1(images))))
        return self.layer4(self.layer3(self.layer2(self.layer1(x))))

    def forward(self, images: Tensor) -> BackboneOutput:
        """(N, 3, H, W) normalised images -> :class:`BackboneOutput` (H, W multiples of 32)."""
        if images.dim() != 4 or images.shape[1] != 3:
            raise ValueError(f"images must be (N, 3, H, W), got {tuple(images.shape)}")
        if not self.training:
            # Inference in channels-last: oneDNN's convolutions ran 2x faster in bf16 and 1.3x in
            # fp32 with it on these CPUs (ResNet-152 at 384x384). Not in training, where batch
            # norm's training kernels made it 1.5x slower here.
            images = images.contiguous(memory_format=torch.channels_last)
        trunk = self.forward_trunk(images)
        features = self.deconv_layers(trunk)
        heatmaps = self.final_layer(features)
        alg = self.alg_confidences(trunk) if self.alg_confidences is not None else None
        vol = self.vol_confidences(trunk) if self.vol_confidences is not None else None
        return BackboneOutput(heatmaps, features, alg, vol)
