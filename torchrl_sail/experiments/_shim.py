"""What the deprecated ``experiments`` modules share."""
from __future__ import annotations

import warnings


def deprecated_module(old: str, new: str) -> None:
    warnings.warn(f"{old} is deprecated; import from {new}", DeprecationWarning, stacklevel=3)


def run(cfg, run_dir: str, logger=None) -> dict:
    """The old ``experiments.<domain>.run(cfg, run_dir, logger)``: the app's run, no results file."""
    from ..app import run_experiment

    return run_experiment(cfg, run_dir, logger=logger)
