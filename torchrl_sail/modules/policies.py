"""Policy networks SAIL trains: a softmax table and a fixed-noise Gaussian MLP.

Both come as TorchRL :class:`~torchrl.modules.ProbabilisticActor` s, so
collectors, ``env.rollout`` and the losses use them like any TorchRL actor.
The per-sample score functions in :mod:`torchrl_sail.scores` recognise the
inner modules defined here and use closed forms for them.

Every factory takes ``device``: the actor is initialised on the CPU (so its initial
parameters are the same numbers whatever the device) and then moved there, spec included.
"""
from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.data import Categorical as CategoricalSpec
from torchrl.data import Unbounded
from torchrl.modules import MLP, IndependentNormal, ProbabilisticActor

from .standardize import Standardize

__all__ = ["TabularSoftmaxPolicy", "find_tabular_policy", "GaussianMLP", "make_tabular_actor", "make_gaussian_actor",
           "make_categorical_mlp_actor", "make_epsilon_uniform_actor", "with_learned_scale"]


_ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU}


def _activation(name: str) -> type[nn.Module]:
    if name not in _ACTIVATIONS:
        raise ValueError(f"activation must be one of {sorted(_ACTIVATIONS)}, got {name!r}")
    return _ACTIVATIONS[name]


def _categorical_actor(module: TensorDictModule, num_actions: int, action_key, device=None) -> ProbabilisticActor:
    """Wrap a module writing ``"logits"`` as a Categorical actor over integer actions."""
    actor = ProbabilisticActor(
        module,
        in_keys=["logits"],
        out_keys=[action_key],
        distribution_class=torch.distributions.Categorical,
        return_log_prob=True,
        spec=CategoricalSpec(num_actions, dtype=torch.int64, device=device),
    )
    return actor if device is None else actor.to(device)


class TabularSoftmaxPolicy(nn.Module):
    """``pi(a|s) = softmax(logits[s])``; ``theta = logits.flatten()`` (state major).

    Examples:
        >>> import torch
        >>> from torchrl_sail.modules import TabularSoftmaxPolicy
        >>> pol = TabularSoftmaxPolicy(4, 3)
        >>> pol(torch.tensor([0, 3])).shape
        torch.Size([2, 3])
    """

    def __init__(self, num_states: int, num_actions: int, logits: torch.Tensor | None = None):
        super().__init__()
        if logits is None:
            logits = torch.zeros(num_states, num_actions)
        logits = torch.as_tensor(logits, dtype=torch.float32)
        if logits.shape != (num_states, num_actions):
            raise ValueError(
                f"logits must have shape [{num_states}, {num_actions}], got {list(logits.shape)}"
            )
        self.num_states, self.num_actions = num_states, num_actions
        self.logits = nn.Parameter(logits.clone())

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        return self.logits[observation.long()]

    def probs(self) -> torch.Tensor:
        """``[S, A]`` action probabilities of every state."""
        return torch.softmax(self.logits.detach(), -1)


def find_tabular_policy(actor: nn.Module) -> TabularSoftmaxPolicy | None:
    """The :class:`TabularSoftmaxPolicy` inside ``actor`` (e.g. :func:`make_tabular_actor`'s), or None."""
    for m in actor.modules():
        if isinstance(m, TabularSoftmaxPolicy):
            return m
    return None


class GaussianMLP(nn.Module):
    """``N(a; mlp(s), diag(exp(log_std))^2)`` with a state-independent scale.

    ``theta`` is ``mlp``'s parameters followed by ``log_std`` when it is learned;
    a fixed scale is a buffer and not part of ``theta`` (the paper's walker
    policy: the network's output is the torque, the noise is exploration).

    ``input_norm`` (a :class:`Standardize`, buffers only, not part of ``theta``)
    standardises the observation before the first layer. The walker sets it to
    the demonstrated states' mean and std; it starts as the identity.

    Examples:
        >>> import torch
        >>> from torchrl_sail.modules import GaussianMLP
        >>> net = GaussianMLP(24, 4, hidden=(100,), std=0.1)
        >>> loc, scale = net(torch.randn(2, 24))
        >>> loc.shape, scale.shape
        (torch.Size([2, 4]), torch.Size([2, 4]))
    """

    def __init__(
        self,
        in_features: int,
        out_features: int,
        hidden: Sequence[int] = (100,),
        *,
        activation: str = "tanh",
        std: float = 0.1,
        learn_std: bool = False,
    ):
        super().__init__()
        self.input_norm = Standardize(in_features)
        self.net = MLP(
            in_features=in_features,
            out_features=out_features,
            num_cells=list(hidden),
            activation_class=_activation(activation),
        )
        log_std = torch.full((out_features,), float(torch.log(torch.tensor(std))))
        if learn_std:
            self.log_std = nn.Parameter(log_std)
        else:
            self.register_buffer("log_std", log_std)
        self.learn_std = learn_std

    def standardize(self, observation: torch.Tensor) -> torch.Tensor:
        return self.input_norm(observation)

    def forward(self, observation: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc = self.net(self.standardize(observation))
        return loc, self.log_std.exp().expand_as(loc)


def make_tabular_actor(
    num_states: int,
    num_actions: int,
    logits: torch.Tensor | None = None,
    *,
    observation_key="observation",
    action_key="action",
    device: torch.device | str | None = None,
) -> ProbabilisticActor:
    """A ``ProbabilisticActor`` over a :class:`TabularSoftmaxPolicy` (Categorical), on ``device``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.modules import make_tabular_actor
        >>> actor = make_tabular_actor(4, 3)
        >>> td = actor(TensorDict({"observation": torch.tensor([1, 2])}, [2]))
        >>> td["action"].shape, td["action_log_prob"].shape
        (torch.Size([2]), torch.Size([2]))
    """
    module = TensorDictModule(
        TabularSoftmaxPolicy(num_states, num_actions, logits),
        in_keys=[observation_key],
        out_keys=["logits"],
    )
    return _categorical_actor(module, num_actions, action_key, device)


def make_epsilon_uniform_actor(actor: ProbabilisticActor, epsilon: float) -> ProbabilisticActor:
    """A behaviour actor for ``actor`` (a Categorical one): ``(1 - epsilon) pi + epsilon`` uniform.

    The new actor runs ``actor``'s logits module (the same parameters, so it follows every update of
    ``actor``), then :class:`~torchrl_sail.modules.EpsilonUniformLogits`; its ``action_log_prob`` is
    the mixture's, which off-policy SAIL's weights divide by. ``actor`` itself is not changed. The mixture
    applies under ``ExplorationType.RANDOM`` (a collector's default); elsewhere the actor runs as
    ``actor`` would (a ``ProbabilisticActor`` outside a collector takes its deterministic mode).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.envs.utils import ExplorationType, set_exploration_type
        >>> from torchrl_sail.modules import make_epsilon_uniform_actor, make_tabular_actor
        >>> actor = make_tabular_actor(2, 4, torch.tensor([[30.0, 0, 0, 0], [0, 0, 0, 0]]))
        >>> behavior = make_epsilon_uniform_actor(actor, 0.2)
        >>> with set_exploration_type(ExplorationType.RANDOM):  # as inside a collector
        ...     td = behavior(TensorDict({"observation": torch.tensor([0])}, [1]))
        >>> td["logits"].softmax(-1)  # 0.8 + 0.2 / 4 on the policy's action, 0.2 / 4 on each other
        tensor([[0.8500, 0.0500, 0.0500, 0.0500]], grad_fn=<SoftmaxBackward0>)
    """
    from tensordict.nn import TensorDictSequential

    from .exploration import EpsilonUniformLogits

    head = actor.module[-1] if isinstance(actor, ProbabilisticActor) else None
    if head is None or head.distribution_class is not torch.distributions.Categorical:
        raise TypeError("make_epsilon_uniform_actor needs a Categorical ProbabilisticActor (e.g. make_tabular_actor's "
                        f"or make_categorical_mlp_actor's), got {type(actor).__name__}")
    action_key = head.out_keys[0]
    spec = None if actor.spec is None else actor.spec.get(action_key, None)
    if not isinstance(spec, CategoricalSpec):
        raise TypeError(f"make_epsilon_uniform_actor: the actor's {action_key!r} spec must be a Categorical one, "
                        f"got {spec}")
    mixed = TensorDictSequential(actor.module[0], EpsilonUniformLogits(epsilon))
    return _categorical_actor(mixed, int(spec.n), action_key, spec.device)


def make_gaussian_actor(
    in_features: int,
    out_features: int,
    hidden: Sequence[int] = (100,),
    *,
    activation: str = "tanh",
    std: float = 0.1,
    learn_std: bool = False,
    observation_key="observation",
    action_key="action",
    device: torch.device | str | None = None,
) -> ProbabilisticActor:
    """A ``ProbabilisticActor`` over a :class:`GaussianMLP` (``IndependentNormal``), on ``device``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.envs.utils import ExplorationType, set_exploration_type
        >>> from torchrl_sail.modules import make_gaussian_actor
        >>> actor = make_gaussian_actor(24, 4, std=0.1)
        >>> with set_exploration_type(ExplorationType.RANDOM):
        ...     td = actor(TensorDict({"observation": torch.randn(5, 24)}, [5]))
        >>> td["action"].shape
        torch.Size([5, 4])
    """
    module = TensorDictModule(
        GaussianMLP(in_features, out_features, hidden, activation=activation, std=std, learn_std=learn_std),
        in_keys=[observation_key],
        out_keys=["loc", "scale"],
    )
    actor = ProbabilisticActor(
        module,
        in_keys=["loc", "scale"],
        out_keys=[action_key],
        distribution_class=IndependentNormal,
        return_log_prob=True,
        spec=Unbounded(shape=(out_features,), device=device),
    )
    return actor if device is None else actor.to(device)


def make_categorical_mlp_actor(
    in_features: int,
    num_actions: int,
    hidden: Sequence[int] = (64,),
    *,
    activation: str = "tanh",
    observation_key="observation",
    action_key="action",
    device: torch.device | str | None = None,
) -> ProbabilisticActor:
    """A ``ProbabilisticActor``: an MLP's logits, a Categorical over integer actions, on ``device``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.modules import make_categorical_mlp_actor
        >>> actor = make_categorical_mlp_actor(8, 4)
        >>> actor(TensorDict({"observation": torch.randn(3, 8)}, [3]))["action"].shape
        torch.Size([3])
    """
    net = MLP(in_features=in_features, out_features=num_actions, num_cells=list(hidden),
              activation_class=_activation(activation))
    return _categorical_actor(TensorDictModule(net, in_keys=[observation_key], out_keys=["logits"]),
                              num_actions, action_key, device)


def with_learned_scale(actor: ProbabilisticActor) -> ProbabilisticActor:
    """A copy of a :class:`GaussianMLP` actor whose ``log_std`` is a parameter (SAC's actor, for SQIL).

    The copy starts from the actor's weights, standardisation and scale, so a BC policy is a
    warm start; ``actor`` itself is not changed.

    Examples:
        >>> import torch
        >>> from torchrl_sail.modules import make_gaussian_actor, with_learned_scale
        >>> actor = make_gaussian_actor(3, 2, (8,), std=0.1)
        >>> sac_actor = with_learned_scale(actor)
        >>> sum(p.numel() for p in sac_actor.parameters()) - sum(p.numel() for p in actor.parameters())
        2
    """
    net = next((m for m in actor.modules() if isinstance(m, GaussianMLP)), None)
    if net is None:
        raise TypeError("with_learned_scale needs a Gaussian actor (a GaussianMLP inside); discrete actions "
                        "have no scale")
    linears = [m for m in net.net if isinstance(m, nn.Linear)]
    activation = "tanh" if any(isinstance(m, nn.Tanh) for m in net.net) else "relu"
    device = net.log_std.device
    copy = make_gaussian_actor(linears[0].in_features, linears[-1].out_features,
                               [m.out_features for m in linears[:-1]], activation=activation,
                               std=float(net.log_std.detach().exp()[0]), learn_std=True)
    inner = next(m for m in copy.modules() if isinstance(m, GaussianMLP))
    inner.load_state_dict(net.state_dict())
    return copy.to(device)
