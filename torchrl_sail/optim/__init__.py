"""Optimisers for SAIL's many tiny updates (plain ``torch.optim.Optimizer`` subclasses)."""
from .flat_rmsprop import FlatRMSprop

__all__ = ["FlatRMSprop"]
