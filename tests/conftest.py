"""Shared pytest setup: deterministic, single-threaded torch so parallel workers do not fight."""

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
import pytest

try:
    import torch

    torch.set_num_threads(1)
except ImportError:  # the ROS-side tests do not all need torch
    torch = None


@pytest.fixture
def rng():
    return np.random.default_rng(0)


@pytest.fixture(autouse=True)
def _seed_torch():
    if torch is not None:
        torch.manual_seed(0)
