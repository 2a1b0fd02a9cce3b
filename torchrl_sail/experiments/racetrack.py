"""The racetrack experiment (paper section 4.1.1, Fig. 1): oracle, demos, baselines, SAIL."""
from __future__ import annotations

import logging
import os
import time

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from ..baselines import tabular_supervised_logits, tabular_supervised_policy
from ..data import load_demonstrations, save_demonstrations
from ..envs import RacetrackConfig, make_racetrack, optimal_policy
from ..modules import make_tabular_actor, make_tabular_grad_net
from ._losses import sail_losses
from ..tabular import finite_horizon_return, sample_episodes
from ..objectives import TDDivergenceError
from ..trainer import Checkpointer, SAILTrainer, TrainerConfig

log = logging.getLogger(__name__)

__all__ = ["build_racetrack", "oracle_demonstrations", "evaluate_policy", "run", "SAIL_ALGOS"]

#: SAIL variants: on-policy, reuse of the last episodes, a fixed set of uniform-policy episodes.
SAIL_ALGOS = ("sail", "sail_reuse", "sail_uniform")


def build_racetrack(domain_cfg) -> tuple:
    """``(racetrack, oracle_actions [S])`` from the ``domain`` config group."""
    track_kwargs = OmegaConf.to_container(domain_cfg.track, resolve=True) if domain_cfg.get("track") else {}
    for key in ("start", "inner_x", "inner_y"):
        if key in track_kwargs:
            track_kwargs[key] = tuple(track_kwargs[key])
    try:
        rt = make_racetrack(RacetrackConfig(**track_kwargs))
    except TypeError as err:
        raise ValueError(f"domain.track: {err}") from None
    actions, _ = optimal_policy(rt, gamma=float(domain_cfg.oracle_gamma))
    return rt, actions


def oracle_demonstrations(rt, oracle_actions: torch.Tensor, episodes: int, seed: int) -> TensorDict:
    """``episodes`` seeded oracle episodes through the TorchRL env, as a flat TensorDict.

    Each step keeps ``observation``, ``action``, the ``next`` entries and the
    episode index ``episode``; steps after an episode's end are dropped.
    """
    logits = torch.nn.functional.one_hot(oracle_actions, rt.num_actions).float() * 20.0
    actor = make_tabular_actor(rt.mdp.num_states, rt.num_actions, logits)
    env = rt.make_env(num_envs=episodes, seed=seed)
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        roll = env.rollout(rt.config.max_steps, actor, break_when_any_done=False, break_when_all_done=True)
    done = roll.get(("next", "done")).squeeze(-1)
    # keep steps up to and including each row's first done
    before = (done.cumsum(-1) - done.long()) == 0
    roll.set("episode", torch.arange(episodes)[:, None].expand_as(done).clone())
    keep = roll[before]
    return keep.select("observation", "action", "episode", "next").clone()


def evaluate_policy(rt, probs: torch.Tensor, oracle_actions: torch.Tensor, *, episodes: int, seed: int) -> dict:
    """Score and Fig. 1a soft counts of a tabular policy ``probs [S, A]``.

    ``score_*`` come from ``episodes`` Monte-Carlo episodes with the step limit;
    ``score_exact`` is the exact expected score (dynamic programming, same
    limit). The soft counts sum ``pi(a*(s) | s)`` over all grid states and over
    the states visited in those episodes.
    """
    G = rt.num_grid_states
    limit = rt.config.max_steps
    stats = sample_episodes(rt.mdp, probs, episodes, limit, seed=seed)
    mass = probs[torch.arange(G), oracle_actions[:G]].double()
    visited = stats.visited[:G]
    return {
        "score_mean": float(stats.returns.mean()),
        "score_std": float(stats.returns.std(unbiased=False)),
        "score_exact": finite_horizon_return(rt.mdp, probs, limit),
        "episodes": int(episodes),
        "finish_rate": float(stats.terminated.double().mean()),
        "mean_length": float(stats.lengths.double().mean()),
        "optimal_action_mass_all": float(mass.sum()),
        "optimal_action_mass_visited": float(mass[visited].sum()),
        "states_all": int(G),
        "states_visited": int(visited.sum()),
        "chance_all": float(G / rt.num_actions),
        "chance_visited": float(visited.sum()) / rt.num_actions,
        "max_steps": int(limit),
    }


def _demonstrations(cfg, rt, oracle_actions, run_dir):
    from torchrl.data import Categorical

    spec = Categorical(rt.num_actions)
    path = cfg.demos.get("path")
    if path:
        demos = load_demonstrations(path, action_spec=spec)
        obs = demos.get("observation")
        if obs.is_floating_point() or obs.min() < 0 or obs.max() >= rt.mdp.num_states:
            from ..data import DemonstrationError

            raise DemonstrationError(
                f"demonstrations key 'observation' must hold state indices in [0, {rt.mdp.num_states})"
            )
        return demos, path
    demos = oracle_demonstrations(rt, oracle_actions, int(cfg.demos.episodes), int(cfg.demos.seed))
    out = os.path.join(run_dir, "demos")
    save_demonstrations(demos, out)
    return load_demonstrations(out, action_spec=spec), out


def run(cfg: DictConfig, run_dir: str, logger=None) -> dict:
    """Run ``cfg.algo.name`` (``sail`` or ``supervised``) on the racetrack; return results."""
    torch.manual_seed(int(cfg.seed))
    t_start = time.perf_counter()
    rt, oracle_actions = build_racetrack(cfg.domain)
    S, A = rt.mdp.num_states, rt.num_actions
    demos, demo_path = _demonstrations(cfg, rt, oracle_actions, run_dir)
    log.info("racetrack: %d states, %d demonstration steps in %s", S, demos.numel(), demo_path)
    n_eval, eval_seed = int(cfg.eval.episodes), int(cfg.seed) + 10_000
    results = {"domain": "racetrack", "algo": cfg.algo.name, "demonstrations": demo_path,
               "demo_steps": int(demos.numel()), "policies": {}}
    oracle_probs = torch.nn.functional.one_hot(oracle_actions, A).float()
    results["policies"]["optimal"] = evaluate_policy(rt, oracle_probs, oracle_actions, episodes=n_eval, seed=eval_seed)
    sup_probs, _ = tabular_supervised_policy(demos, S, A)
    results["policies"]["supervised"] = evaluate_policy(rt, sup_probs, oracle_actions, episodes=n_eval, seed=eval_seed)
    if cfg.algo.name in SAIL_ALGOS:
        try:
            trained, history, timings = train_sail(cfg, rt, demos, logger=logger, run_dir=run_dir)
        except TDDivergenceError as err:  # a safe stop: the last good checkpoint stays, results are written
            results["status"] = "diverged"
            results["error"] = str(err)
            results["checkpoint"] = os.path.join(run_dir, "checkpoint.pt")
            results["wall_seconds"] = time.perf_counter() - t_start
            return results
        results["policies"]["sail"] = evaluate_policy(rt, trained, oracle_actions, episodes=n_eval, seed=eval_seed)
        results["history"] = history
        results["timings"] = timings
        if "sample_episodes" in cfg.algo:
            results["sample_episodes"] = int(cfg.algo.sample_episodes)
    elif cfg.algo.name == "relent_irl":
        irl = run_relent_irl(cfg, rt, demos, results["policies"]["supervised"]["score_exact"])
        results.update(irl)
        out = irl["relent_irl"]
        results["policies"]["relent_irl"] = {
            "score_exact": out["bounded_mean"],  # bounded below by supervised, per trial, as the paper reports
            "score_exact_unbounded": out["mean"],
            "score_std_over_trials": out["std"],
            "trials": out["trials"],
        }
    elif cfg.algo.name != "supervised":
        raise ValueError(
            f"algo.name={cfg.algo.name!r} is not available on the racetrack "
            f"(choose one of: {', '.join(SAIL_ALGOS + ('supervised', 'relent_irl'))})"
        )
    results["wall_seconds"] = time.perf_counter() - t_start
    return results


def build_sail_trainer(cfg: DictConfig, rt, demos, logger=None):
    """The racetrack's :class:`SAILTrainer` (collector, losses, optimiser) from the supervised start.

    Returns ``(trainer, policy)`` where ``policy`` is the trained
    :class:`~torchrl_sail.modules.TabularSoftmaxPolicy`.
    """
    from torchrl.collectors import Collector

    S, A = rt.mdp.num_states, rt.num_actions
    algo, tr = cfg.algo, cfg.trainer
    logits0 = tabular_supervised_logits(demos, S, A, logit_scale=float(algo.init_logit_scale))
    actor = make_tabular_actor(S, A, logits0)
    f = make_tabular_grad_net(S, S * A)
    td_loss, objective = sail_losses(actor, f, algo)
    opt = torch.optim.RMSprop(objective.parameters(), lr=float(algo.policy_lr))
    n_eps = int(tr.episodes_per_iteration)
    env = rt.make_env(num_envs=n_eps, seed=int(cfg.seed))
    steps = int(tr.steps_per_batch)
    collector = Collector(env, actor, frames_per_batch=n_eps * steps, total_frames=-1)
    policy = actor.module[0].module  # the TabularSoftmaxPolicy

    def eval_fn(iteration):
        probs = policy.probs()
        return {"score_exact": finite_horizon_return(rt.mdp, probs, rt.config.max_steps)}

    replay = None
    if algo.name in ("sail_reuse", "sail_uniform"):
        replay, n_eps, collector = _replay_setup(cfg, rt, actor, td_loss, collector)
    iterations = int(algo.get("iterations") or tr.iterations)
    if algo.name == "sail_reuse":  # one new episode per iteration: N sample episodes = N iterations
        iterations = int(algo.sample_episodes)
    config = TrainerConfig(
        iterations=iterations, episodes_per_iteration=n_eps, replay_episodes=int(algo.get("replay_episodes", 20)), td_lr=float(algo.td_lr), td_lr_decay=float(algo.td_lr_decay),
        first_state=str(algo.first_state), eval_interval=int(tr.eval_interval), log_interval=int(tr.log_interval),
        progress=bool(tr.progress),
    )
    trainer = SAILTrainer(collector, td_loss, objective, opt, demos, config, eval_fn=eval_fn, logger=logger,
                          generator=torch.Generator().manual_seed(int(cfg.seed)), replay=replay)
    return trainer, policy


def uniform_episodes(rt, episodes: int, seed: int) -> list:
    """``episodes`` episodes of the uniform policy through the TorchRL env (with behaviour log-probs)."""
    actor = make_tabular_actor(rt.mdp.num_states, rt.num_actions)  # zero logits: uniform
    env = rt.make_env(num_envs=episodes, seed=seed)
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        roll = env.rollout(rt.config.max_steps, actor, break_when_any_done=False, break_when_all_done=True)
    done = roll.get(("next", "done")).squeeze(-1)
    first_end = done.int().argmax(-1).tolist()  # the step limit guarantees a done in every row
    return [roll[n, : e + 1].clone() for n, e in enumerate(first_end)]


def _replay_setup(cfg, rt, actor, td_loss, collector):
    """The replay buffer and collection of the off-policy variants (paper 4.1.2)."""
    from torchrl.collectors import Collector

    from ..data import EpisodeReplayBuffer, OffPolicyWeights

    algo = cfg.algo
    w = algo.weights
    weigher = OffPolicyWeights(actor, mode=str(w.mode), truncation=float(w.truncation), beta=float(w.beta),
                               trace_clip=None if w.trace_clip is None else float(w.trace_clip))
    td_loss.set_keys(weight=weigher.out_key)
    limit = rt.config.max_steps
    if algo.name == "sail_reuse":
        collector.shutdown()
        env = rt.make_env(num_envs=1, seed=int(cfg.seed))
        collector = Collector(env, actor, frames_per_batch=int(cfg.trainer.steps_per_batch), total_frames=-1)
        replay = EpisodeReplayBuffer(int(algo.replay_capacity), limit, transform=weigher, seed=int(cfg.seed))
        return replay, 1, collector
    collector.shutdown()
    n = int(algo.sample_episodes)
    replay = EpisodeReplayBuffer(n, limit, transform=weigher, seed=int(cfg.seed))
    replay.extend(uniform_episodes(rt, n, seed=int(cfg.seed) + 777))
    return replay, 0, None


def train_sail(cfg: DictConfig, rt, demos, logger=None, run_dir: str | None = None):
    """Algorithm 1 on the racetrack from the supervised start; returns ``(probs, history, timings)``.

    With ``trainer.checkpoint_interval > 0`` a checkpoint is written atomically
    to ``run_dir/checkpoint.pt`` at that interval and at the end; with
    ``resume=true`` the run continues from it and reaches the same result as
    an uninterrupted run with the same seed.
    """
    trainer, policy = build_sail_trainer(cfg, rt, demos, logger=logger)
    collector = trainer.collector
    interval = int(cfg.trainer.get("checkpoint_interval") or 0)
    checkpointer = None
    if run_dir is not None:
        checkpointer = Checkpointer.attach(trainer, os.path.join(run_dir, "checkpoint.pt"), interval,
                                           bool(cfg.get("resume")))
        if cfg.get("resume"):
            log.info("resumed from %s at iteration %d", checkpointer.path, trainer.state.iteration)
    try:
        trainer.train()
        if checkpointer is not None and interval > 0:
            checkpointer.save(trainer)
    finally:
        if collector is not None:
            collector.shutdown()
        torch.set_num_threads(1)
    timings = dict(trainer.timings, iterations=trainer.state.iteration, frames=trainer.state.frames,
                   episodes=trainer.state.episodes)
    return policy.probs(), trainer.state.history, timings


def run_relent_irl(cfg: DictConfig, rt, demos, supervised_score: float) -> dict:
    """RelEntIRL (Boularias et al. 2011) from uniform-policy samples, as the paper reports it."""
    from ..baselines.relent_irl import relent_irl_score

    algo = cfg.algo
    kwargs = {k: v for k, v in OmegaConf.to_container(algo, resolve=True).items()
              if k not in ("name", "sample_episodes", "trials")}
    out = relent_irl_score(rt, demos, int(algo.sample_episodes), trials=int(algo.trials), seed=int(cfg.seed),
                           supervised_score=supervised_score, progress=bool(cfg.trainer.progress), **kwargs)
    return {"relent_irl": out, "sample_episodes": int(algo.sample_episodes)}
