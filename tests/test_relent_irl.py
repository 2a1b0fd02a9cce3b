"""Relative Entropy IRL baseline (torchrl_sail.baselines.relent_irl)."""
from __future__ import annotations

import math
from types import SimpleNamespace

import pytest
import torch
from tensordict import TensorDict

from torchrl_sail.baselines.relent_irl import (
    greedy_value_iteration,
    relent_irl_dual,
    relent_irl_policy,
    relent_irl_reward,
    relent_irl_score,
    sample_uniform_episodes,
    trajectory_features,
)
from torchrl_sail.tabular import TabularMDP, value_iteration

# 3 x 3 deterministic grid, start (0, 0) top-left, entering (2, 2) ends the episode.
N = 3
MOVES = [(1, 0), (-1, 0), (0, 1), (0, -1)]  # (dc, dr): right, left, down, up
GOAL = N * N - 1
TERM = N * N  # absorbing terminal state


def grid_mdp() -> TabularMDP:
    S, A = N * N + 1, 4
    P = torch.zeros(S, A, S, dtype=torch.float64)
    for r in range(N):
        for c in range(N):
            s = r * N + c
            if s == GOAL:
                continue
            for a, (dc, dr) in enumerate(MOVES):
                nr, nc = min(max(r + dr, 0), N - 1), min(max(c + dc, 0), N - 1)
                ns = nr * N + nc
                P[s, a, TERM if ns == GOAL else ns] = 1.0
    P[TERM, :, TERM] = 1.0
    P[GOAL, :, TERM] = 1.0  # never entered (its entry leads to TERM), kept stochastic
    initial = torch.zeros(S, dtype=torch.float64)
    initial[0] = 1.0
    terminal = torch.zeros(S, dtype=torch.bool)
    terminal[TERM] = True
    return TabularMDP.from_dense(P, initial, terminal=terminal)


#: the demonstrated route: right, right, down, down (along the top row, then the right column)
DEMO_ACTIONS = [0, 0, 2, 2]
DEMO_STATES = [0, 1, 2, 5]  # states acted in
DEMO_NEXT = [1, 2, 5, TERM]


def grid_demos(episodes: int = 5) -> TensorDict:
    n = len(DEMO_ACTIONS)
    done = torch.zeros(episodes * n, 1, dtype=torch.bool)
    done[n - 1 :: n] = True
    return TensorDict({
        "observation": torch.tensor(DEMO_STATES * episodes),
        "action": torch.tensor(DEMO_ACTIONS * episodes),
        "episode": torch.arange(episodes).repeat_interleave(n),
        "next": TensorDict({"observation": torch.tensor(DEMO_NEXT * episodes), "done": done}, [episodes * n]),
    }, [episodes * n])


@pytest.fixture(scope="module")
def grid():
    mdp = grid_mdp()
    return mdp, grid_demos(), sample_uniform_episodes(mdp, 4000, 30, seed=0)


# ------------------------------------------------------------------ sampler
def test_sampler_episodes_follow_the_model(grid):
    mdp, _, td = grid
    obs, act, nxt = td["observation"], td["action"], td["next", "observation"]
    ep, step, done = td["episode"], td["step"], td["next", "done"].squeeze(-1)
    # every transition is one the model allows
    P = mdp.dense_transition()
    assert (P[obs, act, nxt] > 0).all()
    # episodes are contiguous and in time order, starting in the initial state
    first = torch.ones_like(done)
    first[1:] = ep[1:] != ep[:-1]
    assert (obs[first] == 0).all() and (step[first] == 0).all()
    assert (step[~first] == step[torch.nonzero(~first).squeeze(-1) - 1] + 1).all()
    assert torch.equal(obs[~first], nxt[torch.nonzero(~first).squeeze(-1) - 1])
    # done exactly at each episode's last step: terminated or cut at 30 steps
    last = torch.cat([first[1:], torch.tensor([True])])
    assert torch.equal(done, last)
    term, trunc = td["next", "terminated"].squeeze(-1), td["next", "truncated"].squeeze(-1)
    assert torch.equal(term, mdp.terminal[nxt]) and not (term & trunc).any()
    assert (step[trunc] == 29).all()
    assert ep.unique().numel() == 4000
    # the actions are uniform
    freq = torch.bincount(act, minlength=4).double() / act.numel()
    assert (freq - 0.25).abs().max() < 0.01


def test_sampler_is_deterministic_under_a_seed(grid):
    mdp, _, td = grid
    again = sample_uniform_episodes(mdp, 4000, 30, seed=0)
    assert (td == again).all()
    other = sample_uniform_episodes(mdp, 4000, 30, seed=1)
    assert other.numel() != td.numel() or not torch.equal(other["action"], td["action"])


# ----------------------------------------------------------------- features
def test_features_window_and_absorbing_padding():
    td = TensorDict({
        "episode": torch.tensor([7, 7, 3, 3, 3]),
        "next": {"observation": torch.tensor([1, 4, 2, 2, 0])},
    }, [5])
    absorbing = torch.tensor([False, False, False, False, True])
    idx, w = trajectory_features(td, horizon=4, absorbing=absorbing)
    f = torch.zeros(2, 5, dtype=torch.float64).scatter_add_(1, idx, w)
    # ordered by episode id: 3 first; episode 7 ends in the absorbing state 4 after 2 steps
    assert torch.equal(f, torch.tensor([[1.0, 0, 2, 0, 0], [0, 1, 0, 0, 3]], dtype=torch.float64))
    idx, w = trajectory_features(td, horizon=2, discount=0.5)
    f = torch.zeros(2, 5, dtype=torch.float64).scatter_add_(1, idx, w)
    assert torch.equal(f, torch.tensor([[0, 0, 1.5, 0, 0], [0, 1, 0, 0, 0.5]], dtype=torch.float64))
    # infinite window, discounted: the absorbing state keeps 0.5^2 / (1 - 0.5)
    idx, w = trajectory_features(td, discount=0.5, absorbing=absorbing)
    f = torch.zeros(2, 5, dtype=torch.float64).scatter_add_(1, idx, w)
    assert f[1, 4].item() == pytest.approx(0.5 + 0.5)
    assert f.sum(-1)[1].item() == pytest.approx(2.0)


# --------------------------------------------------------------------- dual
def test_subgradient_matches_finite_differences(grid):
    mdp, demos, samples = grid
    S = mdp.num_states
    di, dw = trajectory_features(demos, horizon=4, absorbing=mdp.terminal)
    si, sw = trajectory_features(samples, horizon=4, absorbing=mdp.terminal)
    f_demo = torch.zeros(5, S, dtype=torch.float64).scatter_add_(1, di, dw).mean(0)
    gen = torch.Generator().manual_seed(0)
    theta = torch.randn(S, dtype=torch.float64, generator=gen)
    assert (theta.abs() > 1e-3).all()
    eps = torch.rand(S, dtype=torch.float64, generator=gen) * 0.1
    g, sub = relent_irl_dual(theta, f_demo, si, sw, eps)
    h = 1e-6
    fd = torch.tensor([
        (relent_irl_dual(theta + h * e, f_demo, si, sw, eps)[0] - relent_irl_dual(theta - h * e, f_demo, si, sw, eps)[0])
        / (2 * h)
        for e in torch.eye(S, dtype=torch.float64)
    ], dtype=torch.float64)
    torch.testing.assert_close(sub, fd, atol=1e-6, rtol=1e-5)
    # the dual itself, written out densely
    F = torch.zeros(si.shape[0], S, dtype=torch.float64).scatter_add_(1, si, sw)
    ref = theta @ f_demo - (torch.logsumexp(F @ theta, 0) - math.log(F.shape[0])) - (eps * theta.abs()).sum()
    assert g == pytest.approx(float(ref), abs=1e-10)


def test_subgradient_at_zero_is_soft_thresholded(grid):
    mdp, demos, samples = grid
    S = mdp.num_states
    di, dw = trajectory_features(demos, horizon=4)
    si, sw = trajectory_features(samples, horizon=4)
    f_demo = torch.zeros(5, S, dtype=torch.float64).scatter_add_(1, di, dw).mean(0)
    F = torch.zeros(si.shape[0], S, dtype=torch.float64).scatter_add_(1, si, sw)
    r = f_demo - F.mean(0)
    eps = 0.3
    _, sub = relent_irl_dual(torch.zeros(S, dtype=torch.float64), f_demo, si, sw, eps)
    torch.testing.assert_close(sub, torch.sign(r) * (r.abs() - eps).clamp_min(0))
    assert (sub == 0).any() and (sub != 0).any()


def test_ascent_increases_the_dual(grid):
    mdp, demos, samples = grid
    S = mdp.num_states
    theta, info = relent_irl_reward(demos, samples, S, epsilon=0.01, lr=1.0, iterations=200, discount=0.9,
                                    absorbing=mdp.terminal, return_info=True)
    dual = info["dual"]
    assert dual[0] == 0.0 and dual.shape == (201,)
    assert (dual[1:] >= dual[:-1]).all()  # best-so-far record
    assert dual[-1] > 1.0
    # the returned theta attains the recorded best value
    di, dw = trajectory_features(demos, horizon=4, discount=0.9, absorbing=mdp.terminal)
    si, sw = trajectory_features(samples, horizon=4, discount=0.9, absorbing=mdp.terminal)
    f_demo = torch.zeros(5, S, dtype=torch.float64).scatter_add_(1, di, dw).mean(0)
    assert relent_irl_dual(theta, f_demo, si, sw, 0.01)[0] == pytest.approx(float(dual[-1]))
    # and more steps do not do worse
    _, info2 = relent_irl_reward(demos, samples, S, epsilon=0.01, lr=1.0, iterations=400, discount=0.9,
                                 absorbing=mdp.terminal, return_info=True)
    assert info2["dual"][-1] >= dual[-1]


# ---------------------------------------------------------- reward & policy
@pytest.mark.parametrize("kw", [dict(epsilon=0.01, iterations=300, discount=1.0), {}], ids=["plain", "defaults"])
def test_reward_is_highest_on_demonstrated_states_and_policy_reproduces_the_demo(grid, kw):
    mdp, demos, samples = grid
    S = mdp.num_states
    theta = relent_irl_reward(demos, samples, S, absorbing=mdp.terminal, **kw)
    demo_states = torch.tensor(DEMO_NEXT[:-1])  # entered along the demo (TERM aside)
    others = torch.tensor([s for s in range(N * N) if s not in DEMO_NEXT + [0, GOAL]])  # GOAL is never entered
    # state 1 is entered as often by the uniform samples: RelEntIRL leaves it near 0
    assert theta[demo_states].min() > theta[others].max()
    assert theta[demo_states].sum() > 1.0 and theta[TERM] > theta[demo_states].max()
    probs = relent_irl_policy(mdp, theta, 0.99, absorbing_steps=math.inf)
    assert torch.allclose(probs.sum(-1), torch.ones(S, dtype=torch.float64))
    for s, a in zip(DEMO_STATES, DEMO_ACTIONS):
        assert probs[s, a] == 1.0, (s, probs[s])


def test_without_the_absorbing_reward_the_policy_parks(grid):
    """Paying theta[TERM] once instead of forever: a positive state beats ending the episode."""
    mdp, demos, samples = grid
    theta = relent_irl_reward(demos, samples, mdp.num_states, epsilon=0.01, iterations=300, discount=1.0)
    assert theta[5] > 0
    probs = relent_irl_policy(mdp, theta, 0.99, absorbing_steps=0.0)
    assert probs[5, 2] == 0.0  # does not step into the goal
    assert probs[5, 0] == 1.0  # "right" is clipped at the border: stays on state 5


def test_greedy_value_iteration_matches_value_iteration(grid):
    mdp, _, _ = grid
    gen = torch.Generator().manual_seed(3)
    from dataclasses import replace

    model = replace(mdp, rewards=torch.randn(mdp.rewards.shape, dtype=torch.float64, generator=gen))
    probs, Q, _ = greedy_value_iteration(model, 0.9)
    _, Q_ref = value_iteration(model, 0.9)
    best = Q_ref.argmax(-1)
    assert (probs[torch.arange(mdp.num_states), best] > 0).all()
    # non-tied states are decided as by exact value iteration
    gap = Q_ref.sort(-1).values
    decided = (gap[:, -1] - gap[:, -2]) > 1e-6
    assert torch.equal(probs[decided].argmax(-1), best[decided])
    assert (Q - Q_ref).abs().max() < 1e-3


def test_policy_ties_are_uniform():
    # two actions with the same successor: the policy splits between them
    P = torch.zeros(3, 2, 3, dtype=torch.float64)
    P[0, :, 1] = 1.0
    P[1, :, 2] = 1.0
    P[2, :, 2] = 1.0
    mdp = TabularMDP.from_dense(P, torch.tensor([1.0, 0, 0], dtype=torch.float64),
                                terminal=torch.tensor([False, False, True]))
    probs = relent_irl_policy(mdp, torch.tensor([0.0, 1.0, 2.0], dtype=torch.float64))
    torch.testing.assert_close(probs[:2], torch.full((2, 2), 0.5, dtype=torch.float64))


def test_reward_is_deterministic_under_a_seed(grid):
    mdp, demos, _ = grid
    kw = dict(epsilon=0.01, iterations=50, absorbing=mdp.terminal)
    a = relent_irl_reward(demos, sample_uniform_episodes(mdp, 500, 30, seed=5), mdp.num_states, **kw)
    b = relent_irl_reward(demos, sample_uniform_episodes(mdp, 500, 30, seed=5), mdp.num_states, **kw)
    c = relent_irl_reward(demos, sample_uniform_episodes(mdp, 500, 30, seed=6), mdp.num_states, **kw)
    assert torch.equal(a, b) and not torch.equal(a, c)


# -------------------------------------------------------------------- score
def test_score_on_the_grid_is_optimal_and_bounded():
    mdp = grid_mdp()
    # score: +1 for the lap (entering TERM), so the exact expected score of the demo route is 1
    rewards = torch.zeros_like(mdp.rewards)
    rewards[mdp.successors == TERM] = 1.0
    rewards[TERM] = 0.0
    from dataclasses import replace

    scored = replace(mdp, rewards=rewards)
    rt = SimpleNamespace(mdp=scored, config=SimpleNamespace(max_steps=30))
    out = relent_irl_score(rt, grid_demos(), 2000, trials=2, seed=0, epsilon=0.01, iterations=200)
    assert out["trials"] == 2 and len(out["scores"]) == 2
    assert out["mean"] == pytest.approx(1.0)
    # the supervised baseline acts at random off the demo route but only the route is ever
    # visited from the start: it also scores 1
    assert out["supervised_score"] == pytest.approx(1.0)
    assert out["bounded_mean"] >= out["supervised_score"] - 1e-12
    low = relent_irl_score(rt, grid_demos(), 2000, trials=1, seed=0, supervised_score=2.0, iterations=20)
    assert low["bounded_mean"] == 2.0 and low["bounded_of_mean"] == 2.0


def test_score_on_the_racetrack_smoke():
    from torchrl_sail.envs import make_racetrack, optimal_policy
    from torchrl_sail.domains.racetrack import oracle_demonstrations

    rt = make_racetrack()
    actions, _ = optimal_policy(rt)
    demos = oracle_demonstrations(rt, actions, 10, seed=0)
    out = relent_irl_score(rt, demos, 20, trials=2, seed=0, iterations=50)
    assert out["max_steps"] == 500 and len(out["scores"]) == 2
    assert all(-60.0 < s <= 5.0 for s in out["scores"])
    assert out["bounded_mean"] >= out["supervised_score"]
    assert out["bounded_mean"] >= out["mean"]
