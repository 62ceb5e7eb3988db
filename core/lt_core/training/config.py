"""Training configuration (``config/models/<preset>.yaml``), validated on load."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from ..models import get_config

# "auto": bf16 where the device computes it natively (lt_core.precision), else none.
AMP_MODES = ("none", "auto", "bf16", "fp16")
PELVIS_SOURCES = ("gt", "model")
LR_SCHEDULES = ("constant", "cosine")


@dataclass
class DataConfig:
    """A dataset in the Human3.6M-as-prepared format (real Human3.6M or ``lt-synth`` output)."""

    root: str = ""
    labels: str = ""  # default: <root>/human36m-multiview-labels-GTbboxes.npy
    train_subjects: list = field(default_factory=list)  # empty: every subject not in val_subjects
    val_subjects: list = field(default_factory=list)  # with val_root: empty means all of its subjects
    # Validation on another dataset, e.g. the held-out motion (lt-synth --motion 01_03).
    val_root: str = ""
    val_labels: str = ""
    undistorted: bool = False  # False: raw images, undistorted with the camera model
    every_nth_train: int = 1
    every_nth_val: int = 5  # the paper evaluates every fifth frame
    exclude_damaged_val: bool = True
    num_workers: int = 0
    # Augmentation (training only): random view subsets and counts, box jitter, whole frames,
    # cube rotation about the vertical axis (nets that use a cube: the volumetric one).
    min_views: int = 2
    max_views: int | None = None
    box_jitter: bool = True
    p_whole_frame: float = 0.0
    cube_rotation: bool = True


@dataclass
class TrainConfig:
    name: str = "run"
    model: str = "tiny_alg"
    model_overrides: dict = field(default_factory=dict)
    init_weights: str | None = None  # e.g. an algebraic model to seed a volumetric one (non-strict)
    data: DataConfig = field(default_factory=DataConfig)
    out_dir: str = "runs/run"
    seed: int = 0
    device: str = "auto"  # "auto": CUDA when present
    amp: str = "none"  # "auto", "bf16" (CPU with AMX / CUDA) or "fp16" (CUDA)
    batch_size: int = 8
    epochs: int = 1
    max_steps: int | None = None  # stop early after this many optimiser steps
    lr: float = 1e-5  # backbone (and the whole algebraic model), the paper's algebraic setting
    lr_volume: float = 1e-3  # volumetric part: feature 1x1 conv and V2V
    lr_schedule: str = "constant"  # or "cosine": decay to lr_final_factor x lr over the run
    lr_final_factor: float = 0.01
    warmup_steps: int = 0  # linear warm-up of the learning rates
    triangulation_loss_weight: float = 1.0  # the paper's 3D loss; 0: 2D only (pretraining a backbone)
    # 2D supervision for backbones trained from scratch (the paper starts from a COCO-trained one):
    loss_2d_weight: float = 0.0  # > 0: add the L1 of the soft-argmax 2D joints (crop pixels)
    heatmap_loss_weight: float = 0.0  # > 0: add the heatmap MSE against Gaussians ("simple baselines")
    heatmap_sigma: float = 1.5  # of those Gaussians, heatmap pixels
    soft_mse_threshold: float = 400.0  # cm^2 (coordinates scaled by 0.1)
    volumetric_beta: float = 0.01
    pelvis_source: str = "gt"  # cube centre while training: ground truth (+ jitter) or the model's own
    pelvis_jitter_mm: float = 100.0  # so the net tolerates a pelvis off by a few centimetres
    log_every: int = 10
    val_every: int = 0  # steps; 0: at the end of each epoch
    checkpoint_every: int = 0  # steps; 0: at the end of each epoch only
    val_max_samples: int | None = None

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> TrainConfig:
        values = dict(values)
        data = values.pop("data", {}) or {}
        _check_keys(values, cls, "training config")
        _check_keys(data, DataConfig, "training config 'data'")
        cfg = cls(**values, data=DataConfig(**data))
        cfg.validate()
        return cfg

    @classmethod
    def from_yaml(cls, path: str | Path) -> TrainConfig:
        import yaml

        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"training config {path} does not exist")
        try:
            values = yaml.safe_load(path.read_text()) or {}
        except yaml.YAMLError as exc:
            raise ValueError(f"training config {path} is not valid YAML: {exc}") from exc
        try:
            return cls.from_mapping(values)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"training config {path}: {exc}") from exc

    def validate(self) -> None:
        get_config(self.model, **self.model_overrides)
        if self.amp not in AMP_MODES:
            raise ValueError(f"amp must be one of {AMP_MODES}, got {self.amp!r}")
        if self.pelvis_source not in PELVIS_SOURCES:
            raise ValueError(f"pelvis_source must be one of {PELVIS_SOURCES}, got {self.pelvis_source!r}")
        for name in ("batch_size", "epochs", "log_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.lr <= 0 or self.lr_volume <= 0:
            raise ValueError("learning rates must be positive")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"lr_schedule must be one of {LR_SCHEDULES}, got {self.lr_schedule!r}")
        if not 0 <= self.lr_final_factor <= 1:
            raise ValueError(f"lr_final_factor must be in [0, 1], got {self.lr_final_factor}")
        for name in ("warmup_steps", "checkpoint_every", "val_every"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("loss_2d_weight", "heatmap_loss_weight", "triangulation_loss_weight"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {getattr(self, name)}")
        if not (math.isfinite(self.heatmap_sigma) and self.heatmap_sigma > 0):
            raise ValueError(f"heatmap_sigma must be a positive number, got {self.heatmap_sigma}")
        if not self.data.root:
            raise ValueError("data.root is required")

    def to_dict(self) -> dict:
        return asdict(self)


def _check_keys(values: Mapping, cls, where: str) -> None:
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ValueError(f"unknown {where} setting(s) {unknown}; valid: {sorted(known)}")
