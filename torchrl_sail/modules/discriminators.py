"""GAIL's discriminators ``D(s, a)``: a table for tabular domains and an MLP with standardised inputs.

Both are ``TensorDictModule`` s reading ``observation`` and ``action`` and writing
``d_logits``, which TorchRL's :class:`~torchrl.objectives.GAILLoss` reads. Despite
the key's name TorchRL applies ``BCELoss`` to it, so the value is a probability:
``D = P(expert | s, a) = sigmoid(logit)``. The logit itself is written too, under
``d_logit``, because the rewards are functions of it
(:func:`~torchrl_sail.baselines.gail.discriminator_reward`) and recovering it from a
saturated sigmoid loses precision.
"""
from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import MLP

from .standardize import Standardize, pair_inputs

__all__ = ["TabularDiscriminator", "MLPDiscriminator", "make_tabular_discriminator", "make_mlp_discriminator",
           "DISCRIMINATOR_OUT_KEYS"]

#: What a discriminator module writes: the probability GAILLoss reads and its logit.
DISCRIMINATOR_OUT_KEYS = ("d_logits", "d_logit")


class TabularDiscriminator(nn.Module):
    """``logit[s, a]``, a table of ``[S, A]`` zeros at the start (``D = 1/2`` everywhere).

    Examples:
        >>> import torch
        >>> from torchrl_sail.modules import TabularDiscriminator
        >>> prob, logit = TabularDiscriminator(4, 3)(torch.tensor([0, 3]), torch.tensor([2, 1]))
        >>> prob.squeeze(-1).tolist(), logit.shape
        ([0.5, 0.5], torch.Size([2, 1]))
    """

    def __init__(self, num_states: int, num_actions: int) -> None:
        super().__init__()
        self.num_states, self.num_actions = int(num_states), int(num_actions)
        self.logits = nn.Parameter(torch.zeros(self.num_states, self.num_actions))

    def forward(self, observation: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if observation.is_floating_point() or action.is_floating_point():
            raise TypeError("TabularDiscriminator reads integer state and action indices, got floating point")
        logit = self.logits[observation.long(), action.long()].unsqueeze(-1)
        return torch.sigmoid(logit), logit


class MLPDiscriminator(nn.Module):
    """``logit = mlp(standardise([s, a]))``; ``input_norm`` holds fixed statistics (set them from data).

    Examples:
        >>> import torch
        >>> from torchrl_sail.modules import MLPDiscriminator
        >>> prob, logit = MLPDiscriminator(24, 4, hidden=(32,))(torch.randn(5, 24), torch.randn(5, 4))
        >>> prob.shape, bool(((prob > 0) & (prob < 1)).all())
        (torch.Size([5, 1]), True)
    """

    def __init__(self, observation_dim: int, action_dim: int, hidden: Sequence[int] = (100, 100), *,
                 activation: type[nn.Module] = nn.Tanh) -> None:
        super().__init__()
        self.observation_dim, self.action_dim = int(observation_dim), int(action_dim)
        self.input_norm = Standardize(self.observation_dim + self.action_dim)
        self.net = MLP(in_features=self.observation_dim + self.action_dim, out_features=1, num_cells=list(hidden),
                       activation_class=activation)

    def forward(self, observation: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if action.shape[-1:] != (self.action_dim,) or observation.shape[-1:] != (self.observation_dim,):
            raise ValueError(f"MLPDiscriminator expects observation [..., {self.observation_dim}] and action "
                             f"[..., {self.action_dim}], got {list(observation.shape)} and {list(action.shape)}")
        logit = self.net(self.input_norm(torch.cat([observation, action.to(observation.dtype)], -1)))
        return torch.sigmoid(logit), logit


def _wrap(net: nn.Module, observation_key, action_key, device) -> TensorDictModule:
    module = TensorDictModule(net, in_keys=[observation_key, action_key], out_keys=list(DISCRIMINATOR_OUT_KEYS))
    return module if device is None else module.to(device)


def make_tabular_discriminator(num_states: int, num_actions: int, *, observation_key="observation",
                               action_key="action", device=None) -> TensorDictModule:
    """A :class:`TabularDiscriminator` as a ``TensorDictModule`` (``d_logits``, ``d_logit``)."""
    return _wrap(TabularDiscriminator(num_states, num_actions), observation_key, action_key, device)


def make_mlp_discriminator(observation_dim: int, action_dim: int, hidden: Sequence[int] = (100, 100), *,
                           demonstrations=None, observation_key="observation", action_key="action",
                           device=None) -> TensorDictModule:
    """An :class:`MLPDiscriminator` as a ``TensorDictModule``; ``demonstrations`` set its input statistics.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.modules import make_mlp_discriminator
        >>> demos = TensorDict({"observation": torch.randn(50, 3), "action": torch.randn(50, 2)}, [50])
        >>> d = make_mlp_discriminator(3, 2, (16,), demonstrations=demos)
        >>> d(demos[:4])["d_logits"].shape
        torch.Size([4, 1])
    """
    net = MLPDiscriminator(observation_dim, action_dim, hidden)
    if demonstrations is not None:
        net.input_norm.fit_(pair_inputs(demonstrations, observation_dim, action_dim, observation_key, action_key))
    return _wrap(net, observation_key, action_key, device)
