"""Shared test setup for the tests and the docstring examples: single-threaded torch, seeded."""
from __future__ import annotations

import pytest
import torch

# Two shared cores: tiny models are much slower with more than one thread.
torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _single_thread_and_seed():
    """Every test and doctest starts single-threaded (collectors may change it) and seeded, so its
    result does not depend on which tests ran before it in the same worker."""
    torch.set_num_threads(1)
    torch.manual_seed(0)
    yield
    torch.set_num_threads(1)
