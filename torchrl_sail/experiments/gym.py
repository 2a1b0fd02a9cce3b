"""SAIL on any gymnasium env with a demonstration file (``domain=gym``).

Continuous actions: the paper's Gaussian MLP policy with a fixed exploration
std; discrete actions: an MLP-logits Categorical policy. ``f_w`` is an MLP
trained with RMSprop on minibatches of transitions. The policy starts from
behaviour cloning (Algorithm 1, line 2); both are evaluated by mean return.
"""
from __future__ import annotations

import logging
import time

import torch
from omegaconf import DictConfig
from torchrl.collectors import Collector
from torchrl.data import Categorical
from torchrl.envs.utils import ExplorationType, set_exploration_type

from ..baselines import behaviour_cloning
from ..data import DemonstrationError, load_demonstrations
from ..envs import make_gym_env
from ..modules import make_categorical_mlp_actor, make_gaussian_actor, make_mlp_grad_net
from ._losses import sail_losses
from ..scores import num_parameters
from ..trainer import SAILTrainer, TrainerConfig

log = logging.getLogger(__name__)

__all__ = ["run", "evaluate_return"]


def _actor(d, env):
    obs_dim = env.observation_spec["observation"].shape[-1]
    spec = env.action_spec
    if isinstance(spec, Categorical):
        return make_categorical_mlp_actor(obs_dim, spec.space.n, tuple(d.hidden)), obs_dim
    return make_gaussian_actor(obs_dim, spec.shape[-1], tuple(d.hidden), std=float(d.policy_std)), obs_dim


@torch.no_grad()
def evaluate_return(env, actor, episodes: int, seed: int) -> dict:
    """Mean undiscounted return of the deterministic policy over ``episodes`` episodes.

    ``env`` is a one-env batch; episode ``k`` is seeded ``seed + k``.
    """
    returns = []
    for k in range(episodes):
        env.set_seed(seed + k)
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            roll = env.rollout(100_000, actor)
        returns.append(float(roll.get(("next", "reward")).sum()))
    t = torch.tensor(returns, dtype=torch.float64)
    return {"return_mean": float(t.mean()), "return_std": float(t.std(unbiased=False)), "episodes": len(returns)}


def run(cfg: DictConfig, run_dir: str, logger=None) -> dict:
    torch.manual_seed(int(cfg.seed))
    t0 = time.perf_counter()
    d = cfg.domain
    if not cfg.demos.get("path"):
        raise DemonstrationError("domain=gym needs demos.path=FILE (make one with scripts/make_gym_demos.py)")
    env = make_gym_env(str(d.env_id), int(cfg.trainer.episodes_per_iteration), seed=int(cfg.seed))
    actor, obs_dim = _actor(d, env)
    demos = load_demonstrations(cfg.demos.path, action_spec=env.action_spec, observation_shapes={"observation": (obs_dim,)})
    demos = demos.select("observation", "action")
    if not demos.get("observation").is_floating_point():
        raise DemonstrationError("demonstrations key 'observation' must hold float observations for a gym env")
    demos.set("observation", demos.get("observation").float())
    if demos.get("action").is_floating_point():
        demos.set("action", demos.get("action").float())
    bc_losses = behaviour_cloning(actor, demos, epochs=int(d.bc_epochs), lr=float(d.bc_lr), seed=int(cfg.seed),
                                  progress=bool(cfg.trainer.progress))
    eval_env = make_gym_env(str(d.env_id), 1)
    n_eval, eval_seed = int(cfg.eval.episodes), int(cfg.seed) + 10_000
    results = {"domain": "gym", "env_id": str(d.env_id), "algo": cfg.algo.name, "demonstrations": str(cfg.demos.path),
               "demo_steps": int(demos.batch_size.numel()), "bc_final_loss": bc_losses[-1], "policies": {}}
    results["policies"]["supervised"] = evaluate_return(eval_env, actor, n_eval, eval_seed)
    if cfg.algo.name == "sail":
        f = make_mlp_grad_net(obs_dim, num_parameters(actor), tuple(d.f_hidden))
        td_loss, objective = sail_losses(actor, f, cfg.algo)
        td_opt = torch.optim.RMSprop(td_loss.parameters(), lr=float(d.f_lr))
        pi_opt = torch.optim.RMSprop(objective.parameters(), lr=float(d.sail_policy_lr))
        n_env = int(cfg.trainer.episodes_per_iteration)
        collector = Collector(env, actor, frames_per_batch=n_env * int(cfg.trainer.steps_per_batch), total_frames=-1)
        def eval_fn(iteration):
            return {"return_mean": evaluate_return(eval_env, actor, min(n_eval, 5), eval_seed)["return_mean"]}

        config = TrainerConfig(iterations=int(cfg.trainer.iterations), episodes_per_iteration=None,
                               td_minibatch=int(d.td_minibatch), first_state=str(cfg.algo.first_state),
                               policy_start_episodes=int(d.policy_start_episodes),
                               demo_batch_size=int(d.demo_batch_size), eval_interval=int(cfg.trainer.eval_interval),
                               log_interval=int(cfg.trainer.log_interval), progress=bool(cfg.trainer.progress))
        trainer = SAILTrainer(collector, td_loss, objective, pi_opt, demos, config, td_optimizer=td_opt,
                              eval_fn=eval_fn, logger=logger, generator=torch.Generator().manual_seed(int(cfg.seed)))
        try:
            trainer.train()
        finally:
            collector.shutdown()
            torch.set_num_threads(1)
        results["policies"]["sail"] = evaluate_return(eval_env, actor, n_eval, eval_seed)
        results["history"] = trainer.state.history
        results["timings"] = dict(trainer.timings, iterations=trainer.state.iteration, frames=trainer.state.frames,
                                  episodes=trainer.state.episodes)
    elif cfg.algo.name != "supervised":
        raise ValueError(f"algo.name={cfg.algo.name!r} is not available on domain=gym (choose sail or supervised)")
    results["wall_seconds"] = time.perf_counter() - t0
    return results
