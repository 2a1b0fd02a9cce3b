"""The Domain protocol: what the algorithms (:mod:`torchrl_sail.algorithms`) need from a domain.

A domain is built from the typed configuration (:class:`~torchrl_sail.config.AppConfig`)
and a run directory; building it does no work (no env, no value iteration), so a
wrong option is reported before anything runs. The algorithms then ask it, in order,
for the demonstrations, the supervised (BC) policy, SAIL's start, the gradient
network ``f_w``, a collector, an evaluation, a figure.

Options are read where they are used, so an option a run does not use stays unread;
``tests/test_config.py`` checks that every composed option of every domain x algorithm
pair is read by some run of that pair.
"""
from __future__ import annotations

import contextlib
from collections.abc import Callable
from typing import Any, ClassVar

import torch
from tensordict import TensorDictBase

from ..config import AppConfig, ConfigError

__all__ = ["Domain", "preserve_num_threads"]


@contextlib.contextmanager
def preserve_num_threads():
    """Restore torch's thread count on exit (TorchRL's multi-process collectors lower it)."""
    n = torch.get_num_threads()
    try:
        yield
    finally:
        if torch.get_num_threads() != n:
            torch.set_num_threads(n)


class Domain:
    """Base class of the domains; subclasses set the class attributes and override the methods.

    Attributes:
        name: the ``domain=`` name.
        tabular: ``f_w`` is a table (per-transition TD, :class:`~torchrl_sail.updaters.SequentialTabularTD`);
            otherwise a network (:class:`~torchrl_sail.updaters.MinibatchTD`).
        baseline_key: ``results["policies"]`` key of the supervised (BC) policy.
        figure: file name of the figure :meth:`plot` draws (None: none).
        selection_metrics: the reward-free numbers :meth:`training_eval` reports that a run can keep its
            policy by (``trainer.select_by``; lower is better). None on a domain whose evaluation has none.
        sets_training_eval_episodes: :meth:`training_eval` reads ``trainer.eval_episodes``.
    """

    name: ClassVar[str] = ""
    tabular: ClassVar[bool] = False
    baseline_key: ClassVar[str] = "supervised"
    figure: ClassVar[str | None] = None
    selection_metrics: ClassVar[tuple[str, ...]] = ()
    sets_training_eval_episodes: ClassVar[bool] = False

    def __init__(self, cfg: AppConfig, run_dir: str) -> None:
        self.cfg, self.run_dir = cfg, run_dir
        self.opts = cfg.domain
        self.seed = int(cfg.seed)
        self.progress = bool(cfg.trainer.progress)

    def eval_seed(self) -> int:
        """The seed of the final evaluation: ``eval.seed``, or the training seed + 10000 when it is null
        (so a training run's own evaluation and ``mode=eval seed=S`` replay the same episodes)."""
        chosen = self.cfg.eval.seed
        return self.seed + 10_000 if chosen is None else int(chosen)

    # --------------------------------------------------------------- data
    def demonstrations(self) -> TensorDictBase:
        """The flat demonstrations ``[N]`` (``observation``, ``action``); may build the domain first."""
        raise NotImplementedError

    def describe(self, demos: TensorDictBase) -> dict:
        """The first entries of ``results.json`` (domain, demonstrations, ...)."""
        return {"domain": self.name, "demo_steps": int(demos.batch_size.numel())}

    def reference_policies(self) -> dict[str, dict]:
        """Evaluations of reference policies (the racetrack's oracle); none by default."""
        return {}

    # ------------------------------------------------ supervised and start
    def supervised(self, demos: TensorDictBase) -> tuple[Any, dict]:
        """The supervised baseline: ``(policy, extra results)``; ``policy`` goes to :meth:`evaluate`."""
        raise NotImplementedError

    def sail_start(self, demos: TensorDictBase, supervised_policy) -> Any:
        """SAIL's actor (a TorchRL ``ProbabilisticActor``) from the supervised start (Algorithm 1, line 2)."""
        raise NotImplementedError

    def fresh_actor(self, demos: TensorDictBase) -> Any:
        """The domain's actor, untrained (GAIL's ``start=scratch``); ``demos`` may set its input scaling."""
        raise ConfigError(f"domain={self.name} has no untrained actor")

    # ------------------------------------------------------- the peers' pieces
    def make_value_net(self, demos: TensorDictBase) -> Any:
        """GAIL's critic: a ``TensorDictModule`` writing ``state_value``."""
        raise ConfigError(f"domain={self.name} has no value network")

    def make_discriminator(self, demos: TensorDictBase) -> Any:
        """GAIL's ``D(s, a)`` (:mod:`torchrl_sail.modules.discriminators`)."""
        raise ConfigError(f"domain={self.name} has no discriminator")

    def interactive_expert(self):
        """The expert's action in every state, ``[S]`` (DAgger's oracle; tabular domains)."""
        raise ConfigError(f"domain={self.name} has no interactive expert")

    def make_qvalue_net(self, demos: TensorDictBase) -> Any:
        """SQIL's ``Q(s, a)``: a ``TensorDictModule`` writing ``state_action_value``."""
        raise ConfigError(f"domain={self.name} has no Q network")

    # ------------------------------------------------------- SAIL's pieces
    def make_grad_net(self, actor) -> Any:
        """``f_w``: a ``TensorDictModule`` writing ``state_dist_grad`` (``[|theta|]`` per state)."""
        raise NotImplementedError

    def make_collector(self, actor, *, num_envs: int | None = None, **devices):
        """A TorchRL collector of ``actor`` (with the domain's exploration), ``[num_envs, T]`` batches.

        ``num_envs=None``: the domain's ``num_envs`` option. ``devices`` are TorchRL's collector
        device arguments (``policy_device``, ``env_device``, ``storing_device``), passed through.
        The batches carry each action's behaviour log-probability under ``"action_log_prob"``
        (what off-policy SAIL's :class:`~torchrl_sail.data.OffPolicyWeights` divides by).
        """
        raise NotImplementedError

    def uniform_episodes(self, episodes: int, seed: int) -> list[TensorDictBase]:
        """Episodes of the uniform policy with behaviour log-probs (off-policy SAIL)."""
        raise ConfigError(f"domain={self.name} has no uniform-policy episodes")

    def tabular_model(self):
        """The exact model (``.mdp``, ``.config.max_steps``) of a tabular domain."""
        raise ConfigError(f"domain={self.name} is not tabular")

    def training_eval(self, actor, *, name: str = "sail") -> Callable[[int], dict]:
        """``fn(iteration) -> dict``: the evaluation during training (learning curve) of the policy ``name``."""
        raise NotImplementedError

    def after_training(self, actor, trainer, *, name: str = "sail") -> None:
        """Called once a trainer's run ended: :meth:`save_policy` with the run's counters."""
        self.save_policy(actor, name=name, iteration=trainer.state.iteration, episodes=trainer.state.episodes,
                         frames=trainer.state.frames)

    def save_policy(self, policy, *, name: str, **meta) -> None:
        """Write the trained ``policy`` as ``<run dir>/<name>_policy.pt`` for ``mode=eval`` (domains with
        an eval mode; the others keep nothing)."""

    # ---------------------------------------------------------- evaluation
    def evaluate(self, policy) -> dict:
        """The final evaluation of a policy (``eval.episodes`` episodes)."""
        raise NotImplementedError

    def evaluate_checkpoints(self) -> dict:
        """``mode=eval``: evaluate saved policies, no training."""
        raise ConfigError(f"mode=eval is not available on domain={self.name}")

    def finalize(self, results: dict) -> None:
        """Last touches to ``results`` before they are written (none by default)."""

    def plot(self, results: dict, path: str) -> None:
        """Draw :attr:`figure` from ``results``."""
