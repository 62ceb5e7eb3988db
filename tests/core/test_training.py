"""Training through its real path: generated multi-camera data of the CMU training motion, the
Human3.6M-format dataset reader, the paper's losses, Adam, checkpoints; resume and DDP."""

import json
from pathlib import Path

import pytest
import torch

from lt_core import precision
from lt_core.models import METHOD_SPECS, build_model, load_weights
from lt_core.synth.generate import generate_dataset
from lt_core.training import TrainConfig, train
from lt_core.training.trainer import TRIANGULATION_LOSSES, _autocast, learning_rate_factor, training_loss_of

TINY = {"image_size": (64, 64)}


@pytest.fixture(scope="module")
def dataset_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth")
    generate_dataset(
        root, motion="01_01", frames=6, rig="h36m", num_rigs=2, seed=0, image_size=(160, 160), progress=False
    )
    return root


def _config(root, out, **kw) -> TrainConfig:
    values = dict(
        name="t",
        model="tiny_alg",
        out_dir=str(out),
        seed=3,
        batch_size=2,
        epochs=50,
        max_steps=12,
        lr=1e-3,
        log_every=1,
        data={"root": str(root), "val_subjects": ["S2"], "min_views": 2, "every_nth_val": 1},
    )
    values.update(kw)
    return TrainConfig.from_mapping(values)


def _log(out):
    return [json.loads(line) for line in (Path(out) / "train_log.jsonl").read_text().splitlines()]


@pytest.mark.parametrize(
    "preset,extra",
    [
        ("tiny_alg", {}),
        ("tiny_vol_softmax", {}),
        # stage 1 of the shipped weights: 2D heatmaps only, no triangulation loss
        ("tiny_alg_noconf", {"triangulation_loss_weight": 0.0, "heatmap_loss_weight": 10.0}),
    ],
    ids=["alg", "vol", "2d_only"],
)
def test_a_few_steps_reduce_the_loss(dataset_root, tmp_path, preset, extra):
    # Six frames of one sequence, two batches per epoch: the loss must fall when the optimiser
    # works on the real losses.
    steps = 15
    cfg = _config(
        dataset_root,
        tmp_path / "run",
        model=preset,
        max_steps=steps,
        batch_size=3,
        lr=1e-3,
        lr_volume=1e-2,
        pelvis_jitter_mm=0.0,
        **extra,
        data={
            "root": str(dataset_root),
            "train_subjects": ["S1"],
            "min_views": 4,
            "box_jitter": False,
            "cube_rotation": False,
        },
    )
    summary = train(cfg, progress=False)
    assert summary["steps"] == steps
    losses = [r["loss"] for r in _log(cfg.out_dir) if "loss" in r]
    assert len(losses) == steps and all(map(lambda x: x == x, losses))  # finite
    first, last = sum(losses[:5]) / 5, sum(losses[-5:]) / 5
    assert last < 0.8 * first, (first, last)
    # The final weights load into a fresh model of the same preset.
    load_weights(build_model(preset), Path(cfg.out_dir) / "weights.pth")


def test_resumed_run_continues_exactly(dataset_root, tmp_path):
    straight = _config(dataset_root, tmp_path / "straight", max_steps=6)
    train(straight, progress=False)
    split = _config(dataset_root, tmp_path / "split", max_steps=3)
    train(split, progress=False)
    split.max_steps = 6
    train(split, progress=False)  # resumes from checkpoints/last.pth
    a = torch.load(Path(straight.out_dir) / "checkpoints/last.pth", weights_only=False)["model"]
    b = torch.load(Path(split.out_dir) / "checkpoints/last.pth", weights_only=False)["model"]
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    la = [r["loss"] for r in _log(straight.out_dir) if "loss" in r]
    lb = [r["loss"] for r in _log(split.out_dir) if "loss" in r]
    assert la == lb


def test_validation_is_logged_and_outputs_are_not_overwritten(dataset_root, tmp_path):
    cfg = _config(dataset_root, tmp_path / "v", max_steps=2, val_every=2)
    summary = train(cfg, progress=False)
    assert summary["val"]["samples"] > 0 and summary["val"]["mpjpe_mm"] > 0
    assert any("val" in r for r in _log(cfg.out_dir))
    other = tmp_path / "not_a_run"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError):
        train(_config(dataset_root, other), progress=False)
    assert (other / "notes.txt").read_text() == "mine"


def test_config_errors(tmp_path):
    with pytest.raises(ValueError, match="unknown training config"):
        TrainConfig.from_mapping({"modle": "tiny_alg", "data": {"root": "x"}})
    with pytest.raises(ValueError, match="unknown training config 'data'"):
        TrainConfig.from_mapping({"data": {"root": "x", "rooot": 1}})
    with pytest.raises(ValueError, match="amp"):
        TrainConfig.from_mapping({"amp": "fp8", "data": {"root": "x"}})
    with pytest.raises(ValueError, match="data.root"):
        TrainConfig.from_mapping({})
    with pytest.raises(ValueError, match="lr_schedule"):
        TrainConfig.from_mapping({"lr_schedule": "step", "data": {"root": "x"}})
    with pytest.raises(ValueError, match="loss_2d_weight"):
        TrainConfig.from_mapping({"loss_2d_weight": -1.0, "data": {"root": "x"}})


def test_each_method_names_its_training_loss(tmp_path):
    # The registry, not the trainer, says which loss a method trains with.
    for method, spec in METHOD_SPECS.items():
        assert spec.training_loss is None or spec.training_loss in TRIANGULATION_LOSSES, method
    assert training_loss_of(build_model("tiny_alg")) is TRIANGULATION_LOSSES["soft_mse"]
    assert training_loss_of(build_model("tiny_vol_sum")) is TRIANGULATION_LOSSES["l1_volume_ce"]
    with pytest.raises(ValueError, match="no trainable triangulation"):
        train(
            TrainConfig.from_mapping(
                {"model": "tiny_ransac", "out_dir": str(tmp_path), "data": {"root": "x"}}
            )
        )


@pytest.mark.parametrize("native", [False, True])
def test_amp_auto_is_bf16_only_where_native(monkeypatch, native):
    monkeypatch.setattr(precision, "cpu_has_bf16", lambda: native)
    cfg = TrainConfig.from_mapping({"amp": "auto", "data": {"root": "x"}})
    with _autocast(cfg, torch.device("cpu")):
        y = torch.randn(2, 4) @ torch.randn(4, 4)
    assert y.dtype == (torch.bfloat16 if native else torch.float32)


def test_learning_rate_schedule():
    cfg = TrainConfig.from_mapping(
        {"lr_schedule": "cosine", "warmup_steps": 10, "lr_final_factor": 0.1, "data": {"root": "x"}}
    )
    f = [learning_rate_factor(cfg, s, 110) for s in range(110)]
    assert f[0] == pytest.approx(0.1) and f[9] == pytest.approx(1.0)  # linear warm-up
    assert f[10] == pytest.approx(1.0) and f[60] == pytest.approx(0.55)  # cosine half-way
    assert f[-1] == pytest.approx(0.1, abs=1e-3) and all(a >= b for a, b in zip(f[10:], f[11:]))
    constant = TrainConfig.from_mapping({"data": {"root": "x"}})
    assert {learning_rate_factor(constant, s, 50) for s in range(50)} == {1.0}


def test_2d_loss_schedule_and_periodic_checkpoints(dataset_root, tmp_path, monkeypatch):
    # The from-scratch recipe of the shipped weights: 2D supervision added to the triangulation
    # loss, cosine schedule, a checkpoint every few steps; resuming continues exactly.
    kw = dict(
        max_steps=5,
        batch_size=2,
        loss_2d_weight=10.0,
        heatmap_loss_weight=10.0,
        lr_schedule="cosine",
        warmup_steps=1,
        checkpoint_every=2,
        epochs=2,
    )
    saved = []
    real_save = torch.save
    monkeypatch.setattr(
        "lt_core.training.trainer.torch.save",
        lambda obj, f, *a, **k: (saved.append(obj.get("step")), real_save(obj, f, *a, **k)),
    )
    straight = _config(dataset_root, tmp_path / "straight", **kw)
    train(straight, progress=False)
    assert saved[:4] == [2, 3, 4, 5]  # every 2 steps, plus the epoch ends (3 batches per epoch) and the end
    split = _config(dataset_root, tmp_path / "split", **{**kw, "max_steps": 2})
    train(split, progress=False)
    split.max_steps = 5
    train(split, progress=False)
    la = [r["loss"] for r in _log(straight.out_dir) if "loss" in r]
    lb = [r["loss"] for r in _log(split.out_dir) if "loss" in r]
    assert la == lb and len(la) == 5
    base = [r["loss"] for r in _log(_run_without_2d(dataset_root, tmp_path, kw)) if "loss" in r]
    assert base[0] < la[0]  # the same first batch: the 2D term adds to the loss


def _run_without_2d(root, tmp_path, kw):
    cfg = _config(
        root, tmp_path / "no2d", **{**kw, "loss_2d_weight": 0.0, "heatmap_loss_weight": 0.0, "max_steps": 1}
    )
    train(cfg, progress=False)
    return cfg.out_dir
