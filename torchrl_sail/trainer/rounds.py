"""The loop of the peers that learn from rounds of fresh data (GAIL, SQIL): collect -> update -> hooks.

Unlike :class:`~torchrl_sail.trainer.SAILTrainer`, which knows Algorithm 1's three
steps, a round here is one collector batch handed to one ``updater`` call. The hooks
(:mod:`torchrl_sail.trainer.hooks`) are the same: evaluation, logging, progress and
atomic checkpoints of the components' own ``state_dict`` s.
"""
from __future__ import annotations

import time
from dataclasses import asdict

import torch

from .hook_states import hook_states, load_hook_states
from .loop import TrainerState, run_with_hooks
from .sources import _flatten_workers

__all__ = ["RoundTrainer", "ROUND_CHECKPOINT_FORMAT"]

ROUND_CHECKPOINT_FORMAT = "torchrl_sail.RoundTrainer/1"


class RoundTrainer:
    """Each iteration: one ``[N, T]`` batch from ``collector``, then ``updater(batch) -> metrics``.

    Args:
        collector: a TorchRL collector in frames mode (``[N, T]`` or ``[W, N, T]`` batches).
        updater: a callable on a batch returning a dict of metrics, with ``state_dict`` /
            ``load_state_dict`` (:class:`~torchrl_sail.baselines.GAILUpdater`,
            :class:`~torchrl_sail.baselines.SQILUpdater`).

    Keyword Args:
        iterations (int): rounds to run in :meth:`train`.
        hooks: as for :class:`~torchrl_sail.trainer.SAILTrainer`.

    Attributes:
        state: the iteration, episode and frame counters (a
            :class:`~torchrl_sail.trainer.TrainerState`).
        timings: seconds spent collecting and updating.

    Examples:
        >>> import torch
        >>> from torchrl_sail.modules import make_tabular_actor
        >>> from torchrl_sail.tabular import TabularEnv, random_mdp
        >>> from torchrl_sail.trainer import ResumableCollector, RoundTrainer
        >>> mdp, _ = random_mdp(5, 2, seed=0)
        >>> actor = make_tabular_actor(5, 2)
        >>> collector = ResumableCollector(TabularEnv(mdp, num_envs=2, seed=0), actor, frames_per_batch=8,
        ...                                total_frames=-1)
        >>> class CountFrames:
        ...     def __call__(self, batch):
        ...         return {"frames": batch.numel()}
        ...     def state_dict(self):
        ...         return {}
        ...     def load_state_dict(self, state):
        ...         pass
        >>> trainer = RoundTrainer(collector, CountFrames(), iterations=3)
        >>> trainer.train().frames
        24
        >>> collector.shutdown()
    """

    checkpoint_format = ROUND_CHECKPOINT_FORMAT

    def __init__(self, collector, updater, *, iterations: int, hooks=()) -> None:
        if iterations < 0:
            raise ValueError(f"iterations must be >= 0, got {iterations}")
        self.collector, self.updater = collector, updater
        self.iterations = int(iterations)
        self.hooks = list(hooks)
        self.state = TrainerState()
        self.timings = {"collect": 0.0, "update": 0.0}
        self._stream = None

    def run_iteration(self) -> dict:
        """One round; returns its metrics."""
        t0 = time.perf_counter()
        if self._stream is None:
            self._stream = iter(self.collector)
        batch = _flatten_workers(next(self._stream))
        t1 = time.perf_counter()
        metrics = dict(self.updater(batch))
        self.collector.update_policy_weights_()
        t2 = time.perf_counter()
        episodes = int(batch.get(("next", "done")).sum())
        self.state.episodes += episodes
        self.state.frames += batch.numel()
        self.state.iteration += 1
        self.timings["collect"] += t1 - t0
        self.timings["update"] += t2 - t1
        metrics.update(episodes_in_iteration=episodes, frames_in_iteration=batch.numel())
        return metrics

    def train(self, stop=None) -> TrainerState:
        """Run until ``iterations``; the hooks see the start, every iteration and the end (``stop``: see
        :func:`~torchrl_sail.trainer.loop.run_with_hooks`)."""
        return run_with_hooks(self, stop)

    def state_dict(self) -> dict:
        coll = self.collector.state_dict() if hasattr(self.collector, "state_dict") else None
        return {
            "format": self.checkpoint_format,
            "state": asdict(self.state),
            "timings": dict(self.timings),
            "collector": coll,
            "updater": self.updater.state_dict(),
            "hooks": hook_states(self.hooks),
            "torch_rng": torch.get_rng_state(),
        }

    def load_state_dict(self, state: dict) -> None:
        self.state = TrainerState(**state["state"])
        self.timings.update(state["timings"])
        self.updater.load_state_dict(state["updater"])
        if state["collector"] is not None and hasattr(self.collector, "load_state_dict"):
            self.collector.load_state_dict(state["collector"])
        load_hook_states(self.hooks, state["hooks"])
        torch.set_rng_state(state["torch_rng"])
        self._stream = None
