"""Inference rewrites keep the networks' outputs."""

import pytest
import torch
from torch import nn

from lt_core.benchmarks.models import synthetic_rig
from lt_core.models import build_model, fuse_batch_norms


def _randomise_norms(model):
    # Fresh BatchNorms are identities; give them statistics so that folding them is tested.
    g = torch.Generator().manual_seed(0)
    for m in model.modules():
        if isinstance(m, (nn.BatchNorm2d, nn.BatchNorm3d)):
            m.running_mean.copy_(torch.randn(m.num_features, generator=g) * 0.1)
            m.running_var.copy_(torch.rand(m.num_features, generator=g) + 0.5)
            m.weight.data.copy_(torch.rand(m.num_features, generator=g) + 0.5)
            m.bias.data.copy_(torch.randn(m.num_features, generator=g) * 0.1)
    return model.eval()


@pytest.mark.parametrize(
    "preset, overrides",
    [
        ("tiny_alg", {}),
        ("tiny_vol_conf", {}),
        ("tiny_ransac", {}),
        ("paper_h36m_alg", {"image_size": (64, 64)}),
        ("paper_h36m_vol_softmax", {"image_size": (64, 64), "volume_size": 32}),
    ],
)
def test_fused_network_gives_the_same_outputs(preset, overrides):
    # float64: folding is exact algebra, so any difference beyond rounding is a wrong fold (in
    # float32 the 150 layers of ResNet-152 accumulate rounding that hides nothing but blurs it).
    model = _randomise_norms(build_model(preset, **overrides)).double()
    fused = fuse_batch_norms(model)
    assert not any(isinstance(m, (nn.BatchNorm2d, nn.BatchNorm3d)) for m in fused.modules())
    assert any(isinstance(m, (nn.BatchNorm2d, nn.BatchNorm3d)) for m in model.modules())  # copy, not in place
    size = model.config.image_size
    proj, pelvis = synthetic_rig(1, 3, size, dtype=torch.float64)
    images = torch.randn(1, 3, 3, *size, dtype=torch.float64)
    with torch.inference_mode():
        a, b = model(images, proj, pelvis=pelvis), fused(images, proj, pelvis=pelvis)
    scale = a.heatmaps.abs().max()
    torch.testing.assert_close(b.heatmaps / scale, a.heatmaps / scale, rtol=0, atol=1e-9)
    torch.testing.assert_close(b.keypoints_3d, a.keypoints_3d, rtol=0, atol=1e-6)
