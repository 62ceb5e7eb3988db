"""Training and evaluation of the triangulation models (``lt-train``)."""

from .config import DataConfig, TrainConfig
from .evaluation import camera_sweep, evaluate_methods, evaluation_table, predict
from .trainer import compute_loss, evaluate, train

__all__ = [
    "DataConfig",
    "TrainConfig",
    "camera_sweep",
    "compute_loss",
    "evaluate",
    "evaluate_methods",
    "evaluation_table",
    "predict",
    "train",
]
