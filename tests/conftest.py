"""Shared test set-up: one thread (CI has 2 cores), float64 throughout."""

import os
import sys
from pathlib import Path

import pytest
import torch

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "research" / "configs"
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture
def configs_dir():
    return CONFIGS
