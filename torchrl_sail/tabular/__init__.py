"""Tabular MDPs: the model, its batched TorchRL env and exact references."""
from .mdp import MDPValidationError, TabularMDP
from .exact import (
    ChainError,
    finite_horizon_return,
    grad_log_stationary,
    policy_chain,
    softmax_scores,
    stationary_distribution,
    td_fixed_point,
    value_iteration,
)
from .env import TabularEnv
from .restart_chain import RestartChain
from .random import random_mdp
from .rollout import EpisodeStats, sample_episodes

__all__ = [
    "TabularMDP",
    "MDPValidationError",
    "ChainError",
    "TabularEnv",
    "RestartChain",
    "finite_horizon_return",
    "grad_log_stationary",
    "policy_chain",
    "softmax_scores",
    "stationary_distribution",
    "td_fixed_point",
    "value_iteration",
    "random_mdp",
    "sample_episodes",
    "EpisodeStats",
]
