"""torchrl-sail: State Aware Imitation Learning (Schroecker & Isbell, 2017) for TorchRL.

The public API:

* losses: :class:`StateDistGradLoss` (TD objective for ``f_w ~ grad log d^pi``),
  :class:`SAILObjective` (demo likelihood + state term + prior);
* networks: :func:`make_tabular_actor`, :func:`make_gaussian_actor`,
  :func:`make_tabular_grad_net`, :func:`make_mlp_grad_net`;
* per-sample scores: :func:`make_score_function`;
* the trainer: :class:`SAILTrainer`, :class:`TrainerConfig`;
* tabular tools: :class:`TabularMDP`, :class:`TabularEnv` and the exact references
  in :mod:`torchrl_sail.tabular`.
"""
from .data import DemonstrationError, link_episode_restarts, load_demonstrations, save_demonstrations
from .modules import (
    GaussianMLP,
    TabularGradNet,
    TabularSoftmaxPolicy,
    make_gaussian_actor,
    make_mlp_grad_net,
    make_tabular_actor,
    make_tabular_grad_net,
)
from .objectives import SAILObjective, StateDistGradLoss, TDDivergenceError
from .scores import FuncScore, GaussianMLPScore, TabularSoftmaxScore, make_score_function
from .tabular import TabularEnv, TabularMDP
from .trainer import SAILTrainer, TrainerConfig

__version__ = "0.1.0"

__all__ = [
    "DemonstrationError",
    "FuncScore",
    "GaussianMLP",
    "GaussianMLPScore",
    "SAILObjective",
    "SAILTrainer",
    "StateDistGradLoss",
    "TDDivergenceError",
    "TabularEnv",
    "TabularGradNet",
    "TabularMDP",
    "TabularSoftmaxPolicy",
    "TabularSoftmaxScore",
    "TrainerConfig",
    "link_episode_restarts",
    "load_demonstrations",
    "make_gaussian_actor",
    "make_mlp_grad_net",
    "make_score_function",
    "make_tabular_actor",
    "make_tabular_grad_net",
    "save_demonstrations",
]
