"""The noisy BipedalWalker domain (paper section 4.2, Fig. 3): ``domain=walker``.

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
* :class:`WalkerDomain`: the domain for ``sail domain=walker algo=bc|sail [mode=eval]``.
"""
from __future__ import annotations

import functools
import logging
import os
import pickle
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
from ..utils.io import atomic_torch_save, load_format_file, unreadable_line
from .base import Domain, preserve_num_threads

log = logging.getLogger(__name__)

__all__ = [
    "OBS_DIM",
    "ACT_DIM",
    "WALKER_ASSETS",
    "WALKER_DEMO_PATH",
    "WALKER_ACTION_SPEC",
    "make_walker_policy",
    "make_exploration_policy",
    "gaussian_mlp",
    "evaluate_failure_rate",
    "make_walker_collector",
    "make_walker_demonstration",
    "load_walker_demonstration",
    "save_walker_policy",
    "load_walker_policy",
    "WalkerCheckpointError",
    "WalkerDomain",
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
        >>> from torchrl_sail.domains.walker import make_walker_policy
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
    """``actor``'s network followed by Gaussian noise held for ``hold`` frames (SAIL's sampling); it writes
    each action's behaviour log-probability under ``"action_log_prob"`` (off-policy SAIL's weights read it)."""
    return TensorDictSequential(actor.module[0], HeldGaussianExploration(hold, seed=seed, log_prob_key="action_log_prob"))


def save_walker_policy(actor, path: str, **meta) -> None:
    """Write the actor's network and how to rebuild it to ``path``, atomically."""
    net = gaussian_mlp(actor)
    hidden = [m.out_features for m in net.net if isinstance(m, torch.nn.Linear)][:-1]
    activation = "tanh" if any(isinstance(m, torch.nn.Tanh) for m in net.net) else "relu"
    atomic_torch_save({"format": POLICY_FORMAT, "hidden": hidden, "activation": activation,
                       "std": float(net.log_std.detach().exp()[0]), "state_dict": net.state_dict(), "meta": meta}, path)


def load_walker_policy(path: str):
    """Rebuild an actor saved by :func:`save_walker_policy`; returns ``(actor, meta)``."""
    ck = load_format_file(path, POLICY_FORMAT, WalkerCheckpointError, "walker policy")
    actor = make_walker_policy(tuple(ck["hidden"]), std=ck["std"], activation=ck["activation"])
    try:
        gaussian_mlp(actor).load_state_dict(ck["state_dict"])
    except RuntimeError as err:
        raise WalkerCheckpointError(f"{path} does not match its own architecture: {str(err).splitlines()[0]}") from None
    return actor, ck.get("meta", {})


# ----------------------------------------------------------------- evaluation
def make_walker_collector(policy, num_envs: int, *, workers: int = 1, asynchronous: bool = False, seed: int = 0,
                          noise_std: float = 0.1, noise_hold: int = 5, steps_per_batch: int = 50,
                          backend: str = "process", ray_init_config: dict | None = None, **kwargs):
    """A TorchRL collector over ``num_envs`` noisy walkers (gymnasium ``SyncVectorEnv`` inside).

    * ``workers=1, asynchronous=False``: a ``Collector`` in this process.
    * ``workers=W > 1``: a ``MultiSyncCollector`` over ``W`` processes of ``num_envs // W``
      walkers each; batches come as ``[W, num_envs // W, T]``, the envs in a fixed order.
      Worker ``w`` seeds its walkers with ``seed + 1000 * w``.
    * ``asynchronous=True`` (one worker): a ``MultiAsyncCollector`` whose process collects
      the next batch while this one learns from the last, so the two cores overlap; the
      batch is one policy update behind (``update_policy_weights_`` sends the new weights).
    * ``backend="ray"``: TorchRL's ``Collector(backend="ray", sync=True)`` over ``W`` Ray
      actors of ``num_envs // W`` walkers each (the optional ``[ray]`` extra). Sync mode
      stacks one batch per actor in a fixed order, ``[W, num_envs // W, T]``, seeded like
      ``MultiSyncCollector``'s workers, so the restart link sees each env's frames in
      order. ``ray_init_config`` goes to ``ray.init`` (None: TorchRL's default, a local Ray;
      ``{"address": "auto"}`` joins a running cluster).

    The multi-process kinds move tensors between processes: where the default file-descriptor
    sharing fails ("unable to resize file"), the program (not this function) sets the
    ``file_system`` sharing strategy of ``torch.multiprocessing``, as ``sail`` does.
    """
    workers = int(workers)
    if workers < 1 or num_envs % workers:
        raise ValueError(f"workers must be >= 1 and divide num_envs={num_envs}, got {workers}")
    if asynchronous and workers != 1:
        raise ValueError("asynchronous collection takes one worker (SAIL links each env's consecutive batches)")
    if backend not in ("process", "ray"):
        raise ValueError(f"backend must be 'process' or 'ray', got {backend!r}")
    frames = num_envs * int(steps_per_batch)
    if workers == 1 and not asynchronous and backend == "process":
        env = make_walker_env(num_envs, noise_std=noise_std, noise_hold=noise_hold, seed=seed)
        # the walker's policies carry no recurrent state: no InitTracker to append (TorchRL warns otherwise)
        kwargs.setdefault("auto_register_policy_transforms", False)
        return Collector(env, policy, frames_per_batch=frames, total_frames=-1, **kwargs)
    factories = [functools.partial(make_walker_env, num_envs // workers, noise_std=noise_std,
                                   noise_hold=noise_hold, seed=seed + 1000 * w) for w in range(workers)]
    if backend == "ray":
        if asynchronous:
            raise ValueError("the Ray collector runs in sync mode (SAIL links each env's consecutive batches)")
        try:
            import ray  # noqa: F401
        except ImportError as err:
            raise ImportError("domain.collector=ray needs Ray: pip install 'torchrl-sail[ray]'") from err
        # TorchRL 0.14.1's RayCollector reads total_frames=-1 literally (its loop runs while
        # collected < total_frames), so it would yield nothing: "endless" is a very large count here
        return Collector(factories, policy, frames_per_batch=frames, total_frames=2**62, backend="ray",
                         num_collectors=workers, sync=True, ray_init_config=ray_init_config, **kwargs)
    from torchrl.collectors import MultiAsyncCollector, MultiSyncCollector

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
    with preserve_num_threads():
        collector = make_walker_collector(policy, num_envs, workers=workers, seed=seed, noise_std=noise_std,
                                          noise_hold=noise_hold, steps_per_batch=steps_per_batch,
                                          exploration_type=ExplorationType.DETERMINISTIC)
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
        with preserve_num_threads():
            collector.shutdown()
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
        with preserve_num_threads():
            env = make_walker_env(1, noise_std=noise_std, noise_hold=noise_hold, seed=seed + k)
            with set_exploration_type(ExplorationType.DETERMINISTIC):
                roll = env.rollout(1600, oracle, break_when_any_done=True)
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


# ---------------------------------------------------------------- the domain
class WalkerDomain(Domain):
    """The noisy walker for the algorithms: BC start, MLP ``f_w``, failure-rate evaluation."""

    name = "walker"
    tabular = False
    baseline_key = "bc"
    figure = "fig3.png"

    def _eval_kwargs(self, training: bool = False) -> dict:
        o = self.opts
        # the final evaluation replays eval.seed's traversals; those during training use seed + 10001
        seed = self.seed + 10_001 if training else self.eval_seed()
        return {"seed": seed, "num_envs": int(o.eval_num_envs),
                "workers": int(o.eval_workers), "noise_std": float(o.noise_std), "noise_hold": int(o.noise_hold)}

    # --------------------------------------------------------------- data
    def demonstrations(self):
        return load_walker_demonstration(self.cfg.demos.path or None)

    def describe(self, demos) -> dict:
        return {"domain": self.name, "mode": "train", "demo_steps": int(demos.batch_size.numel())}

    # ------------------------------------------------ supervised and start
    def supervised(self, demos):
        """Behaviour cloning (the paper: RMSprop, batch 128); writes ``bc_policy.pt``."""
        from ..baselines import behaviour_cloning
        from ..baselines.bc import bc_record, tuned_bc_kwargs

        o = self.opts
        actor = make_walker_policy(tuple(o.hidden), std=float(o.exploration_std), activation=str(o.activation),
                                   demonstrations=demos)
        t0 = time.perf_counter()
        losses = behaviour_cloning(actor, demos, epochs=int(o.bc_epochs), batch_size=int(o.bc_batch_size),
                                   lr=float(o.bc_lr), seed=self.seed, progress=self.progress,
                                   **tuned_bc_kwargs(o))
        extra = {"bc_seconds": time.perf_counter() - t0, "bc_final_nll": losses[-1], **bc_record(losses)}
        with torch.no_grad():
            loc = gaussian_mlp(actor)(demos.get("observation"))[0]
        extra["bc_final_mse"] = float(((loc - demos.get("action")) ** 2).mean())
        tuned = {}  # recorded only when used, so an untuned BC file stays byte for byte what it was
        if float(o.bc_weight_decay) or float(o.bc_holdout):
            tuned = {"bc_weight_decay": float(o.bc_weight_decay), "bc_holdout": float(o.bc_holdout),
                     "bc_best_epoch": losses.best_epoch}
        save_walker_policy(actor, os.path.join(self.run_dir, "bc_policy.pt"), seed=self.seed,
                           bc_epochs=int(o.bc_epochs), bc_lr=float(o.bc_lr), **tuned)
        return actor, extra

    def sail_start(self, demos, supervised_policy):
        return supervised_policy  # SAIL continues from the BC policy

    def fresh_actor(self, demos):
        o = self.opts
        return make_walker_policy(tuple(o.hidden), std=float(o.exploration_std), activation=str(o.activation),
                                  demonstrations=demos)

    # ------------------------------------------------------- the peers' pieces
    def make_value_net(self, demos):
        from ..modules import make_mlp_value

        return make_mlp_value(OBS_DIM, tuple(self.opts.value_hidden), demonstrations=demos)

    def make_discriminator(self, demos):
        from ..modules import make_mlp_discriminator

        return make_mlp_discriminator(OBS_DIM, ACT_DIM, tuple(self.opts.disc_hidden), demonstrations=demos)

    def make_qvalue_net(self, demos):
        from ..modules import make_mlp_qvalue, spec_action_bounds

        # BipedalWalker's torques are clipped to the spec's [-1, 1] (HeldTorqueNoise clips after adding its noise)
        return make_mlp_qvalue(OBS_DIM, ACT_DIM, tuple(self.opts.qvalue_hidden), demonstrations=demos,
                               action_bounds=spec_action_bounds(WALKER_ACTION_SPEC))

    # ------------------------------------------------------- SAIL's pieces
    def make_grad_net(self, actor):
        from ..modules import make_mlp_grad_net
        from ..scores import num_parameters

        f = make_mlp_grad_net(OBS_DIM, num_parameters(actor), tuple(self.opts.f_hidden), input_norm=True)
        norm = gaussian_mlp(actor).input_norm  # f_w sees the states standardised as the policy does
        f.module[0].set_(norm.loc.clone(), norm.scale.clone())
        return f

    def make_collector(self, actor, *, num_envs: int | None = None, **devices):
        o = self.opts
        policy = make_exploration_policy(actor, int(o.exploration_hold), seed=self.seed + 7)
        with preserve_num_threads():
            kind, workers = str(o.collector), int(o.collector_workers or 1)
            ray_address = o.ray_address
            if kind in ("local", "async"):
                workers = 1
            ray_init = None
            if kind == "ray":
                ray_init = {"address": ray_address} if ray_address else {"num_cpus": workers,
                                                                         "include_dashboard": False}
            return make_walker_collector(policy, int(o.num_envs if num_envs is None else num_envs),
                                         workers=workers, asynchronous=kind == "async", seed=self.seed,
                                         noise_std=float(o.noise_std), noise_hold=int(o.noise_hold),
                                         steps_per_batch=int(o.steps_per_batch),
                                         backend="ray" if kind == "ray" else "process",
                                         ray_init_config=ray_init, **devices)

    def training_eval(self, actor, *, name: str = "sail"):
        n = int(self.opts.train_eval_episodes)

        def fn(iteration: int) -> dict:
            out = evaluate_failure_rate(actor, n, **self._eval_kwargs(training=True))
            meta = {"seed": self.seed, "iteration": iteration, "failure_rate_train_eval": out["failure_rate"],
                    "success_rate_train_eval": out["success_rate"]}
            save_walker_policy(actor, os.path.join(self.run_dir, f"{name}_policy.pt"), **meta)
            save_walker_policy(actor, os.path.join(self.run_dir, "policies", f"{name}_policy_{iteration:06d}.pt"), **meta)
            return {k: out[k] for k in ("failure_rate", "success_rate", "falls", "reached_end", "timeouts",
                                        "return_mean")} | {"episodes_evaluated": out["episodes"]}

        return fn

    def save_policy(self, policy, *, name: str, **meta) -> None:
        save_walker_policy(policy, os.path.join(self.run_dir, f"{name}_policy.pt"), seed=self.seed, **meta)

    # ---------------------------------------------------------- evaluation
    def evaluate(self, policy) -> dict:
        n = int(self.cfg.eval.episodes)
        kwargs = self._eval_kwargs()
        res = dict(evaluate_failure_rate(policy, n, **kwargs), eval_seed=kwargs["seed"])
        log.info("failure rate %.3f (%d of %d)", res["failure_rate"], res["falls"], res["episodes"])
        return res

    def evaluate_checkpoints(self) -> dict:
        """``mode=eval``: the failure rates of the shipped (or given) checkpoints, no training."""
        ck = self.opts.checkpoints
        paths = {"bc": str(ck.bc), "sail": str(ck.sail), "oracle": str(ck.oracle), "gail": str(ck.gail),
                 "sqil": str(ck.sqil), "sail_best": str(ck.sail_best)}
        results = {"domain": self.name, "mode": "eval", "checkpoints": {}, "policies": {}}
        for name in [str(w) for w in self.opts.eval_policies]:
            if not paths[name]:
                raise WalkerCheckpointError(f"domain.eval_policies has {name} but domain.checkpoints.{name} is empty: "
                                            f"give the path of a {name}_policy.pt")
            if name == "oracle":
                if not os.path.exists(paths[name]):
                    raise WalkerCheckpointError(f"no walker oracle at {paths[name]} (scripts/train_walker_oracle.py)")
                try:
                    policy = load_walker_oracle(paths[name])
                except pickle.UnpicklingError as err:  # pickled code or not a torch file: never unpickled
                    raise WalkerCheckpointError(unreadable_line(paths[name], err)) from None
            else:
                policy, _ = load_walker_policy(paths[name])
            log.info("evaluating %s (%s) on %d noisy traversals", name, paths[name], int(self.cfg.eval.episodes))
            results["checkpoints"][name] = paths[name]
            results["policies"][name] = self.evaluate(policy)
        return results

    def finalize(self, results: dict) -> None:
        for name, res in results.get("policies", {}).items():  # results["bc"] etc., as the walker always wrote
            results[name] = res

    def plot(self, results: dict, path: str) -> None:
        from ..reporting.figures import plot_fig3

        plot_fig3(results, path)
