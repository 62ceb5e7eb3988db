"""The volumetric network: a V2V-PoseNet-style (Moon et al., 2018) 3D encoder-decoder.

Front blocks, an hourglass of residual 3D blocks (max-pool down, transposed conv up, a residual
skip block added at each level), back blocks and a 1x1x1 conv to one 3D heatmap per joint.
Names follow the published ``volume_net.*`` keys; widths and the number of levels are parameters
so that the CPU presets can use a lighter network on a smaller cube.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from ..skeleton import NUM_JOINTS

__all__ = [
    "Basic3DBlock",
    "Res3DBlock",
    "Upsample3DBlock",
    "EncoderDecoder3D",
    "V2VNet",
    "PAPER_V2V_CHANNELS",
]

# Channels at the input of each level of the paper's encoder-decoder and at its bottom:
# 64^3x32 -> 32^3x64 -> 16^3x128 -> 8^3 -> 4^3 -> 2^3 (all 128).
PAPER_V2V_CHANNELS: tuple[int, ...] = (32, 64, 128, 128, 128, 128)


class Conv3d(nn.Conv3d):
    """``nn.Conv3d`` (same parameters and state-dict keys) that always uses oneDNN for float32 on CPU.

    PyTorch sends batch-1 float32 convolutions with ``N * C * D * H <= 20480`` and a kernel of at
    most 3 to its generic im2col kernel, a heuristic tuned for 2D images. For volumes that is
    exactly the live case (32 channels on a 24^3 cube, 16 channels on 32^3) and measured 2.5-4x
    slower than oneDNN on these CPUs; the paper's 64^3 cube never hits it. Under autocast, on
    other devices or dtypes, the stock path runs.
    """

    def forward(self, x: Tensor) -> Tensor:
        if (
            _FORCE_ONEDNN
            and x.device.type == "cpu"
            and x.dtype == torch.float32
            and self.weight.dtype == torch.float32
            and self.padding_mode == "zeros"
            and torch.backends.mkldnn.enabled
            and not torch.is_autocast_enabled("cpu")
        ):
            return torch.mkldnn_convolution(
                x, self.weight, self.bias, self.padding, self.stride, self.dilation, self.groups
            )
        return super().forward(x)


_FORCE_ONEDNN = hasattr(torch, "mkldnn_convolution") and torch.backends.mkldnn.is_available()


class Basic3DBlock(nn.Module):
    """Conv3d (same padding, with bias) + BN + ReLU."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int):
        super().__init__()
        if kernel_size % 2 != 1:
            raise ValueError(f"kernel_size must be odd to keep the volume size, got {kernel_size}")
        self.block = nn.Sequential(
            Conv3d(in_channels, out_channels, kernel_size, padding=kernel_size // 2),
            nn.BatchNorm3d(out_channels),
            nn.ReLU(inplace=True),
        )

    def forward(self, x: Tensor) -> Tensor:
        return self.block(x)


class Res3DBlock(nn.Module):
    """Two 3x3x3 conv+BN with a shortcut (1x1x1 conv+BN only when the width changes), then ReLU."""

    def __init__(self, in_channels: int, out_channels: int):
        super().__init__()
        self.res_branch = nn.Sequential(
            Conv3d(in_channels, out_channels, 3, padding=1),
            nn.BatchNorm3d(out_channels),
            nn.ReLU(inplace=True),
            Conv3d(out_channels, out_channels, 3, padding=1),
            nn.BatchNorm3d(out_channels),
        )
        # Identity has no parameters, so same-width blocks have no skip_con keys (as published).
        self.skip_con = (
            nn.Identity()
            if in_channels == out_channels
            else nn.Sequential(Conv3d(in_channels, out_channels, 1), nn.BatchNorm3d(out_channels))
        )
        self.relu = nn.ReLU(inplace=True)

    def forward(self, x: Tensor) -> Tensor:
        return self.relu(self.res_branch(x) + self.skip_con(x))


class Upsample3DBlock(nn.Module):
    """ConvTranspose3d (kernel 2, stride 2, with bias) + BN + ReLU: doubles the volume size."""

    def __init__(self, in_channels: int, out_channels: int):
        super().__init__()
        self.block = nn.Sequential(
            nn.ConvTranspose3d(in_channels, out_channels, 2, stride=2),
            nn.BatchNorm3d(out_channels),
            nn.ReLU(inplace=True),
        )

    def forward(self, x: Tensor) -> Tensor:
        return self.block(x)


class EncoderDecoder3D(nn.Module):
    """Hourglass with ``len(channels) - 1`` levels.

    Level i (1-based) reads ``channels[i-1]`` channels: ``skip_res{i}`` keeps them for the way up,
    max-pool 2 halves the size, ``encoder_res{i}`` widens to ``channels[i]``. At the bottom
    ``mid_res``; on the way up ``decoder_res{i}`` then ``decoder_upsample{i}`` back to
    ``channels[i-1]``, plus the skip. The volume size must be divisible by 2**levels.
    """

    def __init__(self, channels: Sequence[int] = PAPER_V2V_CHANNELS):
        super().__init__()
        channels = tuple(int(c) for c in channels)
        if len(channels) < 2 or min(channels) < 1:
            raise ValueError(f"channels needs at least two positive widths, got {channels}")
        self.channels = channels
        self.levels = len(channels) - 1
        n = self.levels
        self.pool = nn.MaxPool3d(2)
        # Registration order mirrors the published state dict (encoders, mid, decoders, skips),
        # so files we save list their keys in the same order as theirs.
        for i in range(1, n + 1):
            setattr(self, f"encoder_res{i}", Res3DBlock(channels[i - 1], channels[i]))
        self.mid_res = Res3DBlock(channels[n], channels[n])
        for i in range(n, 0, -1):
            setattr(self, f"decoder_res{i}", Res3DBlock(channels[i], channels[i]))
            setattr(self, f"decoder_upsample{i}", Upsample3DBlock(channels[i], channels[i - 1]))
        for i in range(1, n + 1):
            setattr(self, f"skip_res{i}", Res3DBlock(channels[i - 1], channels[i - 1]))

    def forward(self, x: Tensor) -> Tensor:
        n = self.levels
        size = x.shape[-3:]
        if any(s % (2**n) for s in size):
            raise ValueError(f"volume size {tuple(size)} must be divisible by 2**{n} = {2**n} for {n} levels")
        skips = []
        for i in range(1, n + 1):
            skips.append(getattr(self, f"skip_res{i}")(x))
            x = getattr(self, f"encoder_res{i}")(self.pool(x))
        x = self.mid_res(x)
        for i in range(n, 0, -1):
            x = getattr(self, f"decoder_upsample{i}")(getattr(self, f"decoder_res{i}")(x))
            x = x + skips[i - 1]
        return x


class V2VNet(nn.Module):
    """Aggregated feature volume (B, in_channels, D, D, D) -> 3D heatmap logits (B, out_channels, D, D, D).

    Args:
        in_channels: K, channels of the aggregated volume (paper 32).
        out_channels: J.
        front_channels: width of the input block (paper 16).
        channels: see :class:`EncoderDecoder3D`; ``channels[0]`` is also the width of the front
            residual blocks and of the back blocks (paper :data:`PAPER_V2V_CHANNELS`).
        front_kernel: kernel size of the input block (paper 7). At full resolution a 7^3 kernel
            costs 13 times a 3^3 one: a third of the paper V2V's compute at 64^3.
    """

    def __init__(
        self,
        in_channels: int = 32,
        out_channels: int = NUM_JOINTS,
        front_channels: int = 16,
        channels: Sequence[int] = PAPER_V2V_CHANNELS,
        front_kernel: int = 7,
    ):
        super().__init__()
        channels = tuple(int(c) for c in channels)
        width = channels[0]
        self.front_layers = nn.Sequential(
            Basic3DBlock(in_channels, front_channels, front_kernel),
            Res3DBlock(front_channels, width),
            Res3DBlock(width, width),
            Res3DBlock(width, width),
        )
        self.encoder_decoder = EncoderDecoder3D(channels)
        self.back_layers = nn.Sequential(
            Res3DBlock(width, width),
            Basic3DBlock(width, width, 1),
            Basic3DBlock(width, width, 1),
        )
        self.output_layer = Conv3d(width, out_channels, 1)
        self._init_weights()

    def _init_weights(self) -> None:
        # The V2V-PoseNet initialisation (Xavier-normal convs, N(0, 0.001) transposed convs),
        # kept so that training from scratch starts where that architecture was tuned.
        for m in self.modules():
            if isinstance(m, nn.Conv3d):
                nn.init.xavier_normal_(m.weight)
                nn.init.zeros_(m.bias)
            elif isinstance(m, nn.ConvTranspose3d):
                nn.init.normal_(m.weight, std=0.001)
                nn.init.zeros_(m.bias)

    @property
    def levels(self) -> int:
        return self.encoder_decoder.levels

    def forward(self, volumes: Tensor) -> Tensor:
        if volumes.dim() != 5:
            raise ValueError(f"volumes must be (B, K, D, H, W), got {tuple(volumes.shape)}")
        if not self.training:
            # Inference in channels-last: oneDNN's 3D convolutions ran 2x faster in bf16 and 1.2x in
            # fp32 with it for the paper cube on these CPUs (training keeps the default layout, as
            # the backbone does).
            volumes = volumes.contiguous(memory_format=torch.channels_last_3d)
        x = self.front_layers(volumes)
        x = self.encoder_decoder(x)
        x = self.back_layers(x)
        return self.output_layer(x)
