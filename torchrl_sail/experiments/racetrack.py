"""Deprecated: use :mod:`torchrl_sail.domains.racetrack` (``sail domain=racetrack``)."""
from ..domains.racetrack import build_racetrack, evaluate_policy, oracle_demonstrations, uniform_episodes  # noqa: F401
from ._shim import deprecated_module, run  # noqa: F401

deprecated_module("torchrl_sail.experiments.racetrack", "torchrl_sail.domains.racetrack")

#: SAIL variants: on-policy, reuse of the last episodes, a fixed set of uniform-policy episodes.
SAIL_ALGOS = ("sail", "sail_reuse", "sail_uniform")

__all__ = ["build_racetrack", "oracle_demonstrations", "evaluate_policy", "uniform_episodes", "run", "SAIL_ALGOS"]
