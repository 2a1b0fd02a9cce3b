"""Critics for the peers: ``V(s)`` for GAIL's PPO (a table, an MLP) and ``Q(s, a)`` for SQIL's SAC.

The value networks write ``state_value`` (``[..., 1]``), the key TorchRL's
:class:`~torchrl.objectives.value.GAE` and :class:`~torchrl.objectives.ClipPPOLoss` read;
the Q network writes ``state_action_value``, the key :class:`~torchrl.objectives.SACLoss` reads.
"""
from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import MLP

from .standardize import Standardize, pair_inputs

__all__ = ["TabularValue", "make_tabular_value", "make_mlp_value", "make_mlp_qvalue"]


class TabularValue(nn.Module):
    """``V[s]``, a table of zeros at the start.

    Examples:
        >>> import torch
        >>> from torchrl_sail.modules import TabularValue
        >>> TabularValue(5)(torch.tensor([0, 4])).shape
        torch.Size([2, 1])
    """

    def __init__(self, num_states: int) -> None:
        super().__init__()
        self.values = nn.Parameter(torch.zeros(int(num_states)))

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        if observation.is_floating_point():
            raise TypeError("TabularValue reads integer state indices, got floating point")
        return self.values[observation.long()].unsqueeze(-1)


def make_tabular_value(num_states: int, *, observation_key="observation", device=None) -> TensorDictModule:
    """A :class:`TabularValue` as a ``TensorDictModule`` writing ``state_value``."""
    module = TensorDictModule(TabularValue(num_states), in_keys=[observation_key], out_keys=["state_value"])
    return module if device is None else module.to(device)


def make_mlp_value(in_features: int, hidden: Sequence[int] = (64, 64), *, demonstrations=None,
                   observation_key="observation", device=None) -> TensorDictModule:
    """``V(s) = mlp(standardise(s))`` (tanh) as a ``TensorDictModule`` writing ``state_value``.

    ``demonstrations`` set the standardisation (the demonstrated states' mean and std);
    without them it is the identity.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.modules import make_mlp_value
        >>> v = make_mlp_value(3, (8,))
        >>> v(TensorDict({"observation": torch.randn(4, 3)}, [4]))["state_value"].shape
        torch.Size([4, 1])
    """
    norm = Standardize(in_features)
    if demonstrations is not None:
        norm.fit_(demonstrations.get(observation_key))
    net = nn.Sequential(norm, MLP(in_features=in_features, out_features=1, num_cells=list(hidden),
                                  activation_class=nn.Tanh))
    module = TensorDictModule(net, in_keys=[observation_key], out_keys=["state_value"])
    return module if device is None else module.to(device)


class _ConcatInputs(nn.Module):
    """``mlp(standardise([s, a]))``."""

    def __init__(self, observation_dim: int, action_dim: int, hidden: Sequence[int]) -> None:
        super().__init__()
        self.input_norm = Standardize(observation_dim + action_dim)
        self.net = MLP(in_features=observation_dim + action_dim, out_features=1, num_cells=list(hidden),
                       activation_class=nn.ReLU)

    def forward(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.net(self.input_norm(torch.cat([observation, action.to(observation.dtype)], -1)))


def make_mlp_qvalue(observation_dim: int, action_dim: int, hidden: Sequence[int] = (256, 256), *,
                    demonstrations=None, observation_key="observation", action_key="action",
                    device=None) -> TensorDictModule:
    """``Q(s, a) = mlp(standardise([s, a]))`` (ReLU) writing ``state_action_value``.

    ``demonstrations`` set the standardisation (their states' and actions' mean and std).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.modules import make_mlp_qvalue
        >>> q = make_mlp_qvalue(3, 2, (8,))
        >>> q(TensorDict({"observation": torch.randn(4, 3), "action": torch.randn(4, 2)}, [4]))["state_action_value"].shape
        torch.Size([4, 1])
    """
    net = _ConcatInputs(observation_dim, action_dim, hidden)
    if demonstrations is not None:
        net.input_norm.fit_(pair_inputs(demonstrations, observation_dim, action_dim, observation_key, action_key))
    module = TensorDictModule(net, in_keys=[observation_key, action_key], out_keys=["state_action_value"])
    return module if device is None else module.to(device)
