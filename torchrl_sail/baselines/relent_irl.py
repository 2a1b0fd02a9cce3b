"""Relative Entropy IRL (Boularias, Kober & Peters, AISTATS 2011) on a tabular MDP.

The SAIL paper (section 4.1.2, Fig. 2) compares against RelEntIRL on the
racetrack: samples from a **uniform** policy, a tabular (one-hot state) reward,
the L1-bounded dual maximised by subgradient ascent, then the optimal policy of
the learned reward by value iteration on the exact model, scored and averaged
over 20 independent sample sets and bounded below by the supervised baseline.
This module is generic over :class:`~torchrl_sail.tabular.TabularMDP`.

**The dual.** With trajectory features ``f_tau`` (below), demonstration mean
``f_D`` and ``N`` sample trajectories drawn from a sampling policy ``pi``,
RelEntIRL maximises::

    g(theta) = theta . f_D - log( (1/N) sum_tau w_tau exp(theta . f_tau) )
               - sum_i eps_i |theta_i|,

with importance weights ``w_tau = Q(tau) / pi(tau)``, where ``Q`` is the
trajectory distribution of the (uniform) base policy. Both ``Q(tau)`` and
``pi(tau)`` are the same product of initial and transition probabilities times
the product of action probabilities; for a uniform sampling policy the action
probabilities are ``1/|A|`` in both, so **every** ``w_tau = 1`` and the
estimate is the plain mean written above (the dynamics never have to be
known). Its subgradient is ``f_D - sum_tau p_tau f_tau - eps * sign(theta)``
with ``p = softmax(theta . f_tau)``; at ``theta_i = 0`` we take the
minimum-norm element, ``soft_threshold(r_i, eps_i)`` where
``r = f_D - E_p[f]`` (the steepest-ascent direction; it keeps coordinates
whose residual lies inside the ``eps`` bound at exactly 0 instead of making
them oscillate around it). Subgradient ascent is not monotone, so the iterate
with the best dual value is returned.

**Features and trajectory lengths.** A feature is one state: ``f_tau[i]`` is
the (optionally discounted) number of times ``tau`` *enters* state ``i``,
counted over its first ``horizon`` steps on the next-observations
``s_1, s_2, ...`` (the first state is shared by every trajectory when the
initial state is fixed, and the reward below is paid on entering a state, so
``theta . f_tau`` is exactly ``tau``'s return under that reward). The
demonstrations (about 9 steps on the racetrack) and the uniform samples
(mostly cut at the 500-step limit) are made comparable by a common window:

* ``horizon=None`` (default) uses the demos' longest episode ``H`` (14 with
  the 100 racetrack demos): every trajectory is described by its first ``H``
  steps, each step ``t`` weighted ``discount ** t`` (default 0.9).
* with ``absorbing`` (a bool ``[S]`` mask; :func:`relent_irl_score` passes
  ``mdp.terminal``), an episode that ends in such a state before the window
  closes keeps *occupying* it for the remaining steps (a finished lap is an
  absorbing state). Every trajectory then carries the same total feature
  mass, so the dual is invariant to adding a constant to ``theta`` (only the
  L1 term picks the representative); the policy step is made invariant too by
  paying entering a terminal state the reward of staying there forever
  (``absorbing_steps=inf``). Without this, a terminal reward paid once loses
  against parking on any positive-reward state (shown on a grid in the tests).

**Measured on the racetrack** (100 oracle demos, seed 0; exact expected score
within 500 steps; supervised 2.926, optimal 4.795; 20 trials, sample seeds
0-19; ``python -m studies.fig2_racetrack.relent_irl_table --trials 20`` in the repository)::

    samples  raw mean +- std   near-opt / park / cheat / idle   bounded mean
    10        -0.00 +-  0.00        0 /  0 / 16 / 4              2.926
    100      -19.58 +- 24.49        1 /  8 /  5 / 6              3.017
    1000     -27.82 +- 26.60        8 / 12 /  0 / 0              3.655
    5000     -30.54 +- 25.89        7 / 13 /  0 / 0              3.563

Each trial's policy is one of four things: near-optimal (4.68-4.76, the
oracle's route); *parking* (-49.54) on a demonstrated off-track infield state
such as ``(3, 5)`` at rest, whose reward is unbounded in the dual (no sample
enters it, so only the L1 bound holds it) and beats the finish; the *cheat*
(0.00, finishes): cross the finish line the wrong way at the start and back
(-5 + 5), the fastest way into the terminal state, whose states the uniform
samples leave almost unpenalised; or idling on the track (0.00). The paper
reports RelEntIRL below SAIL throughout and prone to shortcuts through the
off-track area; this matches. Tuning (4 trials on sample seeds 1000-1003,
``n`` in 100/1000/5000): ``epsilon`` in {0.001, 0.01, 0.1}, ``lr`` in
{0.1, 1, 10}, ``iterations`` in {100, 1000} changed the bounded mean by at
most one trial (2.93-3.37); the feature discount mattered more (1.0: 3.37,
0.8-0.95: 3.37-4.30 at n >= 1000); counting the terminal once instead of
padding (2.93), windows 8 or 30 instead of 14 (<= 3.38) and discounted full
500-step windows (2.93, and 60 s a trial) were worse. With ``discount=1`` the
20-trial table reads 3.018 / 3.018 / 3.013 / 3.101.

**Policy.** :func:`relent_irl_policy` pays ``theta[s']`` on entering ``s'``
and runs value iteration on a copy of the model with these rewards; the policy
is greedy, uniform over actions whose ``Q`` ties with the best (states the
reward says nothing about are acted in at random, not with action 0).
"""
from __future__ import annotations

import math
import time
from dataclasses import replace

import torch
from tensordict import TensorDict, TensorDictBase

from ..tabular.exact import finite_horizon_return
from ..tabular.mdp import TabularMDP

__all__ = [
    "sample_uniform_episodes",
    "trajectory_features",
    "relent_irl_dual",
    "relent_irl_reward",
    "relent_irl_policy",
    "greedy_value_iteration",
    "relent_irl_score",
]


# ------------------------------------------------------------------ sampling
def sample_uniform_episodes(mdp: TabularMDP, episodes: int, max_steps: int, seed: int = 0,
                            *, probs: torch.Tensor | None = None) -> TensorDict:
    """``episodes`` episodes of the uniform policy (or ``probs [S, A]``), batched, from the model.

    An episode ends on entering a terminal state or after ``max_steps`` steps.
    Returns a flat TensorDict of all steps, episode by episode in time order:
    ``observation``, ``action``, ``episode``, ``step`` (time index) and
    ``("next", key)`` for ``observation``, ``reward`` ``[n, 1]``, ``done``,
    ``terminated``, ``truncated`` (``[n, 1]`` bool).

    Examples:
        >>> import torch
        >>> from torchrl_sail.tabular import TabularMDP
        >>> from torchrl_sail.baselines.relent_irl import sample_uniform_episodes
        >>> P = torch.zeros(2, 2, 2); P[0, :, 1] = 1; P[1, :, 1] = 1
        >>> mdp = TabularMDP.from_dense(P, torch.tensor([1.0, 0.0]), terminal=torch.tensor([False, True]))
        >>> td = sample_uniform_episodes(mdp, 3, 10, seed=0)
        >>> td["episode"].tolist(), td["next", "done"].squeeze(-1).tolist()
        ([0, 1, 2], [True, True, True])
    """
    if episodes < 1 or max_steps < 1:
        raise ValueError(f"sample_uniform_episodes: episodes and max_steps must be >= 1, got {episodes}, {max_steps}")
    gen = torch.Generator().manual_seed(int(seed))
    S, A = mdp.num_states, mdp.num_actions
    cdf = mdp.probs.to(torch.float64).cumsum(-1)
    cdf = cdf / cdf[..., -1:]
    pcdf = None
    if probs is not None:
        pcdf = probs.to(torch.float64).cumsum(-1)
        pcdf = pcdf / pcdf[..., -1:]
    init = mdp.initial.to(torch.float64).cumsum(0)
    s = torch.searchsorted(init, torch.rand(episodes, generator=gen, dtype=torch.float64) * init[-1], right=True)
    s = s.clamp_max(S - 1)
    obs = torch.empty(max_steps, episodes, dtype=torch.int64)
    act = torch.empty_like(obs)
    nxt = torch.empty_like(obs)
    rew = torch.zeros(max_steps, episodes, dtype=mdp.rewards.dtype)
    valid = torch.zeros(max_steps, episodes, dtype=torch.bool)
    alive = torch.ones(episodes, dtype=torch.bool)
    T = 0
    for t in range(max_steps):
        if not alive.any():
            break
        T = t + 1
        if pcdf is None:
            a = torch.randint(A, (episodes,), generator=gen)
        else:
            a = (torch.rand(episodes, 1, generator=gen, dtype=torch.float64) >= pcdf[s]).sum(-1).clamp_max(A - 1)
        k = (torch.rand(episodes, 1, generator=gen, dtype=torch.float64) >= cdf[s, a]).sum(-1)
        k = k.clamp_max(mdp.successors.shape[-1] - 1)
        s2 = mdp.successors[s, a, k].long()
        obs[t], act[t], nxt[t], rew[t], valid[t] = s, a, s2, mdp.rewards[s, a, k], alive
        s = torch.where(alive, s2, s)
        alive = alive & ~mdp.terminal[s2]
    # episode-major flat order
    obs, act, nxt, rew, valid = (x[:T].T.reshape(-1) for x in (obs, act, nxt, rew, valid))
    ep = torch.arange(episodes).repeat_interleave(T)
    step = torch.arange(T).repeat(episodes)
    obs, act, nxt, rew, ep, step = (x[valid] for x in (obs, act, nxt, rew, ep, step))
    terminated = mdp.terminal[nxt]
    last = torch.ones_like(terminated)
    last[:-1] = ep[1:] != ep[:-1]
    truncated = last & ~terminated
    n = obs.numel()
    return TensorDict({
        "observation": obs, "action": act, "episode": ep, "step": step,
        "next": TensorDict({
            "observation": nxt, "reward": rew[:, None], "done": (terminated | truncated)[:, None],
            "terminated": terminated[:, None], "truncated": truncated[:, None],
        }, [n]),
    }, [n])


# ------------------------------------------------------------------ features
def trajectory_features(
    steps: TensorDictBase,
    *,
    horizon: int | None = None,
    discount: float = 1.0,
    absorbing: torch.Tensor | None = None,
    episode_key="episode",
    next_observation_key=("next", "observation"),
) -> tuple[torch.Tensor, torch.Tensor]:
    """Sparse one-hot state features of each trajectory in a flat step TensorDict.

    Steps of one episode share ``steps[episode_key]`` and must appear in time
    order (episodes may be interleaved). Step ``t`` of an episode adds
    ``discount ** t`` to the count of the state it enters; only steps
    ``t < horizon`` count (``None`` or ``inf``: all). With ``absorbing`` (bool ``[S]``),
    an episode whose last state is absorbing and that is shorter than
    ``horizon`` keeps counting that state for the remaining steps.

    Returns ``(index [N, L] int64, weight [N, L] float64)``: trajectory ``n``'s
    feature vector is ``scatter_add(zeros(S), index[n], weight[n])`` (padding
    entries have weight 0), with trajectories ordered by episode id.
    """
    ep = steps.get(episode_key).reshape(-1).long()
    nxt = steps.get(next_observation_key).reshape(-1).long()
    if ep.numel() == 0:
        raise ValueError("trajectory_features: no steps")
    if horizon is None:
        horizon = math.inf
    if not horizon >= 1:
        raise ValueError(f"trajectory_features: horizon must be >= 1 (or inf), got {horizon}")
    if absorbing is not None and math.isinf(horizon) and not discount < 1.0:
        raise ValueError("trajectory_features: absorbing padding with an infinite horizon needs discount < 1")
    ids, inv, counts = torch.unique(ep, return_inverse=True, return_counts=True)
    N = ids.numel()
    order = torch.sort(inv, stable=True).indices  # group by episode, keep time order
    inv_s, nxt_s = inv[order], nxt[order]
    starts = torch.cumsum(counts, 0) - counts
    t = torch.arange(ep.numel()) - starts[inv_s]
    L = int(min(horizon, int(counts.max())))
    keep = t < L
    index = torch.zeros(N, L + 1, dtype=torch.int64)
    weight = torch.zeros(N, L + 1, dtype=torch.float64)
    index[inv_s[keep], t[keep]] = nxt_s[keep]
    weight[inv_s[keep], t[keep]] = float(discount) ** t[keep].double()
    if absorbing is not None:
        last_state = nxt_s[starts + counts - 1]
        lens = counts.double()
        pad = absorbing[last_state] & (lens < horizon)
        # sum_{t = len}^{horizon - 1} discount^t
        if discount == 1.0:
            mass = horizon - lens
        else:
            tail = 0.0 if math.isinf(horizon) else discount**horizon
            mass = (discount**lens - tail) / (1.0 - discount)
        index[:, L] = last_state
        weight[:, L] = torch.where(pad, mass, torch.zeros_like(mass))
    return index, weight


def _dense(index: torch.Tensor, weight: torch.Tensor, num_states: int) -> torch.Tensor:
    out = torch.zeros(index.shape[0], num_states, dtype=torch.float64)
    return out.scatter_add_(1, index, weight)


# ----------------------------------------------------------------------- dual
def _dual_and_subgradient(theta, f_demo, index, weight, eps):
    z = (theta[index] * weight).sum(-1)  # [N] theta . f_tau
    lse = torch.logsumexp(z, 0) - math.log(z.numel())
    p = torch.softmax(z, 0)
    expected = torch.zeros_like(theta).scatter_add_(0, index.reshape(-1), (p[:, None] * weight).reshape(-1))
    r = f_demo - expected
    g = theta @ f_demo - lse - (eps * theta.abs()).sum()
    sub = torch.where(theta != 0, r - eps * torch.sign(theta), torch.sign(r) * (r.abs() - eps).clamp_min(0.0))
    return float(g), sub


def relent_irl_dual(theta, f_demo, index, weight, eps) -> tuple[float, torch.Tensor]:
    """``(g(theta), subgradient [S])`` of the RelEntIRL dual (module docstring).

    ``f_demo [S]`` is the demonstrations' mean feature vector, ``(index,
    weight)`` the samples' features from :func:`trajectory_features`, ``eps``
    a float or ``[S]`` tensor.
    """
    theta = theta.to(torch.float64)
    eps = torch.as_tensor(eps, dtype=torch.float64).expand_as(theta)
    return _dual_and_subgradient(theta, f_demo.to(torch.float64), index, weight.to(torch.float64), eps)


def relent_irl_reward(
    demos: TensorDictBase,
    samples: TensorDictBase,
    num_states: int,
    *,
    epsilon: float | torch.Tensor = 0.1,
    lr: float = 1.0,
    iterations: int = 1000,
    horizon: int | str | None = None,
    discount: float = 0.9,
    absorbing: torch.Tensor | None = None,
    lr_decay: str = "sqrt",
    return_info: bool = False,
):
    """RelEntIRL's state reward ``theta [S]`` (float64) from demos and uniform-policy samples.

    Args:
        demos, samples: flat step TensorDicts with ``episode`` and
            ``("next", "observation")`` (steps of an episode in time order).
        num_states: ``S``.
        epsilon: the L1 bounds ``eps_i`` (float or ``[S]``).
        lr: step size of subgradient ascent; step ``k`` uses ``lr / sqrt(k + 1)``
            (``lr_decay="sqrt"``) or ``lr`` (``"none"``).
        iterations: ascent steps from ``theta = 0``.
        horizon: feature window in steps; ``None`` = the demos' longest
            episode, ``"all"`` = no window (needs ``discount < 1`` with ``absorbing``).
        discount: per-step discount of the feature counts.
        absorbing: bool ``[S]`` states an ended episode keeps occupying
            until the window closes (e.g. ``mdp.terminal``); ``None``: off.
        return_info: also return ``{"dual": [iterations + 1] best-so-far dual values
            (entry 0 is g(0)), "horizon": H, "best_iteration": k}``.

    The defaults (``epsilon=0.1, lr=1, iterations=1000, discount=0.9``) were
    tuned on the racetrack (module docstring).
    The samples must come from the uniform policy: the importance weights
    ``Q(tau) / pi(tau)`` are then all 1 and are left out.
    """
    if lr_decay not in ("sqrt", "none"):
        raise ValueError(f"relent_irl_reward: lr_decay must be 'sqrt' or 'none', got {lr_decay!r}")
    if horizon is None:
        horizon = int(torch.unique(demos.get("episode").reshape(-1), return_counts=True)[1].max())
    elif horizon == "all":
        horizon = math.inf
    di, dw = trajectory_features(demos, horizon=horizon, discount=discount, absorbing=absorbing)
    si, sw = trajectory_features(samples, horizon=horizon, discount=discount, absorbing=absorbing)
    f_demo = _dense(di, dw, num_states).mean(0)
    eps = torch.as_tensor(epsilon, dtype=torch.float64).expand(num_states)
    theta = torch.zeros(num_states, dtype=torch.float64)
    g, sub = _dual_and_subgradient(theta, f_demo, si, sw, eps)
    best, best_theta, best_k, history = g, theta.clone(), 0, [g]
    for k in range(iterations):
        step = lr / math.sqrt(k + 1) if lr_decay == "sqrt" else lr
        theta = theta + step * sub
        g, sub = _dual_and_subgradient(theta, f_demo, si, sw, eps)
        if g > best:
            best, best_theta, best_k = g, theta.clone(), k + 1
        history.append(best)
    if return_info:
        return best_theta, {"dual": torch.tensor(history), "horizon": horizon, "best_iteration": best_k}
    return best_theta


# --------------------------------------------------------------------- policy
def greedy_value_iteration(mdp: TabularMDP, gamma: float = 0.99, *, tie_tol: float = 1e-9,
                           tol: float = 1e-10, max_iter: int = 100_000) -> tuple[torch.Tensor, torch.Tensor, int]:
    """Value iteration that stops once its greedy action sets are provably optimal.

    The same backup as :func:`~torchrl_sail.tabular.value_iteration` (terminal
    states are worth 0), on flat precomputed tensors. After iteration ``k``
    with ``delta = max |V_k - V_{k-1}|``, every ``Q`` is within
    ``err = 2 * delta / (1 - gamma)`` of ``Q*``; iteration stops when, in every
    state, the best action not tied with the maximum (within ``tie_tol``
    times the largest ``|Q|``) trails it by more than ``2 * err``, so the
    greedy sets cannot change any more; or when ``delta < tol`` (times the
    largest ``|reward|``). Returns ``(probs [S, A], Q [S, A], iterations)``:
    ``probs`` is uniform over each state's tied greedy actions.
    """
    S, A, K = mdp.successors.shape
    succ = mdp.successors.long().reshape(S * A, K)
    P = (mdp.probs.to(torch.float64) * (~mdp.terminal)[mdp.successors.long()].to(torch.float64)).reshape(S * A, K)
    R = mdp.expected_reward().to(torch.float64).reshape(S * A)
    rmax = float(mdp.rewards.abs().max()) or 1.0
    V = torch.zeros(S, dtype=torch.float64)
    # one column per successor slot: K fused multiply-adds beat a [S*A, K] reduction
    cols = [(succ[:, j].contiguous(), (gamma * P[:, j]).contiguous()) for j in range(K)]

    def backup(V):
        out = R.clone()
        for s_j, p_j in cols:
            out.addcmul_(p_j, V[s_j])
        return out.view(S, A)

    k = 0
    for k in range(1, max_iter + 1):
        Q = backup(V)
        V_new = Q.amax(-1)
        V_new[mdp.terminal] = 0.0
        delta = float((V_new - V).abs().max())
        V = V_new
        if delta < tol * rmax:
            break
        if k % 10 == 0:
            Q = backup(V)
            best = Q.amax(-1, keepdim=True)
            tie = tie_tol * max(1.0, float(best.abs().max()))
            err = 2.0 * delta / (1.0 - gamma)
            runner_up = torch.where(Q >= best - tie, torch.full_like(Q, -math.inf), Q).amax(-1)
            if bool(((best.squeeze(-1) - runner_up) > 2 * err + tie).all()):
                break
    Q = backup(V)
    best = Q.amax(-1, keepdim=True)
    ties = (Q >= best - tie_tol * max(1.0, float(best.abs().max()))).to(torch.float64)
    return ties / ties.sum(-1, keepdim=True), Q, k


def relent_irl_policy(mdp: TabularMDP, theta: torch.Tensor, gamma: float = 0.99, *,
                      absorbing_steps: float = 0.0, tie_tol: float = 1e-9) -> torch.Tensor:
    """Greedy policy ``probs [S, A]`` of value iteration with reward ``theta[s']`` on entering ``s'``.

    Builds a copy of ``mdp`` whose rewards are replaced and runs
    :func:`greedy_value_iteration` on it. Entering a terminal state ``s'``
    additionally earns ``theta[s']`` for each of ``absorbing_steps`` further
    (discounted) steps spent there (``float("inf")``: forever, in all
    ``theta[s'] / (1 - gamma)``), matching features that count the absorbing
    state. The reward is rescaled to ``max |theta| = 1`` first (the greedy
    policy is unchanged). Actions within ``tie_tol`` of the best ``Q`` share
    the probability uniformly.
    """
    theta = theta.to(torch.float64)
    scale = theta.abs().max()
    r = theta / scale if scale > 0 else theta
    r_enter = r
    if absorbing_steps:
        if math.isinf(absorbing_steps):
            extra = gamma / (1 - gamma)
        else:
            extra = sum(gamma**j for j in range(1, int(absorbing_steps) + 1))
        r_enter = torch.where(mdp.terminal, r * (1 + extra), r)
    model = replace(mdp, rewards=r_enter[mdp.successors.long()].to(torch.float64))
    probs, _, _ = greedy_value_iteration(model, gamma, tie_tol=tie_tol)
    return probs


# --------------------------------------------------------------------- score
def relent_irl_score(
    rt,
    demos: TensorDictBase,
    n_sample_episodes: int,
    *,
    trials: int = 20,
    seed: int = 0,
    supervised_score: float | None = None,
    gamma: float = 0.99,
    pad_absorbing: bool = True,
    absorbing_steps: float | None = None,
    max_steps: int | None = None,
    progress: bool = False,
    sample_fn=None,
    **reward_kwargs,
) -> dict:
    """RelEntIRL's exact expected score on ``rt`` (racetrack-like: ``.mdp``, ``.config.max_steps``).

    Each trial ``j`` draws ``n_sample_episodes`` uniform episodes (seed
    ``seed + j``, step limit ``max_steps``, default ``rt.config.max_steps``),
    learns ``theta`` (:func:`relent_irl_reward`, ``reward_kwargs`` passed on),
    takes the policy (:func:`relent_irl_policy`, discount ``gamma``) and scores
    it exactly within the step limit (:func:`finite_horizon_return`);
    ``finish_rates`` are the exact probabilities of ending the episode in a
    terminal state within the limit.
    ``pad_absorbing`` counts the terminal state for the rest of the feature
    window and pays it accordingly in the policy step.
    ``sample_fn(j)``, when given, returns trial ``j``'s samples instead (a flat
    step TensorDict as :func:`sample_uniform_episodes` returns; e.g. the very
    episodes off-policy SAIL learns from, for a paired comparison).

    The paper bounds RelEntIRL's score below by the supervised baseline's:
    ``bounded_mean`` is the mean over trials of ``max(score, supervised)``,
    ``bounded_of_mean`` is ``max(mean, supervised)``. ``supervised_score``
    defaults to the exact score of :func:`tabular_supervised_policy` on ``demos``.
    """
    from .supervised import tabular_supervised_policy

    mdp = rt.mdp
    limit = int(rt.config.max_steps if max_steps is None else max_steps)
    if supervised_score is None:
        sup, _ = tabular_supervised_policy(demos, mdp.num_states, mdp.num_actions)
        supervised_score = finite_horizon_return(mdp, sup, limit)
    absorbing = mdp.terminal if pad_absorbing else None
    # P(the episode ends in a terminal state within the limit), by the same exact recursion
    reach = replace(mdp, rewards=mdp.terminal[mdp.successors.long()].to(mdp.rewards.dtype))
    scores, finish, seconds = [], [], []
    trial_iter = range(trials)
    if progress:
        from tqdm.auto import tqdm

        trial_iter = tqdm(trial_iter, desc=f"RelEntIRL, {n_sample_episodes} sample episodes", dynamic_ncols=True)
    for j in trial_iter:
        t0 = time.perf_counter()
        if sample_fn is None:
            samples = sample_uniform_episodes(mdp, n_sample_episodes, limit, seed=seed + j)
        else:
            samples = sample_fn(j)
        theta, info = relent_irl_reward(demos, samples, mdp.num_states, absorbing=absorbing, return_info=True,
                                        **reward_kwargs)
        steps = absorbing_steps
        if steps is None:
            steps = math.inf if pad_absorbing else 0.0
        probs = relent_irl_policy(mdp, theta, gamma, absorbing_steps=steps)
        scores.append(finite_horizon_return(mdp, probs, limit))
        finish.append(finite_horizon_return(reach, probs, limit))
        seconds.append(time.perf_counter() - t0)
    s = torch.tensor(scores, dtype=torch.float64)
    bounded = s.clamp_min(supervised_score)
    return {
        "n_sample_episodes": int(n_sample_episodes),
        "trials": int(trials),
        "mean": float(s.mean()),
        "std": float(s.std(unbiased=False)),
        "min": float(s.min()),
        "max": float(s.max()),
        "scores": scores,
        "finish_rates": finish,
        "supervised_score": float(supervised_score),
        "bounded_mean": float(bounded.mean()),
        "bounded_of_mean": max(float(s.mean()), float(supervised_score)),
        "seconds_per_trial": sum(seconds) / len(seconds),
        "max_steps": limit,
    }
