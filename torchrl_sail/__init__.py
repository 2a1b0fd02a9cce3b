"""torchrl-sail: State Aware Imitation Learning (Schroecker & Isbell, 2017) for TorchRL.

The public API:

* losses: :class:`StateDistGradLoss` (TD objective for ``f_w ~ grad log d^pi``),
  :class:`SAILObjective` (demo likelihood + state term + prior);
* networks: :func:`make_tabular_actor`, :func:`make_gaussian_actor`,
  :func:`make_tabular_grad_net`, :func:`make_mlp_grad_net`;
* per-sample scores: :func:`make_score_function`;
* updaters: :class:`SequentialTabularTD`, :class:`MinibatchTD`, :class:`StateDistMean`;
* the trainer: :class:`SAILTrainer`, :class:`SAILStep`, :class:`OnPolicySource`,
  :class:`EpisodeReplaySource` and the hooks in :mod:`torchrl_sail.trainer`;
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
from .trainer import EpisodeReplaySource, OnPolicySource, SAILStep, SAILTrainer
from .updaters import MinibatchTD, SequentialTabularTD, StateDistMean

__version__ = "0.1.0"

__all__ = [
    "DemonstrationError",
    "EpisodeReplaySource",
    "MinibatchTD",
    "OnPolicySource",
    "SAILStep",
    "SequentialTabularTD",
    "StateDistMean",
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
    "link_episode_restarts",
    "load_demonstrations",
    "make_gaussian_actor",
    "make_mlp_grad_net",
    "make_score_function",
    "make_tabular_actor",
    "make_tabular_grad_net",
    "save_demonstrations",
]
