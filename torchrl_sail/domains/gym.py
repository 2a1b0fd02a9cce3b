"""Any gymnasium env with a demonstration file: ``domain=gym``.

Continuous actions: the paper's Gaussian MLP policy with a fixed exploration std;
discrete actions: an MLP-logits Categorical policy. ``f_w`` is an MLP trained with
RMSprop on minibatches of transitions. The policy starts from behaviour cloning
(Algorithm 1, line 2); policies are evaluated by their mean undiscounted return
(:func:`evaluate_return`).
"""
from __future__ import annotations

import logging

import torch
from torchrl.data import Categorical
from torchrl.envs.utils import ExplorationType, set_exploration_type

from ..config import ConfigError
from ..data import DemonstrationError, load_demonstrations
from ..envs import make_gym_env
from .base import Domain

log = logging.getLogger(__name__)

__all__ = ["GymDomain", "evaluate_return"]

#: Episodes per evaluation during training (at most ``eval.episodes``).
TRAIN_EVAL_EPISODES = 5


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


class GymDomain(Domain):
    """A gymnasium env for the algorithms: BC start, MLP ``f_w``, mean-return evaluation."""

    name = "gym"
    tabular = False
    baseline_key = "supervised"

    def __init__(self, cfg, run_dir: str) -> None:
        super().__init__(cfg, run_dir)
        if not cfg.demos.path:
            raise ConfigError("domain=gym needs demos.path=DIR (make one with scripts/make_gym_demos.py)")
        import gymnasium

        self.env_id = str(self.opts.env_id)
        try:
            gymnasium.spec(self.env_id)
        except gymnasium.error.Error as err:
            raise ConfigError(f"domain.env_id={self.env_id!r} is not a registered gymnasium env: {err}") from None
        self._eval_env = None

    @property
    def eval_env(self):
        """One env: the evaluation's, and where the policy's input and action specs are read."""
        if self._eval_env is None:
            self._eval_env = make_gym_env(self.env_id, 1)
        return self._eval_env

    @property
    def obs_dim(self) -> int:
        return self.eval_env.observation_spec["observation"].shape[-1]

    # --------------------------------------------------------------- data
    def demonstrations(self):
        env = self.eval_env
        demos = load_demonstrations(self.cfg.demos.path, action_spec=env.action_spec,
                                    observation_shapes={"observation": (self.obs_dim,)})
        # the transitions' successors stay where the dataset has them (SQIL reads them; BC and SAIL do not)
        demos = demos.select("observation", "action", ("next", "observation"), ("next", "terminated"), strict=False)
        if not demos.get("observation").is_floating_point():
            raise DemonstrationError("demonstrations key 'observation' must hold float observations for a gym env")
        demos.set("observation", demos.get("observation").float())
        if demos.get("action").is_floating_point():
            demos.set("action", demos.get("action").float())
        return demos

    def describe(self, demos) -> dict:
        return {"domain": self.name, "env_id": self.env_id, "demonstrations": str(self.cfg.demos.path),
                "demo_steps": int(demos.batch_size.numel())}

    # ------------------------------------------------ supervised and start
    def _actor(self):
        from ..modules import make_categorical_mlp_actor, make_gaussian_actor

        spec, hidden = self.eval_env.action_spec, tuple(self.opts.hidden)
        std = float(self.opts.policy_std)
        if isinstance(spec, Categorical):
            return make_categorical_mlp_actor(self.obs_dim, spec.space.n, hidden)
        return make_gaussian_actor(self.obs_dim, spec.shape[-1], hidden, std=std)

    def supervised(self, demos):
        """Behaviour cloning: the supervised baseline and SAIL's start."""
        from ..baselines import behaviour_cloning
        from ..baselines.bc import bc_record, tuned_bc_kwargs

        o = self.opts
        actor = self._actor()
        losses = behaviour_cloning(actor, demos, epochs=int(o.bc_epochs), lr=float(o.bc_lr), seed=self.seed,
                                   progress=self.progress, **tuned_bc_kwargs(o))
        return actor, {"bc_final_loss": losses[-1], **bc_record(losses)}

    def sail_start(self, demos, supervised_policy):
        return supervised_policy

    def fresh_actor(self, demos):
        return self._actor()

    # ------------------------------------------------------- the peers' pieces
    def make_value_net(self, demos):
        from ..modules import make_mlp_value

        return make_mlp_value(self.obs_dim, tuple(self.opts.value_hidden), demonstrations=demos)

    def make_discriminator(self, demos):
        from ..modules import make_mlp_discriminator

        spec = self.eval_env.action_spec
        if isinstance(spec, Categorical):
            raise ConfigError(f"algo=gail on domain=gym needs continuous actions; {self.env_id} has discrete ones")
        return make_mlp_discriminator(self.obs_dim, spec.shape[-1], tuple(self.opts.disc_hidden),
                                      demonstrations=demos)

    def make_qvalue_net(self, demos):
        from ..modules import make_mlp_qvalue, spec_action_bounds

        spec = self.eval_env.action_spec
        if isinstance(spec, Categorical):
            raise ConfigError(f"algo=sqil on domain=gym needs continuous actions; {self.env_id} has discrete ones")
        # Q reads the action as the bounded env executes it
        return make_mlp_qvalue(self.obs_dim, spec.shape[-1], tuple(self.opts.qvalue_hidden), demonstrations=demos,
                               action_bounds=spec_action_bounds(spec))

    # ------------------------------------------------------- SAIL's pieces
    def make_grad_net(self, actor):
        from ..modules import make_mlp_grad_net
        from ..scores import num_parameters

        return make_mlp_grad_net(self.obs_dim, num_parameters(actor), tuple(self.opts.f_hidden))

    def make_collector(self, actor, *, num_envs: int | None = None, **devices):
        from ..trainer import ResumableCollector

        n = int(self.opts.num_envs if num_envs is None else num_envs)
        env = make_gym_env(self.env_id, n, seed=self.seed)
        return ResumableCollector(env, actor, frames_per_batch=n * int(self.opts.steps_per_batch), total_frames=-1,
                                  **devices)

    def training_eval(self, actor, *, name: str = "sail"):
        n = min(int(self.cfg.eval.episodes), TRAIN_EVAL_EPISODES)

        def fn(iteration: int) -> dict:
            return {"return_mean": evaluate_return(self.eval_env, actor, n, self.seed + 10_000)["return_mean"]}

        return fn

    # ---------------------------------------------------------- evaluation
    def evaluate(self, policy) -> dict:
        return evaluate_return(self.eval_env, policy, int(self.cfg.eval.episodes), self.eval_seed())
