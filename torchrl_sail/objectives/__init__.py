"""TorchRL LossModules of SAIL (pure: no optimiser, no state written in ``forward``)."""
from ..updaters.divergence import TDDivergenceError  # re-exported: it used to live here
from .sail import SAILObjective
from .state_dist_grad import StateDistGradLoss

__all__ = ["SAILObjective", "StateDistGradLoss", "TDDivergenceError"]
