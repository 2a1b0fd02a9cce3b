"""The SAIL training loop: source -> step -> hooks (paper Algorithm 1)."""
from __future__ import annotations

import contextlib
import time
from dataclasses import asdict, dataclass

import torch

from .hook_states import hook_states, load_hook_states
from .step import SAILStep

__all__ = ["SAILTrainer", "TrainerState", "CHECKPOINT_FORMAT", "run_with_hooks"]

CHECKPOINT_FORMAT = "torchrl_sail.SAILTrainer/2"


@dataclass
class TrainerState:
    """Counters of a :class:`SAILTrainer` run (``trainer.state``)."""

    iteration: int = 0
    episodes: int = 0
    frames: int = 0


def run_with_hooks(trainer, stop=None) -> TrainerState:
    """``trainer.run_iteration()`` until ``trainer.iterations``, calling ``trainer.hooks`` at the start, after
    every iteration and at the end, and closing them also after an error. Returns ``trainer.state``.

    ``stop``: a :class:`~torchrl_sail.trainer.interrupt.StopRequest`. When it is set (a signal), the loop
    stops after the iteration it is in and its hooks: every hook's ``on_interrupt(trainer)`` takes the
    state (a checkpoint), then :class:`~torchrl_sail.trainer.interrupt.TrainingInterrupted` is raised
    with the iteration. A stop set during the last iteration is raised after ``on_train_end``.

    ``trainer.timings["wall"]`` adds up the wall-clock seconds of the iterations and their hooks; it is
    part of the trainer's ``state_dict``, so a resumed run counts the time of the runs before it (up to
    the checkpoint it resumed from)."""
    start: dict = {}  # shared like an iteration's metrics: an evaluation at the start reaches the logger
    trainer.timings.setdefault("wall", 0.0)
    last = time.perf_counter()
    for hook in trainer.hooks:
        if hasattr(hook, "on_train_start"):
            hook.on_train_start(trainer, start)
    try:
        with stop.deferring() if stop is not None else contextlib.nullcontext():
            while trainer.state.iteration < trainer.iterations:
                metrics = trainer.run_iteration()
                now = time.perf_counter()  # before the hooks: a checkpoint written by them holds it
                trainer.timings["wall"] += now - last
                last = now
                for hook in trainer.hooks:
                    hook.after_iteration(trainer, metrics)
                if stop is not None and stop.requested and trainer.state.iteration < trainer.iterations:
                    for hook in trainer.hooks:
                        if hasattr(hook, "on_interrupt"):
                            hook.on_interrupt(trainer)
                    stop.check(trainer.state.iteration)
            for hook in trainer.hooks:
                if hasattr(hook, "on_train_end"):
                    hook.on_train_end(trainer)
            trainer.timings["wall"] += time.perf_counter() - last
        if stop is not None:
            stop.check(trainer.state.iteration)
    finally:  # also after an error: release what the hooks hold (progress bars, files)
        for hook in trainer.hooks:
            if hasattr(hook, "close"):
                hook.close()
    return trainer.state


class SAILTrainer:
    """Runs Algorithm 1: each iteration takes a source's transitions, steps SAIL, calls the hooks.

    One iteration:

    1. for each part the source yields (``S_E, A_E``): :meth:`SAILStep.td_part`;
       then :meth:`SAILStep.end_td` (one divergence check);
    2. :meth:`SAILStep.refresh_mu_from` the parts' states (and weights);
    3. once ``policy_start_episodes`` episodes have been collected,
       :meth:`SAILStep.policy_step` and ``source.policy_updated()``;
    4. every hook's ``after_iteration(trainer, metrics)``, in order.

    The loop knows nothing about a domain. Evaluation, logging, progress and
    checkpoints are hooks (:mod:`torchrl_sail.trainer.hooks`).

    Args:
        source: an :class:`~torchrl_sail.trainer.OnPolicySource` or
            :class:`~torchrl_sail.trainer.EpisodeReplaySource`.
        step: the :class:`~torchrl_sail.trainer.SAILStep`.

    Keyword Args:
        iterations (int): iterations to run in :meth:`train`.
        policy_start_episodes (int): episodes to collect before the policy moves.
        hooks: objects with ``after_iteration(trainer, metrics)`` and optionally
            ``on_train_start(trainer, metrics)``, ``on_train_end(trainer)`` (after the
            last iteration), ``close()`` (always, also after an error),
            ``state_dict()`` / ``load_state_dict()``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.modules import make_tabular_actor, make_tabular_grad_net
        >>> from torchrl_sail.objectives import SAILLoss, StateDistGradLoss
        >>> from torchrl_sail.tabular import TabularEnv, random_mdp
        >>> from torchrl_sail.trainer import OnPolicySource, ResumableCollector, SAILStep, SAILTrainer
        >>> from torchrl_sail.updaters import SequentialTabularTD, StateDistMean
        >>> mdp, _ = random_mdp(5, 2, seed=0)
        >>> actor, f = make_tabular_actor(5, 2), make_tabular_grad_net(5, 10)
        >>> objective = SAILLoss(actor, f, state_dist_mean=StateDistMean(f))
        >>> demos = TensorDict({"observation": torch.tensor([0, 1]), "action": torch.tensor([1, 0])}, [2])
        >>> step = SAILStep(SequentialTabularTD(StateDistGradLoss(f, actor), lr=0.1), objective,
        ...                 torch.optim.RMSprop(objective.parameters(), lr=0.01), demos, grad_net=f)
        >>> collector = ResumableCollector(TabularEnv(mdp, num_envs=4, seed=0), actor, frames_per_batch=20,
        ...                                total_frames=-1)
        >>> trainer = SAILTrainer(OnPolicySource(collector), step, iterations=3)
        >>> trainer.train().iteration
        3
        >>> collector.shutdown()
    """

    def __init__(self, source, step: SAILStep, *, iterations: int, policy_start_episodes: int = 0,
                 hooks=()) -> None:
        if iterations < 0:
            raise ValueError(f"iterations must be >= 0, got {iterations}")
        if policy_start_episodes < 0:
            raise ValueError(f"policy_start_episodes must be >= 0, got {policy_start_episodes}")
        self.source, self.step = source, step
        self.iterations, self.policy_start_episodes = int(iterations), int(policy_start_episodes)
        self.hooks = list(hooks)
        self.state = TrainerState()
        self.timings = {"collect": 0.0, "td": 0.0, "policy": 0.0}

    def run_iteration(self) -> dict:
        """One iteration of Algorithm 1; returns its metrics."""
        t_collect = t_td = 0.0
        episodes = frames = 0
        done, part_metrics = [], {}
        parts = self.source.iteration()
        while True:
            t0 = time.perf_counter()
            part = next(parts, None)
            t1 = time.perf_counter()
            t_collect += t1 - t0
            if part is None:
                break
            self.step.td_part(part)
            t_td += time.perf_counter() - t1
            episodes += part.episodes
            frames += part.frames
            part_metrics.update(part.metrics)
            done.append(part)
        t1 = time.perf_counter()
        metrics = dict(part_metrics, **self.step.end_td())
        self.step.refresh_mu_from(done)
        t2 = time.perf_counter()
        self.state.episodes += episodes
        self.state.frames += frames
        metrics.update(episodes_in_iteration=episodes, frames_in_iteration=frames)
        if self.state.episodes >= self.policy_start_episodes:
            metrics.update(self.step.policy_step())
            self.source.policy_updated()
        t3 = time.perf_counter()
        self.timings["collect"] += t_collect
        self.timings["td"] += t_td + (t2 - t1)
        self.timings["policy"] += t3 - t2
        self.state.iteration += 1
        return metrics

    def train(self, stop=None) -> TrainerState:
        """Run until ``iterations``; the hooks see the start, every iteration and the end (``stop``: see
        :func:`run_with_hooks`)."""
        return run_with_hooks(self, stop)

    # ------------------------------------------------------------------ state
    def state_dict(self) -> dict:
        """Everything an exact resume needs, at an iteration boundary: the components' own states."""
        return {
            "format": CHECKPOINT_FORMAT,
            "state": asdict(self.state),
            "timings": dict(self.timings),
            "source": self.source.state_dict(),
            "step": self.step.state_dict(),
            "hooks": hook_states(self.hooks),
            "torch_rng": torch.get_rng_state(),
        }

    def load_state_dict(self, state: dict) -> None:
        self.state = TrainerState(**state["state"])
        self.timings.update(state["timings"])
        self.step.load_state_dict(state["step"])
        self.source.load_state_dict(state["source"])
        load_hook_states(self.hooks, state["hooks"])
        torch.set_rng_state(state["torch_rng"])
