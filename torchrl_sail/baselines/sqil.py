"""SQIL (Reddy, Dragan & Levine 2020): soft Q-learning with reward 1 on demonstrations, 0 on the agent's data.

:class:`SQILUpdater` runs TorchRL's :class:`~torchrl.objectives.SACLoss` on batches that are
half demonstration transitions (reward 1) and half the agent's own transitions from a
TorchRL replay buffer (reward 0), whatever the environment's reward was. Each call adds a
collected batch to the buffer and takes ``updates_per_round`` SAC steps, with a soft update
of the target Q networks after each (:class:`~torchrl.objectives.SoftUpdate`).

SQIL needs demonstration *transitions* ``(s, a, s', terminated)``;
:func:`demonstration_transitions` builds them from what a dataset has.
"""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers import RandomSampler
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import SACLoss, SoftUpdate

from .._validation import require_finite, require_key

__all__ = ["demonstration_transitions", "SQILUpdater"]

_KEYS = ("observation", "action", ("next", "observation"), ("next", "terminated"), ("next", "done"),
         ("next", "reward"))


def demonstration_transitions(demos: TensorDictBase) -> TensorDictBase:
    """Flat demonstration transitions with ``("next", "observation")``, ``terminated`` and ``done``.

    Where the dataset stores ``("next", "observation")`` it is used as is (with its
    ``("next", "terminated")`` when present, else False). Otherwise the steps are taken as
    ordered trajectories, split by ``episode`` where that key exists (one trajectory without
    it): each step's successor is the next step's observation, and each trajectory's last
    step, whose successor is unknown, is dropped.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.baselines.sqil import demonstration_transitions
        >>> demos = TensorDict({"observation": torch.arange(5.0)[:, None], "action": torch.zeros(5, 1),
        ...                     "episode": torch.tensor([0, 0, 0, 1, 1])}, [5])
        >>> t = demonstration_transitions(demos)
        >>> t["observation"].squeeze(-1).tolist(), t["next", "observation"].squeeze(-1).tolist()
        ([0.0, 1.0, 3.0], [1.0, 2.0, 4.0])
    """
    if demos.batch_size.numel() == 0:
        raise ValueError("SQIL: the demonstrations are empty")
    flat = demos.reshape(-1)
    for key in ("observation", "action"):
        require_finite(require_key(flat, key, "SQIL demonstrations"), key, "SQIL demonstrations")
    obs, act = flat.get("observation"), flat.get("action")
    nxt = flat.get(("next", "observation"), None)
    if nxt is not None:
        term = flat.get(("next", "terminated"), None)
        term = torch.zeros(obs.shape[0], 1, dtype=torch.bool) if term is None else term.reshape(-1, 1).bool()
        keep = torch.ones(obs.shape[0], dtype=torch.bool)
    else:
        episode = flat.get("episode", None)
        episode = torch.zeros(obs.shape[0], dtype=torch.long) if episode is None else episode.reshape(-1)
        keep = torch.zeros(obs.shape[0], dtype=torch.bool)
        keep[:-1] = episode[1:] == episode[:-1]
        nxt = torch.cat([obs[1:], obs[-1:]], 0)
        term = torch.zeros(obs.shape[0], 1, dtype=torch.bool)
    if not bool(keep.any()):
        raise ValueError("SQIL: the demonstrations hold no transition (every trajectory has a single step)")
    out = flat.empty()
    out.set("observation", obs.float())
    out.set("action", act.float() if act.is_floating_point() else act)
    out.set(("next", "observation"), require_finite(nxt.float(), ("next", "observation"), "SQIL demonstrations"))
    out.set(("next", "terminated"), term)
    out.set(("next", "done"), term.clone())
    return out[keep]


class SQILUpdater:
    """One SQIL round per call: store the agent's transitions (reward 0), then SAC steps on half-and-half batches.

    Args:
        actor: a stochastic TorchRL actor with ``rsample`` (for the walker, a Gaussian MLP with a
            learned scale); the collector's, so the parameters are shared.
        qvalue: ``Q(s, a)``, a ``TensorDictModule`` writing ``state_action_value`` (SACLoss makes
            ``num_qvalue_nets`` independently initialised copies).
        demonstrations: flat TensorDict; :func:`demonstration_transitions` makes the transitions.

    Keyword Args:
        batch_size (int): transitions per SAC step, half demonstrated and half the agent's.
        updates_per_round (int): SAC steps per call.
        buffer_capacity (int): the agent replay buffer's size (a TorchRL ``LazyTensorStorage``).
        lr (float): Adam over the Q networks and the temperature (and the actor, without ``actor_lr``).
        actor_lr (float, optional): the actor's Adam learning rate, when it should move slower than the
            critic (a BC start drifts from the demonstrations within a few thousand steps at 3e-4).
        bc_weight (float): adds ``bc_weight * ||mu(s) - a||^2`` over the batch's demonstrated half to
            the actor's loss (``loss_bc``; the deterministic action ``mu``, as TD3+BC does). 0 (the
            default) is SQIL as published; above 0 it is a labelled variant, "SQIL + BC".
        gamma (float): discount; tau (float): the target networks' soft-update rate.
        alpha_init (float): SAC's initial temperature (learned toward ``-|A|`` entropy).
        critic_warmup_steps (int): the first SAC steps update only the Q networks, so a warm-started
            actor is not pushed around by an untrained critic.
        generator (torch.Generator, optional): draws the demonstration halves.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.baselines.sqil import SQILUpdater
        >>> from torchrl_sail.modules import make_gaussian_actor, make_mlp_qvalue
        >>> actor = make_gaussian_actor(3, 2, (8,), learn_std=True)
        >>> demos = TensorDict({"observation": torch.randn(20, 3), "action": torch.randn(20, 2)}, [20])
        >>> sqil = SQILUpdater(actor, make_mlp_qvalue(3, 2, (8,)), demos, batch_size=8, updates_per_round=2)
        >>> batch = TensorDict({"observation": torch.randn(2, 5, 3), "action": torch.randn(2, 5, 2),
        ...     "next": {"observation": torch.randn(2, 5, 3), "reward": torch.randn(2, 5, 1),
        ...              "done": torch.zeros(2, 5, 1, dtype=torch.bool),
        ...              "terminated": torch.zeros(2, 5, 1, dtype=torch.bool)}}, [2, 5])
        >>> metrics = sqil(batch)
        >>> sorted(k for k in metrics if k.startswith("loss_")), len(sqil.replay)
        (['loss_actor', 'loss_alpha', 'loss_qvalue'], 10)
    """

    def __init__(self, actor, qvalue, demonstrations: TensorDictBase, *, batch_size: int = 256,
                 updates_per_round: int = 1, buffer_capacity: int = 1_000_000, lr: float = 3e-4,
                 gamma: float = 0.99, tau: float = 0.005, alpha_init: float = 1.0, critic_warmup_steps: int = 0,
                 actor_lr: float | None = None, bc_weight: float = 0.0,
                 generator: torch.Generator | None = None) -> None:
        for name, value in (("batch_size", batch_size), ("updates_per_round", updates_per_round),
                            ("buffer_capacity", buffer_capacity)):
            if int(value) < 1:
                raise ValueError(f"{name} must be >= 1, got {value}")
        if int(critic_warmup_steps) < 0:
            raise ValueError(f"critic_warmup_steps must be >= 0, got {critic_warmup_steps}")
        if int(batch_size) < 2:
            raise ValueError(f"batch_size must be >= 2 (half demonstrated, half collected), got {batch_size}")
        self.actor = actor
        device = next(actor.parameters()).device
        demo = demonstration_transitions(demonstrations).to(device)
        demo.set(("next", "reward"), torch.ones(demo.shape[0], 1, device=device))
        self.demonstrations = demo
        self.batch_size, self.updates_per_round = int(batch_size), int(updates_per_round)
        self.loss = SACLoss(actor, qvalue, num_qvalue_nets=2, alpha_init=float(alpha_init), loss_function="l2")
        self.loss.make_value_estimator(gamma=float(gamma))
        self.target_updater = SoftUpdate(self.loss, tau=float(tau))
        if actor_lr is not None and not actor_lr > 0:
            raise ValueError(f"actor_lr must be > 0 or None, got {actor_lr}")
        if not bc_weight >= 0:
            raise ValueError(f"bc_weight must be >= 0, got {bc_weight}")
        self.bc_weight = float(bc_weight)
        actor_params = {id(p) for p in self.loss.actor_network_params.values(True, True)}
        params = list(self.loss.parameters())
        self.optimizer = torch.optim.Adam([
            {"params": [p for p in params if id(p) in actor_params],
             "lr": float(lr if actor_lr is None else actor_lr)},
            {"params": [p for p in params if id(p) not in actor_params]},
        ], lr=float(lr))
        self.replay = ReplayBuffer(storage=LazyTensorStorage(int(buffer_capacity), device=device),
                                   sampler=RandomSampler(), batch_size=self.batch_size - self.batch_size // 2)
        self.critic_warmup_steps = int(critic_warmup_steps)
        self.steps = 0
        self.generator = generator if generator is not None else torch.Generator().manual_seed(0)

    def extend(self, batch: TensorDictBase) -> None:
        """Store a collected batch's transitions with reward 0."""
        flat = batch.reshape(-1)
        for key in _KEYS[:4]:
            require_finite(require_key(flat, key, "SQILUpdater batch"), key, "SQILUpdater batch")
        agent = flat.select(*_KEYS[:5], strict=False).clone()
        if ("next", "done") not in agent.keys(True):
            agent.set(("next", "done"), agent.get(("next", "terminated")).clone())
        agent.set(("next", "reward"), torch.zeros(flat.shape[0], 1, device=agent.get("observation").device))
        agent.set("observation", agent.get("observation").float())
        agent.set(("next", "observation"), agent.get(("next", "observation")).float())
        self.replay.extend(agent)

    def sample(self) -> TensorDictBase:
        """Half a batch of demonstrated transitions (reward 1), half of the agent's (reward 0)."""
        k = self.batch_size // 2
        idx = torch.randint(self.demonstrations.shape[0], (k,), generator=self.generator)
        expert = self.demonstrations[idx.to(self.demonstrations.device)]
        mine = self.replay.sample()
        return torch.cat([expert.select(*_KEYS), mine.select(*_KEYS)], 0)

    def __call__(self, batch: TensorDictBase) -> dict:
        self.extend(batch)
        sums: dict = {}
        for _ in range(self.updates_per_round):
            sample = self.sample()
            losses = self.loss(sample)
            warm = self.steps < self.critic_warmup_steps
            if self.bc_weight and not warm:
                losses.set("loss_bc", self.bc_weight * self._bc_error(sample[: self.batch_size // 2]))
            total = losses["loss_qvalue"] if warm else sum(v for k, v in losses.items() if k.startswith("loss_"))
            self.optimizer.zero_grad(set_to_none=True)
            total.backward()
            self.optimizer.step()
            self.target_updater.step()
            self.steps += 1
            for k, v in losses.items():
                if k.startswith("loss_") or k in ("alpha", "entropy"):
                    sums[k] = sums.get(k, 0.0) + v.detach()
        return {k: float(v) / self.updates_per_round for k, v in sums.items()}

    def _bc_error(self, expert: TensorDictBase) -> torch.Tensor:
        """Mean squared distance of the actor's deterministic action from the demonstrated one."""
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            out = self.actor(expert.select("observation").clone())
        return (out.get("action") - expert.get("action")).pow(2).sum(-1).mean()

    def state_dict(self) -> dict:
        return {"loss": self.loss.state_dict(), "optimizer": self.optimizer.state_dict(),
                "replay": self.replay.state_dict(), "generator": self.generator.get_state(), "steps": self.steps}

    def load_state_dict(self, state: dict) -> None:
        self.loss.load_state_dict(state["loss"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.replay.load_state_dict(state["replay"])
        self.generator.set_state(state["generator"])
        self.steps = int(state["steps"])
