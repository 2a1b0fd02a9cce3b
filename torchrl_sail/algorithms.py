"""The algorithms of the ``sail`` app, written once for every domain.

* ``bc``: the supervised baseline only (behaviour cloning; the racetrack's tabular supervised policy);
* ``sail``: on-policy SAIL (Algorithm 1) from the supervised start;
* ``sail_reuse``: off-policy SAIL reusing the last episodes of the current policy (paper 4.1.2 a);
* ``sail_uniform``: off-policy SAIL from a fixed set of uniform-policy episodes (paper 4.1.2 b);
* ``relent_irl``: the RelEntIRL baseline (tabular domains);
* ``gail``: GAIL (TorchRL's GAILLoss and ClipPPOLoss) from the supervised start or from scratch;
* ``sqil``: SQIL (TorchRL's SACLoss on half-demonstrated batches), continuous-action domains;
* ``dagger``: DAgger with the oracle as the interactive expert (tabular domains): an upper reference.

Each builds the library's pieces (docs/concepts.md, "Architecture") from the typed ``algo`` and
``trainer`` options and asks the :class:`~torchrl_sail.domains.Domain` for the rest.
Which domain runs which algorithm is the domain options' ``algorithms`` (checked by
:func:`~torchrl_sail.config.load_config`).

Examples:
    >>> from torchrl_sail.algorithms import ALGORITHMS
    >>> sorted(ALGORITHMS)
    ['bc', 'dagger', 'gail', 'relent_irl', 'sail', 'sail_reuse', 'sail_uniform', 'sqil']
"""
from __future__ import annotations

import dataclasses
import logging
import math
import os
import time
from typing import ClassVar

import torch

from .config import AppConfig, ConfigError
from .domains import Domain

log = logging.getLogger("torchrl_sail")

__all__ = ["Algorithm", "BC", "SAIL", "SAILReuse", "SAILUniform", "RelEntIRL", "GAIL", "SQIL", "DAgger", "ALGORITHMS", "make_algorithm"]


class Algorithm:
    """Runs one algorithm on a domain in ``mode=train``; :meth:`run` returns the results dict."""

    name: ClassVar[str] = ""
    #: whether training evaluates the policy as it goes (``trainer.eval_interval``; what ``trainer.select_by`` needs)
    has_training_evaluations: ClassVar[bool] = False

    def __init__(self, cfg: AppConfig, domain: Domain, logger=None) -> None:
        self.cfg, self.domain, self.logger = cfg, domain, logger
        self.opts = cfg.algo
        self.seed = int(cfg.seed)
        #: the final checkpoints training took but did not write: the app writes them after the results
        self.final_checkpoints: list = []
        #: a :class:`~torchrl_sail.trainer.interrupt.StopRequest` the training loops read (None: no stop)
        self.stop = None

    def run(self) -> dict:
        """Demonstrations, references, the supervised baseline, then :meth:`train`."""
        from .trainer.interrupt import TrainingInterrupted

        t_start = time.perf_counter()
        d = self.domain
        self.check_selection()
        results: dict = {"algo": self.name, "policies": {}}
        try:
            demos = d.demonstrations()
            results = {**d.describe(demos), **results}
            results["policies"].update(d.reference_policies())
            supervised, extra = d.supervised(demos)
            results.update(extra)
            results["policies"][d.baseline_key] = d.evaluate(supervised)
            self.train(demos, supervised, results)
        except TrainingInterrupted as err:  # what the run has so far goes up with the stop
            results["wall_seconds"] = time.perf_counter() - t_start + results.get("resumed_seconds", 0.0)
            if err.results is None:
                err.results = results
            err.checkpoints = list(self.final_checkpoints)
            raise
        # a resumed run adds the training seconds of the runs before its checkpoint
        results["wall_seconds"] = time.perf_counter() - t_start + results.get("resumed_seconds", 0.0)
        self._log_final(results)
        return results

    def train(self, demos, supervised, results: dict) -> None:
        """What the algorithm adds to the supervised baseline (nothing for ``bc``)."""

    def make_collector(self, actor, **kwargs):
        """The domain's collector for ``actor``. With a :attr:`stop`, its worker processes (if any) start
        shielded from the signals that stop the run (:meth:`~torchrl_sail.trainer.interrupt.StopRequest.shielding_children`):
        a Ctrl-C to the whole process group then stops the run at its next safe point instead of killing
        the workers mid-batch."""
        import contextlib

        with self.stop.shielding_children() if self.stop is not None else contextlib.nullcontext():
            return self.domain.make_collector(actor, **kwargs)

    def read_devices(self) -> None:
        """``algo.device`` (the learner's modules and steps) and ``algo.collector_device`` (collected batches)."""
        o = self.opts
        self.device = torch.device(str(o.device))
        self.collector_device = None if o.collector_device is None else torch.device(str(o.collector_device))

    def collector_devices(self) -> dict:
        """TorchRL collector device arguments: the policy on ``device``, batches stored on
        ``collector_device``, the environments on the CPU (none when everything is on the CPU)."""
        storing = self.collector_device or self.device
        if self.device.type == "cpu" and storing.type == "cpu":
            return {}
        return {"policy_device": self.device, "env_device": torch.device("cpu"), "storing_device": storing}

    def _train_with_hooks(self, trainer, actor, results: dict, name: str, shutdown) -> None:
        """Run ``trainer`` (a SAILTrainer or RoundTrainer) with the configured hooks, call ``shutdown``
        (the collector's), then evaluate ``actor`` as ``results["policies"][name]``. With ``resume`` it
        continues from ``<run dir>/checkpoint.pt``."""
        from .trainer import CheckpointHook, EvaluationHook, LoggingHook, PolicySelectionHook, ProgressHook
        from .trainer.interrupt import TrainingInterrupted
        from .updaters import TDDivergenceError

        tr, d = self.cfg.trainer, self.domain
        path = os.path.join(d.run_dir, "checkpoint.pt")
        eval_hook = selection = None
        if int(tr.eval_interval) > 0:
            eval_hook = EvaluationHook(d.training_eval(actor, name=name), interval=int(tr.eval_interval))
            trainer.hooks.append(eval_hook)
        if tr.select_by is not None:  # checked by check_selection before any training
            selection = PolicySelectionHook(eval_hook, actor, key=str(tr.select_by))
            trainer.hooks.append(selection)
        log_interval = int(tr.log_interval)
        if self.logger is not None:
            trainer.hooks.append(LoggingHook(self.logger, interval=log_interval))
        interval = int(tr.checkpoint_interval)
        if interval > 0:
            hook = CheckpointHook(path, interval, defer_final=True)
            trainer.hooks.append(hook)
            self.final_checkpoints.append(hook)
        if self.cfg.trainer.progress:
            trainer.hooks.append(ProgressHook(desc=name.upper(), interval=log_interval))
        try:
            try:
                if self.cfg.resume:
                    CheckpointHook(path, max(1, interval)).load(trainer)
                    # training wall time of the runs before this one, up to the checkpoint
                    results["resumed_seconds"] = float(trainer.timings["wall"])
                    log.info("resumed from %s at iteration %d", path, trainer.state.iteration)
                trainer.train(stop=self.stop)
            except TDDivergenceError as err:  # a safe stop: the last good checkpoint stays, results are written
                results.update(status="diverged", error=str(err), checkpoint=path)
                return
            finally:
                shutdown()
            actor.to("cpu")  # the domains evaluate and save on the CPU, where the environments step
            d.after_training(actor, trainer, name=name)
            results["policies"][name] = d.evaluate(actor)
            if selection is not None:
                self._keep_selected(selection, results, name)
        except TrainingInterrupted as err:  # a signal: the iterations done so far, for the partial results
            err.iteration = trainer.state.iteration
            if interval > 0:
                results["checkpoint"] = path
            raise
        finally:
            results["history"] = [] if eval_hook is None else list(eval_hook.history)
            results["timings"] = dict(trainer.timings, eval=0.0 if eval_hook is None else eval_hook.seconds,
                                      iterations=trainer.state.iteration, frames=trainer.state.frames,
                                      episodes=trainer.state.episodes)

    def _keep_selected(self, selection, results: dict, name: str) -> None:
        """Save and evaluate the policy ``selection`` kept as ``<name>_selected``; its evaluation is in
        ``results["selection"]``."""
        sel, policy = selection.selected, selection.selected_policy()
        if policy is None:  # no evaluation ran (a run resumed at its last iteration with no history)
            log.warning("trainer.select_by=%s: no training evaluation to select from", selection.key)
            return
        self.domain.save_policy(policy, name=f"{name}_selected", selected_by=selection.key, **sel)
        results["policies"][f"{name}_selected"] = self.domain.evaluate(policy)
        results["selection"] = {"by": selection.key, "policy": f"{name}_selected", **sel}
        log.info("selected by %s: the policy of iteration %d (%d frames), %s %.4g", selection.key,
                 sel["iteration"], sel["frames"], selection.key, sel[selection.key])

    def check_selection(self) -> None:
        """``trainer.select_by`` needs training evaluations that report it, and ``trainer.eval_episodes`` a domain
        whose training evaluation reads it: a ConfigError otherwise, before any training."""
        tr, d = self.cfg.trainer, self.domain
        if tr.eval_episodes is not None:
            if not self.has_training_evaluations:
                raise ConfigError(f"trainer.eval_episodes={tr.eval_episodes}: algo={self.name} has no training "
                                  "evaluations")
            if not d.sets_training_eval_episodes:
                raise ConfigError(f"trainer.eval_episodes={tr.eval_episodes}: domain={d.name}'s training evaluation "
                                  "has its own episodes (set on the gym and mujoco domains only)")
        if tr.select_by is None:
            return
        if not self.has_training_evaluations:
            raise ConfigError(f"trainer.select_by={tr.select_by}: algo={self.name} has no training evaluations to "
                              "select a policy from")
        if tr.select_by not in d.selection_metrics:
            have = ", ".join(d.selection_metrics) or "none"
            raise ConfigError(f"trainer.select_by={tr.select_by}: domain={d.name}'s training evaluation does not "
                              f"report it (it reports, without the reward: {have})")
        if tr.eval_interval is None or not int(tr.eval_interval) > 0:
            raise ConfigError(f"trainer.select_by={tr.select_by} selects among the training evaluations: it needs "
                              f"trainer.eval_interval > 0, not {tr.eval_interval}")

    def _log_final(self, results: dict) -> None:
        if self.logger is None:
            return
        for pol, metrics in results["policies"].items():
            for k, v in metrics.items():
                if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
                    self.logger.log_scalar(f"final/{pol}/{k}", float(v), step=0)


class BC(Algorithm):
    """The supervised baseline only: no environment frames (its budget in a comparison is 0)."""

    name = "bc"

    def train(self, demos, supervised, results: dict) -> None:
        results["timings"] = {"iterations": 0, "frames": 0, "episodes": 0}


class _SAILBase(Algorithm):
    """SAIL from the supervised start: losses, TD updater, policy step, hooks, checkpoint, results."""

    has_training_evaluations = True

    def __init__(self, cfg: AppConfig, domain: Domain, logger=None) -> None:
        super().__init__(cfg, domain, logger)
        lr = float(self.opts.td_lr)
        if domain.tabular and lr > 1.0:  # checked before any work: the update would cap it silently
            raise ConfigError(f"algo.td_lr={lr:g}: the tabular TD step moves f(s') by min(td_lr * w, 1) of the way "
                              "to its target (1: onto it), so a td_lr above 1 acts as 1; give a value in (0, 1]")

    def iterations(self) -> int:
        raise NotImplementedError

    def policy_start_episodes(self) -> int:
        return 0

    def make_source(self, actor, td_loss):
        raise NotImplementedError

    def train(self, demos, supervised, results: dict) -> None:
        from .objectives import SAILLoss
        from .trainer import SAILStep
        from .updaters import ParameterTrustRegion

        o, d = self.opts, self.domain
        self.read_devices()
        actor = d.sail_start(demos, supervised).to(self.device)
        demos = demos.to(self.device)
        support_radius, support_decay = self._support_options()
        if self.split_half() != "off":
            for name in ("trust_radius", "state_support"):
                if getattr(o, name) is not None:
                    raise ConfigError(f"algo.{name} is not available with algo.split_half (set one of them)")
            if float(o.policy_lr_decay) != 1.0:
                raise ConfigError("algo.policy_lr_decay is not available with algo.split_half (set one of them)")
            self._train_split_half(actor, demos, results)
            return
        f, td_loss, mu, td = self._estimator(actor)
        objective = SAILLoss(actor, f, state_dist_mean=mu, state_coef=float(o.state_coef),
                                  prior_weight=float(o.prior_weight))
        support = self._demo_support(demos, objective, support_radius, support_decay)
        policy_opt = self.policy_optimizer(objective.parameters())
        trust = None if o.trust_radius is None else ParameterTrustRegion(objective.parameters(), float(o.trust_radius))
        source = self.make_source(actor, td_loss)
        step = SAILStep(td, objective, policy_opt, demos, grad_net=f, demo_batch_size=o.demo_batch_size,
                        generator=torch.Generator().manual_seed(self.seed), trust_region=trust,
                        demo_support=support, policy_scheduler=self.policy_scheduler(policy_opt))
        self._run_with_diagnostics(source, step, actor, f, mu, demos, results)

    def _support_options(self) -> tuple[float | None, float]:
        """``algo.state_support`` and its decay, checked: the decay set without the radius is an error."""
        o = self.opts
        radius, decay = o.state_support, float(o.state_support_decay)
        default = next(f.default for f in dataclasses.fields(o) if f.name == "state_support_decay")
        if radius is None and decay != default:
            raise ConfigError(f"algo.state_support_decay={decay:g} is read only with algo.state_support set; "
                              f"set that too, or leave the decay at {default:g}")
        if radius is not None and self.domain.tabular:
            raise ConfigError("algo.state_support weighs demonstrated states by their distance to the agent's, "
                              "which a tabular domain's state indices do not have: leave it null there")
        return (None if radius is None else float(radius)), decay

    def _demo_support(self, demos, objective, radius: float | None, decay: float):
        """The :class:`~torchrl_sail.updaters.DemoStateSupport` of ``radius`` (None when unset), with the
        objective's ``state_weight`` key set to where the step writes its weights."""
        from .updaters import DemoStateSupport

        if radius is None:
            return None
        objective.set_keys(state_weight="state_support_weight")
        return DemoStateSupport(demos, radius=radius, decay=decay, observation_key=objective.grad_net.in_keys[0])

    def policy_optimizer(self, params) -> torch.optim.Optimizer:
        """The policy's optimiser over ``params``: ``algo.policy_optimizer`` at ``algo.policy_lr``."""
        kind, lr = str(self.opts.policy_optimizer), float(self.opts.policy_lr)
        return torch.optim.SGD(params, lr=lr) if kind == "sgd" else torch.optim.RMSprop(params, lr=lr)

    def policy_scheduler(self, optimizer: torch.optim.Optimizer):
        """``algo.policy_lr_decay`` as a scheduler of ``optimizer`` (None at 1: a constant rate)."""
        decay = float(self.opts.policy_lr_decay)
        return None if decay == 1.0 else torch.optim.lr_scheduler.ExponentialLR(optimizer, gamma=decay)

    def split_half(self) -> str:
        """``"off"``, or how two half-data estimates of ``f_w`` are used (:class:`SplitHalfSAILStep`)."""
        return "off"

    def _estimator(self, actor):
        """``f_w``, its TD loss, its ``mu`` and its TD updater, from ``algo.*``."""
        from .objectives import StateDistGradLoss
        from .updaters import SequentialTabularTD, StateDistMean, make_minibatch_td

        o, d = self.opts, self.domain
        f = d.make_grad_net(actor).to(self.device)
        td_loss = StateDistGradLoss(f, actor, gamma=float(o.gamma))
        mu = StateDistMean(f, mode=str(o.mu_mode), decay=float(o.mu_decay))
        if d.tabular:
            td = SequentialTabularTD(td_loss, lr=float(o.td_lr), lr_decay=float(o.td_lr_decay))
        else:
            td = make_minibatch_td(td_loss, lr=float(o.td_lr), minibatch=o.td_minibatch, lr_decay=float(o.td_lr_decay),
                                   implementation=str(o.td_impl or "auto"), compile=bool(o.td_compile),
                                   cuda_graph=bool(o.td_cuda_graph))
        return f, td_loss, mu, td

    def _train_split_half(self, actor, demos, results: dict) -> None:
        from .objectives import SAILLoss
        from .trainer import SplitHalfSAILStep
        from .trainer.split_half import AveragedGradNet, AveragedStateDistMean

        o = self.opts
        halves = [self._estimator(actor) for _ in range(2)]
        fs, losses, mus, tds = (list(x) for x in zip(*halves))
        mean = AveragedStateDistMean(mus)
        objective = SAILLoss(actor, AveragedGradNet(fs), state_dist_mean=mean, state_coef=float(o.state_coef),
                                  prior_weight=float(o.prior_weight))
        shrink = self.split_half() == "shrink"
        policy_opt = self.policy_optimizer(objective.parameters())
        state_opt = self.policy_optimizer(objective.parameters()) if shrink else None
        source = self.make_split_source(actor, losses)
        step = SplitHalfSAILStep(tds, objective, policy_opt, demos, grad_nets=fs, state_optimizer=state_opt,
                                 shrink=shrink, demo_batch_size=o.demo_batch_size,
                                 generator=torch.Generator().manual_seed(self.seed))
        self._run_with_diagnostics(source, step, actor, fs, mean, demos, results)

    def make_split_source(self, actor, td_losses):
        raise ConfigError(f"algo.split_half is not available for algo={self.name}")

    def _run_with_diagnostics(self, source, step, actor, f, mu, demos, results: dict) -> None:
        diagnostics = self._diagnostics(actor, f, mu, demos)
        self._run_trainer(source, step, actor, results, extra_hooks=() if diagnostics is None else (diagnostics,))
        if diagnostics is not None:
            results["diagnostics"] = diagnostics.history

    def _diagnostics(self, actor, f, mu, demos):
        """``trainer.diagnose_interval > 0``: a :class:`~torchrl_sail.tabular.StateTermDiagnostics` hook."""
        tr = self.cfg.trainer
        interval, directions = int(tr.diagnose_interval), int(tr.diagnose_directions)
        if interval == 0:
            return None
        if not self.domain.tabular:
            raise ConfigError(f"trainer.diagnose_interval needs a tabular domain with a known model, "
                              f"not domain={self.domain.name}")
        from .tabular.diagnostics import StateTermDiagnostics

        model = self.domain.tabular_model()
        return StateTermDiagnostics(model.mdp, actor, f, mu, demos, interval=interval,
                                    state_coef=float(self.opts.state_coef), directions=directions,
                                    horizon=int(model.config.max_steps), seed=self.seed)

    def replay_device(self):
        """Where a replay buffer keeps its episodes: on the learner's device (None on the CPU: the default)."""
        return None if self.device.type == "cpu" else self.device

    def _run_trainer(self, source, step, actor, results: dict, extra_hooks=()) -> None:
        from .trainer import SAILTrainer

        trainer = SAILTrainer(source, step, iterations=self.iterations(),
                              policy_start_episodes=self.policy_start_episodes(), hooks=extra_hooks)
        self._train_with_hooks(trainer, actor, results, "sail", shutdown=source.shutdown)


class SAIL(_SAILBase):
    """On-policy SAIL: a collector of the current policy, restart-linked (Algorithm 1)."""

    name = "sail"

    def iterations(self) -> int:
        return int(self.cfg.trainer.iterations)

    def policy_start_episodes(self) -> int:
        return int(self.opts.policy_start_episodes)

    def make_source(self, actor, td_loss):
        from .trainer import OnPolicySource

        n = self.opts.episodes_per_iteration
        return OnPolicySource(self.make_collector(actor, **self.collector_devices()),
                              episodes_per_iteration=None if n is None else int(n),
                              first_state=str(self.opts.first_state), transition_keys=td_loss.in_keys)


class _Replay(_SAILBase):
    def _weigher(self, actor, td_loss):
        from .data import OffPolicyWeights

        w = self.opts.weights
        weigher = OffPolicyWeights(actor, mode=str(w.mode), truncation=float(w.truncation), beta=float(w.beta),
                                   trace_clip=None if w.trace_clip is None else float(w.trace_clip),
                                   hold=None if w.hold is None else int(w.hold))
        td_loss.set_keys(weight=weigher.out_key)
        return weigher

    def train(self, demos, supervised, results: dict) -> None:
        results["sample_episodes"] = int(self.opts.sample_episodes)
        super().train(demos, supervised, results)


class SAILReuse(_Replay):
    """Off-policy SAIL, paper 4.1.2 (a), on recent data of the current policy.

    Tabular domains: one new episode per iteration, TD on episodes of the last ``replay_capacity``
    (:class:`~torchrl_sail.trainer.EpisodeReplaySource`). Neural domains: one collector batch per
    iteration into a buffer of the last ``replay_frames`` frames, ``replay_ratio`` TD transitions
    per new frame (:class:`~torchrl_sail.trainer.SegmentReplaySource`).
    """

    name = "sail_reuse"

    def __init__(self, cfg: AppConfig, domain: Domain, logger=None) -> None:
        super().__init__(cfg, domain, logger)
        epsilon = float(self.opts.behavior_epsilon)
        if epsilon and not domain.tabular:  # checked before any training
            raise ConfigError(f"algo.behavior_epsilon={epsilon} is for the tabular domains (an epsilon-uniform "
                              f"mixture of discrete actions); domain={domain.name} explores by its own noise: "
                              "leave it at 0")

    def iterations(self) -> int:
        if self.domain.tabular:
            return int(self.opts.sample_episodes)  # one new episode per iteration
        return int(self.cfg.trainer.iterations)

    def policy_start_episodes(self) -> int:
        return int(self.opts.policy_start_episodes)

    def train(self, demos, supervised, results: dict) -> None:
        if self.domain.tabular:
            super().train(demos, supervised, results)
        else:  # no fixed sample size to report
            _SAILBase.train(self, demos, supervised, results)

    def make_source(self, actor, td_loss):
        from .data import EpisodeReplayBuffer
        from .modules import make_epsilon_uniform_actor
        from .trainer import EpisodeReplaySource

        weigher = self._weigher(actor, td_loss)
        if not self.domain.tabular:
            return self._segment_source(actor, weigher)
        epsilon = float(self.opts.behavior_epsilon)
        behavior = actor if epsilon == 0 else make_epsilon_uniform_actor(actor, epsilon)
        collector = self.make_collector(behavior, num_envs=1, **self.collector_devices())
        replay = EpisodeReplayBuffer(int(self.opts.replay_capacity), self.domain.tabular_model().config.max_steps,
                                     transform=weigher, seed=self.seed, device=self.replay_device())
        return EpisodeReplaySource(replay, collector=collector, new_episodes=1,
                                   sample_episodes=int(self.opts.replay_episodes))

    def _segment_source(self, actor, weigher):
        from .data import SegmentReplayBuffer
        from .trainer import SegmentReplaySource

        o = self.opts
        keys = ("action", weigher.behavior_log_prob_key) + (() if weigher.hold is None else (weigher.step_count_key,))
        replay = SegmentReplayBuffer(int(o.replay_frames), keys=keys,
                                     transform=weigher, seed=self.seed, device=self.replay_device())
        return SegmentReplaySource(replay, self.make_collector(actor, **self.collector_devices()),
                                   replay_ratio=float(o.replay_ratio), new_batches=int(o.new_batches))


class SAILUniform(_Replay):
    """Off-policy SAIL, paper 4.1.2 (b): a fixed set of uniform-policy episodes, no collection."""

    name = "sail_uniform"

    def iterations(self) -> int:
        return int(self.opts.iterations)

    def split_half(self) -> str:
        return str(self.opts.split_half)

    def _fixed_source(self, actor, td_loss, episodes: list, sample_episodes: int, seed: int):
        from .data import EpisodeReplayBuffer
        from .trainer import EpisodeReplaySource

        replay = EpisodeReplayBuffer(len(episodes), self.domain.tabular_model().config.max_steps,
                                     transform=self._weigher(actor, td_loss), seed=seed, device=self.replay_device())
        replay.extend(episodes)
        return EpisodeReplaySource(replay, collector=None, new_episodes=0, sample_episodes=sample_episodes)

    def make_source(self, actor, td_loss):
        n = int(self.opts.sample_episodes)
        episodes = self.domain.uniform_episodes(n, seed=uniform_sample_seed(self.seed))
        return self._fixed_source(actor, td_loss, episodes, int(self.opts.replay_episodes), self.seed)

    def make_split_source(self, actor, td_losses):
        """The same episodes as :meth:`make_source`, split by index parity into two halves, each sampled
        for half of ``replay_episodes`` per iteration (the same TD work as one estimate)."""
        from .trainer import GroupedSource

        n, per = int(self.opts.sample_episodes), int(self.opts.replay_episodes)
        if n < 2 or per < 2:
            raise ConfigError(f"algo.split_half needs algo.sample_episodes >= 2 and algo.replay_episodes >= 2, "
                              f"got {n} and {per}")
        episodes = self.domain.uniform_episodes(n, seed=uniform_sample_seed(self.seed))
        return GroupedSource([self._fixed_source(actor, td_losses[k], episodes[k::2], per // 2, self.seed + k)
                              for k in range(2)])


def uniform_sample_seed(seed: int, trial: int = 0) -> int:
    """Seed of the uniform-policy episodes of training seed ``seed``: ``sail_uniform`` learns from trial 0's
    set, and RelEntIRL's trial 0 uses the same episodes (a paired comparison); trial ``j`` draws another set."""
    return int(seed) + 777 + 1_000_003 * int(trial)


class RelEntIRL(Algorithm):
    """RelEntIRL (Boularias et al. 2011) from uniform-policy samples, as the paper reports it.

    With ``algo.paired_samples`` (default) trial ``j`` learns from the uniform episodes
    :meth:`Domain.uniform_episodes` draws at :func:`uniform_sample_seed` ``(seed, j)``: trial 0's
    are exactly the episodes ``sail_uniform`` with the same seed learns from."""

    name = "relent_irl"

    def train(self, demos, supervised, results: dict) -> None:
        from .baselines.relent_irl import relent_irl_score
        from .data.episodes import flat_episode_steps

        o, d = self.opts, self.domain
        n = int(o.sample_episodes)
        sample_fn = None
        if bool(o.paired_samples):
            def sample_fn(j: int):
                return flat_episode_steps(d.uniform_episodes(n, seed=uniform_sample_seed(self.seed, j)))
        out = relent_irl_score(d.tabular_model(), demos, n, trials=int(o.trials), seed=self.seed,
                               supervised_score=results["policies"][d.baseline_key]["return_exact"],
                               progress=bool(self.cfg.trainer.progress), epsilon=float(o.epsilon), lr=float(o.lr),
                               iterations=int(o.iterations), discount=float(o.discount), sample_fn=sample_fn)
        results["relent_irl"] = out
        results["sample_episodes"] = int(o.sample_episodes)
        results["policies"]["relent_irl"] = {
            "return_exact": out["bounded_mean"],  # bounded below by supervised, per trial, as the paper reports
            "return_exact_unbounded": out["mean"],
            "return_std_over_trials": out["std"],
            "trials": out["trials"],
        }


class GAIL(Algorithm):
    """GAIL: TorchRL's GAILLoss for the discriminator, ClipPPOLoss with GAE for the policy.

    The actor is the domain's (SAIL's architecture), from the supervised start
    (``algo.start=bc``, what SAIL starts from) or from the domain's untrained actor
    (``algo.start=scratch``). One iteration is one collector batch
    (:class:`~torchrl_sail.trainer.RoundTrainer`, :class:`~torchrl_sail.baselines.GAILUpdater`).
    """

    name = "gail"
    has_training_evaluations = True

    def train(self, demos, supervised, results: dict) -> None:
        from .baselines import GAILUpdater
        from .trainer import RoundTrainer

        o, d = self.opts, self.domain
        self.read_devices()
        actor = (d.sail_start(demos, supervised) if o.start == "bc" else d.fresh_actor(demos)).to(self.device)
        critic, discriminator = d.make_value_net(demos).to(self.device), d.make_discriminator(demos).to(self.device)
        demos = demos.to(self.device)
        updater = GAILUpdater(actor, critic, discriminator, demos,
                              reward=str(o.reward), disc_steps=int(o.disc_steps), disc_batch=int(o.disc_batch),
                              disc_lr=float(o.disc_lr), grad_penalty=float(o.grad_penalty),
                              ppo_epochs=int(o.ppo_epochs), ppo_minibatch=int(o.ppo_minibatch),
                              policy_lr=float(o.policy_lr), clip_epsilon=float(o.clip_epsilon),
                              entropy_coef=float(o.entropy_coef), critic_coef=float(o.critic_coef),
                              max_grad_norm=float(o.max_grad_norm), gamma=float(o.gamma), lmbda=float(o.lmbda),
                              critic_warmup_rounds=int(o.critic_warmup_rounds),
                              generator=torch.Generator().manual_seed(self.seed))
        collector = self.make_collector(actor, **self.collector_devices())
        trainer = RoundTrainer(collector, updater, iterations=int(self.cfg.trainer.iterations))
        results.update(gail_reward=str(o.reward), gail_start=str(o.start))
        self._train_with_hooks(trainer, actor, results, self.name, shutdown=collector.shutdown)


class SQIL(Algorithm):
    """SQIL: TorchRL's SACLoss, reward 1 on demonstration transitions and 0 on the agent's, half of each batch each.

    The actor is the domain's Gaussian actor with a learned scale
    (:func:`~torchrl_sail.modules.with_learned_scale`), from the BC policy (``algo.start=bc``)
    or untrained (``scratch``). One iteration is one collector batch and
    ``algo.updates_per_round`` SAC steps (:class:`~torchrl_sail.baselines.SQILUpdater`).
    """

    name = "sqil"
    has_training_evaluations = True

    def train(self, demos, supervised, results: dict) -> None:
        from .baselines import SQILUpdater
        from .modules import with_learned_scale
        from .trainer import RoundTrainer

        o, d = self.opts, self.domain
        start = d.sail_start(demos, supervised) if o.start == "bc" else d.fresh_actor(demos)
        try:
            actor = with_learned_scale(start)
        except TypeError as err:
            raise ConfigError(f"algo=sqil on domain={d.name}: {err}") from None
        self.read_devices()
        actor, qvalue, demos = actor.to(self.device), d.make_qvalue_net(demos).to(self.device), demos.to(self.device)
        updater = SQILUpdater(actor, qvalue, demos, batch_size=int(o.batch_size),
                              updates_per_round=int(o.updates_per_round), buffer_capacity=int(o.buffer_capacity),
                              lr=float(o.lr), gamma=float(o.gamma), tau=float(o.tau), alpha_init=float(o.alpha_init),
                              critic_warmup_steps=int(o.critic_warmup_steps),
                              actor_lr=None if o.actor_lr is None else float(o.actor_lr),
                              bc_weight=float(o.bc_weight),
                              generator=torch.Generator().manual_seed(self.seed))
        collector = self.make_collector(actor, **self.collector_devices())
        trainer = RoundTrainer(collector, updater, iterations=int(self.cfg.trainer.iterations))
        results.update(sqil_start=str(o.start), sqil_demo_transitions=int(updater.demonstrations.shape[0]))
        self._train_with_hooks(trainer, actor, results, self.name, shutdown=collector.shutdown)


class DAgger(Algorithm):
    """DAgger with the oracle as the interactive expert: an upper reference (it uses the oracle's labels)."""

    name = "dagger"

    def train(self, demos, supervised, results: dict) -> None:
        from .baselines import tabular_dagger

        o, d, tr = self.opts, self.domain, self.cfg.trainer
        rt = d.tabular_model()
        t0 = time.perf_counter()
        probs, history, frames = tabular_dagger(
            rt.mdp, demos.get("observation"), demos.get("action"), d.interactive_expert(), rounds=int(o.rounds),
            episodes_per_round=int(o.episodes_per_round), max_steps=rt.config.max_steps, seed=self.seed,
            evaluate=lambda p: d.training_eval(p, name=self.name)(0), eval_interval=int(tr.eval_interval))
        results["policies"]["dagger"] = d.evaluate(probs)
        d.save_policy(probs, name="dagger", iteration=int(o.rounds), frames=frames)
        results["history"] = history
        results["timings"] = {"update": time.perf_counter() - t0, "iterations": int(o.rounds), "frames": frames,
                              "episodes": int(o.rounds) * int(o.episodes_per_round)}


ALGORITHMS: dict[str, type[Algorithm]] = {
    cls.name: cls for cls in (BC, SAIL, SAILReuse, SAILUniform, RelEntIRL, GAIL, SQIL, DAgger)}


def make_algorithm(cfg: AppConfig, domain: Domain, logger=None) -> Algorithm:
    """The algorithm ``cfg.algo.name`` names on ``domain``."""
    allowed = type(cfg.domain).algorithms
    if cfg.algo.name not in allowed:
        raise ConfigError(f"algo={cfg.algo.name} is not available on domain={domain.name} "
                          f"(choose one of: {', '.join(allowed)})")
    return ALGORITHMS[cfg.algo.name](cfg, domain, logger)
