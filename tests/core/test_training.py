"""Training through its real path: generated multi-camera data of the CMU training motion, the
Human3.6M-format dataset reader, the paper's losses, Adam, checkpoints; resume and DDP."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import yaml

from lt_core.models import build_model, load_weights
from lt_core.synth.generate import generate_dataset
from lt_core.training import TrainConfig, train

TINY = {"image_size": (64, 64)}


@pytest.fixture(scope="module")
def dataset_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth")
    generate_dataset(root, motion="01_01", frames=6, rig="h36m", num_rigs=2, seed=0, image_size=(160, 160),
                     progress=False)
    return root


def _config(root, out, **kw) -> TrainConfig:
    values = dict(
        name="t", model="tiny_alg", out_dir=str(out), seed=3, batch_size=2, epochs=50, max_steps=12, lr=1e-3,
        log_every=1, data={"root": str(root), "val_subjects": ["S2"], "min_views": 2, "every_nth_val": 1},
    )
    values.update(kw)
    return TrainConfig.from_mapping(values)


def _log(out):
    return [json.loads(line) for line in (Path(out) / "train_log.jsonl").read_text().splitlines()]


@pytest.mark.parametrize("preset", ["tiny_alg", "tiny_vol_softmax"])
def test_a_few_steps_reduce_the_loss(dataset_root, tmp_path, preset):
    # Six frames of one sequence, two batches per epoch: the loss must fall when the optimiser
    # works on the real losses.
    steps = 15
    cfg = _config(dataset_root, tmp_path / "run", model=preset, max_steps=steps, batch_size=3, lr=1e-3,
                  lr_volume=1e-2, pelvis_jitter_mm=0.0,
                  data={"root": str(dataset_root), "train_subjects": ["S1"], "min_views": 4,
                        "box_jitter": False, "cube_rotation": False})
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


def test_ddp_with_two_gloo_processes(dataset_root, tmp_path):
    cfg_path = tmp_path / "ddp.yaml"
    out = tmp_path / "ddp"
    cfg_path.write_text(yaml.safe_dump({
        "model": "tiny_alg", "out_dir": str(out), "batch_size": 2, "epochs": 5, "max_steps": 3, "log_every": 1,
        "data": {"root": str(dataset_root), "val_subjects": ["S2"], "every_nth_val": 2},
    }))
    env = dict(os.environ, OMP_NUM_THREADS="1", MASTER_ADDR="127.0.0.1")
    proc = subprocess.run(
        [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port", "29531",
         "-m", "lt_core.training.cli", "--config", str(cfg_path), "--no-progress"],
        env=env, capture_output=True, text=True, timeout=600,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    log = _log(out)
    assert [r["step"] for r in log if "loss" in r] == [1, 2, 3]  # rank 0 writes alone
    assert (out / "weights.pth").is_file()
    summary = json.loads(proc.stdout[proc.stdout.index("{"):proc.stdout.rindex("}") + 1])
    assert summary["val"]["samples"] > 0


@pytest.mark.parametrize("path", sorted((Path(__file__).resolve().parents[2] / "config" / "models").glob("*.yaml")),
                         ids=lambda p: p.name)
def test_shipped_training_configs_are_valid(path):
    cfg = TrainConfig.from_yaml(path)
    assert cfg.model == path.stem


def test_validation_on_the_held_out_motion(dataset_root, tmp_path):
    held_out = tmp_path / "held_out"
    generate_dataset(held_out, motion="01_03", frames=3, rig="h36m", num_rigs=1, seed=1, image_size=(160, 160),
                     progress=False)
    cfg = _config(dataset_root, tmp_path / "run", max_steps=2,
                  data={"root": str(dataset_root), "val_root": str(held_out), "every_nth_val": 1})
    summary = train(cfg, progress=False)
    assert summary["val"]["samples"] == 3  # every frame of the held-out set, no training subject
