"""The repository root on ``sys.path`` (the study drivers in ``studies/`` are imported by tests);
the seeding and threads fixture is in the root ``conftest.py``, shared with the doctests."""
from __future__ import annotations

import contextlib
import io
import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)


@pytest.fixture(scope="session")
def swingup_demos(tmp_path_factory):
    """Two Pendulum-v1 episodes of the swing-up controller, recorded by ``sail-demos`` (its path)."""
    from torchrl_sail.demos import main as record_main

    path = tmp_path_factory.mktemp("demos") / "pendulum"
    with contextlib.redirect_stdout(io.StringIO()):
        record_main(["--env", "Pendulum-v1", "--expert", "torchrl_sail.demos:pendulum_swingup", "--episodes", "2",
                     "--out", str(path)])
    return path
