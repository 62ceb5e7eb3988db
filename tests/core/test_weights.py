"""Checkpoint loading and saving: the layouts users' files come in, and clear failures."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from lt_core.models import (
    PoseResNet,
    WeightsMismatchError,
    build_model,
    load_weights,
    read_checkpoint,
    save_weights,
)

KEYS_DIR = Path(__file__).resolve().parents[1] / "data" / "reference_keys"


def randomised(model: torch.nn.Module, seed: int = 0) -> dict[str, torch.Tensor]:
    """A state dict of ``model``'s layout with values that differ from its initialisation."""
    g = torch.Generator().manual_seed(seed)
    return {
        k: (
            torch.randint(0, 100, v.shape, generator=g)
            if not v.is_floating_point()
            else torch.randn(v.shape, generator=g)
        )
        for k, v in model.state_dict().items()
    }


def assert_state_equal(model: torch.nn.Module, state: dict[str, torch.Tensor], atol: float = 0.0):
    sd = model.state_dict()
    assert set(sd) == set(state)
    for k, v in state.items():
        assert torch.allclose(sd[k].to(v.dtype), v, atol=atol, rtol=0), k


def test_save_load_round_trip(tmp_path):
    src = build_model("tiny_alg")
    state = randomised(src)
    src.load_state_dict(state)
    path = save_weights(src, tmp_path / "sub" / "w.pth", metadata={"epoch": 3})
    sd, meta, _ = read_checkpoint(path)
    assert meta["preset"] == "tiny_alg" and meta["epoch"] == 3 and meta["config"]["backbone_depth"] == 18
    dst = load_weights(build_model("tiny_alg"), path)
    assert_state_equal(dst, state)
    # Files of ours are plain data: loadable without unpickling code.
    raw = torch.load(path, weights_only=True)
    assert set(raw) == {"state_dict", "meta"}


def test_save_refuses_to_overwrite(tmp_path):
    model = build_model("tiny_alg_noconf")
    path = save_weights(model, tmp_path / "w.pth")
    with pytest.raises(FileExistsError, match="overwrite=True"):
        save_weights(model, path)
    save_weights(model, path, overwrite=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["w.pth"]  # no temporary left behind


def test_half_precision_file(tmp_path):
    src = build_model("tiny_vol_sum")
    state = randomised(src)
    src.load_state_dict(state)
    path = save_weights(src, tmp_path / "half.pth", half=True)
    sd, meta, _ = read_checkpoint(path)
    assert meta["half"] is True
    assert sd["backbone.conv1.weight"].dtype == torch.float16
    assert sd["backbone.bn1.num_batches_tracked"].dtype == torch.int64
    dst = load_weights(build_model("tiny_vol_sum"), path)
    assert dst.backbone.conv1.weight.dtype == torch.float32
    assert_state_equal(
        dst, state, atol=5e-3 * max(v.abs().max().item() for v in state.values() if v.is_floating_point())
    )
    # And the other way round: a float32 file into a float64 model.
    f64 = load_weights(build_model("tiny_vol_sum").double(), src.state_dict())
    assert f64.backbone.conv1.weight.dtype == torch.float64


@pytest.mark.parametrize("layout", ["module", "state_dict", "model", "module_in_state_dict"])
def test_wrapped_and_prefixed_files(tmp_path, layout):
    src = build_model("tiny_alg")
    state = randomised(src)
    prefixed = {f"module.{k}": v for k, v in state.items()}
    data = {
        "module": prefixed,
        "state_dict": {"state_dict": state, "epoch": 7},
        "model": {"model": state, "optimizer": {"lr": 1e-4}},
        "module_in_state_dict": {"state_dict": prefixed},
    }[layout]
    torch.save(data, tmp_path / "w.pth")
    assert_state_equal(load_weights(build_model("tiny_alg"), tmp_path / "w.pth"), state)
    assert_state_equal(load_weights(build_model("tiny_alg"), data), state)  # in memory too


def test_gpu_saved_file_loads_on_cpu(tmp_path, monkeypatch):
    # Write a file whose storages are tagged "cuda:0", exactly what a GPU run saves.
    src = build_model("tiny_alg_noconf")
    state = randomised(src)
    monkeypatch.setattr(torch.serialization, "location_tag", lambda storage: "cuda:0")
    torch.save(state, tmp_path / "gpu.pth")
    monkeypatch.undo()
    if not torch.cuda.is_available():
        with pytest.raises(RuntimeError, match="CUDA"):
            torch.load(tmp_path / "gpu.pth", weights_only=True)
    assert_state_equal(load_weights(build_model("tiny_alg_noconf"), tmp_path / "gpu.pth"), state)


def backbone_only_file(tmp_path, depth=18, deconv_channels=32, joints=20, prefix="module."):
    """A published-style backbone file: no 'backbone.' prefix, a larger joint set."""
    net = PoseResNet(depth, num_joints=joints, deconv_channels=deconv_channels)
    state = randomised(net, seed=5)
    torch.save({f"{prefix}{k}": v for k, v in state.items()}, tmp_path / "pose_resnet.pth")
    return tmp_path / "pose_resnet.pth", state


@pytest.mark.parametrize("preset", ["tiny_alg", "tiny_vol_conf"])
def test_backbone_only_file(tmp_path, preset):
    path, state = backbone_only_file(tmp_path)
    model = build_model(preset)
    before = {k: v.clone() for k, v in model.state_dict().items()}
    load_weights(model, path)
    after = model.state_dict()
    assert torch.equal(after["backbone.final_layer.weight"], state["final_layer.weight"][:17])
    assert torch.equal(after["backbone.final_layer.bias"], state["final_layer.bias"][:17])
    for k, v in state.items():
        if not k.startswith("final_layer."):
            assert torch.equal(after[f"backbone.{k}"], v), k
    untouched = [k for k in after if not k.startswith("backbone.") or "_confidences." in k]
    assert untouched and all(torch.equal(after[k], before[k]) for k in untouched)


def test_backbone_only_file_into_the_paper_model(tmp_path):
    # The released pose_resnet file against the real paper preset (built, never run).
    keys = {}
    for line in (KEYS_DIR / "alg_noconf_keys.txt").read_text().splitlines():
        k, s = line.split(" ", 1)
        keys[k[len("backbone.") :]] = tuple(int(x) for x in s.strip("()").split(",") if x.strip())
    keys["final_layer.weight"], keys["final_layer.bias"] = (20, 256, 1, 1), (20,)
    state = {
        k: torch.full(s, i % 97, dtype=torch.int64 if k.endswith("num_batches_tracked") else torch.float32)
        for i, (k, s) in enumerate(keys.items())
    }
    final = torch.arange(20 * 256, dtype=torch.float32).view(20, 256, 1, 1)
    state["final_layer.weight"] = final
    model = load_weights(build_model("paper_h36m_alg"), state)
    assert torch.equal(model.backbone.final_layer.weight, final[:17])
    assert torch.equal(model.backbone.layer4[2].bn3.running_var, state["layer4.2.bn3.running_var"])


def test_bare_backbone_takes_the_backbone_of_a_full_file():
    src = build_model("tiny_alg")
    state = randomised(src)
    net = load_weights(
        PoseResNet(
            18,
            deconv_channels=32,
            alg_confidence_outputs=17,
            confidence_conv_channels=(32, 32),
            confidence_fc_channels=(32, 32),
        ),
        state,
    )
    assert torch.equal(net.layer1[0].conv1.weight, state["backbone.layer1.0.conv1.weight"])


def test_mismatch_errors_name_file_and_keys(tmp_path):
    path = save_weights(build_model("tiny_alg"), tmp_path / "alg.pth")
    with pytest.raises(WeightsMismatchError) as err:
        load_weights(build_model("tiny_alg_noconf"), path)
    message = str(err.value)
    assert str(path) in message and "tiny_alg_noconf" in message
    assert "20 unexpected key(s)" in message and "backbone.alg_confidences.features.0.weight" in message
    assert isinstance(err.value, ValueError) and len(err.value.unexpected) == 20
    assert "saved from preset 'tiny_alg'" in message

    with pytest.raises(WeightsMismatchError, match=r"missing key\(s\).*process_features\.0\.weight"):
        load_weights(build_model("tiny_vol_softmax"), path)

    # Non-strict tolerates missing / unexpected keys, never a shape mismatch.
    noconf = build_model("tiny_alg_noconf")
    load_weights(noconf, path, strict=False)
    with pytest.raises(
        WeightsMismatchError,
        match=r"shape mismatch.*backbone\.conv1\.weight: file \(32, 3, 7, 7\) vs model \(64, 3, 7, 7\)",
    ):
        load_weights(
            build_model("tiny_alg"),
            save_weights(build_model("live_alg"), tmp_path / "live.pth"),
            strict=False,
        )


def test_backbone_only_mismatch(tmp_path):
    path, _ = backbone_only_file(tmp_path, deconv_channels=64)
    with pytest.raises(WeightsMismatchError, match="backbone-only.*shape mismatch.*deconv_layers"):
        load_weights(build_model("tiny_alg"), path)


def test_missing_and_unreadable_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.pth"):
        load_weights(build_model("tiny_alg"), tmp_path / "nope.pth")
    (tmp_path / "text.pth").write_text("not a checkpoint")
    with pytest.raises(ValueError, match="text.pth"):
        load_weights(build_model("tiny_alg"), tmp_path / "text.pth")
    torch.save({"state_dict": {"a": 1}}, tmp_path / "odd.pth")
    with pytest.raises(ValueError, match="not a tensor"):
        load_weights(build_model("tiny_alg"), tmp_path / "odd.pth")
