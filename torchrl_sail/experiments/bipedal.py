"""The noisy BipedalWalker experiment (paper section 4.2, Fig. 3): ``domain=bipedal``.

Pieces, each usable on its own:

* :func:`make_walker_policy`: the paper's policy, a 24-100(tanh)-4 MLP whose output is the
  torque, as a fixed-std Gaussian ``ProbabilisticActor`` (the std is SAIL's exploration
  noise; the deterministic action is the network's output). Its inputs are standardised by
  the demonstration's state mean and std (buffers, not parameters).
* :func:`make_exploration_policy`: the policy SAIL collects with: the Gaussian noise held
  for ``hold`` frames (:class:`~torchrl_sail.modules.HeldGaussianExploration`).
* :func:`evaluate_failure_rate`: the paper's metric, falls over a fixed number of noisy
  traversals with the deterministic policy.
* :func:`make_walker_demonstration`: one successful noisy traversal of the oracle.
* :func:`save_walker_policy` / :func:`load_walker_policy`: small checkpoint files.
* :func:`run`: what ``sail domain=bipedal algo=...`` runs (``mode=train`` or ``mode=eval``).
"""
from __future__ import annotations

import functools
import logging
import os
import time

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector
from torchrl.data import Bounded
from torchrl.envs.utils import ExplorationType, set_exploration_type

from ..data import DemonstrationError, load_demonstrations
from ..envs.bipedal import (
    FELL,
    REACHED_END,
    WALKER_ORACLE_PATH,
    load_walker_oracle,
    make_walker_env,
    walker_outcome,
)
from ..modules import GaussianMLP, HeldGaussianExploration, make_gaussian_actor
from ..utils.io import atomic_torch_save

log = logging.getLogger(__name__)

__all__ = [
    "OBS_DIM",
    "ACT_DIM",
    "WALKER_ASSETS",
    "WALKER_DEMO_PATH",
    "make_walker_policy",
    "make_exploration_policy",
    "evaluate_failure_rate",
    "make_walker_collector",
    "make_walker_demonstration",
    "load_walker_demonstration",
    "save_walker_policy",
    "load_walker_policy",
    "WalkerCheckpointError",
    "run",
]

OBS_DIM, ACT_DIM = 24, 4
WALKER_ASSETS = os.path.dirname(WALKER_ORACLE_PATH)
#: The single demonstration shipped with the package (``scripts/make_walker_demo.py``).
WALKER_DEMO_PATH = os.path.join(WALKER_ASSETS, "demo")
POLICY_FORMAT = "torchrl_sail.walker_policy/1"
#: BipedalWalker-v3's action space (4 torques in [-1, 1]), without building a Box2D env.
WALKER_ACTION_SPEC = Bounded(-1.0, 1.0, shape=(ACT_DIM,), dtype=torch.float32)


class WalkerCheckpointError(RuntimeError):
    """A walker policy file is missing, unreadable or not a walker policy."""


# ------------------------------------------------------------------- policies
def make_walker_policy(
    hidden=(100,), *, std: float = 0.1, activation: str = "tanh", demonstrations: TensorDictBase | None = None
):
    """The paper's walker policy as a Gaussian ``ProbabilisticActor``.

    ``demonstrations`` (with an ``"observation"`` entry) sets the input standardisation.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.envs.utils import ExplorationType, set_exploration_type
        >>> from torchrl_sail.experiments.bipedal import make_walker_policy
        >>> demos = TensorDict({"observation": torch.randn(50, 24), "action": torch.rand(50, 4)}, [50])
        >>> actor = make_walker_policy(demonstrations=demos)
        >>> sum(p.numel() for p in actor.parameters())  # 24*100 + 100 + 100*4 + 4
        2904
        >>> with set_exploration_type(ExplorationType.DETERMINISTIC):
        ...     actor(demos[:2].exclude("action"))["action"].shape
        torch.Size([2, 4])
    """
    actor = make_gaussian_actor(OBS_DIM, ACT_DIM, tuple(hidden), activation=activation, std=float(std))
    if demonstrations is not None:
        obs = demonstrations.get("observation").reshape(-1, OBS_DIM).float()
        gaussian_mlp(actor).input_norm.set_(obs.mean(0), obs.std(0) if obs.shape[0] > 1 else torch.ones(OBS_DIM))
    return actor


def gaussian_mlp(actor) -> GaussianMLP:
    """The :class:`~torchrl_sail.modules.GaussianMLP` inside a walker actor."""
    for m in actor.modules():
        if isinstance(m, GaussianMLP):
            return m
    raise TypeError("not a walker policy: no GaussianMLP inside")


def make_exploration_policy(actor, hold: int = 8, seed: int | None = None) -> TensorDictSequential:
    """``actor``'s network followed by Gaussian noise held for ``hold`` frames (SAIL's sampling)."""
    return TensorDictSequential(actor.module[0], HeldGaussianExploration(hold, seed=seed))


def save_walker_policy(actor, path: str, **meta) -> None:
    """Write the actor's network and how to rebuild it to ``path``, atomically."""
    net = gaussian_mlp(actor)
    hidden = [m.out_features for m in net.net if isinstance(m, torch.nn.Linear)][:-1]
    activation = "tanh" if any(isinstance(m, torch.nn.Tanh) for m in net.net) else "relu"
    atomic_torch_save({"format": POLICY_FORMAT, "hidden": hidden, "activation": activation,
                       "std": float(net.log_std.exp()[0]), "state_dict": net.state_dict(), "meta": meta}, path)


def load_walker_policy(path: str):
    """Rebuild an actor saved by :func:`save_walker_policy`; returns ``(actor, meta)``."""
    if not os.path.exists(path):
        raise WalkerCheckpointError(f"no walker policy at {path}")
    try:
        ck = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 - a corrupt file of any kind
        raise WalkerCheckpointError(f"cannot read walker policy {path}: {str(err).splitlines()[0]}") from None
    if not isinstance(ck, dict) or ck.get("format") != POLICY_FORMAT:
        raise WalkerCheckpointError(f"{path} is not a walker policy file (format {POLICY_FORMAT!r})")
    actor = make_walker_policy(tuple(ck["hidden"]), std=ck["std"], activation=ck["activation"])
    try:
        gaussian_mlp(actor).load_state_dict(ck["state_dict"])
    except RuntimeError as err:
        raise WalkerCheckpointError(f"{path} does not match its own architecture: {str(err).splitlines()[0]}") from None
    return actor, ck.get("meta", {})


# ----------------------------------------------------------------- evaluation
def make_walker_collector(policy, num_envs: int, *, workers: int = 1, asynchronous: bool = False, seed: int = 0,
                          noise_std: float = 0.1, noise_hold: int = 5, steps_per_batch: int = 50, **kwargs):
    """A TorchRL collector over ``num_envs`` noisy walkers (gymnasium ``SyncVectorEnv`` inside).

    * ``workers=1, asynchronous=False``: a ``Collector`` in this process.
    * ``workers=W > 1``: a ``MultiSyncCollector`` over ``W`` processes of ``num_envs // W``
      walkers each; batches come as ``[W, num_envs // W, T]``, the envs in a fixed order.
      Worker ``w`` seeds its walkers with ``seed + 1000 * w``.
    * ``asynchronous=True`` (one worker): a ``MultiAsyncCollector`` whose process collects
      the next batch while this one learns from the last, so the two cores overlap; the
      batch is one policy update behind (``update_policy_weights_`` sends the new weights).
    """
    workers = int(workers)
    if workers < 1 or num_envs % workers:
        raise ValueError(f"workers must be >= 1 and divide num_envs={num_envs}, got {workers}")
    if asynchronous and workers != 1:
        raise ValueError("asynchronous collection takes one worker (SAIL links each env's consecutive batches)")
    frames = num_envs * int(steps_per_batch)
    if workers == 1 and not asynchronous:
        env = make_walker_env(num_envs, noise_std=noise_std, noise_hold=noise_hold, seed=seed)
        return Collector(env, policy, frames_per_batch=frames, total_frames=-1, **kwargs)
    from torchrl.collectors import MultiAsyncCollector, MultiSyncCollector

    # The default fd sharing fails on this kind of machine ("unable to resize file").
    torch.multiprocessing.set_sharing_strategy("file_system")
    factories = [functools.partial(make_walker_env, num_envs // workers, noise_std=noise_std,
                                   noise_hold=noise_hold, seed=seed + 1000 * w) for w in range(workers)]
    cls = MultiAsyncCollector if asynchronous else MultiSyncCollector
    return cls(factories, policy, frames_per_batch=frames, total_frames=-1, **kwargs)


@torch.no_grad()
def evaluate_failure_rate(
    policy,
    episodes: int = 1000,
    *,
    seed: int = 0,
    num_envs: int = 16,
    workers: int = 1,
    noise_std: float = 0.1,
    noise_hold: int = 5,
    steps_per_batch: int = 50,
) -> dict:
    """Fraction of noisy traversals in which the walker falls, deterministic policy.

    ``num_envs`` walkers run in one batched env driven by a TorchRL ``Collector`` under
    ``ExplorationType.DETERMINISTIC``. Env slot ``i`` counts exactly its first
    ``episodes // num_envs`` (+1 for the first ``episodes % num_envs`` slots) episodes, fixed
    in advance: counting the first ``episodes`` to finish would over-count falls, which end
    episodes early. The result is a function of ``(policy, episodes, seed, num_envs,
    workers)``; ``workers=2`` steps the walkers in two processes (both cores).

    Returns ``failure_rate`` (falls / episodes), ``success_rate`` (traversals that reached
    the far end / episodes), ``episodes``, ``falls``, ``reached_end``, ``timeouts`` (1600
    steps without falling or finishing: no fall, but no traversal either), ``return_mean``,
    ``length_mean`` and ``seconds``. A policy that stops walking has ``failure_rate`` 0 and
    ``success_rate`` 0: read the two together.
    """
    episodes, num_envs = int(episodes), int(num_envs)
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if num_envs > episodes:
        num_envs = max(workers, episodes - episodes % workers)
    quota = torch.full((num_envs,), episodes // num_envs, dtype=torch.long)
    quota[: episodes % num_envs] += 1
    t0 = time.perf_counter()
    collector = make_walker_collector(policy, num_envs, workers=workers, seed=seed, noise_std=noise_std,
                                      noise_hold=noise_hold, steps_per_batch=steps_per_batch,
                                      exploration_type=ExplorationType.DETERMINISTIC)
    torch.set_num_threads(1)
    done_count = torch.zeros(num_envs, dtype=torch.long)
    ret = torch.zeros(num_envs, dtype=torch.float64)
    length = torch.zeros(num_envs, dtype=torch.long)
    outcomes, returns, lengths = [], [], []
    try:
        for batch in collector:
            batch = batch.reshape(num_envs, -1)
            reward = batch.get(("next", "reward")).reshape(num_envs, -1).double()
            done = batch.get(("next", "done")).reshape(num_envs, -1)
            for t in range(done.shape[1]):
                ret += reward[:, t]
                length += 1
                ended = done[:, t].nonzero().squeeze(-1).tolist()
                for i in ended:
                    if done_count[i] < quota[i]:
                        outcomes.append(int(walker_outcome(batch[i, t : t + 1])))
                        returns.append(float(ret[i]))
                        lengths.append(int(length[i]))
                    done_count[i] += 1
                    ret[i] = 0.0
                    length[i] = 0
            if bool((done_count >= quota).all()):
                break
    finally:
        collector.shutdown()
        torch.set_num_threads(1)
    out = torch.tensor(outcomes)
    falls = int((out == FELL).sum())
    return {
        "failure_rate": falls / len(outcomes),
        "success_rate": int((out == REACHED_END).sum()) / len(outcomes),
        "episodes": len(outcomes),
        "falls": falls,
        "reached_end": int((out == REACHED_END).sum()),
        "timeouts": len(outcomes) - falls - int((out == REACHED_END).sum()),
        "return_mean": sum(returns) / len(returns),
        "length_mean": sum(lengths) / len(lengths),
        "seed": int(seed),
        "num_envs": num_envs,
        "seconds": time.perf_counter() - t0,
    }


# -------------------------------------------------------------- demonstration
DEMO_KEYS = ["observation", "action", ("next", "observation"), ("next", "reward"), ("next", "done"),
             ("next", "terminated"), ("next", "truncated")]


@torch.no_grad()
def make_walker_demonstration(oracle=None, *, seed: int = 0, max_tries: int = 100, noise_std: float = 0.1,
                              noise_hold: int = 5) -> tuple[TensorDictBase, dict]:
    """The first successful noisy traversal of the oracle, trying env seeds ``seed, seed+1, ...``.

    Returns the episode (``[T]``, the oracle's clean, pre-noise actions) and a dict with the
    seed used and the outcomes of the tries before it.
    """
    oracle = load_walker_oracle() if oracle is None else oracle
    tries = []
    for k in range(int(max_tries)):
        env = make_walker_env(1, noise_std=noise_std, noise_hold=noise_hold, seed=seed + k)
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            roll = env.rollout(1600, oracle, break_when_any_done=True)
        torch.set_num_threads(1)
        outcome = int(walker_outcome(roll))
        tries.append({"seed": seed + k, "outcome": outcome, "steps": int(roll.shape[0]),
                      "return": float(roll.get(("next", "reward")).sum())})
        if outcome == REACHED_END:
            demo = roll.select(*DEMO_KEYS).clone()
            return demo, {"seed": seed + k, "tries": tries, "steps": int(roll.shape[0]),
                          "return": tries[-1]["return"], "noise_std": noise_std, "noise_hold": noise_hold}
    raise RuntimeError(f"the oracle did not traverse the noisy walker in {max_tries} tries from seed {seed}")


def load_walker_demonstration(path: str | None = None) -> TensorDictBase:
    """The walker demonstration (default: the shipped one), validated, float32."""
    path = WALKER_DEMO_PATH if path is None else path
    if not os.path.exists(path):
        raise DemonstrationError(f"no walker demonstration at {path} (make one with scripts/make_walker_demo.py)")
    demos = load_demonstrations(path, observation_shapes={"observation": (OBS_DIM,)}, action_spec=WALKER_ACTION_SPEC)
    demos = demos.select("observation", "action").reshape(-1)
    if not demos.get("action").is_floating_point():
        raise DemonstrationError("walker demonstrations need float 'action' torques")
    demos.set("observation", demos.get("observation").float())
    demos.set("action", demos.get("action").float())
    return demos


# ------------------------------------------------------------------ the app
def _eval_kwargs(cfg, seed_offset: int = 0) -> dict:
    d = cfg.domain
    return {"seed": int(cfg.seed) + 10_000 + seed_offset, "num_envs": int(d.eval_num_envs),
            "workers": int(d.eval_workers), "noise_std": float(d.noise_std), "noise_hold": int(d.noise_hold)}


def _checkpoint_paths(cfg) -> dict:
    ck = cfg.domain.checkpoints
    return {"bc": str(ck.bc), "sail": str(ck.sail), "oracle": str(ck.oracle)}


def run_eval(cfg, run_dir: str) -> dict:
    """``mode=eval``: the failure rates of the shipped (or given) checkpoints, no training."""
    n = int(cfg.eval.episodes)
    paths = _checkpoint_paths(cfg)
    which = cfg.domain.eval_policies
    which = [w for w in which.split(",") if w] if isinstance(which, str) else [str(w) for w in which]
    unknown = sorted(set(which) - set(paths))
    if unknown:
        raise ValueError(f"domain.eval_policies: unknown {unknown}; choose from {sorted(paths)}")
    results = {"domain": "bipedal", "mode": "eval", "algo": cfg.algo.name, "checkpoints": {}, "policies": {}}
    for name in which:
        if name == "oracle":
            if not os.path.exists(paths[name]):
                raise WalkerCheckpointError(f"no walker oracle at {paths[name]} (scripts/train_walker_oracle.py)")
            policy = load_walker_oracle(paths[name])
        else:
            policy, _ = load_walker_policy(paths[name])
        log.info("evaluating %s (%s) on %d noisy traversals", name, paths[name], n)
        res = evaluate_failure_rate(policy, n, **_eval_kwargs(cfg))
        results["checkpoints"][name] = paths[name]
        results["policies"][name] = res
        results[name] = res
        log.info("%s: failure rate %.3f (%d of %d)", name, res["failure_rate"], res["falls"], res["episodes"])
    return results


def _standardization(actor):
    norm = gaussian_mlp(actor).input_norm
    return norm.loc.clone(), norm.scale.clone()


def run(cfg, run_dir: str, logger=None) -> dict:
    """``sail domain=bipedal algo=supervised|sail [mode=eval]``."""
    from ..baselines import behaviour_cloning
    from ..modules import make_mlp_grad_net
    from ._losses import sail_losses
    from ..scores import num_parameters
    from ..trainer import Checkpointer, SAILTrainer, TrainerConfig

    if cfg.algo.name not in ("sail", "supervised"):
        raise ValueError(f"algo.name={cfg.algo.name!r} is not available on domain=bipedal (choose sail or supervised)")
    if cfg.mode == "eval":
        return run_eval(cfg, run_dir)
    t_start = time.perf_counter()
    d, seed = cfg.domain, int(cfg.seed)
    if str(d.collector) not in ("async", "local"):
        raise ValueError(f"domain.collector={d.collector!r} is not one of: async, local")
    torch.manual_seed(seed)
    demos = load_walker_demonstration(cfg.demos.get("path") or None)
    actor = make_walker_policy(tuple(d.hidden), std=float(d.exploration_std), activation=str(d.activation),
                               demonstrations=demos)
    results = {"domain": "bipedal", "mode": "train", "algo": cfg.algo.name, "demo_steps": int(demos.batch_size.numel()),
               "policies": {}}
    t0 = time.perf_counter()
    bc_losses = behaviour_cloning(actor, demos, epochs=int(d.bc_epochs), batch_size=int(d.bc_batch_size),
                                  lr=float(d.bc_lr), seed=seed, progress=bool(cfg.trainer.progress))
    results["bc_seconds"] = time.perf_counter() - t0
    results["bc_final_nll"] = bc_losses[-1]
    with torch.no_grad():
        loc = gaussian_mlp(actor)(demos.get("observation"))[0]
    results["bc_final_mse"] = float(((loc - demos.get("action")) ** 2).mean())
    save_walker_policy(actor, os.path.join(run_dir, "bc_policy.pt"), seed=seed, bc_epochs=int(d.bc_epochs),
                       bc_lr=float(d.bc_lr))
    res = evaluate_failure_rate(actor, int(cfg.eval.episodes), **_eval_kwargs(cfg))
    results["policies"]["bc"] = results["bc"] = res
    log.info("BC: failure rate %.3f over %d traversals", res["failure_rate"], res["episodes"])
    if cfg.algo.name == "sail":
        f = make_mlp_grad_net(OBS_DIM, num_parameters(actor), tuple(d.f_hidden), input_norm=True)
        f.module[0].set_(*_standardization(actor))
        td_loss, objective = sail_losses(actor, f, cfg.algo)
        td_opt = torch.optim.RMSprop(td_loss.parameters(), lr=float(d.f_lr))
        pi_opt = torch.optim.RMSprop(objective.parameters(), lr=float(d.sail_policy_lr))
        collector = make_walker_collector(
            make_exploration_policy(actor, int(d.exploration_hold), seed=seed + 7), int(d.num_envs),
            asynchronous=str(d.collector) == "async", seed=seed, noise_std=float(d.noise_std), noise_hold=int(d.noise_hold),
            steps_per_batch=int(cfg.trainer.steps_per_batch))
        torch.set_num_threads(1)
        n_train_eval = int(d.train_eval_episodes)

        def eval_fn(iteration):
            out = evaluate_failure_rate(actor, n_train_eval, **_eval_kwargs(cfg, seed_offset=1))
            meta = {"seed": seed, "iteration": iteration, "failure_rate_train_eval": out["failure_rate"],
                    "success_rate_train_eval": out["success_rate"]}
            save_walker_policy(actor, os.path.join(run_dir, "sail_policy.pt"), **meta)
            save_walker_policy(actor, os.path.join(run_dir, "policies", f"sail_policy_{iteration:06d}.pt"), **meta)
            return {k: out[k] for k in ("failure_rate", "success_rate", "falls", "reached_end", "timeouts",
                                        "return_mean")} | {"episodes_evaluated": out["episodes"]}

        config = TrainerConfig(iterations=int(cfg.trainer.iterations),
                               episodes_per_iteration=cfg.trainer.episodes_per_iteration,
                               td_minibatch=int(d.td_minibatch), first_state=str(cfg.algo.first_state),
                               policy_start_episodes=int(d.policy_start_episodes),
                               demo_batch_size=d.demo_batch_size, eval_interval=int(cfg.trainer.eval_interval),
                               log_interval=int(cfg.trainer.log_interval), progress=bool(cfg.trainer.progress))
        trainer = SAILTrainer(collector, td_loss, objective, pi_opt, demos, config, td_optimizer=td_opt,
                              eval_fn=eval_fn, logger=logger, generator=torch.Generator().manual_seed(seed))
        Checkpointer.attach(trainer, os.path.join(run_dir, "checkpoint.pt"), int(cfg.trainer.checkpoint_interval),
                            bool(cfg.get("resume")))
        if cfg.get("resume"):
            log.info("resumed at iteration %d", trainer.state.iteration)
        try:
            trainer.train()
        finally:
            collector.shutdown()
            torch.set_num_threads(1)
        save_walker_policy(actor, os.path.join(run_dir, "sail_policy.pt"), seed=seed,
                           iteration=trainer.state.iteration, episodes=trainer.state.episodes)
        res = evaluate_failure_rate(actor, int(cfg.eval.episodes), **_eval_kwargs(cfg))
        results["policies"]["sail"] = results["sail"] = res
        log.info("SAIL: failure rate %.3f over %d traversals", res["failure_rate"], res["episodes"])
        results["history"] = trainer.state.history
        results["timings"] = dict(trainer.timings, iterations=trainer.state.iteration, frames=trainer.state.frames,
                                  episodes=trainer.state.episodes)
    results["wall_seconds"] = time.perf_counter() - t_start
    return results
