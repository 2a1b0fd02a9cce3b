"""Exploration of the behaviour policies: Gaussian noise held for several frames (the paper's walker
exploration) and an epsilon-uniform mixture for discrete actions (off-policy SAIL's racetrack collector)."""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.envs.utils import ExplorationType, exploration_type

__all__ = ["HeldGaussianExploration", "EpsilonUniformLogits", "epsilon_uniform_logits"]


class HeldGaussianExploration(TensorDictModuleBase):
    """``action = loc + scale * z`` with ``z ~ N(0, I)`` redrawn every ``hold`` frames.

    The paper's walker policy outputs torques; for SAIL it is made stochastic by
    Gaussian noise "kept constant for 8 consecutive frames at a time". This
    module follows a module writing ``loc`` and ``scale`` (e.g. the
    :class:`~torchrl_sail.modules.GaussianMLP` inside
    :func:`~torchrl_sail.modules.make_gaussian_actor`, ``actor.module[0]``) and
    writes ``action``. Each env of a batch holds its own ``z``; a fresh one is
    drawn whenever the env's ``step_count`` (a TorchRL ``StepCounter``) is a
    multiple of ``hold``, so at every reset and then every ``hold`` frames.

    Which action is scored: the stored ``action`` is the sampled one, and SAIL
    scores it under the policy's Gaussian ``N(loc(s), scale^2)``, the marginal
    law of ``action`` given ``s``. Holding makes successive actions correlated
    (the policy is not Markov in ``s`` alone); the score ignores that
    correlation, as the paper does.

    With ``log_prob_key`` set, the module also writes ``log N(action; loc, scale^2)`` summed over the
    action's entries there: the behaviour log-probability that off-policy SAIL
    (:class:`~torchrl_sail.data.OffPolicyWeights`) divides the current policy's by. It is the same
    marginal law the score uses, so the ratio is ``pi(a_t|s_t) / mu(a_t|s_t)`` per frame;
    ``OffPolicyWeights(hold=...)`` then takes one such ratio per held block in its trace.

    Like TorchRL's exploration modules it adds noise only under
    ``ExplorationType.RANDOM`` (a collector's default); under
    ``DETERMINISTIC`` the action is ``loc``, the network's torque.

    Args:
        hold: frames each draw is held (paper: 8).
        seed: seed of the module's own generator (``None``: drawn from torch's global one). The
            generator is a CPU one and the noise is drawn on the CPU, then moved to ``loc``'s
            device, so a seed gives the same noise on every device.
        loc_key, scale_key, action_key, step_count_key: the entries read and written.
        log_prob_key (NestedKey, optional): where to write the action's log-probability (None: nowhere).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictSequential
        >>> from torchrl_sail.modules import HeldGaussianExploration, make_gaussian_actor
        >>> actor = make_gaussian_actor(3, 2, hidden=(8,), std=0.5)
        >>> policy = TensorDictSequential(actor.module[0], HeldGaussianExploration(hold=2, seed=0))
        >>> obs = torch.randn(4, 3)
        >>> a = [policy(TensorDict({"observation": obs, "step_count": torch.full((4, 1), t)}, [4]))["action"]
        ...      for t in range(3)]
        >>> torch.equal(a[0], a[1]), torch.equal(a[1], a[2])  # held for 2 frames, redrawn at t=2
        (True, False)
    """

    def __init__(
        self,
        hold: int = 8,
        *,
        seed: int | None = None,
        loc_key: NestedKey = "loc",
        scale_key: NestedKey = "scale",
        action_key: NestedKey = "action",
        step_count_key: NestedKey = "step_count",
        log_prob_key: NestedKey | None = None,
    ) -> None:
        super().__init__()
        if int(hold) < 1:
            raise ValueError(f"hold must be >= 1, got {hold}")
        self.hold = int(hold)
        self.loc_key, self.scale_key, self.action_key = loc_key, scale_key, action_key
        self.step_count_key = step_count_key
        self.in_keys = [loc_key, scale_key, step_count_key]
        self.log_prob_key = log_prob_key
        self.out_keys = [action_key] if log_prob_key is None else [action_key, log_prob_key]
        self.generator = torch.Generator()
        if seed is None:
            seed = int(torch.randint(0, 2**62, (), dtype=torch.int64))
        self.generator.manual_seed(int(seed))
        self._z: torch.Tensor | None = None

    @property
    def held_noise(self) -> torch.Tensor | None:
        """The standard-normal draws currently held, one row per env."""
        return self._z

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        loc = tensordict.get(self.loc_key, None)
        scale = tensordict.get(self.scale_key, None)
        if loc is None or scale is None:
            raise KeyError(f"HeldGaussianExploration needs {self.loc_key!r} and {self.scale_key!r} in the input "
                           f"(put a module writing them first); found {sorted(map(str, tensordict.keys(True)))}")
        if exploration_type() not in (ExplorationType.RANDOM, None):
            return self._write(tensordict, loc, loc, scale)
        count = tensordict.get(self.step_count_key, None)
        if count is None:
            raise KeyError(f"HeldGaussianExploration needs {self.step_count_key!r} (add a torchrl StepCounter "
                           "transform to the env) to know when to redraw its noise")
        draw = ((count.reshape(loc.shape[:-1]) % self.hold) == 0).to(loc.device)
        if self._z is None or self._z.shape != loc.shape:
            self._z = torch.zeros(loc.shape, dtype=loc.dtype, device=loc.device)
            draw = torch.ones_like(draw)
        z = self._z.to(loc.device)
        if draw.any():
            # drawn on the CPU generator, then moved: the same draws on every device
            fresh = torch.randn(loc.shape, generator=self.generator, dtype=loc.dtype).to(loc.device)
            z = torch.where(draw.unsqueeze(-1), fresh, z)
        self._z = z
        return self._write(tensordict, loc + scale * z, loc, scale)

    def _write(self, tensordict: TensorDictBase, action: torch.Tensor, loc: torch.Tensor,
               scale: torch.Tensor) -> TensorDictBase:
        tensordict.set(self.action_key, action)
        if self.log_prob_key is not None:
            log_prob = torch.distributions.Normal(loc, scale).log_prob(action).sum(-1)
            tensordict.set(self.log_prob_key, log_prob)
        return tensordict


def epsilon_uniform_logits(logits: torch.Tensor, epsilon: float) -> torch.Tensor:
    """Logits of ``(1 - epsilon) * softmax(logits) + epsilon / A`` over the last dimension (``A`` actions).

    ``epsilon = 0`` returns ``logits`` itself (the same tensor, untouched), so a collector with no
    exploration samples exactly as before.
    """
    if epsilon == 0:
        return logits
    probs = torch.softmax(logits, -1)
    return torch.log((1 - epsilon) * probs + epsilon / logits.shape[-1])


class EpsilonUniformLogits(TensorDictModuleBase):
    """Mixes a Categorical policy with the uniform one: ``logits <- log((1 - eps) pi + eps / A)``.

    An exploratory behaviour policy for off-policy SAIL on discrete actions: with probability
    ``epsilon`` an action is drawn uniformly, so the collected episodes also try the actions the
    current policy almost never takes (a demonstration-fitted table puts nearly all its mass on the
    demonstrated action, and its own episodes then say little about the others). Placed after the
    module writing ``logits`` (``actor.module[0]`` of :func:`~torchrl_sail.modules.make_tabular_actor`),
    before the distribution, it rewrites ``logits``, so the collector's ``action_log_prob`` is the
    behaviour's ``log mu(a|s)`` that :class:`~torchrl_sail.data.OffPolicyWeights` divides by, and the
    learning policy itself is unchanged (it shares the parameters). :func:`make_epsilon_uniform_actor`
    builds such an actor; :class:`~torchrl_sail.tabular.collector.TabularModelCollector` applies the
    same mixture when it finds this module in its actor.

    Like TorchRL's exploration modules it explores only under ``ExplorationType.RANDOM`` (a collector's
    default) and leaves ``logits`` as they are under ``DETERMINISTIC`` and ``MODE``.

    Args:
        epsilon: the uniform share, in ``[0, 1]``.
        logits_key: the entry read and rewritten (default ``"logits"``).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.modules import EpsilonUniformLogits
        >>> from torchrl.envs.utils import ExplorationType, set_exploration_type
        >>> td = TensorDict({"logits": torch.tensor([[0.0, 20.0]])}, [1])
        >>> with set_exploration_type(ExplorationType.RANDOM):
        ...     EpsilonUniformLogits(0.1)(td)["logits"].softmax(-1)
        tensor([[0.0500, 0.9500]])
    """

    def __init__(self, epsilon: float, *, logits_key: NestedKey = "logits") -> None:
        super().__init__()
        epsilon = float(epsilon)
        if not 0.0 <= epsilon <= 1.0:  # also False for NaN
            raise ValueError(f"epsilon must be in [0, 1], got {epsilon}")
        self.epsilon = epsilon
        self.logits_key = logits_key
        self.in_keys = [logits_key]
        self.out_keys = [logits_key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        logits = tensordict.get(self.logits_key, None)
        if logits is None:
            raise KeyError(f"EpsilonUniformLogits needs {self.logits_key!r} in the input (put the module writing "
                           f"the policy's logits first); found {sorted(map(str, tensordict.keys(True)))}")
        if exploration_type() in (ExplorationType.RANDOM, None):
            tensordict.set(self.logits_key, epsilon_uniform_logits(logits, self.epsilon))
        return tensordict
