"""Adapters to TorchRL's own training machinery."""
from .torchrl_trainer import SAILOptimizationStepper

__all__ = ["SAILOptimizationStepper"]
