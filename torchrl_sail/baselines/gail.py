"""GAIL (Ho & Ermon 2016) from TorchRL's pieces: ``GAILLoss`` for ``D``, ``ClipPPOLoss`` + GAE for the policy.

One round of :class:`GAILUpdater` on a collected ``[N, T]`` batch of the current policy:

1. ``disc_steps`` discriminator steps, each on ``disc_batch`` demonstrated pairs and as
   many collected pairs (TorchRL's :class:`~torchrl.objectives.GAILLoss`: expert label 1,
   agent label 0, optional gradient penalty);
2. the environment's reward is replaced by the discriminator's
   (:func:`discriminator_reward`; the true one is kept under ``("next", "env_reward")``);
3. the behaviour log-probabilities are recomputed under the current policy (so a collector
   that samples with its own noise, as the walker's held exploration does, still gives
   PPO the ratio it needs), GAE writes the advantages;
4. ``ppo_epochs`` passes of :class:`~torchrl.objectives.ClipPPOLoss` over shuffled
   minibatches of ``ppo_minibatch`` transitions, with gradient clipping.

Two rewards, as the literature uses them:

* ``"survival"``: ``-log(1 - D)``. Never negative, so where falls end episodes it pays
  for staying alive whatever the gait (the termination bias of imitation's issue #324);
* ``"logit"``: ``log D - log(1 - D)``, the discriminator's logit, of either sign (AIRL's
  form), which has no such bias.

Both are computed from the logit, exactly: ``-log(1 - sigmoid(l)) = softplus(l)``.
"""
from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.objectives import ClipPPOLoss, GAILLoss, ValueEstimators

from .._validation import require_finite, require_key

__all__ = ["GAIL_REWARDS", "discriminator_reward", "GAILUpdater"]

#: The discriminator rewards :class:`GAILUpdater` can use.
GAIL_REWARDS = ("survival", "logit")


def discriminator_reward(logit: torch.Tensor, kind: str) -> torch.Tensor:
    """The reward of a pair from the discriminator's logit ``l`` (``D = sigmoid(l)`` = P(expert)).

    Examples:
        >>> import torch
        >>> from torchrl_sail.baselines.gail import discriminator_reward
        >>> l = torch.tensor([-2.0, 0.0, 2.0])
        >>> discriminator_reward(l, "survival")  # -log(1 - D): positive everywhere
        tensor([0.1269, 0.6931, 2.1269])
        >>> discriminator_reward(l, "logit")     # log D - log(1 - D)
        tensor([-2.,  0.,  2.])
    """
    if kind == "survival":
        return torch.nn.functional.softplus(logit)
    if kind == "logit":
        return logit
    raise ValueError(f"reward must be one of {GAIL_REWARDS}, got {kind!r}")


class GAILUpdater:
    """One GAIL round per call: discriminator steps, discriminator reward, GAE, PPO epochs.

    Args:
        actor: the policy, a TorchRL ``ProbabilisticActor`` (the collector's, so the
            parameters are shared).
        critic: ``V(s)``, a ``TensorDictModule`` writing ``state_value``.
        discriminator: a ``TensorDictModule`` reading ``observation``, ``action`` and
            writing ``d_logits`` (the probability TorchRL's GAILLoss reads) and
            ``d_logit`` (:mod:`torchrl_sail.modules.discriminators`).
        demonstrations: flat ``[M]`` TensorDict with ``observation`` and ``action``.

    Keyword Args:
        reward (str): ``"survival"`` or ``"logit"`` (see the module docstring).
        disc_steps (int): discriminator steps per round.
        disc_batch (int): demonstrated pairs (and collected pairs) per discriminator step.
        disc_lr (float): Adam's learning rate for ``D``.
        grad_penalty (float): gradient-penalty weight (0: none; needs float inputs).
        ppo_epochs, ppo_minibatch: passes over the round's data and transitions per PPO step.
        policy_lr (float): Adam's learning rate for the actor and the critic.
        clip_epsilon, entropy_coef, critic_coef, max_grad_norm: PPO's usual knobs.
        gamma, lmbda: GAE's discount and trace.
        critic_warmup_rounds (int): the first rounds' PPO epochs update only the critic (the
            discriminator trains from the first round), so an untrained value function does not
            push a warm-started actor around with noise advantages.
        generator (torch.Generator, optional): draws the demonstration batches and minibatches.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.envs.utils import ExplorationType, set_exploration_type
        >>> from torchrl_sail.baselines import GAILUpdater
        >>> from torchrl_sail.modules import make_tabular_actor, make_tabular_discriminator, make_tabular_value
        >>> from torchrl_sail.tabular import TabularEnv, random_mdp
        >>> _ = torch.manual_seed(0)  # the rollout's actions and PPO's minibatches draw from torch's generator
        >>> mdp, _ = random_mdp(6, 3, seed=0)
        >>> actor = make_tabular_actor(6, 3)
        >>> demos = TensorDict({"observation": torch.arange(6), "action": torch.zeros(6, dtype=torch.long)}, [6])
        >>> gail = GAILUpdater(actor, make_tabular_value(6), make_tabular_discriminator(6, 3), demos,
        ...                    disc_batch=6, ppo_minibatch=8, policy_lr=0.1, reward="logit", entropy_coef=0.01)
        >>> with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        ...     batch = TabularEnv(mdp, num_envs=4, seed=0).rollout(8, actor, break_when_any_done=False)
        >>> metrics = gail(batch)
        >>> sorted(k for k in metrics if k.startswith("loss_"))
        ['loss_critic', 'loss_discriminator', 'loss_entropy', 'loss_objective']
        >>> bool((actor.module[0].module.probs() - 1 / 3).abs().max() > 0)  # one round moved the uniform start
        True

    (One round from a uniform start moves the policy in a direction that depends on the draws;
    ``tests/test_gail.py`` checks that rounds pull it toward the demonstrated actions.)
    """

    def __init__(self, actor, critic, discriminator, demonstrations: TensorDictBase, *, reward: str = "logit",
                 disc_steps: int = 1, disc_batch: int = 256, disc_lr: float = 3e-4, grad_penalty: float = 0.0,
                 ppo_epochs: int = 4, ppo_minibatch: int = 256, policy_lr: float = 3e-4, clip_epsilon: float = 0.2,
                 entropy_coef: float = 0.0, critic_coef: float = 0.5, max_grad_norm: float = 0.5,
                 gamma: float = 0.99, lmbda: float = 0.95, critic_warmup_rounds: int = 0,
                 generator: torch.Generator | None = None) -> None:
        if reward not in GAIL_REWARDS:
            raise ValueError(f"reward must be one of {GAIL_REWARDS}, got {reward!r}")
        for name, value in (("disc_steps", disc_steps), ("disc_batch", disc_batch), ("ppo_epochs", ppo_epochs),
                            ("ppo_minibatch", ppo_minibatch)):
            if int(value) < 1:
                raise ValueError(f"{name} must be >= 1, got {value}")
        if grad_penalty < 0:
            raise ValueError(f"grad_penalty must be >= 0, got {grad_penalty}")
        if int(critic_warmup_rounds) < 0:
            raise ValueError(f"critic_warmup_rounds must be >= 0, got {critic_warmup_rounds}")
        if demonstrations.batch_size.numel() == 0:
            raise ValueError("GAILUpdater: the demonstrations are empty")
        demos = demonstrations.reshape(-1)
        for key in ("observation", "action"):
            require_finite(require_key(demos, key, "GAILUpdater demonstrations"), key, "GAILUpdater demonstrations")
        if grad_penalty > 0 and not (demos.get("observation").is_floating_point()
                                     and demos.get("action").is_floating_point()):
            raise ValueError("GAILUpdater: grad_penalty needs float observations and actions "
                             "(a tabular discriminator has no input gradient)")
        self.actor, self.critic, self.discriminator = actor, critic, discriminator
        self.demonstrations = demos.select("observation", "action")
        self.reward = reward
        self.disc_steps, self.disc_batch = int(disc_steps), int(disc_batch)
        self.ppo_epochs, self.ppo_minibatch = int(ppo_epochs), int(ppo_minibatch)
        self.max_grad_norm = float(max_grad_norm)
        self.critic_warmup_rounds, self.rounds = int(critic_warmup_rounds), 0
        self.gail_loss = GAILLoss(discriminator, use_grad_penalty=grad_penalty > 0, gp_lambda=float(grad_penalty))
        self.ppo_loss = ClipPPOLoss(actor, critic, clip_epsilon=float(clip_epsilon), entropy_bonus=entropy_coef > 0,
                                    entropy_coeff=float(entropy_coef) if entropy_coef > 0 else None,
                                    critic_coeff=float(critic_coef), normalize_advantage=True,
                                    loss_critic_type="l2")
        self.ppo_loss.make_value_estimator(ValueEstimators.GAE, gamma=float(gamma), lmbda=float(lmbda))
        self.disc_optimizer = torch.optim.Adam(self.gail_loss.parameters(), lr=float(disc_lr))
        self.policy_optimizer = torch.optim.Adam(self.ppo_loss.parameters(), lr=float(policy_lr))
        self.generator = generator if generator is not None else torch.Generator().manual_seed(0)

    # -------------------------------------------------------------- pieces
    def _indices(self, n: int, k: int, device) -> torch.Tensor:
        g = self.generator
        idx = torch.randperm(n, generator=g)[:k] if k <= n else torch.randint(n, (k,), generator=g)
        return idx.to(device)

    def discriminator_step(self, agent: TensorDictBase) -> dict:
        """One GAILLoss step on ``disc_batch`` demonstrated and collected pairs (``agent`` flat)."""
        k = self.disc_batch
        expert = self.demonstrations[self._indices(self.demonstrations.numel(), k, self.demonstrations.device)]
        mine = agent[self._indices(agent.numel(), k, agent.device)]
        keys = self.gail_loss.tensor_keys
        td = TensorDict({keys.expert_observation: expert.get("observation"), keys.expert_action: expert.get("action"),
                         keys.collector_observation: mine.get("observation"),
                         keys.collector_action: mine.get("action")}, [k])
        loss = self.gail_loss(td)["loss"]
        self.disc_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.disc_optimizer.step()
        return {"loss_discriminator": loss.detach()}

    @torch.no_grad()
    def _d(self, td: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.discriminator(td.select("observation", "action").clone(False))
        return out.get("d_logits"), out.get("d_logit")

    @torch.no_grad()
    def relabel(self, batch: TensorDictBase) -> TensorDictBase:
        """The batch with the discriminator's reward, the current log-probs and GAE's advantages."""
        batch = batch.clone(False)
        env_reward = require_key(batch, ("next", "reward"), "GAILUpdater batch")
        _, logit = self._d(batch)
        batch.set(("next", "env_reward"), env_reward)
        batch.set(("next", "reward"), discriminator_reward(logit, self.reward).reshape(env_reward.shape))
        dist = self.actor.get_dist(batch)
        batch.set(self.ppo_loss.tensor_keys.sample_log_prob, dist.log_prob(batch.get("action")))
        self.ppo_loss.value_estimator(batch)
        return batch

    def ppo_epoch(self, flat: TensorDictBase, critic_only: bool = False) -> dict:
        n, mb = flat.numel(), self.ppo_minibatch
        perm = torch.randperm(n, generator=self.generator).to(flat.device)
        sums: dict = {}
        steps = 0
        for start in range(0, n, mb):
            part = flat[perm[start:start + mb]]
            losses = self.ppo_loss(part)
            total = losses["loss_critic"] if critic_only else sum(v for k, v in losses.items() if k.startswith("loss_"))
            self.policy_optimizer.zero_grad(set_to_none=True)
            total.backward()
            torch.nn.utils.clip_grad_norm_(self.ppo_loss.parameters(), self.max_grad_norm)
            self.policy_optimizer.step()
            for k, v in losses.items():
                if k.startswith("loss_"):
                    sums[k] = sums.get(k, 0.0) + v.detach()
            steps += 1
        return {k: v / steps for k, v in sums.items()}

    # -------------------------------------------------------------- a round
    def __call__(self, batch: TensorDictBase) -> dict:
        for key in ("observation", "action"):
            require_finite(require_key(batch, key, "GAILUpdater batch"), key, "GAILUpdater batch")
        flat = batch.reshape(-1)
        metrics: dict = {}
        for _ in range(self.disc_steps):
            metrics.update(self.discriminator_step(flat))
        prob_expert, _ = self._d(self.demonstrations)
        prob_agent, _ = self._d(flat)
        labelled = self.relabel(batch)
        metrics.update(d_expert=prob_expert.mean(), d_agent=prob_agent.mean(),
                       reward_mean=labelled.get(("next", "reward")).mean(),
                       env_reward_mean=labelled.get(("next", "env_reward")).float().mean())
        flat = labelled.reshape(-1)
        critic_only = self.rounds < self.critic_warmup_rounds
        for _ in range(self.ppo_epochs):
            metrics.update(self.ppo_epoch(flat, critic_only=critic_only))
        self.rounds += 1
        return {k: float(v) for k, v in metrics.items()}

    # --------------------------------------------------------------- state
    def state_dict(self) -> dict:
        return {"gail_loss": self.gail_loss.state_dict(), "ppo_loss": self.ppo_loss.state_dict(),
                "disc_optimizer": self.disc_optimizer.state_dict(),
                "policy_optimizer": self.policy_optimizer.state_dict(), "generator": self.generator.get_state(),
                "rounds": self.rounds}

    def load_state_dict(self, state: dict) -> None:
        self.gail_loss.load_state_dict(state["gail_loss"])
        self.ppo_loss.load_state_dict(state["ppo_loss"])
        self.disc_optimizer.load_state_dict(state["disc_optimizer"])
        self.policy_optimizer.load_state_dict(state["policy_optimizer"])
        self.generator.set_state(state["generator"])
        self.rounds = int(state["rounds"])
