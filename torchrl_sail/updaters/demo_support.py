"""Which demonstrated states the agent's own states reach: the weights of a support-restricted state term.

``f_w`` is fitted by TD on the states the agent visits. At a demonstrated state far from all of them its
value is an extrapolation, and on a MuJoCo task from one demonstration most demonstrated states are far
(most of them more than one standard deviation from every state the sampled policy visits), their
extrapolated rows as large as the fitted ones or larger. :class:`DemoStateSupport` keeps, for each
demonstrated state, a weight in ``[0, 1]`` that says how close the agent's recent states came to it;
:class:`~torchrl_sail.objectives.SAILLoss` reads it (``set_keys(state_weight=...)``) to average the state
term over the reached part only.
"""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torch import nn

from .._validation import require_key
from ..data.state_distance import DemoStateDistance

__all__ = ["DemoStateSupport"]


class DemoStateSupport(nn.Module):
    """A running weight per demonstrated state: how near the agent's states come to it.

    Each :meth:`update` measures, for every demonstrated state, the distance ``d`` to the nearest of the
    given states (each coordinate in units of its std over the demonstrations, as
    :class:`~torchrl_sail.data.DemoStateDistance`), turns it into ``k = exp(-d^2 / (2 radius^2))`` and
    moves the buffer ``weights`` (``[N]``) toward it: ``weights <- decay * weights + (1 - decay) * k``
    (the first update sets it to ``k``). A demonstrated state the agent keeps passing within ``radius``
    weighs about 1, one it never comes within ``3 radius`` of about 0.

    Args:
        demonstrations: the demonstrated pairs, flat ``[N]``; their ``observation_key`` entry is read.

    Keyword Args:
        radius (float): the kernel's width, in demonstration std units (> 0).
        decay (float): the running average's decay, in ``[0, 1)`` (0: the last update only).
        observation_key: the observation entry of the demonstrations and of the states given to ``update``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.updaters import DemoStateSupport
        >>> demos = TensorDict({"observation": torch.tensor([[0.0], [1.0], [10.0]])}, [3])
        >>> support = DemoStateSupport(demos, radius=0.1, decay=0.0)  # radius in demonstration std units
        >>> support.update(TensorDict({"observation": torch.tensor([[0.0], [1.0]])}, [2]))
        tensor([1., 1., 0.])
    """

    def __init__(self, demonstrations: TensorDictBase, *, radius: float, decay: float = 0.99,
                 observation_key="observation") -> None:
        super().__init__()
        if not radius > 0:
            raise ValueError(f"DemoStateSupport: radius must be > 0, got {radius}")
        if not 0.0 <= decay < 1.0:
            raise ValueError(f"DemoStateSupport: decay must lie in [0, 1), got {decay}")
        if demonstrations.batch_size.numel() == 0:
            raise ValueError("DemoStateSupport: the demonstrations are empty")
        flat = demonstrations.reshape(-1)
        obs = require_key(flat, observation_key, "DemoStateSupport demonstrations")
        self.observation_key = observation_key
        # float32 on the demonstrations' device: about four times the float64 CPU default's speed
        self.distance = DemoStateDistance(obs.reshape(obs.shape[0], -1).float(), dtype=torch.float32,
                                          device=obs.device)
        self.radius, self.decay = float(radius), float(decay)
        self.register_buffer("weights", torch.zeros(obs.shape[0], dtype=torch.float32, device=obs.device))
        self.register_buffer("initialised", torch.zeros((), dtype=torch.bool, device=obs.device))

    @torch.no_grad()
    def update(self, states: TensorDictBase) -> torch.Tensor:
        """Move the weights toward the kernel of ``states`` (flat or batched, their ``observation_key``)."""
        obs = require_key(states, self.observation_key, "DemoStateSupport states")
        to_states, _ = self.distance.nearest(obs.reshape(-1, self.distance.demo_states.shape[1]), both=False)
        k = torch.exp(-0.5 * (to_states / self.radius) ** 2).to(self.weights)
        if bool(self.initialised):
            self.weights.mul_(self.decay).add_(k, alpha=1.0 - self.decay)
        else:
            self.weights.copy_(k)
            self.initialised.fill_(True)
        return self.weights

    def forward(self, index: torch.Tensor | None = None) -> torch.Tensor:
        """The weights of the demonstrated pairs at ``index`` (all of them without); all ones before any
        update, so that a policy step before the first update is the unrestricted one."""
        w = self.weights if bool(self.initialised) else torch.ones_like(self.weights)
        return w if index is None else w[index.to(w.device)]
