"""Deprecated: use :mod:`torchrl_sail.domains.walker` (``sail domain=walker``)."""
from ..domains.walker import (  # noqa: F401
    ACT_DIM,
    OBS_DIM,
    WALKER_ACTION_SPEC,
    WALKER_ASSETS,
    WALKER_DEMO_PATH,
    WalkerCheckpointError,
    evaluate_failure_rate,
    gaussian_mlp,
    load_walker_demonstration,
    load_walker_policy,
    make_exploration_policy,
    make_walker_collector,
    make_walker_demonstration,
    make_walker_policy,
    save_walker_policy,
)
from ._shim import deprecated_module, run  # noqa: F401

deprecated_module("torchrl_sail.experiments.bipedal", "torchrl_sail.domains.walker")

__all__ = ["OBS_DIM", "ACT_DIM", "WALKER_ASSETS", "WALKER_DEMO_PATH", "WALKER_ACTION_SPEC", "make_walker_policy",
           "make_exploration_policy", "gaussian_mlp", "evaluate_failure_rate", "make_walker_collector",
           "make_walker_demonstration", "load_walker_demonstration", "save_walker_policy", "load_walker_policy",
           "WalkerCheckpointError", "run"]
