"""Write an MDP file for `python -m torchrl_sail.verify` and check the estimator on it.

    python examples/verify_my_mdp.py my_mdp.pt
    python -m torchrl_sail.verify --mdp my_mdp.pt --transitions 500000
    python -m torchrl_sail.verify --mdp my_mdp.pt --behavior-logits-key behavior_logits
    python -m torchrl_sail.verify --mdp my_mdp.pt --behavior-logits-key behavior_logits --no-weights
"""
import sys

import torch

S, A = 12, 3
gen = torch.Generator().manual_seed(0)
transition = torch.rand(S, A, S, generator=gen) ** 3  # a skewed, ergodic chain
transition /= transition.sum(-1, keepdim=True)
logits = torch.randn(S, A, generator=gen)
torch.save({
    "transition": transition,
    "initial": torch.full((S,), 1.0 / S),
    "logits": logits,                                          # the target policy
    "behavior_logits": logits + torch.randn(S, A, generator=gen),  # a behaviour policy
}, sys.argv[1] if len(sys.argv) > 1 else "my_mdp.pt")
