"""Per-view confidence heads and the published normalisation of their outputs.

The paper's algebraic net weighs each view's DLT rows by a learned confidence w_{c,j}: a small
network q (two conv layers, global average pooling, three fully connected layers) on the trunk's
last stage. The volumetric "conf" aggregation uses a second head of the same shape with one
output per volume channel.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

__all__ = ["ConfidenceHead", "normalize_view_confidences", "PUBLISHED_CONFIDENCE_EPS"]

# Added after dividing by the sum over views, so that no view's weight is exactly zero (a zero
# row pair would leave the DLT of a two-view joint rank deficient). Value of the published code.
PUBLISHED_CONFIDENCE_EPS = 1e-5


class ConfidenceHead(nn.Module):
    """conv3x3+BN+maxpool2+ReLU twice, global average pooling, 3 Linear layers, sigmoid.

    Submodule indices (``features.0,1,4,5``, ``head.0,2,4``) are those of the published
    ``alg_confidences`` keys.

    Args:
        in_channels: channels of the trunk output it reads (2048 for ResNet-152).
        num_outputs: J (algebraic) or K (volumetric "conf").
        conv_channels: widths of the two conv layers (paper: 512, 256).
        fc_channels: widths of the two hidden Linear layers (paper: 512, 256).
    """

    def __init__(
        self,
        in_channels: int,
        num_outputs: int,
        conv_channels: Sequence[int] = (512, 256),
        fc_channels: Sequence[int] = (512, 256),
    ):
        super().__init__()
        if len(conv_channels) != 2 or len(fc_channels) != 2:
            raise ValueError(
                f"conv_channels and fc_channels must have two widths each, "
                f"got {tuple(conv_channels)}, {tuple(fc_channels)}"
            )
        c1, c2 = (int(c) for c in conv_channels)
        f1, f2 = (int(c) for c in fc_channels)
        # ceil_mode: identical to floor mode on even sizes (the paper's 12x12 -> 6 -> 3), and keeps
        # the head usable on the small inputs of the CPU presets, where layer4 can be 2x2 or 1x1.
        self.features = nn.Sequential(
            nn.Conv2d(in_channels, c1, 3, padding=1),
            nn.BatchNorm2d(c1),
            nn.MaxPool2d(2, ceil_mode=True),
            nn.ReLU(inplace=True),
            nn.Conv2d(c1, c2, 3, padding=1),
            nn.BatchNorm2d(c2),
            nn.MaxPool2d(2, ceil_mode=True),
            nn.ReLU(inplace=True),
        )
        self.head = nn.Sequential(
            nn.Linear(c2, f1),
            nn.ReLU(inplace=True),
            nn.Linear(f1, f2),
            nn.ReLU(inplace=True),
            nn.Linear(f2, num_outputs),
        )
        self.num_outputs = num_outputs

    def forward(self, x: Tensor) -> Tensor:
        """(N, in_channels, h, w) -> (N, num_outputs) confidences in (0, 1)."""
        x = self.features(x).mean(dim=(-2, -1))
        return torch.sigmoid(self.head(x))


def normalize_view_confidences(
    confidences: Tensor,
    view_mask: Tensor | None = None,
    eps: float = PUBLISHED_CONFIDENCE_EPS,
) -> Tensor:
    """Divide per-view confidences by their sum over views, then add ``eps`` (published recipe).

    Args:
        confidences: (B, V, J) non-negative confidences.
        view_mask: (B, V) bool, True where the view exists; missing views are left out of the sum
            and get weight exactly 0.
        eps: added after the division.

    Returns:
        (B, V, J) weights.
    """
    if confidences.dim() != 3:
        raise ValueError(f"confidences must be (B, V, J), got {tuple(confidences.shape)}")
    if view_mask is not None:
        if view_mask.shape != confidences.shape[:2]:
            raise ValueError(
                f"view_mask must be (B, V) = {tuple(confidences.shape[:2])}, got {tuple(view_mask.shape)}"
            )
        keep = view_mask.unsqueeze(-1)
        confidences = torch.where(keep, confidences, torch.zeros_like(confidences))
    total = confidences.sum(dim=1, keepdim=True)
    # tiny floor only guards the all-views-missing case (0 / 0); sigmoid outputs are > 0 otherwise.
    weights = confidences / total.clamp_min(torch.finfo(confidences.dtype).tiny) + eps
    if view_mask is not None:
        weights = torch.where(keep, weights, torch.zeros_like(weights))
    return weights
