"""torchrl-sail: State Aware Imitation Learning (Schroecker & Isbell, 2017) for TorchRL.

The public API:

* losses: :class:`StateDistGradLoss` (TD objective for ``f_w ~ grad log d^pi``),
  :class:`SAILLoss` (demo likelihood + state term + prior);
* networks: :func:`make_tabular_actor`, :func:`make_gaussian_actor`,
  :func:`make_tabular_grad_net`, :func:`make_mlp_grad_net`;
* per-sample scores: :func:`make_score_function`;
* updaters: :class:`SequentialTabularTD`, :class:`MinibatchTD`, :class:`StateDistMean`;
* optimisers: :class:`FlatRMSprop` (``torch.optim.RMSprop`` on one flat buffer);
* the trainer: :class:`SAILTrainer`, :class:`SAILStep`, :class:`OnPolicySource`,
  :class:`EpisodeReplaySource` and the hooks in :mod:`torchrl_sail.trainer`;
* tabular tools: :class:`TabularMDP`, :class:`TabularEnv` and the exact references
  in :mod:`torchrl_sail.tabular`.
"""
import importlib

# The public names, imported on first use (PEP 562): ``import torchrl_sail.app`` (the
# ``sail`` command) does not pay for TorchRL's import before it has checked the config.
_EXPORTS = {
    "DemonstrationError": ".data", "link_episode_restarts": ".data", "load_demonstrations": ".data",
    "save_demonstrations": ".data",
    "GaussianMLP": ".modules", "TabularGradNet": ".modules", "TabularSoftmaxPolicy": ".modules",
    "make_gaussian_actor": ".modules", "make_mlp_grad_net": ".modules", "make_tabular_actor": ".modules",
    "make_tabular_grad_net": ".modules",
    "SAILLoss": ".objectives", "StateDistGradLoss": ".objectives", "TDDivergenceError": ".updaters",
    "FuncScore": ".scores", "GaussianMLPScore": ".scores", "TabularSoftmaxScore": ".scores",
    "make_score_function": ".scores",
    "TabularEnv": ".tabular", "TabularMDP": ".tabular",
    "EpisodeReplaySource": ".trainer", "OnPolicySource": ".trainer", "SAILStep": ".trainer",
    "SAILTrainer": ".trainer",
    "FlatRMSprop": ".optim",
    "MinibatchTD": ".updaters", "SequentialTabularTD": ".updaters", "StateDistMean": ".updaters",
}


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'torchrl_sail' has no attribute {name!r}")
    value = getattr(importlib.import_module(module, __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))


__version__ = "0.2.0"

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
    "SAILLoss",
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
