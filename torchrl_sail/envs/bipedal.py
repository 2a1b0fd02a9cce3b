"""The noisy BipedalWalker-v3 domain of the paper's section 4.2.

The paper makes BipedalWalker harder by adding Gaussian noise with standard deviation 0.1 to
each of the 4 joint torques, "kept constant for five consecutive frames at a time".
:class:`HeldTorqueNoise` is that noise as a TorchRL transform, and :func:`make_walker_env`
builds the environment (one ``GymEnv`` or a gymnasium ``SyncVectorEnv`` inside a
``GymWrapper``, the fastest batched path in a collector on this machine).

Which action lands in the data
------------------------------
The noise is added on the transform's *inverse* path (``_inv_call``), i.e. to a shallow copy
of the tensordict that goes into the base env. The tensordict the caller (``env.step``,
``env.rollout`` or a ``Collector``) keeps, and hence every collected batch and replay buffer,
holds the CLEAN action the policy produced (with its ``action_log_prob`` when the policy is
probabilistic); the executed torque is ``clip(action + noise, -1, 1)``. SAIL's score function
``grad log pi(a|s)`` must score the action the policy sampled, which is exactly the stored
``"action"``: the held torque noise is part of the environment's transition dynamics, not of
the policy. Pass ``noise_key="torque_noise"`` to also record the noise applied at each step
under ``("next", "torque_noise")`` (zeros at reset); the executed torque is then
``(action + next.torque_noise).clamp(-1, 1)``.

How a fall shows in the data
----------------------------
From gymnasium's ``BipedalWalker.step`` (gymnasium 1.x, ``envs/box2d/bipedal_walker.py``)::

    terminated = False
    if self.game_over or pos[0] < 0:      # hull touched the ground / walked off the left edge
        reward = -100
        terminated = True
    if pos[0] > (TERRAIN_LENGTH - TERRAIN_GRASS) * TERRAIN_STEP:   # reached the far end
        terminated = True

``game_over`` is set by the contact listener when the HULL touches anything (legs touching the
ground do not count). So a step is a fall exactly when ``terminated`` is True and the reward
is *exactly* -100 (the reward is overwritten, not added to; a non-fall step's reward is a small
shaping difference minus a torque cost, never near -100). Reaching the end sets
``terminated`` with the ordinary shaping reward. The time limit (1600 steps, gymnasium's
``TimeLimit`` wrapper) sets ``truncated`` instead, never ``terminated``. An episode thus ends
in one of three ways, see :func:`walker_outcome`: a fall (``FELL``), reaching the end
(``REACHED_END``), or the time limit (``TIMEOUT``, e.g. a walker standing still). The paper's
failure rate counts falls; :func:`walker_failed` does the same and a caller who also wants
to count timeouts as failures uses ``~walker_reached_end(td)``. (If the hull touches the ground
in the very step the end is reached, gymnasium gives -100 and we count a fall.)
"""
from __future__ import annotations

import os

import torch
from tensordict import TensorDictBase
from torchrl.data import Unbounded
from torchrl.envs import Transform

__all__ = [
    "WALKER_ENV_ID",
    "WALKER_FALL_REWARD",
    "HeldTorqueNoise",
    "make_walker_env",
    "walker_fell",
    "walker_failed",
    "walker_reached_end",
    "walker_outcome",
    "FELL",
    "REACHED_END",
    "TIMEOUT",
    "RUNNING",
    "WALKER_ORACLE_PATH",
    "make_oracle_policy_net",
    "make_oracle_actor",
    "load_walker_oracle",
]

WALKER_ENV_ID = "BipedalWalker-v3"
#: The reward gymnasium assigns (it overwrites the step's reward) on the step of a fall.
WALKER_FALL_REWARD = -100.0

# Episode outcome codes returned by :func:`walker_outcome`.
RUNNING = 0  #: the trajectory has no terminal step (yet)
FELL = 1  #: terminated with reward -100: hull contact or walked off the left edge
REACHED_END = 2  #: terminated without the -100: reached the far end of the terrain
TIMEOUT = 3  #: truncated by the time limit without terminating


class HeldTorqueNoise(Transform):
    """Gaussian torque noise, each sample held for ``hold`` consecutive frames.

    On its way into the environment (the inverse path) the action ``a`` becomes
    ``clip(a + eps, low, high)`` with ``eps ~ N(0, std^2 I)`` drawn from the transform's own
    ``torch.Generator``. A fresh ``eps`` is drawn for an env at its first step after a reset
    and then every ``hold`` steps, so frames ``1..hold`` of an episode share one sample,
    frames ``hold+1..2*hold`` the next, and so on. Batched (batch-locked) envs keep one noise
    vector and one frame counter per env; a partial reset (a ``"_reset"`` mask) restarts only
    the envs that reset, so the envs' noise samples and phases are independent.

    The tensordict returned to the caller keeps the clean action (see the module docstring).

    Args:
        std: standard deviation of each torque's noise (paper: 0.1).
        hold: number of consecutive frames a sample is held (paper: 5).
        low, high: bounds the noisy action is clipped to (BipedalWalker: -1, 1). ``None``
            reads them from the parent's action spec.
        seed: seed of the transform's generator. ``None`` draws one from torch's global
            generator, so ``torch.manual_seed`` makes runs reproducible too.
        action_key: the action entry.
        noise_key: if given, the noise applied at each step is written to
            ``("next", noise_key)`` (and zeros to the reset tensordict) and added to the
            observation spec.

    Examples:
        >>> import torch
        >>> from torchrl.envs import GymEnv, TransformedEnv
        >>> torch.set_num_threads(1)
        >>> env = TransformedEnv(GymEnv("BipedalWalker-v3"), HeldTorqueNoise(0.1, 5, seed=0))
        >>> td = env.rollout(12)
        >>> noise = env.transform.noise  # the sample currently held
        >>> tuple(noise.shape), env.transform.frame_count.item()  # 12 = 2 * 5 + 2
        ((4,), 2)
    """

    def __init__(
        self,
        std: float = 0.1,
        hold: int = 5,
        *,
        low: float | None = -1.0,
        high: float | None = 1.0,
        seed: int | None = None,
        action_key: str = "action",
        noise_key: str | None = None,
    ) -> None:
        if std < 0:
            raise ValueError(f"std must be >= 0, got {std}")
        if int(hold) < 1:
            raise ValueError(f"hold must be >= 1, got {hold}")
        super().__init__(in_keys=[], out_keys=[], in_keys_inv=[action_key], out_keys_inv=[action_key])
        self.std = float(std)
        self.hold = int(hold)
        self.low = low
        self.high = high
        self.action_key = action_key
        self.noise_key = noise_key
        self.generator = torch.Generator()
        if seed is None:
            seed = int(torch.randint(0, 2**62, (), dtype=torch.int64))
        self.set_seed(seed)
        # Lazily shaped from the first action seen: (*batch, action_dim) and (*batch,).
        self._noise: torch.Tensor | None = None
        self._count: torch.Tensor | None = None

    # ------------------------------------------------------------------ state
    def set_seed(self, seed: int) -> int:
        """Reseed the noise generator (the per-env noise and counters are cleared too)."""
        self.seed = int(seed)
        self.generator.manual_seed(self.seed)
        self._noise = None
        self._count = None
        return self.seed

    @property
    def noise(self) -> torch.Tensor | None:
        """The noise currently held, shape ``(*batch, action_dim)`` (``None`` before a step)."""
        return self._noise

    @property
    def frame_count(self) -> torch.Tensor | None:
        """Frames the current sample has been applied for, per env (0 = draw at next step)."""
        return self._count

    def _bounds(self, action: torch.Tensor):
        low, high = self.low, self.high
        if (low is None or high is None) and self.parent is not None:
            spec = self.parent.full_action_spec[self.action_key]
            low = spec.space.low if low is None else low
            high = spec.space.high if high is None else high
        return low, high

    def _init_state(self, action: torch.Tensor) -> None:
        self._noise = torch.zeros(action.shape, dtype=action.dtype, device=action.device)
        self._count = torch.zeros(action.shape[:-1], dtype=torch.long, device=action.device)

    # ------------------------------------------------------------- env hooks
    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get(self.action_key)
        if self._noise is None or self._noise.shape != action.shape:
            self._init_state(action)
        draw = self._count == 0
        if draw.any():
            fresh = torch.randn(self._noise.shape, generator=self.generator, dtype=self._noise.dtype)
            fresh = fresh.to(self._noise.device) * self.std
            self._noise = torch.where(draw.unsqueeze(-1), fresh, self._noise)
        self._count = (self._count + 1) % self.hold
        noisy = action + self._noise
        low, high = self._bounds(action)
        if low is not None or high is not None:
            noisy = _clamp(noisy, low, high)
        tensordict.set(self.action_key, noisy)
        return tensordict

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        if self.noise_key is not None and self._noise is not None:
            next_tensordict.set(self.noise_key, self._noise.clone())
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase | None, tensordict_reset: TensorDictBase) -> TensorDictBase:
        mask = None
        if tensordict is not None:
            mask = tensordict.get("_reset", None)
        if self._count is not None:
            if mask is None:
                self._count.zero_()
                self._noise.zero_()
            else:
                mask = mask.reshape(*self._count.shape, -1).any(-1)
                self._count = self._count.masked_fill(mask, 0)
                self._noise = self._noise.masked_fill(mask.unsqueeze(-1), 0.0)
        if self.noise_key is not None:
            spec = self.parent.full_action_spec[self.action_key]
            zeros = torch.zeros(spec.shape, dtype=spec.dtype, device=spec.device)
            if self._noise is not None and mask is not None:
                zeros = self._noise.clone()  # envs that did not reset keep their noise
            tensordict_reset.set(self.noise_key, zeros)
        return tensordict_reset

    def transform_observation_spec(self, observation_spec):
        if self.noise_key is not None:
            spec = self.parent.full_action_spec[self.action_key]
            observation_spec[self.noise_key] = Unbounded(
                shape=spec.shape, dtype=spec.dtype, device=spec.device
            )
        return observation_spec

    def __repr__(self) -> str:
        return f"{type(self).__name__}(std={self.std}, hold={self.hold}, seed={self.seed})"


def _clamp(x: torch.Tensor, low, high) -> torch.Tensor:
    low = torch.as_tensor(low, dtype=x.dtype, device=x.device) if low is not None else None
    high = torch.as_tensor(high, dtype=x.dtype, device=x.device) if high is not None else None
    return torch.clamp(x, low, high)


def make_walker_env(
    num_envs: int = 1,
    noise_std: float = 0.1,
    noise_hold: int = 5,
    seed: int | None = None,
    vectorized: bool = True,
    *,
    step_counter: bool = True,
    noise_seed: int | None = None,
    noise_key: str | None = None,
):
    """BipedalWalker-v3 as a TorchRL env, with the paper's held torque noise.

    Args:
        num_envs: number of walkers. ``1`` gives a ``GymEnv`` (batch size ``[]``); more gives
            batch size ``[num_envs]``: with ``vectorized=True`` (default, the fastest in a
            collector) a ``GymWrapper`` around a gymnasium ``SyncVectorEnv`` with autoreset
            disabled (TorchRL resets single envs through ``"_reset"`` masks), else a
            ``SerialEnv`` of ``GymEnv``.
        noise_std, noise_hold: the :class:`HeldTorqueNoise`; ``noise_std=0`` adds no
            transform at all (the noise-free domain the oracle is trained on).
        seed: seeds the walkers' terrain/initial-state RNG (``env.set_seed``) and, unless
            ``noise_seed`` is given, the noise generator (with ``seed + 1_000_003``).
        step_counter: append a ``StepCounter`` (``"step_count"``, no limit of its own: the
            1600-step limit is gymnasium's ``TimeLimit``, reported as ``truncated``).
        noise_key: see :class:`HeldTorqueNoise`.

    Returns:
        a ``TransformedEnv``; its :class:`HeldTorqueNoise` (``None`` when noise-free) is
        the attribute ``env.torque_noise``.
    """
    import gymnasium
    from torchrl.envs import Compose, GymEnv, GymWrapper, SerialEnv, StepCounter, TransformedEnv

    num_envs = int(num_envs)
    if num_envs < 1:
        raise ValueError(f"num_envs must be >= 1, got {num_envs}")
    if num_envs == 1:
        base = GymEnv(WALKER_ENV_ID)
    elif vectorized:
        venv = gymnasium.vector.SyncVectorEnv(
            [lambda: gymnasium.make(WALKER_ENV_ID) for _ in range(num_envs)],
            autoreset_mode=gymnasium.vector.AutoresetMode.DISABLED,
        )
        base = GymWrapper(venv)
    else:
        base = SerialEnv(num_envs, lambda: GymEnv(WALKER_ENV_ID))
    transforms = []
    noise = None
    if noise_std > 0:
        if noise_seed is None and seed is not None:
            noise_seed = int(seed) + 1_000_003
        noise = HeldTorqueNoise(noise_std, noise_hold, seed=noise_seed, noise_key=noise_key)
        transforms.append(noise)
    if step_counter:
        transforms.append(StepCounter())
    env = TransformedEnv(base, Compose(*transforms))
    if seed is not None:
        env.set_seed(int(seed))
    env.torque_noise = noise
    return env


# ---------------------------------------------------------------------- outcomes
def _next(td: TensorDictBase, key: str) -> torch.Tensor:
    if ("next", key) in td.keys(True):
        return td.get(("next", key))
    return td.get(key)


def walker_fell(td: TensorDictBase) -> torch.Tensor:
    """Per-step fall mask: ``terminated & (reward == -100)``, shape of ``td`` (no trailing 1).

    Reads ``("next", "reward")`` and ``("next", "terminated")`` (or root ``reward`` /
    ``terminated`` for a tensordict that is already a "next" step).
    """
    reward = _next(td, "reward")
    terminated = _next(td, "terminated")
    fell = terminated.bool() & torch.isclose(
        reward, torch.full_like(reward, WALKER_FALL_REWARD), rtol=0.0, atol=1e-3
    )
    return fell.reshape(td.shape)


def walker_reached_end(td: TensorDictBase) -> torch.Tensor:
    """Whether each trajectory (time = last dim of ``td``) terminated without falling."""
    terminated = _next(td, "terminated").bool().reshape(td.shape)
    success = terminated & ~walker_fell(td)
    return success.any(-1) if td.ndim else success


def walker_failed(td: TensorDictBase) -> torch.Tensor:
    """Whether each trajectory (time = last dim of ``td``) contains a fall.

    ``td`` holds whole episodes, e.g. one ``env.rollout`` (shape ``[T]`` or ``[B, T]``),
    giving a bool of shape ``[]`` or ``[B]``; a 0-dim tensordict (one step) is scored alone.
    A timeout (truncation without termination) is NOT a failure here (see the module
    docstring); use ``~walker_reached_end(td)`` to count it as one.
    """
    fell = walker_fell(td)
    return fell.any(-1) if td.ndim else fell


def walker_outcome(td: TensorDictBase) -> torch.Tensor:
    """Outcome code per trajectory: ``FELL``, ``REACHED_END``, ``TIMEOUT`` or ``RUNNING``.

    Uses the first terminal step (``terminated`` or ``truncated``) of each trajectory along
    the last dim of ``td``.
    """
    shape = td.shape
    fell = walker_fell(td)
    terminated = _next(td, "terminated").bool().reshape(shape)
    truncated = _next(td, "truncated")
    truncated = (
        truncated.bool().reshape(shape) if truncated is not None else torch.zeros(shape, dtype=torch.bool)
    )
    if td.ndim == 0:
        fell, terminated, truncated = fell[None], terminated[None], truncated[None]
    done = terminated | truncated
    any_done = done.any(-1)
    first = done.long().argmax(-1, keepdim=True)
    out = torch.full(any_done.shape, RUNNING, dtype=torch.long)
    f = fell.gather(-1, first).squeeze(-1)
    t = terminated.gather(-1, first).squeeze(-1)
    out = torch.where(any_done & f, torch.full_like(out, FELL), out)
    out = torch.where(any_done & t & ~f, torch.full_like(out, REACHED_END), out)
    out = torch.where(any_done & ~t, torch.full_like(out, TIMEOUT), out)
    return out.squeeze(0) if td.ndim == 0 else out


# ------------------------------------------------------------------------ oracle
#: Where ``scripts/train_walker_oracle.py`` writes the oracle's policy-network weights.
WALKER_ORACLE_PATH = os.path.join(
    os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "assets", "walker", "oracle_actor.pt"
)


def make_oracle_policy_net(hidden: int = 128) -> torch.nn.Module:
    """The oracle's policy network: obs (24) -> hidden -> hidden (ReLU) -> (loc, scale) of 4 torques."""
    from tensordict.nn import NormalParamExtractor
    from torchrl.modules import MLP

    return torch.nn.Sequential(
        MLP(in_features=24, out_features=8, num_cells=[hidden, hidden], activation_class=torch.nn.ReLU),
        NormalParamExtractor(),
    )


def make_oracle_actor(policy_net: torch.nn.Module | None = None, hidden: int = 128):
    """A TanhNormal ``ProbabilisticActor`` (bounds -1, 1) around :func:`make_oracle_policy_net`.

    Sampled under ``ExplorationType.RANDOM`` (its default, for SAC's exploration); under
    ``set_exploration_type(ExplorationType.DETERMINISTIC)`` it returns ``tanh(loc)``, the
    oracle's action.
    """
    from tensordict.nn import TensorDictModule
    from torchrl.envs.utils import ExplorationType
    from torchrl.modules import ProbabilisticActor, TanhNormal

    policy_net = make_oracle_policy_net(hidden) if policy_net is None else policy_net
    module = TensorDictModule(policy_net, in_keys=["observation"], out_keys=["loc", "scale"])
    return ProbabilisticActor(
        module,
        in_keys=["loc", "scale"],
        out_keys=["action"],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": -1.0, "high": 1.0},
        return_log_prob=True,
        default_interaction_type=ExplorationType.RANDOM,
    )


def load_walker_oracle(path: str | None = None):
    """The trained oracle (see ``scripts/train_walker_oracle.py``) as an actor.

    Call it under ``set_exploration_type(ExplorationType.DETERMINISTIC)`` for the oracle's
    deterministic torques.
    """
    path = WALKER_ORACLE_PATH if path is None else path
    net = make_oracle_policy_net()
    net.load_state_dict(torch.load(path, map_location="cpu", weights_only=True))
    return make_oracle_actor(net)
