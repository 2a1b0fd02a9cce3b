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

__all__ = ["TabularValue", "make_tabular_value", "make_mlp_value", "make_mlp_qvalue", "spec_action_bounds"]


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
    """``mlp(standardise([s, clip(a)]))``."""

    def __init__(self, observation_dim: int, action_dim: int, hidden: Sequence[int], action_bounds=None) -> None:
        super().__init__()
        self.input_norm = Standardize(observation_dim + action_dim)
        self.net = MLP(in_features=observation_dim + action_dim, out_features=1, num_cells=list(hidden),
                       activation_class=nn.ReLU)
        self.clip = action_bounds is not None
        if self.clip:  # rebuilt from the action spec, not saved
            low, high = (torch.as_tensor(b, dtype=torch.float32).reshape(-1) for b in action_bounds)
            if {low.numel(), high.numel()} - {1, action_dim}:
                raise ValueError(f"make_mlp_qvalue: action_bounds need 1 or {action_dim} values each, got "
                                 f"{low.numel()} and {high.numel()}")
            low, high = low.expand(action_dim).clone(), high.expand(action_dim).clone()
            if not bool((low < high).all()):
                raise ValueError(f"make_mlp_qvalue: action_bounds need low < high, got {low.tolist()}, {high.tolist()}")
            self.register_buffer("action_low", low, persistent=False)
            self.register_buffer("action_high", high, persistent=False)

    def forward(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        action = action.to(observation.dtype)
        if self.clip:
            action = torch.clamp(action, self.action_low.to(action.dtype), self.action_high.to(action.dtype))
        return self.net(self.input_norm(torch.cat([observation, action], -1)))


def spec_action_bounds(spec) -> tuple[torch.Tensor, torch.Tensor] | None:
    """``(low, high)`` of a TorchRL action spec's last dimension where they are finite (a ``Bounded``
    box), else None: the ``action_bounds`` :func:`make_mlp_qvalue` takes. A batch dimension of the
    spec is dropped.

    Examples:
        >>> from torchrl.data import Bounded, Unbounded
        >>> from torchrl_sail.modules import spec_action_bounds
        >>> [b.tolist() for b in spec_action_bounds(Bounded(-2.0, 2.0, shape=(1, 3)))]
        [[-2.0, -2.0, -2.0], [2.0, 2.0, 2.0]]
        >>> spec_action_bounds(Unbounded(shape=(3,))) is None
        True
    """
    from torchrl.data import Bounded

    if not isinstance(spec, Bounded):  # an Unbounded spec's box is +-float max, not a bound
        return None
    low, high = spec.space.low, spec.space.high
    if not bool(torch.isfinite(low).all() and torch.isfinite(high).all()):
        return None
    n = spec.shape[-1]
    return low.float().cpu().reshape(-1)[-n:], high.float().cpu().reshape(-1)[-n:]


def make_mlp_qvalue(observation_dim: int, action_dim: int, hidden: Sequence[int] = (256, 256), *,
                    demonstrations=None, observation_key="observation", action_key="action",
                    action_bounds=None, device=None) -> TensorDictModule:
    """``Q(s, a) = mlp(standardise([s, a]))`` (ReLU) writing ``state_action_value``.

    ``demonstrations`` set the standardisation (their states' and actions' mean and std).
    ``action_bounds=(low, high)`` (numbers or per-dimension tensors; :func:`spec_action_bounds`
    reads them from an action spec): ``Q`` reads the action
    clipped to them, as an environment that clips its actions executes it. With an unbounded
    Gaussian actor this matters: without it ``Q`` extrapolates beyond the box, the actor
    follows, and the bootstrapped targets can diverge (a SQIL walker trial's Q loss went from
    0.6 to 6e10 in 40 rounds); with it the actor gains nothing past the bounds.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.modules import make_mlp_qvalue
        >>> q = make_mlp_qvalue(3, 2, (8,))
        >>> q(TensorDict({"observation": torch.randn(4, 3), "action": torch.randn(4, 2)}, [4]))["state_action_value"].shape
        torch.Size([4, 1])
        >>> qc = make_mlp_qvalue(3, 2, (8,), action_bounds=(-1.0, 1.0))
        >>> s = torch.randn(1, 3)
        >>> bool(qc.module(s, torch.tensor([[5.0, -3.0]])) == qc.module(s, torch.tensor([[1.0, -1.0]])))
        True
    """
    net = _ConcatInputs(observation_dim, action_dim, hidden, action_bounds)
    if demonstrations is not None:
        net.input_norm.fit_(pair_inputs(demonstrations, observation_dim, action_dim, observation_key, action_key))
    module = TensorDictModule(net, in_keys=[observation_key, action_key], out_keys=["state_action_value"])
    return module if device is None else module.to(device)
