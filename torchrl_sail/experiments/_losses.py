"""The two SAIL losses built from an ``algo`` config group (shared by the domains)."""
from __future__ import annotations

from ..objectives import SAILObjective, StateDistGradLoss

__all__ = ["sail_losses"]


def sail_losses(actor, grad_net, algo) -> tuple[StateDistGradLoss, SAILObjective]:
    """``(StateDistGradLoss, SAILObjective)`` for ``actor`` and ``f_w = grad_net`` from ``algo``'s
    ``gamma``, ``state_coef``, ``prior_weight``, ``mu_mode`` and ``mu_decay``."""
    td_loss = StateDistGradLoss(grad_net, actor, gamma=float(algo.gamma))
    objective = SAILObjective(actor, grad_net, state_coef=float(algo.state_coef),
                              prior_weight=float(algo.prior_weight), mu_mode=str(algo.mu_mode),
                              mu_decay=float(algo.mu_decay))
    return td_loss, objective
