"""Deprecated: use :mod:`torchrl_sail.domains.gym` (``sail domain=gym``)."""
from ..domains.gym import evaluate_return  # noqa: F401
from ._shim import deprecated_module, run  # noqa: F401

deprecated_module("torchrl_sail.experiments.gym", "torchrl_sail.domains.gym")

__all__ = ["evaluate_return", "run"]
