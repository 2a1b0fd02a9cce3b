"""TorchRL LossModules of SAIL (pure: no optimiser, no state written in ``forward``)."""
from .sail import SAILLoss
from .state_dist_grad import StateDistGradLoss

__all__ = ["SAILLoss", "StateDistGradLoss"]
