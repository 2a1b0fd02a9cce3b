"""TorchRL LossModules of SAIL."""
from .sail import SAILObjective
from .state_dist_grad import StateDistGradLoss, TDDivergenceError

__all__ = ["SAILObjective", "StateDistGradLoss", "TDDivergenceError"]
