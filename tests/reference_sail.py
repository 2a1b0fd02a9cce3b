"""Reference SAIL, tabular case, in one file of plain torch: a test oracle.

State Aware Imitation Learning (Schroecker & Isbell, 2017), Algorithm 1::

    1: function SAIL(w, alpha_theta, alpha_w, S_D, A_D)
    2:   theta <- SupervisedTraining(S_D, A_D)                      (the caller's logits0)
    3:   for k <- 0..#Iterations do
    4:     S_E, A_E <- CollectUnsupervisedEpisode(pi_theta)          collect()
    5:     w <- w + alpha_w sum (f(s) + grad log pi(a|s) - f(s')) grad_w f(s')   td_update_()
    6:     mu <- 1/|S_E| sum_{s in S_E} f(s)                          state_mean()
    7:     theta <- theta + alpha_theta (1/|S_D| sum_D (grad log pi(a|s) + f(s) - mu)
                                         + grad log p(theta))       policy_step_()

written to do, number for number, what the package's collector-driven trainer does
on the racetrack (``torchrl_sail`` SAILTrainer with a TabularEnv, a TorchRL Collector,
the restart link, per-transition TD on a dense table and RMSprop on SAILLoss).
Started from the same logits with the same seeds it reaches the same policy, so the
tests compare the package against it. Read it top to bottom against the paper.

Parametrisation (as in the package):
    * policy: a softmax table, pi(a|s) = softmax(logits[s]); theta = logits.flatten()
      (state major), so |theta| = S * A and the score is
      g(s, a) = grad_theta log pi(a|s) = e_s (x) (e_a - pi(.|s)): only block s of theta.
    * f: a dense float32 table [S, S * A], f[s] ~ grad_theta log d^pi(s) + const.

Implementation choices of the package that this file reproduces (none is in the paper):
    * line 4, collection: N parallel copies of the MDP; each iteration takes [N, T]
      batches (T steps of every env) until ``episodes_per_iteration`` episodes have
      finished; an env whose episode ends is reset in place and episodes run on
      across batches and iterations (so the transition stream is the policy's own).
    * line 5, TD: not the batch average of line 5 but eq. 5 (eq. 6 for gamma < 1)
      applied per transition, in collection order (env-major within each batch),
      as the exact row update of a table: with gain c = min(lr_k, max_gain),
          f[s'] <- (1 - c) f[s'] + c (gamma f[s] + g(s, a)),
      lr_k = td_lr * td_lr_decay ** k. g is computed with the policy of the moment
      of the update (theta only moves in line 7).
    * episodic tasks, the "restart link": d^pi is the stationary distribution of the
      chain in which a finished episode restarts from the initial distribution
      (terminal -> initial). A transition whose next state is terminal is therefore
      trained as (s_last, a_last) -> s_reset, the reset state that follows it in the
      same env. If it sits in the last column of a batch, its reset state is the first
      root state of the env in the next batch: it is held back and processed first
      in the next batch's update. Truncated episodes (step limit) are not linked:
      their last transition is a real one.
    * line 6, mu: the mean of f (after the iteration's TD updates) over every root
      state of every batch of the iteration.
    * line 7, policy: one RMSprop step on
          loss = -mean_D log pi(a|s) - state_coef <sg(mean_D f(s) - mu), theta>
                 + 0.5 prior_weight ||theta||^2,
      whose negative gradient is line 7's direction (with a Gaussian prior).

Random numbers (so that the same seeds give the same trajectories as the package):
    * the environment owns a torch.Generator seeded with ``env_seed`` (as
      ``TabularEnv(seed=...)``): initial states by inverse-CDF search of float64
      uniforms, successors by counting cumulative-probability entries <= a float32
      uniform, one uniform per env per step; resets draw one uniform per reset env.
    * actions come from the GLOBAL torch RNG, one
      ``torch.distributions.Categorical(logits=logits[s]).sample()`` over all N envs
      per step (what TorchRL's ProbabilisticActor does under a Collector).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import torch

from torchrl_sail.tabular import TabularMDP

__all__ = [
    "SAILConfig",
    "TabularEnvs",
    "RestartLink",
    "sample_actions",
    "collect_batch",
    "td_update_",
    "state_mean",
    "sail_loss",
    "policy_step_",
    "ReferenceSAIL",
]


@dataclass
class SAILConfig:
    num_envs: int = 4                        # N parallel envs
    steps_per_batch: int = 5                 # T: a batch is N * T transitions (frames_per_batch)
    episodes_per_iteration: int | None = 20  # finished episodes that end an iteration (None: one batch)
    max_steps: int | None = None             # step limit (truncation) of an episode, None: none
    td_lr: float = 0.1                       # alpha_w of line 5 (plain per-transition SGD)
    td_lr_decay: float = 1.0                 # alpha_w at iteration k: td_lr * td_lr_decay ** k
    max_gain: float = 1.0                    # cap of the per-transition gain c
    gamma: float = 1.0                       # 1.0: eq. 5; < 1: eq. 6
    restart_link: bool = True                # link terminating transitions to the reset state
    policy_lr: float = 0.01                  # alpha_theta of line 7 (RMSprop)
    state_coef: float = 1.0                  # weight of the state term (f(s) - mu)
    prior_weight: float = 0.0                # precision of the Gaussian prior p(theta)
    env_seed: int = 0                        # seed of the environment's own generator


# --------------------------------------------------------------------------------------
# The environment: N copies of a tabular MDP stepped together (CollectUnsupervisedEpisode)
# --------------------------------------------------------------------------------------
class TabularEnvs:
    """N copies of a :class:`TabularMDP`, with their own generator.

    The MDP is in successor-list form: taking a in s leads to ``successors[s, a, k]``
    with probability ``probs[s, a, k]``; entering a ``terminal`` state ends the episode.
    """

    def __init__(self, mdp: TabularMDP, num_envs: int, seed: int, max_steps: int | None = None):
        self.mdp, self.num_envs, self.max_steps = mdp, num_envs, max_steps
        self.gen = torch.Generator().manual_seed(int(seed))
        self.successors = mdp.successors.long()
        self.cdf = mdp.probs.to(torch.float32).cumsum(-1)  # [S, A, K]
        self.cdf[..., -1] = 1.0 + 1e-6                      # round-off never leaves a row unsampled
        self.initial_cdf = mdp.initial.to(torch.float64).cumsum(0)
        self.state = self.sample_initial(num_envs)          # the first reset of every env
        self.steps = torch.zeros(num_envs, dtype=torch.long)

    def sample_initial(self, n: int) -> torch.Tensor:
        u = torch.rand(n, generator=self.gen, dtype=torch.float64) * self.initial_cdf[-1]
        return torch.searchsorted(self.initial_cdf, u, right=True).clamp_max(self.mdp.num_states - 1)

    def step(self, action: torch.Tensor):
        """Step every env; returns ``(next_state, terminated, done)`` and resets finished envs."""
        s = self.state
        u = torch.rand(self.num_envs, generator=self.gen)
        k = (u[:, None] >= self.cdf[s, action]).sum(-1)   # first successor with cdf > u
        next_state = self.successors[s, action, k]
        terminated = self.mdp.terminal[next_state]
        self.steps = self.steps + 1
        done = terminated.clone()
        if self.max_steps is not None:
            done |= self.steps >= self.max_steps             # truncation: done, not terminated
        self.state = next_state.clone()
        if done.any():                                       # reset finished envs in place
            self.state[done] = self.sample_initial(int(done.sum()))
            self.steps[done] = 0
        return next_state, terminated, done


def sample_actions(logits: torch.Tensor, states: torch.Tensor) -> torch.Tensor:
    """a ~ pi(.|s) for every env, from the global torch RNG (as the TorchRL actor does)."""
    return torch.distributions.Categorical(logits=logits[states]).sample()


def collect_batch(envs: TabularEnvs, logits: torch.Tensor, steps: int) -> dict:
    """One [N, T] batch of transitions (s, a, s') of the current policy.

    ``observation[n, t]`` is the root state at which the action was taken; after a
    finished episode it is the reset state, so ``observation[n, t + 1]`` follows a
    terminating step ``t`` (the restart link uses it).
    """
    obs, act, nxt, term, done = [], [], [], [], []
    with torch.no_grad():
        for _ in range(steps):
            s = envs.state.clone()
            a = sample_actions(logits, s)
            s2, te, d = envs.step(a)
            for lst, x in zip((obs, act, nxt, term, done), (s, a, s2, te, d)):
                lst.append(x)
    return {"observation": torch.stack(obs, 1), "action": torch.stack(act, 1),   # [N, T] each
            "next_observation": torch.stack(nxt, 1), "terminated": torch.stack(term, 1),
            "done": torch.stack(done, 1)}


# --------------------------------------------------------------------------------------
# The restart link: the order and the successor of every transition of a batch
# --------------------------------------------------------------------------------------
class RestartLink:
    """Turns [N, T] batches into the list of (s, a, s') that line 5 processes, in order.

    Order: first the transitions held back from the previous batch (terminated in its
    last column; in env order), linked to this batch's first root state of their env;
    then this batch env-major (env 0 steps 0..T-1, env 1, ...), where a terminated
    transition's successor is the next root state of its env (the reset state). A
    terminated transition in the last column is held for the next batch.
    """

    def __init__(self, enabled: bool = True):
        self.enabled = enabled
        self.held: list[tuple[int, int, int]] = []  # (env, s, a)
        self.restarts = 0                            # transitions linked so far
        self.held_over = 0                           # ... of which waited for the next batch

    def __call__(self, batch: dict) -> list[tuple[int, int, int]]:
        obs, act = batch["observation"].tolist(), batch["action"].tolist()
        nxt, term = batch["next_observation"].tolist(), batch["terminated"].tolist()
        N, T = len(obs), len(obs[0])
        if not self.enabled:  # first_state = "none": every transition as collected
            return [(obs[n][t], act[n][t], nxt[n][t]) for n in range(N) for t in range(T)]
        out = [(s, a, obs[n][0]) for n, s, a in self.held]
        self.restarts += len(self.held)
        self.held_over += len(self.held)
        self.held = []
        for n in range(N):
            for t in range(T):
                s, a = obs[n][t], act[n][t]
                if not term[n][t]:
                    out.append((s, a, nxt[n][t]))
                elif t + 1 < T:
                    out.append((s, a, obs[n][t + 1]))   # terminal -> the reset state
                    self.restarts += 1
                else:
                    self.held.append((n, s, a))         # its reset state is in the next batch
        return out


# --------------------------------------------------------------------------------------
# Line 5: the TD update of f (eq. 5, eq. 6 for gamma < 1), one transition at a time
# --------------------------------------------------------------------------------------
@torch.no_grad()
def td_update_(f: torch.Tensor, transitions, logits: torch.Tensor, lr: float, *,
               gamma: float = 1.0, max_gain: float = 1.0) -> None:
    """Eq. 5 on a table, in place: w += alpha grad_w f(s') (gamma f(s) + g(s,a) - f(s')).

    For a table grad_w f(s') selects row s', so with c = min(lr, max_gain) the update is
    f[s'] <- (1 - c) f[s'] + c (gamma f[s] + g(s, a)), written as the package computes it
    (float32; a lerp for gamma = 1; g only touches block s of the row).
    """
    if not transitions:
        return
    S, A = logits.shape
    pi = torch.softmax(logits.detach(), -1)                           # pi(.|s), fixed during line 5
    c = min(float(torch.tensor(lr, dtype=torch.float32)), max_gain)  # the gain, a float32 number
    s_all, a_all, _ = torch.tensor(transitions).unbind(-1)
    cg = c * (torch.eye(A)[a_all] - pi[s_all])                        # c g(s, a) on block s: c (e_a - pi(.|s))
    row = f.unbind(0)                                                 # row[s] is a view of f[s]
    for (s, a, s2), cg_i in zip(transitions, cg.unbind(0)):
        if gamma == 1.0:
            row[s2].lerp_(row[s], c)                                  # (1 - c) f[s'] + c f[s]
        elif s == s2:
            row[s2].mul_(1.0 - c + c * gamma)                         # (1 - c) f[s] + c gamma f[s]
        else:
            row[s2].mul_(1.0 - c).add_(row[s], alpha=c * gamma)       # (1 - c) f[s'] + c gamma f[s]
        row[s2][s * A:(s + 1) * A].add_(cg_i)                         # + c g(s, a)


# --------------------------------------------------------------------------------------
# Line 6: mu, the mean of f over the sampled states
# --------------------------------------------------------------------------------------
def state_mean(f: torch.Tensor, states: torch.Tensor) -> torch.Tensor:
    """1/|S_E| sum_{s in S_E} f(s): estimates E_{d^pi}[f], so f(s) - mu ~ grad log d^pi(s)."""
    return f[states.reshape(-1)].mean(0)


# --------------------------------------------------------------------------------------
# Line 7: the policy step
# --------------------------------------------------------------------------------------
def sail_loss(theta: torch.Tensor, f: torch.Tensor, mu: torch.Tensor, demo_states: torch.Tensor,
              demo_actions: torch.Tensor, state_coef: float, prior_weight: float) -> torch.Tensor:
    """-log p(theta | S_D, A_D) up to a constant, with the state term as a surrogate.

    Its gradient: -(mean_D g(s, a) + state_coef (mean_D f(s) - mu) - prior_weight theta),
    line 7 with the 1/|S_D| average (eq. 7: likelihood + state term + prior).
    """
    log_pi = torch.log_softmax(theta, -1)[demo_states, demo_actions]  # log pi(a|s) on the demos
    direction = (f[demo_states].mean(0) - mu).detach().view_as(theta)  # sg(mean_D f(s) - mu)
    loss_likelihood = -log_pi.mean()
    loss_state = -state_coef * (direction * theta).sum()
    loss_prior = 0.5 * prior_weight * theta.pow(2).sum()
    return loss_likelihood + loss_state + loss_prior


def policy_step_(theta: torch.nn.Parameter, optimizer: torch.optim.Optimizer, f, mu, demo_states,
                 demo_actions, state_coef: float, prior_weight: float) -> float:
    loss = sail_loss(theta, f, mu, demo_states, demo_actions, state_coef, prior_weight)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    return float(loss.detach())


# --------------------------------------------------------------------------------------
# Algorithm 1
# --------------------------------------------------------------------------------------
@dataclass
class ReferenceSAIL:
    """Algorithm 1 from ``logits0`` (line 2, the supervised start, is the caller's).

    Call :meth:`iteration` (lines 4-7 once) or :meth:`train`. The action samples use
    the global torch RNG: seed it (``torch.manual_seed``) before constructing/running,
    exactly as before running the package's trainer.
    """

    mdp: TabularMDP
    logits0: torch.Tensor
    demo_states: torch.Tensor
    demo_actions: torch.Tensor
    config: SAILConfig = field(default_factory=SAILConfig)

    def __post_init__(self):
        cfg, S, A = self.config, self.mdp.num_states, self.mdp.num_actions
        self.theta = torch.nn.Parameter(torch.as_tensor(self.logits0, dtype=torch.float32).clone())
        self.f = torch.zeros(S, S * A)                     # f_w: row s is f(s), |theta| entries
        self.mu = torch.zeros(S * A)
        self.optimizer = torch.optim.RMSprop([self.theta], lr=cfg.policy_lr)
        self.envs = TabularEnvs(self.mdp, cfg.num_envs, cfg.env_seed, cfg.max_steps)
        self.link = RestartLink(cfg.restart_link)
        self.k = 0                                         # iteration counter
        self.episodes = 0
        self.frames = 0

    def iteration(self) -> dict:
        cfg = self.config
        lr = cfg.td_lr * cfg.td_lr_decay ** self.k
        episodes, sampled = 0, []
        while True:
            # line 4: S_E, A_E from pi_theta (one [N, T] batch at a time)
            batch = collect_batch(self.envs, self.theta.detach(), cfg.steps_per_batch)
            episodes += int(batch["done"].sum())
            self.frames += batch["observation"].numel()
            # line 5: eq. 5 on each (restart-linked) transition, in order
            td_update_(self.f, self.link(batch), self.theta.detach(), lr, gamma=cfg.gamma, max_gain=cfg.max_gain)
            sampled.append(batch["observation"].reshape(-1))
            if cfg.episodes_per_iteration is None or episodes >= cfg.episodes_per_iteration:
                break
        # line 6: mu over every sampled state of the iteration
        self.mu = state_mean(self.f, torch.cat(sampled))
        # line 7: the policy step on the demonstrations
        loss = policy_step_(self.theta, self.optimizer, self.f, self.mu, self.demo_states, self.demo_actions,
                            cfg.state_coef, cfg.prior_weight)
        self.episodes += episodes
        self.k += 1
        return {"episodes_in_iteration": episodes, "loss": loss}

    def train(self, iterations: int) -> torch.Tensor:
        for _ in range(iterations):
            self.iteration()
        return self.theta.detach().clone()
