"""The racetrack domain (paper section 4.1, Figs. 1 and 2): ``domain=racetrack``.

An exact tabular MDP (:mod:`torchrl_sail.envs.racetrack`): the oracle is value
iteration on the model, the demonstrations are its seeded episodes, the supervised
baseline is the paper's tabular one (the demonstrated action where demonstrated,
uniform elsewhere), SAIL starts from a softmax table with ``init_logit_scale`` on the
demonstrated actions and learns a dense tabular ``f_w``. A policy's **return** is the
oracle's reward summed over an episode within the step limit: ``return_mean`` /
``return_std`` over ``eval.episodes`` Monte-Carlo episodes, ``return_exact`` by dynamic
programming.

Public helpers: :func:`build_racetrack`, :func:`oracle_demonstrations`,
:func:`evaluate_policy`, :func:`uniform_episodes`.
"""
from __future__ import annotations

import logging
import os

import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from ..baselines import tabular_supervised_logits, tabular_supervised_policy
from ..config import ConfigError
from ..data import DemonstrationError, load_demonstrations, save_demonstrations
from ..envs import RacetrackConfig, make_racetrack, optimal_policy
from ..modules import make_tabular_actor, make_tabular_grad_net
from ..tabular import finite_horizon_return, sample_episodes
from .base import Domain

log = logging.getLogger(__name__)

__all__ = ["RacetrackDomain", "build_racetrack", "oracle_demonstrations", "evaluate_policy", "uniform_episodes",
           "track_config", "save_racetrack_policy", "load_racetrack_policy", "RacetrackPolicyError",
           "RACETRACK_POLICY_FORMAT"]

RACETRACK_POLICY_FORMAT = "torchrl_sail.racetrack_policy/1"


class RacetrackPolicyError(RuntimeError):
    """A racetrack policy file is missing, unreadable or made for another track."""


def _track_fields(config) -> dict:
    import dataclasses

    return {f.name: (list(v) if isinstance(v := getattr(config, f.name), tuple) else v)
            for f in dataclasses.fields(config)}


def save_racetrack_policy(probs: torch.Tensor, path: str, rt, **meta) -> None:
    """Write a tabular policy ``probs [S, A]`` for the track ``rt`` to ``path``, atomically (``mode=eval`` reads it)."""
    from ..utils.io import atomic_torch_save

    probs = probs.detach().to("cpu", torch.float32)
    if tuple(probs.shape) != (rt.mdp.num_states, rt.num_actions):
        raise ValueError(f"a policy of shape {tuple(probs.shape)} for a track of {rt.mdp.num_states} states x "
                         f"{rt.num_actions} actions")
    atomic_torch_save({"format": RACETRACK_POLICY_FORMAT, "probs": probs, "track": _track_fields(rt.config),
                       "meta": meta}, path)


def load_racetrack_policy(path: str, rt) -> tuple[torch.Tensor, dict]:
    """``(probs [S, A], meta)`` from a file :func:`save_racetrack_policy` wrote for the same track."""
    from ..utils.io import load_format_file

    ck = load_format_file(path, RACETRACK_POLICY_FORMAT, RacetrackPolicyError, "racetrack policy")
    track = _track_fields(rt.config)
    if ck["track"] != track:
        diff = sorted(k for k in track if ck["track"].get(k) != track[k])
        raise RacetrackPolicyError(f"{path} was made for another track (domain.track differs in: {', '.join(diff)})")
    probs = ck["probs"]
    if tuple(probs.shape) != (rt.mdp.num_states, rt.num_actions) or not torch.isfinite(probs).all() \
            or (probs < 0).any() or not torch.allclose(probs.sum(-1), torch.ones(probs.shape[0]), atol=1e-4):
        raise RacetrackPolicyError(f"{path}: 'probs' is not a [{rt.mdp.num_states}, {rt.num_actions}] table of "
                                   "probability rows")
    return probs, ck.get("meta", {})


def track_config(track) -> RacetrackConfig:
    """A :class:`RacetrackConfig` from ``domain.track`` (typed options, a mapping or a DictConfig)."""
    import dataclasses

    if dataclasses.is_dataclass(track):
        kwargs = {f.name: getattr(track, f.name) for f in dataclasses.fields(RacetrackConfig)}
    else:
        from omegaconf import OmegaConf

        kwargs = OmegaConf.to_container(track, resolve=True) if OmegaConf.is_config(track) else dict(track or {})
    for key in ("start", "inner_x", "inner_y"):
        if key in kwargs:
            kwargs[key] = tuple(kwargs[key])
    try:
        return RacetrackConfig(**kwargs)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"domain.track: {err}") from None


def build_racetrack(domain_cfg) -> tuple:
    """``(racetrack, oracle_actions [S])`` from the ``domain`` options (``track``, ``oracle_gamma``)."""
    track = domain_cfg.track if hasattr(domain_cfg, "track") else domain_cfg.get("track")
    rt = make_racetrack(track_config(track))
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
    """Return and Fig. 1a soft counts of a tabular policy ``probs [S, A]``.

    ``return_mean`` / ``return_std`` come from ``episodes`` Monte-Carlo episodes with
    the step limit; ``return_exact`` is the exact expected return (dynamic programming,
    same limit). The soft counts sum ``pi(a*(s) | s)`` over all grid states and over
    the states visited in those episodes.
    """
    G = rt.num_grid_states
    limit = rt.config.max_steps
    stats = sample_episodes(rt.mdp, probs, episodes, limit, seed=seed)
    mass = probs[torch.arange(G), oracle_actions[:G]].double()
    visited = stats.visited[:G]
    return {
        "return_mean": float(stats.returns.mean()),
        "return_std": float(stats.returns.std(unbiased=False)),
        "return_exact": finite_horizon_return(rt.mdp, probs, limit),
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


def uniform_episodes(rt, episodes: int, seed: int) -> list:
    """``episodes`` episodes of the uniform policy through the TorchRL env (with behaviour log-probs)."""
    actor = make_tabular_actor(rt.mdp.num_states, rt.num_actions)  # zero logits: uniform
    env = rt.make_env(num_envs=episodes, seed=seed)
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        roll = env.rollout(rt.config.max_steps, actor, break_when_any_done=False, break_when_all_done=True)
    done = roll.get(("next", "done")).squeeze(-1)
    first_end = done.int().argmax(-1).tolist()  # the step limit guarantees a done in every row
    return [roll[n, : e + 1].clone() for n, e in enumerate(first_end)]


def _probs(policy) -> torch.Tensor:
    """``[S, A]`` probabilities of a probability table or a tabular actor."""
    if isinstance(policy, torch.Tensor):
        return policy
    from ..modules import find_tabular_policy

    found = find_tabular_policy(policy)
    if found is None:
        raise TypeError("not a tabular policy: no TabularSoftmaxPolicy inside")
    return found.probs()


class RacetrackDomain(Domain):
    """The racetrack for the algorithms; builds the track and its oracle on first use."""

    name = "racetrack"
    tabular = True
    baseline_key = "supervised"
    figure = "fig1.png"

    def __init__(self, cfg, run_dir: str) -> None:
        super().__init__(cfg, run_dir)
        self._rt = self._oracle = None
        self.demo_path = None

    @property
    def rt(self):
        if self._rt is None:
            self._rt, self._oracle = build_racetrack(self.opts)
        return self._rt

    @property
    def oracle_actions(self) -> torch.Tensor:
        self.rt  # noqa: B018 - builds it
        return self._oracle

    def tabular_model(self):
        return self.rt

    # --------------------------------------------------------------- data
    def demonstrations(self):
        from torchrl.data import Categorical

        rt, spec = self.rt, Categorical(self.rt.num_actions)
        demos_opts = self.cfg.demos
        path = demos_opts.path
        if path:
            demos = load_demonstrations(path, action_spec=spec)
            obs = demos.get("observation")
            if obs.is_floating_point() or obs.min() < 0 or obs.max() >= rt.mdp.num_states:
                raise DemonstrationError(
                    f"demonstrations key 'observation' must hold state indices in [0, {rt.mdp.num_states})")
        else:
            demos = oracle_demonstrations(rt, self.oracle_actions, int(demos_opts.episodes), int(demos_opts.seed))
            path = os.path.join(self.run_dir, "demos")
            save_demonstrations(demos, path)
            demos = load_demonstrations(path, action_spec=spec)
        self.demo_path = path
        log.info("racetrack: %d states, %d demonstration steps in %s", rt.mdp.num_states, demos.numel(), path)
        return demos

    def describe(self, demos) -> dict:
        return {"domain": self.name, "demonstrations": self.demo_path, "demo_steps": int(demos.numel())}

    def reference_policies(self) -> dict:
        probs = torch.nn.functional.one_hot(self.oracle_actions, self.rt.num_actions).float()
        return {"optimal": self.evaluate(probs)}

    # ------------------------------------------------ supervised and start
    def supervised(self, demos):
        probs, _ = tabular_supervised_policy(demos, self.rt.mdp.num_states, self.rt.num_actions)
        return probs, {}

    def sail_start(self, demos, supervised_policy):
        S, A = self.rt.mdp.num_states, self.rt.num_actions
        logits = tabular_supervised_logits(demos, S, A, logit_scale=float(self.opts.init_logit_scale))
        return make_tabular_actor(S, A, logits)

    def fresh_actor(self, demos):
        return make_tabular_actor(self.rt.mdp.num_states, self.rt.num_actions)  # zero logits: uniform

    # ------------------------------------------------------- the peers' pieces
    def interactive_expert(self):
        return self.oracle_actions

    def make_value_net(self, demos):
        from ..modules import make_tabular_value

        return make_tabular_value(self.rt.mdp.num_states)

    def make_discriminator(self, demos):
        from ..modules import make_tabular_discriminator

        return make_tabular_discriminator(self.rt.mdp.num_states, self.rt.num_actions)

    # ------------------------------------------------------- SAIL's pieces
    def make_grad_net(self, actor):
        S, A = self.rt.mdp.num_states, self.rt.num_actions
        return make_tabular_grad_net(S, S * A)

    def make_collector(self, actor, *, num_envs: int | None = None, **devices):
        from ..trainer import ResumableCollector

        n = int(self.opts.num_envs if num_envs is None else num_envs)
        frames = n * int(self.opts.steps_per_batch)
        if self.opts.collector == "model":
            from ..tabular.collector import TabularModelCollector

            return TabularModelCollector(self.rt.mdp, actor, num_envs=n, frames_per_batch=frames,
                                         max_steps=self.rt.config.max_steps, seed=self.seed,
                                         storing_device=devices.get("storing_device"))
        env = self.rt.make_env(num_envs=n, seed=self.seed)
        return ResumableCollector(env, actor, frames_per_batch=frames, total_frames=-1, **devices)

    def uniform_episodes(self, episodes: int, seed: int) -> list:
        return uniform_episodes(self.rt, episodes, seed)

    def training_eval(self, actor, *, name: str = "sail"):
        rt = self.rt

        def fn(iteration: int) -> dict:
            return {"return_exact": finite_horizon_return(rt.mdp, _probs(actor), rt.config.max_steps)}

        return fn

    def save_policy(self, policy, *, name: str, **meta) -> None:
        save_racetrack_policy(_probs(policy), os.path.join(self.run_dir, f"{name}_policy.pt"), self.rt,
                              seed=self.seed, **meta)

    # ---------------------------------------------------------- evaluation
    def evaluate(self, policy) -> dict:
        return evaluate_policy(self.rt, _probs(policy), self.oracle_actions, episodes=int(self.cfg.eval.episodes),
                               seed=self.eval_seed())

    def evaluate_checkpoints(self) -> dict:
        """``mode=eval``: the saved (default: the shipped) policies of ``domain.eval_policies``, no training;
        ``supervised`` and ``optimal`` are rebuilt from the demonstrations and the model."""
        ck = self.opts.checkpoints
        paths = {"sail": str(ck.sail), "gail": str(ck.gail), "dagger": str(ck.dagger)}
        results = {"domain": self.name, "mode": "eval", "checkpoints": {}, "policies": {}}
        for name in [str(p) for p in self.opts.eval_policies]:
            if name == "optimal":
                results["policies"].update(self.reference_policies())
                continue
            if name == "supervised":
                probs, _ = self.supervised(self.demonstrations())
            else:
                if not paths[name]:
                    raise RacetrackPolicyError(f"domain.eval_policies has {name} but domain.checkpoints.{name} is "
                                               f"empty: give the path of a {name}_policy.pt")
                probs, _ = load_racetrack_policy(paths[name], self.rt)
                results["checkpoints"][name] = paths[name]
            log.info("evaluating %s on the racetrack (exact return and %d episodes)", name, int(self.cfg.eval.episodes))
            results["policies"][name] = self.evaluate(probs)
        return results

    def plot(self, results: dict, path: str) -> None:
        from ..reporting.figures import plot_fig1

        plot_fig1(results, path)
