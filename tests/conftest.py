"""Shared test setup: single-threaded torch and the package on ``sys.path``."""
from __future__ import annotations

import os
import sys

import pytest
import torch

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

# Two shared cores: tiny models are much slower with more than one thread.
torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _single_thread_and_seed():
    """Every test starts single-threaded (collectors may change it) and seeded."""
    torch.set_num_threads(1)
    torch.manual_seed(0)
    yield
    torch.set_num_threads(1)
