"""Trainer hooks, one job each: evaluate, keep the selected policy, log, show progress, checkpoint.

A hook has ``after_iteration(trainer, metrics)`` and may have
``on_train_start(trainer, metrics)``, ``on_train_end(trainer)``, ``close()`` and
``state_dict()`` / ``load_state_dict()``. Hooks run in list order after each
iteration and share the iteration's ``metrics`` dict: :class:`EvaluationHook`
adds its results under ``"eval/<name>"``, which :class:`LoggingHook` and
:class:`ProgressHook` then show. Put the evaluation first (and a :class:`PolicySelectionHook`,
which reads the evaluation's history, after it).
"""
from __future__ import annotations

import logging
import math
import os
import pickle
import time
from collections.abc import Callable

import torch

from ..utils.io import (WriteError, atomic_torch_save, remove_stale_temporaries, unreadable_line,
                        whole_archive_problem)
from .hook_states import CheckpointError
from .loop import CHECKPOINT_FORMAT

log = logging.getLogger("torchrl_sail")

__all__ = ["EvaluationHook", "PolicySelectionHook", "LoggingHook", "ProgressHook", "CheckpointHook", "CheckpointError"]


def _scalar(value):
    if isinstance(value, torch.Tensor) and value.numel() == 1:
        value = value.item()
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return None if isinstance(value, float) and math.isnan(value) else float(value)


class EvaluationHook:
    """Call ``fn(iteration) -> dict`` at the start, every ``interval`` iterations and at the end.

    Results go into ``history`` (``{"iteration", "episodes", **fn(...)}`` per call) and
    into the iteration's metrics as ``"eval/<key>"``. ``seconds`` is the time spent in ``fn``.

    Examples:
        >>> from torchrl_sail.trainer import EvaluationHook
        >>> hook = EvaluationHook(lambda it: {"score": 1.0}, interval=100)
        >>> hook.history, hook.interval
        ([], 100)
    """

    def __init__(self, fn: Callable[[int], dict], interval: int) -> None:
        if interval < 1:
            raise ValueError(f"evaluation interval must be >= 1, got {interval}")
        self.fn, self.interval = fn, int(interval)
        self.history: list[dict] = []
        self.seconds = 0.0

    def evaluate(self, trainer) -> dict:
        t0 = time.perf_counter()
        out = self.fn(trainer.state.iteration)
        self.seconds += time.perf_counter() - t0
        self.history.append({"iteration": trainer.state.iteration, "episodes": trainer.state.episodes,
                             "frames": trainer.state.frames, **out})
        return out

    def on_train_start(self, trainer, metrics: dict) -> None:
        if trainer.state.iteration == 0 and not self.history:
            metrics.update({f"eval/{k}": v for k, v in self.evaluate(trainer).items()})

    def after_iteration(self, trainer, metrics: dict) -> None:
        if trainer.state.iteration % self.interval == 0:
            metrics.update({f"eval/{k}": v for k, v in self.evaluate(trainer).items()})

    def on_train_end(self, trainer) -> None:
        if not self.history or self.history[-1]["iteration"] != trainer.state.iteration:
            self.evaluate(trainer)

    def state_dict(self) -> dict:
        return {"history": list(self.history), "seconds": self.seconds}

    def load_state_dict(self, state: dict) -> None:
        self.history, self.seconds = list(state["history"]), float(state["seconds"])


class PolicySelectionHook:
    """Keep a copy of the policy at the training evaluation with the lowest ``key``.

    After each evaluation of ``evaluation`` (an :class:`EvaluationHook`, earlier in the hook list) whose
    record holds ``key`` lower than every one before, the hook copies ``policy``'s state (on the CPU);
    a tie keeps the earlier policy. The evaluation at the start counts, so the start itself can be
    selected. :attr:`selected` says which evaluation it was, :meth:`selected_policy` rebuilds that
    policy. The copy is part of :meth:`state_dict`, so a resumed run keeps it.

    ``key`` should be a number the evaluation reports without the reward (for an imitation run:
    ``state_distance``, how far the evaluation's states are from the demonstrated ones), or the choice
    uses what imitation does not have.

    Examples:
        >>> import torch
        >>> from torchrl_sail.trainer import EvaluationHook, PolicySelectionHook
        >>> policy = torch.nn.Linear(2, 1)
        >>> evaluation = EvaluationHook(lambda it: {"state_distance": 1.0}, interval=10)
        >>> hook = PolicySelectionHook(evaluation, policy, key="state_distance")
        >>> hook.selected is None
        True
    """

    def __init__(self, evaluation: EvaluationHook, policy: torch.nn.Module, key: str) -> None:
        self.evaluation, self.policy, self.key = evaluation, policy, str(key)
        self.selected: dict | None = None
        self._policy_state: dict | None = None
        self._seen = 0

    def _consider(self) -> None:
        history = self.evaluation.history
        if len(history) == self._seen:
            return
        self._seen = len(history)
        record = history[-1]
        if self.key not in record:
            raise KeyError(f"policy selection by {self.key!r}: the training evaluation reports no such number "
                           f"(it reports: {', '.join(k for k in record if k not in ('iteration', 'episodes', 'frames'))})")
        value = _scalar(record[self.key])
        if value is None or not math.isfinite(value):
            raise ValueError(f"policy selection by {self.key!r}: the evaluation at iteration {record['iteration']} "
                             f"gave {record[self.key]!r}, not a finite number")
        if self.selected is None or value < self.selected[self.key]:
            self.selected = {"iteration": int(record["iteration"]), "frames": int(record["frames"]),
                             "episodes": int(record["episodes"]), self.key: value}
            self._policy_state = {k: v.detach().to("cpu", copy=True) for k, v in self.policy.state_dict().items()}

    def on_train_start(self, trainer, metrics: dict) -> None:
        self._consider()

    def after_iteration(self, trainer, metrics: dict) -> None:
        self._consider()

    def on_train_end(self, trainer) -> None:
        self._consider()

    def selected_policy(self) -> torch.nn.Module | None:
        """A copy of the policy with the selected state, on the CPU (None: no evaluation yet)."""
        import copy

        if self._policy_state is None:
            return None
        policy = copy.deepcopy(self.policy).to("cpu")
        policy.load_state_dict(self._policy_state)
        return policy

    def state_dict(self) -> dict:
        return {"key": self.key, "selected": None if self.selected is None else dict(self.selected),
                "policy": self._policy_state, "seen": self._seen}

    def load_state_dict(self, state: dict) -> None:
        if state["key"] != self.key:
            raise CheckpointError(f"the checkpoint's policy selection is by {state['key']!r}, this run's by "
                                  f"{self.key!r}: resume with trainer.select_by={state['key']}")
        self.selected = None if state["selected"] is None else dict(state["selected"])
        self._policy_state, self._seen = state["policy"], int(state["seen"])


class LoggingHook:
    """Log numbers to a TorchRL logger: ``train/<key>`` every ``interval`` iterations, ``eval/<key>``
    whenever an evaluation ran, and the trainer's cumulative ``time/<phase>`` seconds."""

    def __init__(self, logger, interval: int = 10) -> None:
        if interval < 1:
            raise ValueError(f"log interval must be >= 1, got {interval}")
        self.logger, self.interval = logger, int(interval)

    def on_train_start(self, trainer, metrics: dict) -> None:
        for k, v in metrics.items():  # the evaluation before the first iteration
            if k.startswith("eval/") and (x := _scalar(v)) is not None:
                self.logger.log_scalar(k, x, step=trainer.state.iteration)

    def after_iteration(self, trainer, metrics: dict) -> None:
        it = trainer.state.iteration
        regular = it % self.interval == 0
        for k, v in metrics.items():
            is_eval = k.startswith("eval/")
            if not (regular or is_eval):
                continue
            x = _scalar(v)
            if x is not None:
                self.logger.log_scalar(k if is_eval else f"train/{k}", x, step=it)
        if regular:
            for phase, seconds in trainer.timings.items():
                self.logger.log_scalar(f"time/{phase}", float(seconds), step=it)


class ProgressHook:
    """A tqdm progress bar over the iterations, showing the latest evaluation."""

    def __init__(self, desc: str = "SAIL", interval: int = 10) -> None:
        self.desc, self.interval = desc, max(1, int(interval))
        self._bar = None
        self._shown: dict = {}

    def on_train_start(self, trainer, metrics: dict) -> None:
        from tqdm.auto import tqdm

        self._bar = tqdm(total=trainer.iterations, initial=trainer.state.iteration, desc=self.desc,
                         dynamic_ncols=True)

    def after_iteration(self, trainer, metrics: dict) -> None:
        if self._bar is None:
            return
        self._bar.update(1)
        self._shown.update({k[5:]: x for k, v in metrics.items() if k.startswith("eval/")
                            and (x := _scalar(v)) is not None})
        if trainer.state.iteration % self.interval == 0:
            self._bar.set_postfix({**{k: round(v, 3) for k, v in self._shown.items()}, "eps": trainer.state.episodes})

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


class CheckpointHook:
    """Write ``trainer.state_dict()`` atomically every ``interval`` iterations and at the end.

    A crash mid-write leaves the previous checkpoint intact (a temporary file,
    then ``os.replace``). :meth:`load` restores a trainer from the file, read
    with ``torch.load(weights_only=True)``: a checkpoint holds tensors and
    plain containers only, so loading one never runs code.

    A periodic write that fails with an OS error (a full disk, a file-size limit) does not stop
    training: the previous checkpoint stays, the failure is kept in :attr:`failures` (one
    :class:`~torchrl_sail.utils.io.WriteError` each) and logged. The last iteration is written once,
    at the end. With ``defer_final=True`` the end of training only takes the trainer's state;
    :meth:`write_final` writes it, so that a run can write its results first and a failed checkpoint
    never costs them (the final write's error is raised).

    Examples:
        >>> import os, tempfile
        >>> from torchrl_sail.trainer import CheckpointHook
        >>> hook = CheckpointHook(os.path.join(tempfile.mkdtemp(), "checkpoint.pt"), interval=500)
        >>> # trainer.hooks.append(hook); trainer.train()   ...later, in a new process:
        >>> # hook.load(trainer); trainer.train()           continues exactly where it stopped
        >>> hook.interval
        500
    """

    def __init__(self, path: str, interval: int, *, defer_final: bool = False) -> None:
        if interval < 1:
            raise ValueError(f"checkpoint interval must be >= 1, got {interval}")
        self.path, self.interval = os.fspath(path), int(interval)
        self.defer_final = bool(defer_final)
        self.failures: list[WriteError] = []
        self._final_state: dict | None = None
        self._written_iteration: int | None = None  # the iteration whose state the file holds
        self._final_iteration: int | None = None

    def after_iteration(self, trainer, metrics: dict) -> None:
        iteration = trainer.state.iteration
        if iteration % self.interval == 0 and iteration != getattr(trainer, "iterations", None):
            try:
                self.save(trainer)
            except WriteError as err:  # training goes on; the previous checkpoint is intact
                self.failures.append(err)
                log.warning("checkpoint of iteration %d not written (the previous one is intact): %s", iteration, err)

    def on_interrupt(self, trainer) -> None:
        """A stop between iterations (a signal): the state of this iteration is taken for
        :meth:`write_final` (``defer_final=True``) or written now, unless it is already on disk."""
        if self._written_iteration == trainer.state.iteration:
            return
        self.on_train_end(trainer)

    def on_train_end(self, trainer) -> None:
        if self.defer_final:
            self._final_state = trainer.state_dict()  # taken now, before the collector shuts down
            self._final_iteration = trainer.state.iteration
        else:
            self.save(trainer)

    @property
    def iteration_on_disk(self) -> int | None:
        """The iteration of the state this hook last wrote to :attr:`path` (None: it wrote none)."""
        return self._written_iteration

    @property
    def final_pending(self) -> bool:
        """Whether a deferred final state waits for :meth:`write_final`."""
        return self._final_state is not None

    def write_final(self) -> None:
        """Write the state the end of training took (``defer_final=True``); raises its
        :class:`~torchrl_sail.utils.io.WriteError`."""
        if self._final_state is None:
            return
        state, self._final_state = self._final_state, None
        atomic_torch_save(state, self.path)
        self._written_iteration = self._final_iteration

    def save(self, trainer) -> None:
        atomic_torch_save(trainer.state_dict(), self.path)
        self._written_iteration = trainer.state.iteration

    def load(self, trainer) -> None:
        """Restore ``trainer`` from :attr:`path`; raises :class:`CheckpointError` naming the problem."""
        if not os.path.exists(self.path):
            raise CheckpointError(f"no checkpoint at {self.path} to resume from")
        remove_stale_temporaries(self.path)  # a run killed mid-save leaves its temporary file; the checkpoint is whole
        problem = whole_archive_problem(self.path)
        if problem is not None:
            raise CheckpointError(f"the checkpoint {self.path} {problem}")
        try:
            state = torch.load(self.path, map_location="cpu", weights_only=True)
        except pickle.UnpicklingError as err:  # pickled code or not a torch file: never unpickled
            raise CheckpointError(unreadable_line(self.path, err)) from None
        except Exception as err:  # noqa: BLE001 - a corrupt file of any kind
            first = next((line.strip() for line in str(err).splitlines() if line.strip()), type(err).__name__)
            raise CheckpointError(f"cannot read checkpoint {self.path}: {first}") from None
        expected = getattr(trainer, "checkpoint_format", CHECKPOINT_FORMAT)
        if not isinstance(state, dict) or state.get("format") != expected:
            raise CheckpointError(f"{self.path} is not a {expected} checkpoint (missing or other 'format')")
        try:
            trainer.load_state_dict(state)
        except (RuntimeError, KeyError, ValueError, TypeError) as err:
            first = next((line.strip() for line in str(err).splitlines() if line.strip()), type(err).__name__)
            raise CheckpointError(f"the checkpoint {self.path} does not match this run: {first}") from None
