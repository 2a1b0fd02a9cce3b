"""Optimisers for SAIL's many tiny updates (plain ``torch.optim.Optimizer`` subclasses)."""
from .flat_rmsprop import FlatRMSprop, rmsprop_update_

__all__ = ["FlatRMSprop", "rmsprop_update_"]
