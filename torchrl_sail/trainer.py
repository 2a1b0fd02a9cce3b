"""The collector-driven SAIL trainer (paper Algorithm 1), generic over domains.

One iteration:

1. take ``[N, T]`` batches from a TorchRL ``Collector`` running the current
   policy until ``episodes_per_iteration`` episodes have finished
   (``S_E, A_E``; episodes run on across iterations, so the stream of
   transitions is the policy's own, with no bias toward short episodes);
2. update ``f_w`` with :class:`~torchrl_sail.objectives.StateDistGradLoss`:
   per-transition SGD in place for a tabular ``f`` (``online_update_``), or
   optimiser steps on minibatches for a neural one;
3. refresh ``mu`` (mean of ``f_w`` over the sampled states);
4. step the policy on :class:`~torchrl_sail.objectives.SAILObjective` over the
   demonstrations (once ``policy_start_episodes`` episodes have been seen);
5. call the hooks: evaluation, logging, checkpointing.

The trainer knows nothing about a domain: the racetrack and the walker build
their own collector, networks and evaluation and hand them in.
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import torch
from tensordict import TensorDictBase

from .data.episode_buffer import EpisodeAssembler, EpisodeReplayBuffer
from .data.episodes import RestartLinker
from .objectives import SAILObjective, StateDistGradLoss

__all__ = ["SAILTrainer", "TrainerConfig", "CheckpointError", "Checkpointer"]


class CheckpointError(RuntimeError):
    """A checkpoint cannot be read or does not match the run resuming from it."""


@dataclass
class TrainerConfig:
    """Knobs of :class:`SAILTrainer` (the Hydra ``trainer`` group maps onto these).

    Examples:
        >>> from torchrl_sail import TrainerConfig
        >>> TrainerConfig(iterations=10, td_lr=0.05).episodes_per_iteration
        20
        >>> TrainerConfig(first_state="anchor")
        Traceback (most recent call last):
        ...
        ValueError: first_state must be 'wrap' or 'none', got 'anchor'

    Attributes:
        iterations: number of Algorithm-1 iterations.
        episodes_per_iteration: finished episodes that end an iteration (None:
            one collector batch per iteration).
        td_lr: SGD step of the tabular online TD update (ignored with a TD optimiser).
        td_lr_decay: multiply ``td_lr`` by this after every iteration.
        td_minibatch: transitions per optimiser step for a neural ``f`` (None: whole batch).
        first_state: ``"wrap"`` (link each terminating transition to the reset
            state that follows it, the restart chain; see
            :class:`~torchrl_sail.data.RestartLinker`) or ``"none"``.
        policy_start_episodes: episodes to collect before the policy moves.
        demo_batch_size: demonstration pairs per policy step (None: all).
        eval_interval: call ``eval_fn`` every this many iterations (0: never).
        log_interval: log training metrics every this many iterations.
        replay_episodes: with a replay buffer, episodes sampled for the TD
            update each iteration.
    """

    iterations: int = 5000
    episodes_per_iteration: int | None = 20
    td_lr: float = 0.1
    td_lr_decay: float = 1.0
    td_minibatch: int | None = None
    first_state: str = "wrap"
    policy_start_episodes: int = 0
    demo_batch_size: int | None = None
    eval_interval: int = 0
    log_interval: int = 10
    observation_keys: tuple = ("observation",)
    progress: bool = True
    replay_episodes: int = 20

    def __post_init__(self):
        if self.first_state not in ("wrap", "none"):
            raise ValueError(f"first_state must be 'wrap' or 'none', got {self.first_state!r}")
        if self.iterations < 0:
            raise ValueError(f"iterations must be >= 0, got {self.iterations}")


@dataclass
class TrainerState:
    """Counters and evaluation history of a :class:`SAILTrainer` run (``trainer.state``)."""

    iteration: int = 0
    episodes: int = 0
    frames: int = 0
    history: list = field(default_factory=list)


class SAILTrainer:
    """Runs Algorithm 1 from a collector, the two SAIL losses and optimisers.

    Args:
        collector: an iterable of ``[N, T]`` batches (a TorchRL ``Collector``
            over a batched env, in its ordinary frames mode).
        td_loss: the :class:`StateDistGradLoss` of ``f_w``.
        objective: the :class:`SAILObjective` of the policy.
        policy_optimizer: optimiser over ``objective.parameters()``.
        demonstrations: flat TensorDict ``[N]`` of demonstrated pairs.
        config: :class:`TrainerConfig`.
        td_optimizer: optimiser over ``td_loss.parameters()`` for a neural
            ``f``; None uses ``online_update_`` (tabular ``f``).
        eval_fn: ``eval_fn(iteration) -> dict`` of metrics, called every
            ``config.eval_interval`` iterations and at the end.
        logger: a TorchRL logger (``log_scalar(name, value, step)``) or None.
        hooks: extra callables ``hook(trainer)`` after each iteration
            (checkpointing, early stopping).
        replay: an :class:`~torchrl_sail.data.EpisodeReplayBuffer` for
            off-policy SAIL: each iteration adds the newly finished episodes
            (none when ``episodes_per_iteration == 0``: a fixed set) and the TD
            update runs on ``replay_episodes`` episodes sampled from it, weighted
            by the buffer's transform (set the loss's ``weight`` key to match).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.collectors import Collector
        >>> from torchrl_sail import SAILObjective, SAILTrainer, StateDistGradLoss, TrainerConfig
        >>> from torchrl_sail.modules import make_tabular_actor, make_tabular_grad_net
        >>> from torchrl_sail.tabular import TabularEnv, random_mdp
        >>> mdp, _ = random_mdp(5, 2, seed=0)
        >>> actor, f = make_tabular_actor(5, 2), make_tabular_grad_net(5, 10)
        >>> td_loss, objective = StateDistGradLoss(f, actor), SAILObjective(actor, f)
        >>> collector = Collector(TabularEnv(mdp, num_envs=4, seed=0), actor, frames_per_batch=20, total_frames=-1)
        >>> demos = TensorDict({"observation": torch.tensor([0, 1]), "action": torch.tensor([1, 0])}, [2])
        >>> trainer = SAILTrainer(collector, td_loss, objective, torch.optim.RMSprop(objective.parameters(), lr=0.01),
        ...                       demos, TrainerConfig(iterations=3, episodes_per_iteration=None, progress=False))
        >>> trainer.train().iteration
        3
        >>> collector.shutdown()
    """

    def __init__(
        self,
        collector,
        td_loss: StateDistGradLoss,
        objective: SAILObjective,
        policy_optimizer: torch.optim.Optimizer,
        demonstrations: TensorDictBase,
        config: TrainerConfig | None = None,
        *,
        td_optimizer: torch.optim.Optimizer | None = None,
        eval_fn: Callable[[int], dict] | None = None,
        logger=None,
        hooks: list[Callable] | None = None,
        generator: torch.Generator | None = None,
        replay: EpisodeReplayBuffer | None = None,
    ) -> None:
        if demonstrations.batch_size.numel() == 0:
            raise ValueError("SAILTrainer: the demonstrations are empty")
        self.collector = collector
        self.td_loss = td_loss
        self.objective = objective
        self.policy_optimizer = policy_optimizer
        self.td_optimizer = td_optimizer
        self.demonstrations = demonstrations.reshape(-1)
        self.config = config or TrainerConfig()
        self.eval_fn = eval_fn
        self.logger = logger
        self.hooks = list(hooks or [])
        self.state = TrainerState()
        self.generator = generator or torch.Generator().manual_seed(0)
        self._iter = None
        self.linker = RestartLinker(self.config.observation_keys)
        self.replay = replay
        self.assembler = EpisodeAssembler()
        self.timings = {"collect": 0.0, "td": 0.0, "policy": 0.0, "eval": 0.0}

    # ---------------------------------------------------------------- pieces
    def _next_batch(self) -> TensorDictBase:
        if self._iter is None:
            self._iter = iter(self.collector)
        batch = next(self._iter)
        if batch.ndim > 2:  # a multi-process collector stacks its workers: [W, N, T] -> [W * N, T]
            batch = batch.reshape(-1, batch.shape[-1])
        return batch

    def td_update(self, batch: TensorDictBase) -> float:
        """Step ``f_w`` on one ``[N, T]`` batch; returns the mean TD-error norm (or NaN)."""
        cfg = self.config
        batch = self.linker(batch) if cfg.first_state == "wrap" else batch.reshape(-1)
        if batch.batch_size.numel() == 0:
            return math.nan
        if self.td_optimizer is None:
            lr = cfg.td_lr * cfg.td_lr_decay ** self.state.iteration
            self.td_loss.online_update_(batch, lr=lr)
            return math.nan
        flat = batch.reshape(-1)
        size = cfg.td_minibatch or flat.batch_size.numel()
        errs = []
        for mb in flat.split(size):
            out = self.td_loss(mb)
            self.td_optimizer.zero_grad(set_to_none=True)
            out["loss_state_dist_grad"].backward()
            self.td_optimizer.step()
            errs.append(float(out["td_error"]))
        return sum(errs) / max(1, len(errs))

    def demo_batch(self) -> TensorDictBase:
        n = self.config.demo_batch_size
        if n is None or n >= self.demonstrations.batch_size.numel():
            return self.demonstrations
        idx = torch.randint(self.demonstrations.batch_size.numel(), (n,), generator=self.generator)
        return self.demonstrations[idx]

    def policy_update(self) -> dict:
        losses = self.objective(self.demo_batch())
        total = sum(v for k, v in losses.items() if k.startswith("loss_"))
        self.policy_optimizer.zero_grad(set_to_none=True)
        total.backward()
        self.policy_optimizer.step()
        if hasattr(self.collector, "update_policy_weights_"):
            self.collector.update_policy_weights_()
        return {k: float(v.detach()) for k, v in losses.items()}

    # ----------------------------------------------------------- checkpoints
    def _collector_env(self):
        env = getattr(self.collector, "env", None)
        base = getattr(env, "base_env", env)
        return base if hasattr(base, "snapshot") else None

    def _multiprocess(self) -> bool:
        from torchrl.collectors import MultiCollector

        return isinstance(self.collector, MultiCollector)

    def state_dict(self) -> dict:
        """Everything an exact resume needs, at an iteration boundary.

        A multi-process collector's state is not saved (asking its busy workers for it can
        block); such a run resumes with fresh episodes instead of exactly.

        Policy, ``f_w`` (a tabular ``f`` stored as its non-zero rows), ``mu``,
        optimisers, replay buffer, pending stream pieces, RNG states, counters,
        and the collector with its env's hidden state (exact for envs with
        ``snapshot()``, such as :class:`~torchrl_sail.tabular.TabularEnv`).
        """
        from .modules.grad_nets import find_tabular_grad_net

        td_state = {k: v for k, v in self.td_loss.state_dict().items()}
        tables = {}
        tab = find_tabular_grad_net(self.td_loss.grad_net)
        if tab is not None:
            for k in [k for k, v in td_state.items() if isinstance(v, torch.Tensor) and v.data_ptr() == tab.table.data_ptr()]:
                td_state.pop(k)
            rows = (tab.table.detach() != 0).any(-1).nonzero().squeeze(-1)
            tables = {"shape": tuple(tab.table.shape), "rows": rows, "values": tab.table.detach()[rows].clone()}
        sd = {
            "format": "torchrl_sail.SAILTrainer/1",
            "state": {"iteration": self.state.iteration, "episodes": self.state.episodes, "frames": self.state.frames,
                      "history": list(self.state.history)},
            "timings": dict(self.timings),
            "td_loss": td_state,
            "tabular_f": tables,
            "objective": self.objective.state_dict(),
            "policy_optimizer": self.policy_optimizer.state_dict(),
            "td_optimizer": None if self.td_optimizer is None else self.td_optimizer.state_dict(),
            "generator": self.generator.get_state(),
            "torch_rng": torch.get_rng_state(),
            "linker": (self.linker._held, self.linker._held_rows),
            "assembler": self.assembler._pending,
            "replay": None,
            "collector": None,
        }
        if self.replay is not None:
            sd["replay"] = {"storage": self.replay.rb.state_dict(), "generator": self.replay._gen.get_state()}
        if self.collector is not None and hasattr(self.collector, "state_dict") and not self._multiprocess():
            coll = {"state_dict": self.collector.state_dict()}
            carrier = getattr(self.collector, "_carrier", None)
            if carrier is not None:
                coll["carrier"] = carrier.clone()
            env = self._collector_env()
            coll["env"] = None if env is None else env.snapshot()
            sd["collector"] = coll
        return sd

    def load_state_dict(self, sd: dict) -> None:
        """Restore :meth:`state_dict`; raises :class:`CheckpointError` on a mismatch."""
        from .modules.grad_nets import find_tabular_grad_net

        if not isinstance(sd, dict) or sd.get("format") != "torchrl_sail.SAILTrainer/1":
            raise CheckpointError("not a SAILTrainer checkpoint (missing or unknown 'format')")
        try:
            tab = find_tabular_grad_net(self.td_loss.grad_net)
            missing = self.td_loss.load_state_dict(sd["td_loss"], strict=tab is None)
            if tab is not None:
                t = sd["tabular_f"]
                if tuple(t["shape"]) != tuple(tab.table.shape):
                    raise CheckpointError(f"the checkpoint's f table is {list(t['shape'])}, this run's is {list(tab.table.shape)}")
                with torch.no_grad():
                    tab.table.zero_()
                    tab.table[t["rows"]] = t["values"]
            del missing
            self.objective.load_state_dict(sd["objective"])
            self.policy_optimizer.load_state_dict(sd["policy_optimizer"])
            if self.td_optimizer is not None and sd["td_optimizer"] is not None:
                self.td_optimizer.load_state_dict(sd["td_optimizer"])
        except CheckpointError:
            raise
        except (RuntimeError, KeyError, ValueError) as err:
            raise CheckpointError(f"the checkpoint does not match this run: {str(err).splitlines()[0]}") from None
        st = sd["state"]
        self.state = TrainerState(st["iteration"], st["episodes"], st["frames"], list(st["history"]))
        self.timings.update(sd["timings"])
        self.generator.set_state(sd["generator"])
        self.linker._held, self.linker._held_rows = sd["linker"]
        self.assembler._pending = sd["assembler"]
        if self.replay is not None and sd["replay"] is not None:
            self.replay.rb.load_state_dict(sd["replay"]["storage"])
            self.replay._gen.set_state(sd["replay"]["generator"])
        coll = sd["collector"]
        if coll is not None and self.collector is not None:
            try:
                self.collector.load_state_dict(coll["state_dict"])
                carrier = getattr(self.collector, "_carrier", None)
                if "carrier" in coll and carrier is not None:
                    if coll["carrier"].batch_size != carrier.batch_size:
                        raise ValueError(f"the checkpoint's collector ran {list(coll['carrier'].batch_size)} envs, "
                                         f"this run's runs {list(carrier.batch_size)}")
                    carrier.update(coll["carrier"])
                env = self._collector_env()
                if env is not None and coll["env"] is not None:
                    env.load_snapshot(coll["env"])
            except (RuntimeError, KeyError, ValueError) as err:
                raise CheckpointError(f"the checkpoint does not match this run: {str(err).splitlines()[0]}") from None
        self._iter = None
        torch.set_rng_state(sd["torch_rng"])

    # ------------------------------------------------------------- main loop
    def step(self) -> dict:
        """One iteration of Algorithm 1; returns its metrics."""
        if self.replay is not None:
            return self._replay_step()
        cfg = self.config
        n_eps, frames, t_collect, t_td = 0, 0, 0.0, 0.0
        sampled, errs = [], []
        while True:
            t0 = time.perf_counter()
            batch = self._next_batch()
            t1 = time.perf_counter()
            n_eps += int(batch.get(("next", "done")).sum())
            frames += batch.batch_size.numel()
            errs.append(self.td_update(batch))
            sampled.append(batch.select(*cfg.observation_keys).reshape(-1))
            t_collect += t1 - t0
            t_td += time.perf_counter() - t1
            if cfg.episodes_per_iteration is None or n_eps >= cfg.episodes_per_iteration:
                break
        t1 = time.perf_counter()
        self.objective.update_mu(torch.cat(sampled) if len(sampled) > 1 else sampled[0])
        t2 = time.perf_counter()
        t_td += t2 - t1
        finite = [e for e in errs if not math.isnan(e)]
        td_err = sum(finite) / len(finite) if finite else math.nan
        metrics = {"td_error": td_err, "episodes_in_iteration": n_eps, "frames_in_iteration": frames}
        self.state.episodes += n_eps
        self.state.frames += frames
        if self.state.episodes >= self.config.policy_start_episodes:
            metrics.update(self.policy_update())
        t3 = time.perf_counter()
        self.timings["collect"] += t_collect
        self.timings["td"] += t_td
        self.timings["policy"] += t3 - t2
        self.state.iteration += 1
        return metrics

    def _replay_step(self) -> dict:
        cfg = self.config
        t0 = time.perf_counter()
        new, frames = [], 0
        while cfg.episodes_per_iteration and len(new) < cfg.episodes_per_iteration:
            batch = self._next_batch()
            frames += batch.batch_size.numel()
            new.extend(self.assembler(batch))
        self.replay.extend(new)
        t1 = time.perf_counter()
        sample = self.replay.transitions(self.replay.sample(cfg.replay_episodes))
        weight_key = self.td_loss.tensor_keys.weight
        lr = cfg.td_lr * cfg.td_lr_decay ** self.state.iteration
        if self.td_optimizer is None:
            self.td_loss.online_update_(sample, lr=lr)
        else:
            for mb in sample.split(cfg.td_minibatch or sample.batch_size.numel()):
                out = self.td_loss(mb)
                self.td_optimizer.zero_grad(set_to_none=True)
                out["loss_state_dist_grad"].backward()
                self.td_optimizer.step()
        weights = sample.get(weight_key) if weight_key is not None and weight_key in sample.keys(True) else None
        self.objective.update_mu(sample.select(*cfg.observation_keys), weights)
        t2 = time.perf_counter()
        metrics = {"episodes_in_iteration": len(new), "frames_in_iteration": frames,
                   "replay_transitions": sample.batch_size.numel()}
        self.state.episodes += len(new)
        self.state.frames += frames
        metrics.update(self.policy_update())
        t3 = time.perf_counter()
        self.timings["collect"] += t1 - t0
        self.timings["td"] += t2 - t1
        self.timings["policy"] += t3 - t2
        self.state.iteration += 1
        return metrics

    def evaluate(self) -> dict:
        if self.eval_fn is None:
            return {}
        t0 = time.perf_counter()
        out = self.eval_fn(self.state.iteration)
        self.timings["eval"] += time.perf_counter() - t0
        self.state.history.append({"iteration": self.state.iteration, "episodes": self.state.episodes, **out})
        if self.logger is not None:
            for k, v in out.items():
                if isinstance(v, (int, float)):
                    self.logger.log_scalar(f"eval/{k}", float(v), step=self.state.iteration)
        return out

    def train(self) -> TrainerState:
        """Run until ``config.iterations``; evaluates at the start and the end."""
        cfg = self.config
        bar = None
        if cfg.progress:
            try:
                from tqdm.auto import tqdm

                bar = tqdm(total=cfg.iterations, initial=self.state.iteration, desc="SAIL", dynamic_ncols=True)
            except ImportError:  # pragma: no cover - tqdm is a dependency
                bar = None
        if self.state.iteration == 0 and cfg.eval_interval:
            self.evaluate()
        last_eval = {}
        try:
            while self.state.iteration < cfg.iterations:
                metrics = self.step()
                it = self.state.iteration
                if self.logger is not None and it % cfg.log_interval == 0:
                    for k, v in metrics.items():
                        if isinstance(v, (int, float)) and not (isinstance(v, float) and math.isnan(v)):
                            self.logger.log_scalar(f"train/{k}", float(v), step=it)
                if cfg.eval_interval and it % cfg.eval_interval == 0:
                    last_eval = self.evaluate()
                for hook in self.hooks:
                    hook(self)
                if bar is not None:
                    bar.update(1)
                    if it % cfg.log_interval == 0:
                        show = {k: v for k, v in last_eval.items() if isinstance(v, float)}
                        show["eps"] = self.state.episodes
                        bar.set_postfix({k: (round(v, 3) if isinstance(v, float) else v) for k, v in show.items()})
        finally:
            if bar is not None:
                bar.close()
        if cfg.eval_interval and (not self.state.history or self.state.history[-1]["iteration"] != self.state.iteration):
            self.evaluate()
        return self.state


class Checkpointer:
    """Trainer hook: write ``trainer.state_dict()`` atomically every ``interval`` iterations.

    A crash mid-write leaves the previous checkpoint intact (write to a
    temporary file, then ``os.replace``). Use :meth:`load` to resume.

    Examples:
        >>> import os, tempfile
        >>> from torchrl_sail.trainer import Checkpointer
        >>> ck = Checkpointer(os.path.join(tempfile.mkdtemp(), "checkpoint.pt"), interval=500)
        >>> # trainer.hooks.append(ck); trainer.train()   ...later, in a new process:
        >>> # ck.load(trainer); trainer.train()           continues exactly where it stopped
        >>> ck.interval
        500
    """

    def __init__(self, path: str, interval: int):
        if interval <= 0:
            raise ValueError(f"checkpoint interval must be positive, got {interval}")
        self.path, self.interval = path, int(interval)

    @classmethod
    def attach(cls, trainer: SAILTrainer, path: str, interval: int, resume: bool = False) -> Checkpointer | None:
        """Hook a checkpointer to ``trainer`` (every ``interval`` iterations; 0: never) and,
        with ``resume``, restore ``path`` first. Returns it, or None when neither is asked."""
        interval = int(interval)
        if interval <= 0 and not resume:
            return None
        ck = cls(path, interval if interval > 0 else 10**12)
        if interval > 0:
            trainer.hooks.append(ck)
        if resume:
            ck.load(trainer)
        return ck

    def __call__(self, trainer: SAILTrainer) -> None:
        if trainer.state.iteration % self.interval == 0:
            self.save(trainer)

    def save(self, trainer: SAILTrainer) -> None:
        from .utils.io import atomic_torch_save

        atomic_torch_save(trainer.state_dict(), self.path)

    def load(self, trainer: SAILTrainer) -> None:
        import os

        if not os.path.exists(self.path):
            raise CheckpointError(f"no checkpoint at {self.path} to resume from")
        try:
            sd = torch.load(self.path, map_location="cpu", weights_only=False)
        except Exception as err:  # noqa: BLE001 - a corrupt file of any kind
            raise CheckpointError(f"cannot read checkpoint {self.path}: {str(err).splitlines()[0]}") from None
        trainer.load_state_dict(sd)
