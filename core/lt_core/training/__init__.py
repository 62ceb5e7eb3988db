"""Training and evaluation of the triangulation models (``lt-train``)."""

from .config import DataConfig, TrainConfig
from .trainer import compute_loss, evaluate, train

__all__ = ["DataConfig", "TrainConfig", "compute_loss", "evaluate", "train"]
