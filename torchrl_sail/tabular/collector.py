"""A TorchRL collector that rolls a tabular softmax policy through a :class:`TabularMDP` directly."""
from __future__ import annotations

from collections.abc import Iterator

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.collectors import BaseCollector

from ..modules.exploration import EpsilonUniformLogits, epsilon_uniform_logits
from .mdp import ModelSampler, TabularMDP

__all__ = ["TabularModelCollector"]


def _tabular_policy(actor):
    from ..modules import find_tabular_policy

    found = find_tabular_policy(actor)
    if found is not None:
        return found
    raise TypeError("TabularModelCollector needs a tabular actor (a TabularSoftmaxPolicy inside, e.g. "
                    "make_tabular_actor's); use torchrl's Collector over a TabularEnv for other policies")


def _exploration_epsilon(actor) -> float:
    found = [m for m in actor.modules() if isinstance(m, EpsilonUniformLogits)]
    if len(found) > 1:
        raise ValueError(f"TabularModelCollector: the actor has {len(found)} EpsilonUniformLogits modules; "
                         "give it one (make_epsilon_uniform_actor of the learning actor)")
    return found[0].epsilon if found else 0.0


class TabularModelCollector(BaseCollector):
    """The batches of ``Collector(TabularEnv(mdp, N) + StepCounter(max_steps), actor)``, stepped on the model.

    A TorchRL collector (a :class:`~torchrl.collectors.BaseCollector`) for the
    tabular domains: ``num_envs`` episodes run side by side, each batch holds
    ``frames_per_batch // num_envs`` steps of each (``[N, T]``), and finished
    episodes restart from the initial distribution, as TorchRL's ``Collector``
    does with a :class:`~torchrl_sail.tabular.TabularEnv` and a
    :class:`~torchrl.envs.StepCounter`. The batch has the same keys, shapes and
    dtypes (``observation``, ``action``, ``logits``, ``action_log_prob``,
    ``step_count``, the done flags, ``("collector", "traj_ids")`` and the
    ``"next"`` entries), and its trajectories have the same distribution; the
    random numbers differ (actions are drawn by inverse CDF from this collector's
    own generator). What it saves is the per-step cost of the env and the actor's
    TensorDict calls: on the racetrack, collection fell from most of an iteration
    to a small part of it (``benchmarks/bench_trainer_racetrack.py``).

    The actor's table is read once per batch (the policy does not change inside
    a batch); :meth:`update_policy_weights_` is a no-op because the actor is read
    in place. ``state_dict`` holds the episodes in flight and the generator, so a
    resumed run continues exactly.

    An actor from :func:`~torchrl_sail.modules.make_epsilon_uniform_actor` (an
    :class:`~torchrl_sail.modules.EpsilonUniformLogits` after the table) is honoured: the
    actions are drawn from, and ``logits`` / ``action_log_prob`` record, the mixture
    ``(1 - epsilon) pi + epsilon / A``, as TorchRL's ``Collector`` would record them.

    Args:
        mdp: the model. actor: an actor holding a
            :class:`~torchrl_sail.modules.TabularSoftmaxPolicy`.

    Keyword Args:
        num_envs (int): episodes side by side. frames_per_batch (int): a multiple of it.
        max_steps (int, optional): truncation (StepCounter's ``max_steps``); None: episodes
            end only in terminal states (``truncated`` is then always False).
        total_frames (int): -1 for an endless stream.
        seed (int, optional): the generator's seed (default 0).
        storing_device (optional): where the batches go (the model is stepped on the CPU,
            wherever the actor is; its table is copied from there once per batch).
        postproc (callable, optional): applied to each batch, as ``Collector``'s ``postproc``.

    Examples:
        >>> import torch
        >>> from torchrl_sail.modules import make_tabular_actor
        >>> from torchrl_sail.tabular import TabularMDP
        >>> from torchrl_sail.tabular.collector import TabularModelCollector
        >>> P = torch.softmax(torch.randn(5, 2, 5, generator=torch.Generator().manual_seed(0)), -1)
        >>> mdp = TabularMDP.from_dense(P, torch.full((5,), 0.2))
        >>> collector = TabularModelCollector(mdp, make_tabular_actor(5, 2), num_envs=3, frames_per_batch=12,
        ...                                   max_steps=10, seed=0)
        >>> batch = next(iter(collector))
        >>> batch.shape, batch["next", "observation"].dtype
        (torch.Size([3, 4]), torch.int64)
    """

    def __init__(self, mdp: TabularMDP, actor, *, num_envs: int, frames_per_batch: int, max_steps: int | None,
                 total_frames: int = -1, seed: int | None = None,
                 storing_device: torch.device | str | None = None, postproc=None) -> None:
        super().__init__()
        if num_envs < 1 or frames_per_batch < 1 or (max_steps is not None and max_steps < 1):
            raise ValueError(f"num_envs, frames_per_batch and max_steps must be >= 1, got {num_envs}, "
                             f"{frames_per_batch}, {max_steps}")
        if frames_per_batch % num_envs:
            raise ValueError(f"frames_per_batch ({frames_per_batch}) must be a multiple of num_envs ({num_envs})")
        self.trajs_per_batch = None  # BaseCollector's trajectory mode is not offered
        self.mdp, self.actor = mdp, actor
        self.policy = _tabular_policy(actor)
        self.epsilon = _exploration_epsilon(actor)
        if tuple(self.policy.logits.shape) != (mdp.num_states, mdp.num_actions):
            raise ValueError(f"the actor's table is {list(self.policy.logits.shape)}, the MDP has "
                             f"{mdp.num_states} states x {mdp.num_actions} actions")
        self.num_envs, self.steps = int(num_envs), frames_per_batch // num_envs
        self.frames_per_batch, self.total_frames = int(frames_per_batch), int(total_frames)
        self.requested_frames_per_batch = self.frames_per_batch  # BaseCollector.__len__ reads it
        self.max_steps = None if max_steps is None else int(max_steps)
        self.postproc = postproc
        self.storing_device = None if storing_device is None else torch.device(storing_device)
        self._model = ModelSampler(mdp)
        self._gen = torch.Generator()
        self.set_seed(0 if seed is None else seed)
        self._state = self._sample_initial(self.num_envs)
        self._count = torch.zeros(self.num_envs, dtype=torch.long)
        self._traj_ids = torch.arange(self.num_envs)
        self._next_traj_id = self.num_envs
        self._frames = 0

    def _sample_initial(self, n: int) -> torch.Tensor:
        return self._model.initial(n, self._gen)

    # ------------------------------------------------------------- collection
    @torch.no_grad()
    def rollout(self) -> TensorDictBase:
        """One ``[N, T]`` batch of the current policy."""
        N, T, A = self.num_envs, self.steps, self.mdp.num_actions
        logits_table = self.policy.logits.detach().to("cpu", torch.float32)
        eps = self.epsilon  # the behaviour mixes the visited rows with the uniform policy (EpsilonUniformLogits)
        cols = {name: [] for name in ("s", "a", "k", "s2", "term", "trunc", "count", "ids")}
        state, count, ids = self._state, self._count, self._traj_ids
        uniforms = torch.rand(T, N, 2, generator=self._gen).unbind(0)
        for u in uniforms:
            # the visited rows only: a whole-table softmax costs more than a batch of steps
            policy_cdf = torch.softmax(epsilon_uniform_logits(logits_table[state], eps), -1).cumsum_(-1)
            policy_cdf[:, -1] = 1.0 + 1e-6
            a = (u[:, :1] >= policy_cdf).sum(-1)
            nxt, k = self._model.successors_of(state, a, u[:, 1])
            term = self._model.terminal[nxt]
            # StepCounter's rule (a terminal step can be truncated too)
            trunc = torch.zeros_like(term) if self.max_steps is None else count + 1 >= self.max_steps
            for name, v in zip(cols, (state, a, k, nxt, term, trunc, count, ids)):
                cols[name].append(v)
            done = term | trunc
            count = torch.where(done, 0, count + 1)
            n_done = int(done.sum())
            if n_done:
                state = nxt.clone()
                state[done] = self._sample_initial(n_done)
                ids = ids.clone()
                ids[done] = torch.arange(self._next_traj_id, self._next_traj_id + n_done)
                self._next_traj_id += n_done
            else:
                state = nxt
        self._state, self._count, self._traj_ids = state, count, ids
        self._frames += N * T
        c = {name: torch.stack(v, 1) for name, v in cols.items()}
        s, a = c["s"], c["a"]
        logits = epsilon_uniform_logits(logits_table[s], eps)
        term, trunc = c["term"].unsqueeze(-1), c["trunc"].unsqueeze(-1)
        false = torch.zeros(N, T, 1, dtype=torch.bool)
        batch = TensorDict({
            "observation": s,
            "action": a,
            "logits": logits,
            "action_log_prob": torch.log_softmax(logits, -1).gather(-1, a.unsqueeze(-1)).squeeze(-1),
            "step_count": c["count"].unsqueeze(-1),
            "done": false,
            "terminated": false.clone(),
            "truncated": false.clone(),
            "collector": TensorDict({"traj_ids": c["ids"]}, [N, T]),
            "next": TensorDict({
                "observation": c["s2"],
                "reward": self._model.rewards[s, a, c["k"]].unsqueeze(-1),
                "step_count": c["count"].unsqueeze(-1) + 1,
                "terminated": term,
                "truncated": trunc,
                "done": term | trunc,
            }, [N, T]),
        }, [N, T])
        if self.storing_device is not None:
            batch = batch.to(self.storing_device)
        return batch if self.postproc is None else self.postproc(batch)

    def iterator(self) -> Iterator[TensorDictBase]:
        while self.total_frames < 0 or self._frames < self.total_frames:
            yield self.rollout()

    def update_policy_weights_(self, *args, **kwargs) -> None:
        """A no-op: the actor's table is read in place at every batch."""

    # ------------------------------------------------------------------ state
    def set_seed(self, seed: int, static_seed: bool = False) -> int:
        self._gen.manual_seed(int(seed))
        return int(seed)

    def state_dict(self) -> dict:
        return {"state": self._state.clone(), "count": self._count.clone(), "traj_ids": self._traj_ids.clone(),
                "next_traj_id": self._next_traj_id, "frames": self._frames, "generator": self._gen.get_state()}

    def load_state_dict(self, state: dict) -> None:
        if state["state"].shape != self._state.shape:
            raise ValueError(f"TabularModelCollector: the saved state is for {list(state['state'].shape)} envs, "
                             f"this collector runs {self.num_envs}")
        self._state, self._count = state["state"].clone(), state["count"].clone()
        self._traj_ids, self._next_traj_id = state["traj_ids"].clone(), int(state["next_traj_id"])
        self._frames = int(state["frames"])
        self._gen.set_state(state["generator"])

    def shutdown(self, *args, **kwargs) -> None:
        pass
