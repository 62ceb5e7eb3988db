"""Models: published state-dict layouts, presets, and the wiring of the multi-view nets.

Forward passes use the ``tiny_*`` presets or stand-in backbones; the paper presets are only built
(ResNet-152 at 384x384 is ~79 GFLOP per view).
"""

from __future__ import annotations

import inspect
import math
from pathlib import Path

import pytest
import torch
from torch import nn

from lt_core.benchmarks.models import benchmark_preset, synthetic_rig
from lt_core.geometry.projection import project_points
from lt_core.geometry.triangulation import triangulate_dlt
from lt_core.models import (
    METHOD_SPECS,
    METHODS,
    NET_SPECS,
    PRESETS,
    BackboneOutput,
    ModelConfig,
    PoseResNet,
    TriangulationOutput,
    V2VNet,
    build_model,
    get_config,
    list_presets,
    method_spec,
    net_spec,
    normalize_view_confidences,
    triangulation_nets,
)

KEYS_DIR = Path(__file__).resolve().parents[1] / "data" / "reference_keys"


def read_keys(name: str) -> dict[str, tuple[int, ...]]:
    keys = {}
    for line in (KEYS_DIR / f"{name}.txt").read_text().splitlines():
        key, shape = line.split(" ", 1)
        keys[key] = tuple(int(s) for s in shape.strip("()").split(",") if s.strip())
    return keys


def shapes(model: nn.Module) -> dict[str, tuple[int, ...]]:
    return {k: tuple(v.shape) for k, v in model.state_dict().items()}


@pytest.fixture(scope="module")
def paper_models():
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = build_model(name)
        return cache[name]

    return get


# ---------------------------------------------------------------- published layouts


@pytest.mark.parametrize(
    "preset, keys",
    [
        ("paper_h36m_alg", "alg_keys"),
        ("paper_h36m_alg_noconf", "alg_noconf_keys"),
        ("paper_h36m_vol_softmax", "vol_keys"),
    ],
)
def test_paper_presets_have_the_published_keys(paper_models, preset, keys):
    model = paper_models(preset)
    reference = read_keys(keys)
    assert shapes(model) == reference
    g = torch.Generator().manual_seed(0)
    state = {
        k: (
            torch.randint(0, 1000, s, generator=g)
            if k.endswith("num_batches_tracked")
            else torch.rand(s, generator=g)
        )
        for k, s in reference.items()
    }
    model.load_state_dict(state, strict=True)
    sd = model.state_dict()
    assert all(torch.equal(sd[k], v) for k, v in state.items())


def test_paper_vol_sum_conf_and_ransac_keys():
    # No published files for these: built on the meta device (layout only, no memory, no init).
    with torch.device("meta"):
        vol_sum, vol_conf, ransac = (
            build_model(f"paper_h36m_{m}") for m in ("vol_sum", "vol_conf", "ransac")
        )
    vol = read_keys("vol_keys")
    assert shapes(vol_sum) == vol
    assert shapes(ransac) == read_keys("alg_noconf_keys")
    conf = shapes(vol_conf)
    extra = {k: v for k, v in conf.items() if k not in vol}
    assert {k: v for k, v in conf.items() if k in vol} == vol
    # The "conf" head has the algebraic head's layout with K = 32 outputs.
    alg_head = {
        k.replace("alg_confidences", "vol_confidences"): v
        for k, v in read_keys("alg_keys").items()
        if k.startswith("backbone.alg_confidences.")
    }
    alg_head["backbone.vol_confidences.head.4.weight"] = (32, 256)
    alg_head["backbone.vol_confidences.head.4.bias"] = (32,)
    assert extra == alg_head


@pytest.mark.parametrize(
    "depth, params",
    # Trunk parameter counts of the standard ResNets (their classifier excluded).
    [(18, 11_176_512), (34, 21_284_672), (50, 23_508_032), (101, 42_500_160), (152, 58_143_808)],
)
def test_resnet_layouts_match_the_standard_depths(depth, params):
    with torch.device("meta"):
        net = PoseResNet(depth, num_deconv=0)
    trunk = sum(
        p.numel()
        for n, p in net.named_parameters()
        if n.split(".")[0] in ("conv1", "bn1", "layer1", "layer2", "layer3", "layer4")
    )
    assert trunk == params


def test_paper_architecture_compute_matches_the_published_measurements():
    # ~79 GFLOP per 384x384 view for the backbone (with the algebraic confidence head; 76.2
    # without) and ~296 GFLOP per 64^3 cube for V2V were measured on the published
    # implementation; strides, kernels and paddings all show up here. Counted on the meta
    # device: no memory, no arithmetic.
    from torch.utils.flop_counter import FlopCounterMode

    with torch.device("meta"):
        alg, model = build_model("paper_h36m_alg"), build_model("paper_h36m_vol_softmax")
        counter = FlopCounterMode(display=False)
        with counter, torch.no_grad():
            alg.backbone(torch.empty(1, 3, 384, 384))
        backbone = counter.get_total_flops() / 1e9
        counter = FlopCounterMode(display=False)
        with counter, torch.no_grad():
            model.volume_net(torch.empty(1, 32, 64, 64, 64))
        v2v = counter.get_total_flops() / 1e9
    assert 78.5 < backbone < 79.5 and 295.5 < v2v < 297.0, (backbone, v2v)


# ---------------------------------------------------------------- presets


def test_presets_exist_and_are_consistent():
    required = {
        "paper_h36m_alg",
        "paper_h36m_alg_noconf",
        "paper_h36m_vol_softmax",
        "paper_h36m_vol_sum",
        "paper_h36m_vol_conf",
        "paper_h36m_ransac",
        "live_alg",
        "live_alg_noconf",
        "live_vol_softmax",
        "live_vol_sum",
        "live_vol_conf",
        "live_ransac",
    }
    assert required <= set(list_presets())
    for name, config in PRESETS.items():
        assert config.name == name
        if name.startswith("paper_"):
            assert (config.backbone_depth, config.image_size, config.deconv_channels) == (
                152,
                (384, 384),
                256,
            )
            assert (config.volume_size, config.cube_side, config.volume_features) == (64, 2500.0, 32)
            assert config.pixel_convention == "published" and config.unit == "mm"
            assert config.input_channel_order == "BGR" and config.input_mean == (0.485, 0.456, 0.406)
            assert config.heatmap_size == (96, 96)
        else:
            assert config.pixel_convention == "exact"
        if config.method == "volumetric":
            assert config.volume_size % 2 ** (len(config.v2v_channels) - 1) == 0
    assert (
        get_config("paper_h36m_alg").use_confidences
        and not get_config("paper_h36m_alg_noconf").use_confidences
    )


def test_get_config_overrides_and_errors():
    c = get_config("tiny_alg", image_size=[96, 128], pixel_convention="published")
    assert c.image_size == (96, 128) and c.heatmap_size == (24, 32) and hash(c)
    assert PRESETS["tiny_alg"].image_size == (64, 64)  # presets are not modified
    with pytest.raises(ValueError, match="valid presets.*paper_h36m_alg"):
        get_config("paper_alg")
    with pytest.raises(
        ValueError, match="unknown ModelConfig field.*'backbone_layers'.*valid fields.*backbone_depth"
    ):
        get_config("tiny_alg", backbone_layers=18)
    with pytest.raises(ValueError, match="backbone must be one of"):
        get_config("tiny_alg", backbone="vgg")
    with pytest.raises(ValueError, match="image_size"):
        get_config("tiny_alg", image_size=(100, 100))
    with pytest.raises(ValueError, match="volume_size"):
        get_config("tiny_vol_sum", volume_size=18)
    with pytest.raises(ValueError, match="volume_aggregation"):
        build_model("tiny_vol_sum", volume_aggregation="mean")
    for field, bad in (("fine_cube_side", -1.0), ("fine_cube_voxels", 1), ("fine_sigma_px", 0.0)):
        with pytest.raises(ValueError, match=field):
            get_config("blazepose_vol_softmax", **{field: bad})
    assert ModelConfig.from_dict(c.to_dict()) == c


def test_build_model_attaches_config_and_right_classes():
    assert isinstance(build_model("tiny_alg"), triangulation_nets.AlgebraicTriangulationNet)
    vol = build_model("tiny_vol_conf")
    assert (
        isinstance(vol, triangulation_nets.VolumetricTriangulationNet) and vol.config.name == "tiny_vol_conf"
    )
    assert vol.backbone.vol_confidences is not None and vol.backbone.alg_confidences is None
    assert isinstance(build_model(get_config("tiny_ransac")), triangulation_nets.RansacTriangulationNet)


# ---------------------------------------------------------------- building blocks


def test_backbone_outputs_and_small_inputs():
    net = PoseResNet(
        18,
        num_joints=5,
        num_deconv=2,
        deconv_channels=16,
        alg_confidence_outputs=5,
        vol_confidence_outputs=3,
        confidence_conv_channels=(16, 8),
        confidence_fc_channels=(8, 8),
    ).eval()
    for size in ((64, 96), (32, 32)):  # layer4 is 2x3, then 1x1: the heads must still work
        out = net(torch.randn(2, 3, *size))
        h, w = size[0] // 8, size[1] // 8
        assert out.heatmaps.shape == (2, 5, h, w) and out.features.shape == (2, 16, h, w)
        assert out.alg_confidences.shape == (2, 5) and out.vol_confidences.shape == (2, 3)
        assert ((out.alg_confidences > 0) & (out.alg_confidences < 1)).all()
    with pytest.raises(ValueError, match="depth"):
        PoseResNet(19)


def test_v2v_shapes_and_level_check():
    net = V2VNet(4, 3, front_channels=4, channels=(4, 8, 8)).eval()
    assert net(torch.randn(1, 4, 8, 8, 8)).shape == (1, 3, 8, 8, 8)
    with pytest.raises(ValueError, match="divisible"):
        net(torch.randn(1, 4, 6, 6, 6))


def test_v2v_conv3d_matches_the_stock_convolution():
    # Our Conv3d forces oneDNN where PyTorch would pick its im2col kernel (batch 1, small
    # C * D * H): same numbers and gradients as F.conv3d, and the stock path under autocast.
    from lt_core.models.v2v import Conv3d

    conv = Conv3d(8, 6, 3, padding=1)
    x = torch.randn(1, 8, 6, 6, 6, requires_grad=True)
    y = conv(x)
    ref = torch.nn.functional.conv3d(x, conv.weight, conv.bias, padding=1)
    assert torch.allclose(y, ref, atol=1e-5)
    gx, gw = torch.autograd.grad(y.square().sum(), (x, conv.weight))
    rx, rw = torch.autograd.grad(ref.square().sum(), (x, conv.weight))
    assert torch.allclose(gx, rx, atol=1e-4) and torch.allclose(gw, rw, rtol=1e-4, atol=1e-3)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        assert conv(x).dtype == torch.bfloat16
    assert conv.double()(x.double()).dtype == torch.float64


def test_published_confidence_normalisation():
    c = torch.tensor([[[0.2, 0.5], [0.6, 0.5], [0.2, 0.0]]])  # (B=1, V=3, J=2)
    w = normalize_view_confidences(c)
    assert torch.allclose(w, torch.tensor([[[0.2, 0.5], [0.6, 0.5], [0.2, 0.0]]]) + 1e-5, atol=1e-7)
    mask = torch.tensor([[True, True, False]])
    w = normalize_view_confidences(c, mask)
    expected = torch.tensor([[[0.25 + 1e-5, 0.5 + 1e-5], [0.75 + 1e-5, 0.5 + 1e-5], [0.0, 0.0]]])
    assert torch.allclose(w, expected, atol=1e-7)


# ---------------------------------------------------------------- wiring with perfect heatmaps


def image_to_heatmap(uv: torch.Tensor, stride: float, convention: str) -> torch.Tensor:
    """Inverse of the heatmap -> image mapping, written out independently of the library."""
    return (uv + 0.5) / stride - 0.5 if convention == "exact" else uv / stride


def gaussian_logits(
    centres: torch.Tensor, h: int, w: int, sigma: float, inverse_temperature: float
) -> torch.Tensor:
    """(..., 2) centres -> (..., h, w) logits whose soft-argmax is a Gaussian of std ``sigma``."""
    ys = torch.arange(h, dtype=centres.dtype)[:, None]
    xs = torch.arange(w, dtype=centres.dtype)[None, :]
    d2 = (xs - centres[..., 0, None, None]) ** 2 + (ys - centres[..., 1, None, None]) ** 2
    return -d2 / (2 * sigma**2) / inverse_temperature


class FakeBackbone(nn.Module):
    """Returns fixed per-view outputs (B*V, ...) whatever the images are."""

    def __init__(self, heatmaps, features=None, alg_confidences=None, vol_confidences=None, num_joints=None):
        super().__init__()
        self.out = BackboneOutput(
            heatmaps, heatmaps if features is None else features, alg_confidences, vol_confidences
        )
        self.num_joints = num_joints or heatmaps.shape[1]
        self.alg_confidences = alg_confidences  # the nets check for the head's presence
        self.vol_confidences = vol_confidences
        self.calls = []

    def forward(self, images):
        self.calls.append(images.shape[0])
        return self.out


def perfect_scene(B=2, V=4, J=5, H=192, W=256, stride=4, convention="exact", sigma=1.5, alpha=100.0):
    proj, pelvis = synthetic_rig(
        B, V, (H, W), dtype=torch.float64, generator=torch.Generator().manual_seed(1)
    )
    g = torch.Generator().manual_seed(2)
    points = pelvis[:, None] + (torch.rand(B, J, 3, generator=g, dtype=torch.float64) - 0.5) * 600.0
    uv = project_points(proj[:, :, None], points[:, None])  # (B, V, J, 2)
    centres = image_to_heatmap(uv, stride, convention)
    h, w = H // stride, W // stride
    assert (
        (centres > 6 * sigma).all()
        and (centres[..., 0] < w - 6 * sigma).all()
        and (centres[..., 1] < h - 6 * sigma).all()
    )
    logits = gaussian_logits(centres, h, w, sigma, alpha).float()
    return proj.float(), pelvis.float(), points, uv, logits


@pytest.mark.parametrize("convention", ["exact", "published"])
def test_algebraic_net_recovers_points_from_perfect_heatmaps(convention):
    B, V, J, H, W = 2, 4, 5, 192, 256
    proj, _, points, uv, logits = perfect_scene(B, V, J, H, W, convention=convention)
    model = build_model("tiny_alg", num_joints=J, pelvis_index=0, pixel_convention=convention).eval()
    conf = torch.rand(B * V, J, generator=torch.Generator().manual_seed(3)) * 0.9 + 0.05
    model.backbone = FakeBackbone(logits.flatten(0, 1), alg_confidences=conf)
    out = model(torch.zeros(B, V, 3, H, W), proj)
    assert isinstance(out, TriangulationOutput)
    assert out.keypoints_3d.shape == (B, J, 3) and out.keypoints_2d.shape == (B, V, J, 2)
    assert out.heatmaps.shape == (B, V, J, H // 4, W // 4) and out.confidences.shape == (B, V, J)
    assert model.backbone.calls == [B * V]  # one pass over all views
    assert torch.allclose(out.keypoints_2d.double(), uv, atol=1e-3)
    assert out.valid.all()
    assert torch.allclose(out.keypoints_3d.double(), points, atol=0.05)  # mm
    assert torch.allclose(out.confidences, normalize_view_confidences(conf.view(B, V, J)))

    # The same heatmaps read under the other convention land (stride - 1) / 2 pixels away.
    other = "published" if convention == "exact" else "exact"
    model.pixel_convention = other
    shifted = model(torch.zeros(B, V, 3, H, W), proj).keypoints_2d.double()
    sign = 1.0 if other == "exact" else -1.0
    assert torch.allclose(shifted - uv, torch.full_like(uv, sign * 1.5), atol=1e-3)


def test_confidences_weigh_the_views():
    B, V, J, H, W = 1, 4, 3, 192, 256
    proj, _, points, uv, _ = perfect_scene(B, V, J, H, W)
    uv_bad = uv.clone()
    uv_bad[:, 0] += 25.0  # view 0 is off by 25 px for every joint
    logits = gaussian_logits(image_to_heatmap(uv_bad, 4, "exact"), H // 4, W // 4, 1.5, 100.0).float()
    errors = {}
    for name, view0 in (("trusted", 0.999), ("distrusted", 1e-4)):
        conf = torch.full((B * V, J), 0.5)
        conf[0] = view0
        model = build_model("tiny_alg", num_joints=J, pelvis_index=0).eval()
        model.backbone = FakeBackbone(logits.flatten(0, 1), alg_confidences=conf)
        out = model(torch.zeros(B, V, 3, H, W), proj)
        errors[name] = (out.keypoints_3d.double() - points).norm(dim=-1).max().item()
    assert errors["distrusted"] < 1.0 < 20.0 < errors["trusted"]


def test_noconf_net_uses_uniform_weights():
    B, V, J, H, W = 1, 3, 2, 192, 256
    proj, _, points, uv, logits = perfect_scene(B, V, J, H, W)
    model = build_model("tiny_alg_noconf", num_joints=J, pelvis_index=0).eval()
    assert model.backbone.alg_confidences is None
    model.backbone = FakeBackbone(logits.flatten(0, 1))
    out = model(torch.zeros(B, V, 3, H, W), proj)
    assert torch.equal(out.confidences, torch.ones(B, V, J))
    assert torch.allclose(out.keypoints_3d.double(), points, atol=0.05)


def test_ransac_net_rejects_an_outlier_view():
    B, V, J, H, W = 1, 4, 3, 192, 256
    proj, _, points, uv, _ = perfect_scene(B, V, J, H, W)
    uv_bad = uv.clone()
    uv_bad[:, 2] += 30.0
    logits = gaussian_logits(image_to_heatmap(uv_bad, 4, "exact"), H // 4, W // 4, 1.5, 100.0).float()
    model = build_model("tiny_ransac", num_joints=J, pelvis_index=0).eval()
    model.backbone = FakeBackbone(logits.flatten(0, 1))
    out = model(torch.zeros(B, V, 3, H, W), proj)
    assert out.inliers.shape == (B, V, J) and out.confidences is None
    assert (~out.inliers[:, 2]).all() and out.inliers[:, [0, 1, 3]].all()
    assert torch.allclose(out.keypoints_3d.double(), points, atol=0.1)


# ---------------------------------------------------------------- volumetric


def test_volumetric_net_recovers_points_from_perfect_features():
    # Features = Gaussian blobs at each joint's projection, 1x1 conv = identity, V2V replaced by a
    # sharpening scale: the summed volume peaks where the rays of all views meet.
    B, V, J, H, W, D = 1, 4, 3, 192, 256, 32
    proj, pelvis, points, uv, _ = perfect_scene(B, V, J, H, W)
    centres = image_to_heatmap(uv, 4, "exact").float()
    blobs = torch.exp(gaussian_logits(centres, H // 4, W // 4, 1.5, 1.0))
    model = build_model(
        "tiny_vol_sum",
        num_joints=J,
        pelvis_index=0,
        deconv_channels=J,
        volume_features=J,
        volume_size=D,
        cube_side=1000.0,
    ).eval()
    with torch.no_grad():
        model.process_features[0].weight.copy_(torch.eye(J)[:, :, None, None])
        model.process_features[0].bias.zero_()

    class Sharpen(nn.Module):
        # x5: where all four views agree the volume is 15 logits above any single ray, and the
        # resulting blob (~20 mm std) is still wide enough for a sub-voxel soft-argmax.
        def forward(self, v):
            return 5.0 * v

    model.backbone = FakeBackbone(blobs.flatten(0, 1))
    model.volume_net = Sharpen()
    out = model(torch.zeros(B, V, 3, H, W), proj, pelvis=pelvis)
    assert out.volumes.shape == (B, J, D, D, D) and out.cube_coords.shape == (B, D, D, D, 3)
    assert torch.allclose(out.volumes.sum(dim=(-3, -2, -1)), torch.ones(B, J), atol=1e-4)
    assert torch.allclose(out.pelvis, pelvis)
    error = (out.keypoints_3d.double() - points).norm(dim=-1)
    assert error.max() < 0.2 * 1000.0 / (D - 1), error  # a fifth of a voxel (32 mm)


def test_volumetric_net_with_known_pelvis_stays_in_the_cube():
    B, V = 2, 3
    model = build_model("tiny_vol_softmax").eval()
    config = model.config
    proj, pelvis = synthetic_rig(B, V, config.image_size, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        out = model(torch.randn(B, V, 3, *config.image_size), proj, pelvis=pelvis)
    D, J = config.volume_size, config.num_joints
    assert out.keypoints_3d.shape == (B, J, 3) and out.volumes.shape == (B, J, D, D, D)
    assert out.keypoints_2d.shape == (B, V, J, 2) and out.heatmaps.shape == (B, V, J, 16, 16)
    assert out.valid.all()
    offset = (out.keypoints_3d - pelvis[:, None]).abs()
    assert (offset <= config.cube_side / 2 + 1e-3).all()
    assert torch.allclose(out.cube_coords.mean(dim=(1, 2, 3)), pelvis, atol=1e-2)
    corner = out.cube_coords[:, 0, 0, 0]
    assert torch.allclose(
        (out.cube_coords[:, -1, -1, -1] - corner).abs(), torch.full((B, 3), config.cube_side), atol=1e-2
    )

    # A rotated cube keeps its centre; rotation is about the vertical (z) axis.
    rotated = model(
        torch.randn(B, V, 3, *config.image_size), proj, pelvis=pelvis, cube_rotation=torch.tensor([0.3, -1.0])
    )
    assert torch.allclose(rotated.cube_coords.mean(dim=(1, 2, 3)), pelvis, atol=1e-2)
    assert torch.allclose(rotated.cube_coords[..., 2], out.cube_coords[..., 2], atol=1e-3)


def test_volumetric_pelvis_from_the_same_pass():
    B, V = 1, 4
    model = build_model("tiny_vol_sum").eval()
    config = model.config
    proj, _ = synthetic_rig(B, V, config.image_size, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        out = model(torch.randn(B, V, 3, *config.image_size), proj)
    expected = triangulate_dlt(out.keypoints_2d[:, :, config.pelvis_index], proj).points
    assert torch.allclose(out.pelvis, expected, rtol=1e-4, atol=1e-2)
    assert torch.allclose(out.cube_coords.mean(dim=(1, 2, 3)), out.pelvis, atol=1e-2)


def test_volumetric_conventions_reach_the_geometry(monkeypatch):
    seen = {}
    real_unproject, real_rescale = (
        triangulation_nets.unproject_features,
        triangulation_nets.pixel_rescale_matrix,
    )

    def spy_unproject(*args, **kwargs):
        seen["sampling"] = kwargs.get("sampling")
        seen["proj"] = args[1]
        return real_unproject(*args, **kwargs)

    def spy_rescale(sx, sy, convention, **kwargs):
        seen["rescale"] = (sx, sy, convention)
        return real_rescale(sx, sy, convention, **kwargs)

    monkeypatch.setattr(triangulation_nets, "unproject_features", spy_unproject)
    monkeypatch.setattr(triangulation_nets, "pixel_rescale_matrix", spy_rescale)
    for convention in ("published", "exact"):
        model = build_model("tiny_vol_softmax", pixel_convention=convention).eval()
        proj, pelvis = synthetic_rig(1, 2, (64, 64))
        with torch.no_grad():
            model(torch.randn(1, 2, 3, 64, 64), proj, pelvis=pelvis)
        assert seen["sampling"] == convention and seen["rescale"] == (0.25, 0.25, convention)
        assert torch.allclose(seen["proj"], real_rescale(0.25, 0.25, convention, dtype=proj.dtype) @ proj)


# ---------------------------------------------------------------- gradients, masks, autocast


@pytest.mark.parametrize("preset", ["tiny_alg", "tiny_vol_conf"])
def test_gradients_reach_the_images(preset):
    model = build_model(preset).train()
    config = model.config
    B, V = 2, 3
    proj, pelvis = synthetic_rig(B, V, config.image_size, generator=torch.Generator().manual_seed(0))
    images = torch.randn(B, V, 3, *config.image_size, requires_grad=True)
    out = model(images, proj, pelvis=pelvis)  # the algebraic net ignores the pelvis
    assert out.valid.all()
    out.keypoints_3d.sum().backward()
    assert torch.isfinite(images.grad).all() and images.grad.abs().sum() > 0
    assert (
        torch.isfinite(model.backbone.conv1.weight.grad).all()
        and model.backbone.conv1.weight.grad.abs().sum() > 0
    )
    if config.method == "volumetric":
        assert model.volume_net.output_layer.weight.grad.abs().sum() > 0
        assert model.backbone.vol_confidences.head[4].weight.grad.abs().sum() > 0
    else:
        assert model.backbone.alg_confidences.head[4].weight.grad.abs().sum() > 0


@pytest.mark.parametrize("preset", ["tiny_alg", "tiny_vol_softmax"])
def test_masked_view_garbage_does_not_change_the_result(preset):
    model = build_model(preset).eval()
    config = model.config
    B, V = 2, 4
    proj, pelvis = synthetic_rig(B, V, config.image_size, generator=torch.Generator().manual_seed(0))
    images = torch.randn(B, V, 3, *config.image_size)
    mask = torch.tensor([[True, True, False, True], [True, True, True, True]])
    garbage, garbage_proj = images.clone(), proj.clone()
    garbage[0, 2], garbage_proj[0, 2] = float("nan"), float("nan")
    with torch.no_grad():
        masked = model(garbage, garbage_proj, pelvis=pelvis, view_mask=mask)
        full = model(images, proj, pelvis=pelvis)
        three = model(images[:1, [0, 1, 3]], proj[:1, [0, 1, 3]], pelvis=pelvis[:1])
    assert masked.valid.all()
    assert torch.allclose(masked.keypoints_3d[0], three.keypoints_3d[0], atol=1e-2)
    assert torch.allclose(masked.keypoints_3d[1], full.keypoints_3d[1], atol=1e-2)
    assert (
        torch.isnan(masked.keypoints_2d[0, 2]).all()
        and torch.isfinite(masked.keypoints_2d[0, [0, 1, 3]]).all()
    )
    if config.method == "algebraic":
        assert (masked.confidences[0, 2] == 0).all()
        assert torch.allclose(masked.confidences[0, [0, 1, 3]], three.confidences[0], atol=1e-6)


@pytest.mark.parametrize("preset", ["tiny_alg", "tiny_vol_sum"])
def test_samples_without_enough_views_are_invalid(preset):
    model = build_model(preset).eval()
    proj, pelvis = synthetic_rig(3, 2, (64, 64), generator=torch.Generator().manual_seed(0))
    mask = torch.tensor([[False, False], [True, False], [True, True]])
    with torch.no_grad():
        out = model(torch.randn(3, 2, 3, 64, 64), proj, pelvis=pelvis, view_mask=mask)
    # No view: nothing. One view: no DLT, but the volumetric net still reads its cube.
    expected = [False, model.config.method == "volumetric", True]
    assert out.valid.all(dim=1).tolist() == expected and (out.valid.any(dim=1) == out.valid.all(dim=1)).all()
    assert (
        torch.isnan(out.keypoints_3d[~out.valid]).all() and torch.isfinite(out.keypoints_3d[out.valid]).all()
    )


def test_bad_inputs_raise():
    model = build_model("tiny_alg").eval()
    proj, _ = synthetic_rig(1, 2, (64, 64))
    with pytest.raises(ValueError, match="images"):
        model(torch.zeros(2, 3, 64, 64), proj)
    with pytest.raises(ValueError, match="multiples of 32"):
        model(torch.zeros(1, 2, 3, 60, 64), proj)
    with pytest.raises(ValueError, match="proj_matrices"):
        model(torch.zeros(1, 2, 3, 64, 64), proj[:, :1])
    with pytest.raises(ValueError, match="view_mask"):
        model(torch.zeros(1, 2, 3, 64, 64), proj, view_mask=torch.ones(1, 2))
    vol = build_model("tiny_vol_sum").eval()
    with pytest.raises(ValueError, match="pelvis"):
        vol(torch.zeros(1, 2, 3, 64, 64), proj, pelvis=torch.zeros(3))
    with pytest.raises(TypeError):  # everything after proj_matrices is keyword-only
        vol(torch.zeros(1, 2, 3, 64, 64), proj, torch.zeros(1, 3))


def test_every_net_has_the_same_keyword_only_signature():
    # Callers never branch on the method or the backbone: every net's forward takes the same arguments.
    signatures = {key: inspect.signature(spec.net_class.forward) for key, spec in NET_SPECS.items()}
    reference = signatures[("resnet", "algebraic")]
    assert all(sig == reference for sig in signatures.values()), signatures
    params = list(reference.parameters.values())
    assert [p.name for p in params[:3]] == ["self", "images", "proj_matrices"]
    assert all(p.kind is inspect.Parameter.KEYWORD_ONLY and p.default is None for p in params[3:])
    assert {p.name for p in params[3:]} == {"pelvis", "view_mask", "cube_rotation", "generator", "prior"}
    assert set(METHODS) == set(METHOD_SPECS) == {method for _, method in NET_SPECS}
    with pytest.raises(ValueError, match="method"):
        method_spec("dlt")


@pytest.mark.parametrize("preset", list(PRESETS))
def test_every_preset_builds_the_net_of_its_backbone_and_method(preset):
    """Every preset, BlazePose's included: the class its NET_SPECS entry names, its own config, a
    cube exactly for the volumetric method."""
    config = PRESETS[preset]
    spec = net_spec(config)
    assert spec is NET_SPECS[(config.backbone, config.method)]
    model = build_model(preset)
    assert type(model) is spec.net_class and model.config == config
    assert model.uses_cube == spec.uses_cube == (config.method == "volumetric")


@pytest.mark.parametrize("preset", [name for name in PRESETS if name.startswith("tiny_")])
def test_every_preset_net_takes_the_common_keyword_call(preset):
    model = build_model(preset).eval()
    config = model.config
    assert isinstance(model, net_spec(config).net_class)
    assert model.uses_cube == net_spec(config).uses_cube == (config.method == "volumetric")
    B, V = 2, 3
    proj, pelvis = synthetic_rig(B, V, config.image_size, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        out = model(
            torch.randn(B, V, 3, *config.image_size),
            proj,
            pelvis=pelvis,
            view_mask=torch.ones(B, V, dtype=torch.bool),
            cube_rotation=torch.zeros(B),
            generator=torch.Generator().manual_seed(1),
        )
    assert isinstance(out, TriangulationOutput)
    assert out.keypoints_3d.shape == (B, config.num_joints, 3)
    assert out.valid.shape == (B, config.num_joints)
    if model.uses_cube:
        assert torch.allclose(out.pelvis, pelvis)  # the cube sits where it was told


def test_bf16_autocast_keeps_geometry_in_float32():
    model = build_model("tiny_vol_softmax").eval()
    proj, pelvis = synthetic_rig(1, 3, (64, 64), generator=torch.Generator().manual_seed(0))
    images = torch.randn(1, 3, 3, 64, 64)
    with torch.no_grad():
        ref = model(images, proj, pelvis=pelvis)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            out = model(images, proj, pelvis=pelvis)
    assert out.keypoints_3d.dtype == torch.float32 and out.keypoints_2d.dtype == torch.float32
    assert out.valid.all()
    # Same cube, same coordinates; the V2V's bf16 rounding moves a random net's output a little.
    assert (out.keypoints_3d - ref.keypoints_3d).norm(dim=-1).max() < 0.1 * model.config.cube_side


def test_benchmark_rows():
    rows = benchmark_preset("tiny_vol_sum", views=2, repeats=1, warmup=0, threads=1)
    assert [r["dtype"] for r in rows] == ["fp32", "bf16"]
    for r in rows:
        assert r["total_ms"] > 0 and r["backbone_ms"] > 0 and r["v2v_ms"] > 0 and r["unproject_ms"] > 0
        assert r["backbone_ms"] + r["v2v_ms"] + r["unproject_ms"] <= r["total_ms"] + 1e-6
        assert math.isfinite(r["max_diff"]) and r["unit"] == "mm" and r["cpu_ms"] > 0
    assert rows[0]["max_diff"] == 0.0 and rows[0]["heatmap_rel_error"] == 0.0
    assert rows[1]["heatmap_rel_error"] > 0  # bf16 did run in bf16


def test_one_vocabulary_of_weights(tmp_path):
    """'shipped', 'random' or a file: for PipelineConfig.weights as for the node's parameter."""
    from lt_core.models import resolve_weights
    from lt_core.models.weights import DEFAULT_WEIGHTS_DIR
    from lt_core.pipeline import PipelineConfig, PosePipeline

    shipped = DEFAULT_WEIGHTS_DIR / "live_alg.pth"
    assert resolve_weights("live_alg", "shipped") == (str(shipped) if shipped.is_file() else None)
    assert resolve_weights("tiny_alg", "shipped") is None  # none ship: a random initialisation
    assert resolve_weights("blazepose_vol_softmax", "shipped") is None  # built with its weights
    assert resolve_weights("live_alg", "random") is None and resolve_weights(None, "random") is None
    own = tmp_path / "mine.pth"
    own.write_bytes(b"x")
    assert resolve_weights("tiny_alg", str(own)) == str(own) == resolve_weights(None, str(own))
    with pytest.raises(FileNotFoundError, match="weights file not found"):
        resolve_weights("tiny_alg", str(tmp_path / "none.pth"))
    with pytest.raises(ValueError, match="comes with its trained weights"):
        resolve_weights("blazepose_alg", str(own))
    for bad in ("", None):
        with pytest.raises(ValueError, match="weights must be 'shipped', 'random' or a weights file"):
            resolve_weights("tiny_alg", bad)
    assert PipelineConfig().weights == "random"
    with pytest.raises(ValueError, match="weights must be"):
        PosePipeline(PipelineConfig(model="tiny_alg", weights=None))
