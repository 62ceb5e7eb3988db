"""Inference-only rewrites of a trained network (same outputs, less work per frame)."""

from __future__ import annotations

import copy

from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

_CONVS = (nn.Conv2d, nn.Conv3d)
_TRANSPOSED = (nn.ConvTranspose2d, nn.ConvTranspose3d)
_NORMS = (nn.BatchNorm2d, nn.BatchNorm3d)


def fuse_batch_norms(model: nn.Module) -> nn.Module:
    """A copy of ``model`` (in eval mode) with every BatchNorm folded into the convolution before it.

    Batch norm in eval mode is an affine map per channel, so it folds exactly into the preceding
    convolution's weights and bias. On CPU that removes about a tenth of the paper model's time
    (one memory pass per BN) and lets oneDNN run conv + ReLU back to back. Pairs are found where a
    convolution is directly followed by a BatchNorm among a module's children (``nn.Sequential``
    blocks, and the ``conv1``/``bn1`` naming of ResNet blocks), which is how every network here is
    built; ``tests/core/test_models.py`` checks that the outputs do not change. The original model
    is left untouched (its state dict keeps the checkpoint layout).
    """
    fused = copy.deepcopy(model).eval()
    _fuse_children(fused)
    return fused


def _fuse_children(module: nn.Module) -> None:
    children = list(module.named_children())
    for (name, child), (next_name, next_child) in zip(children, children[1:]):
        if isinstance(next_child, _NORMS) and isinstance(child, _CONVS + _TRANSPOSED):
            if child.out_channels == next_child.num_features and next_child.track_running_stats:
                transposed = isinstance(child, _TRANSPOSED)
                setattr(module, name, fuse_conv_bn_eval(child, next_child, transpose=transposed))
                setattr(module, next_name, nn.Identity())
    for _, child in module.named_children():
        _fuse_children(child)
