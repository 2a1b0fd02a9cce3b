"""Random ergodic tabular MDPs for tests, benchmarks and examples."""
from __future__ import annotations

import torch

from .mdp import TabularMDP

__all__ = ["random_mdp"]


def random_mdp(
    num_states: int, num_actions: int, *, seed: int = 0, concentration: float = 1.0, logit_scale: float = 1.0
) -> tuple[TabularMDP, torch.Tensor]:
    """A Dirichlet-random dense MDP (ergodic with probability 1) and random policy logits.

    Examples:
        >>> from torchrl_sail.tabular.random import random_mdp
        >>> mdp, logits = random_mdp(6, 3, seed=1)
        >>> mdp.num_states, tuple(logits.shape)
        (6, (6, 3))
    """
    gen = torch.Generator().manual_seed(seed)
    alpha = torch.full((num_states,), float(concentration), dtype=torch.float64)
    gamma = torch._standard_gamma(alpha.expand(num_states, num_actions, num_states).contiguous(), generator=gen)
    P = gamma / gamma.sum(-1, keepdim=True)
    initial = torch.full((num_states,), 1.0 / num_states, dtype=torch.float64)
    logits = logit_scale * torch.randn(num_states, num_actions, generator=gen)
    return TabularMDP.from_dense(P.float(), initial.float()), logits
