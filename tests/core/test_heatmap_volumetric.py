"""HeatmapVolumetricNet: the volumetric model on per-joint evidence maps, and its training step."""

from __future__ import annotations

import dataclasses
import json

import pytest
import torch

from lt_core.models.heatmap_volumetric import (
    HeatmapVolumetricConfig,
    HeatmapVolumetricNet,
    load_heatmap_volumetric,
    save_heatmap_volumetric,
)
from lt_core.synth.evidence import ErrorModel, EvidenceSimulator
from lt_core.training.evidence_train import evaluate_batches, fine_of_batch, train_step

TINY = HeatmapVolumetricConfig(
    volume_size=16, cube_side=2000.0, v2v_front_channels=4, v2v_channels=(4, 8), evidence_skip_gain=40.0
)
ZERO = ErrorModel.noiseless(occlusion_amplitude=1.0, occlusion_spread=1.0)


@pytest.fixture(scope="module")
def batch():
    sim = EvidenceSimulator("01_01", max_views=4, error_model=ZERO, h36m_share=1.0, spread_scale_range=(1, 1))
    return sim.batch(2, seed=1)


@pytest.mark.parametrize("aggregation", ["softmax", "sum", "conf"])
def test_forward_shapes_and_aggregations(batch, aggregation):
    torch.manual_seed(0)
    net = HeatmapVolumetricNet(TINY, volume_aggregation=aggregation).eval()
    with torch.no_grad():
        out = net(batch.evidence, batch.proj, pelvis=batch.pelvis, view_mask=batch.view_mask,
                  confidences=batch.confidences)  # fmt: skip
    assert out.keypoints_3d.shape == (2, 17, 3) and out.valid.all()
    assert out.volumes.shape == (2, 17, 16, 16, 16) and out.cube_coords.shape == (2, 16, 16, 16, 3)
    assert out.keypoints_2d.shape == (2, 4, 17, 2) and out.heatmaps.shape == batch.evidence.shape
    assert torch.allclose(out.volumes.sum((-3, -2, -1)), torch.ones(2, 17), atol=1e-4)
    if aggregation == "conf":
        other = batch.confidences.clone()
        other[:, 0] *= 0.01
        with torch.no_grad():
            moved = net(batch.evidence, batch.proj, pelvis=batch.pelvis, view_mask=batch.view_mask,
                        confidences=other).keypoints_3d  # fmt: skip
        assert not torch.allclose(moved, out.keypoints_3d)


def test_view_mask_ignores_masked_views(batch):
    net = HeatmapVolumetricNet(TINY).eval()
    mask = batch.view_mask.clone()
    mask[:, 1] = False
    ev, proj = batch.evidence.clone(), batch.proj.clone()
    with torch.no_grad():
        a = net(ev, proj, pelvis=batch.pelvis, view_mask=mask).keypoints_3d
        ev[:, 1] = torch.rand_like(ev[:, 1])
        proj[:, 1] = float("nan")
        b = net(ev, proj, pelvis=batch.pelvis, view_mask=mask).keypoints_3d
    assert torch.equal(a, b)
    bad = batch.pelvis.clone()
    bad[0] = float("nan")
    with torch.no_grad():
        out = net(batch.evidence, batch.proj, pelvis=bad, view_mask=batch.view_mask)
    assert not out.valid[0].any() and out.valid[1].all() and torch.isnan(out.keypoints_3d[0]).all()


def test_perfect_evidence_recovers_joints_within_a_voxel(batch):
    net = HeatmapVolumetricNet(TINY, volume_aggregation="sum").eval()  # zero V2V output at init
    with torch.no_grad():
        out = net(batch.evidence, batch.proj, pelvis=batch.pelvis, view_mask=batch.view_mask)
    voxel = TINY.cube_side / (TINY.volume_size - 1)
    err = (out.keypoints_3d - batch.joints).norm(dim=-1)
    assert float(err.max()) < voxel, err


def test_gradients_flow_and_weights_round_trip(batch, tmp_path):
    torch.manual_seed(0)
    net = HeatmapVolumetricNet(TINY)
    out = net(batch.evidence, batch.proj, pelvis=batch.pelvis, view_mask=batch.view_mask,
              cube_rotation=torch.tensor([0.3, 1.2]))  # fmt: skip
    (out.keypoints_3d - batch.joints).abs().mean().backward()
    assert net.skip_gain.grad.abs().sum() > 0
    assert net.volume_net.output_layer.weight.grad.abs().sum() > 0
    path = tmp_path / "w.pth"
    save_heatmap_volumetric(net, path)
    loaded = load_heatmap_volumetric(path, aggregation="sum")
    assert loaded.config == dataclasses.replace(TINY, volume_aggregation="sum")


def test_short_training_reduces_the_loss():
    em = dataclasses.replace(ZERO, spread=(0.03,) * 17, gross_rate=0.05)
    sim = EvidenceSimulator("01_01", max_views=4, error_model=em, h36m_share=1.0)
    fixed = sim.batch(2, seed=4)
    torch.manual_seed(0)
    net = HeatmapVolumetricNet(TINY)
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    rot = torch.zeros(2)
    losses = [train_step(net, opt, fixed, rot)["loss"] for _ in range(8)]
    assert losses[-1] < losses[0]


def test_fine_stage_of_a_batch_reads_exact_2d_joints_finer_than_the_voxels(batch):
    net = HeatmapVolumetricNet(TINY, volume_aggregation="sum").eval()
    with torch.no_grad():
        coarse = net(batch.evidence, batch.proj, pelvis=batch.pelvis, view_mask=batch.view_mask).keypoints_3d
        fine = fine_of_batch(coarse, batch)
        scores = evaluate_batches(net, [batch])
    coarse_err = (coarse - batch.joints).norm(dim=-1)
    fine_err = (fine - batch.joints).norm(dim=-1)
    # Noiseless 2D joints: the fine cubes land within a few mm, the 133 mm voxels do not.
    assert float(fine_err.median()) < 5.0 < float(coarse_err.median()), (fine_err, coarse_err)
    assert scores["val_fine_median"] < scores["val_median"] and scores["val_samples"] == 2


def test_training_cli_records_the_cube_it_was_asked_for(tmp_path):
    from lt_core.training import evidence_train

    out = tmp_path / "run"
    args = ["--out", str(out), "--steps", "2", "--batch-size", "1", "--val-batches", "1", "--max-views", "3"]
    assert evidence_train.main([*args, "--volume-size", "16", "--evidence-blur-sigma", "3.0"]) == 0
    loaded = load_heatmap_volumetric(out / "weights.pth")
    assert loaded.config.volume_size == 16 and loaded.config.evidence_blur_sigma == 3.0
    final = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()][-1]
    assert final["final"] and final["step"] == 2 and "val_fine_mpjpe" in final


@pytest.mark.parametrize("sigma", [1.5, 3.0])
def test_evidence_blur_equals_a_zero_padded_separable_convolution(sigma):
    import math

    import torch.nn.functional as F

    from lt_core.models.heatmap_volumetric import _blur

    maps = torch.rand(2, 3, 5, 64, 48, generator=torch.Generator().manual_seed(3))  # non-square
    radius = math.ceil(3 * sigma)
    x = torch.arange(-radius, radius + 1, dtype=maps.dtype)
    k = torch.exp(-0.5 * (x / sigma) ** 2)
    k = k / k.sum()
    flat = maps.reshape(-1, 1, 64, 48)
    flat = F.conv2d(
        F.conv2d(flat, k.view(1, 1, 1, -1), padding=(0, radius)), k.view(1, 1, -1, 1), padding=(radius, 0)
    )
    torch.testing.assert_close(_blur(maps, sigma), flat.view(maps.shape), atol=1e-6, rtol=0)
    # The mass that leaves the map through the edges is lost, as with zero padding.
    assert float(_blur(torch.ones(1, 64, 48), sigma).sum()) < 64 * 48
