"""Exact tabular references, the MDP model and its TorchRL environment."""
from __future__ import annotations

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from torchrl_sail.tabular import (
    ChainError,
    MDPValidationError,
    TabularEnv,
    TabularMDP,
    grad_log_stationary,
    policy_chain,
    random_mdp,
    stationary_distribution,
    td_fixed_point,
    value_iteration,
)

SEEDS = [(6, 3, 1), (8, 2, 2), (5, 4, 3)]


def own_stationary(P: torch.Tensor) -> torch.Tensor:
    """Independent reference: replace one balance equation by sum(d) = 1."""
    S = P.shape[0]
    M = torch.eye(S, dtype=P.dtype) - P.T
    M[-1] = 1.0
    b = torch.zeros(S, dtype=P.dtype)
    b[-1] = 1.0
    return torch.linalg.solve(M, b)


def dense_policy_chain(mdp, logits):
    pi = torch.softmax(logits.double(), -1)
    return torch.einsum("sa,sat->st", pi, dense64(mdp))


def dense64(mdp):
    """The model's [S, A, S] transitions in float64, rows renormalised (float32 storage)."""
    P = mdp.dense_transition(torch.float64)
    return P / P.sum(-1, keepdim=True)


# ------------------------------------------------------------ stationary d
@pytest.mark.parametrize("S,A,seed", SEEDS)
def test_stationary_distribution_balances(S, A, seed):
    mdp, logits = random_mdp(S, A, seed=seed)
    d = stationary_distribution(mdp, logits)
    assert d.dtype == torch.float64 and d.shape == (S,)
    P = dense_policy_chain(mdp, logits)
    torch.testing.assert_close(policy_chain(mdp, logits), P, atol=1e-12, rtol=0)
    torch.testing.assert_close(d @ P, d, atol=1e-10, rtol=0)
    torch.testing.assert_close(d.sum(), torch.tensor(1.0, dtype=torch.float64))
    torch.testing.assert_close(d, own_stationary(P), atol=1e-10, rtol=0)


@pytest.mark.parametrize("S,A,seed", SEEDS)
def test_grad_log_stationary_matches_autograd_jacobian(S, A, seed):
    mdp, logits = random_mdp(S, A, seed=seed)
    logits = logits.double()
    G = grad_log_stationary(mdp, logits)
    assert G.shape == (S, S * A) and G.dtype == torch.float64
    # Jacobian of the package's own d (differentiable solve) ...
    J = torch.autograd.functional.jacobian(lambda l: stationary_distribution(mdp, l).log(), logits)
    torch.testing.assert_close(G, J.reshape(S, S * A), atol=1e-6, rtol=1e-6)
    # ... and of an independent solve of the same chain
    P_sa = dense64(mdp)
    J2 = torch.autograd.functional.jacobian(
        lambda l: own_stationary(torch.einsum("sa,sat->st", torch.softmax(l, -1), P_sa)).log(), logits
    )
    torch.testing.assert_close(G, J2.reshape(S, S * A), atol=1e-6, rtol=1e-6)
    assert G.abs().max() > 1e-2


@pytest.mark.parametrize("S,A,seed", SEEDS)
def test_grad_log_stationary_is_centred(S, A, seed):
    mdp, logits = random_mdp(S, A, seed=seed)
    d = stationary_distribution(mdp, logits)
    G = grad_log_stationary(mdp, logits)
    # sum_s d(s) grad log d(s) = grad sum_s d(s) = 0
    torch.testing.assert_close(d @ G, torch.zeros(S * A, dtype=torch.float64), atol=1e-10, rtol=0)


@pytest.mark.parametrize("S,A,seed", SEEDS)
def test_td_fixed_point_tends_to_grad_log_stationary(S, A, seed):
    mdp, logits = random_mdp(S, A, seed=seed)
    G = grad_log_stationary(mdp, logits)
    d = stationary_distribution(mdp, logits)
    dists = []
    for gamma in (0.0, 0.5, 0.9, 0.99, 0.999):
        T = td_fixed_point(mdp, logits, gamma)
        assert T.shape == G.shape
        # centred automatically under d^pi
        torch.testing.assert_close(d @ T, torch.zeros(S * A, dtype=torch.float64), atol=1e-10, rtol=0)
        dists.append(float((T - G).norm() / G.norm()))
    assert all(a > b for a, b in zip(dists, dists[1:])), dists
    assert dists[0] > 0.05  # the discounted fixed point really differs ...
    assert dists[3] < 0.01  # ... and is close at gamma = 0.99
    assert dists[4] < 0.001


def test_td_fixed_point_rejects_gamma_one():
    mdp, logits = random_mdp(4, 2, seed=0)
    with pytest.raises(ValueError, match="gamma"):
        td_fixed_point(mdp, logits, 1.0)


# ------------------------------------------------------------ bad chains
def two_closed_classes():
    P = torch.zeros(4, 2, 4)
    P[0, :, 1] = P[1, :, 0] = 1.0  # {0, 1} closed
    P[2, :, 3] = P[3, :, 2] = 1.0  # {2, 3} closed
    return TabularMDP.from_dense(P, torch.full((4,), 0.25)), torch.zeros(4, 2)


def test_two_closed_classes_raise_chain_error():
    mdp, logits = two_closed_classes()
    with pytest.raises(ChainError, match="closed classes"):
        stationary_distribution(mdp, logits)
    with pytest.raises(ChainError):
        grad_log_stationary(mdp, logits)
    with pytest.raises(ChainError):
        td_fixed_point(mdp, logits, 0.9)


def test_transient_state_raises_in_grad_log_stationary():
    # state 2 is left for good and never entered again: d(2) = 0
    P = torch.zeros(3, 2, 3)
    P[0, 0, 1] = P[0, 1, 0] = 1.0
    P[1, 0, 0] = P[1, 1, 1] = 1.0
    P[2, :, 0] = 1.0
    mdp = TabularMDP.from_dense(P, torch.tensor([0.0, 0.0, 1.0]))
    logits = torch.zeros(3, 2)
    d = stationary_distribution(mdp, logits)  # unique, with a zero entry
    assert d[2] < 1e-12 and d[:2].min() > 0.1
    with pytest.raises(ChainError, match="zero stationary probability"):
        stationary_distribution(mdp, logits, require_positive=True)
    with pytest.raises(ChainError, match="zero stationary probability"):
        grad_log_stationary(mdp, logits)


def test_restart_chain_of_episodic_mdp():
    # 0 -> 1 -> terminal 2; restarts at 0: d = (1/2, 1/2, 0)
    P = torch.zeros(3, 1, 3)
    P[0, 0, 1] = P[1, 0, 2] = P[2, 0, 2] = 1.0
    mdp = TabularMDP.from_dense(P, torch.tensor([1.0, 0.0, 0.0]), terminal=torch.tensor([False, False, True]))
    d = stationary_distribution(mdp, torch.zeros(3, 1))
    torch.testing.assert_close(d, torch.tensor([0.5, 0.5, 0.0], dtype=torch.float64), atol=1e-10, rtol=0)


# ------------------------------------------------------------ value iteration
def test_value_iteration_hand_mdp():
    # state 0: a0 stays (+1), a1 moves to 1 (0); state 1: a0 stays (+2), a1 moves to 0 (0)
    P = torch.zeros(2, 2, 2)
    P[0, 0, 0] = P[0, 1, 1] = P[1, 0, 1] = P[1, 1, 0] = 1.0
    R = torch.tensor([[1.0, 0.0], [2.0, 0.0]])
    mdp = TabularMDP.from_dense(P, torch.tensor([1.0, 0.0]), reward=R)
    V, Q = value_iteration(mdp, gamma=0.9)
    # V1 = 2 / 0.1 = 20; V0 = max(1 + 0.9 V0, 0.9 * 20) = 18
    torch.testing.assert_close(V, torch.tensor([18.0, 20.0], dtype=torch.float64), atol=1e-6, rtol=0)
    torch.testing.assert_close(
        Q, torch.tensor([[17.2, 18.0], [20.0, 16.2]], dtype=torch.float64), atol=1e-6, rtol=0
    )


def test_value_iteration_stochastic_with_terminal():
    # state 0: a0 -> terminal 2 with +5 (prob 0.5) or stays with 0 (0.5); a1 stays with +1.
    P = torch.zeros(3, 2, 3)
    P[0, 0, 2] = P[0, 0, 0] = 0.5
    P[0, 1, 0] = 1.0
    P[1, :, 0] = 1.0
    P[2, :, 2] = 1.0
    R = torch.zeros(3, 2, 3)
    R[0, 0, 2] = 5.0
    R[0, 1, 0] = 1.0
    mdp = TabularMDP.from_dense(P, torch.tensor([1.0, 0.0, 0.0]), reward=R, terminal=torch.tensor([0, 0, 1]).bool())
    gamma = 0.5
    V, Q = value_iteration(mdp, gamma=gamma)
    # a0: V = 2.5 + 0.25 V -> V = 10/3; a1: V = 1 + 0.5 V -> 2.  V0 = 10/3, V1 = 0.5 * V0, V2 = 0
    v0 = 10.0 / 3.0
    torch.testing.assert_close(V, torch.tensor([v0, 0.5 * v0, 0.0], dtype=torch.float64), atol=1e-10, rtol=0)
    torch.testing.assert_close(Q[0], torch.tensor([v0, 1 + 0.5 * v0], dtype=torch.float64), atol=1e-10, rtol=0)


# ------------------------------------------------------------ validation
def good_dense(S=3, A=2):
    return torch.softmax(torch.randn(S, A, S), -1), torch.full((S,), 1.0 / S)


def test_from_dense_round_trip_and_sparse_form():
    P, init = good_dense()
    mdp = TabularMDP.from_dense(P, init)
    torch.testing.assert_close(mdp.dense_transition(), P)
    # successor-list form with K = 2 and a duplicated successor
    succ = torch.tensor([[[1, 1], [0, 2]], [[2, 0], [1, 1]], [[0, 0], [2, 1]]])
    probs = torch.tensor([[[0.5, 0.5], [0.3, 0.7]], [[1.0, 0.0], [0.2, 0.8]], [[0.4, 0.6], [0.9, 0.1]]])
    sparse = TabularMDP(succ, probs, torch.zeros(3, 2, 2), init, torch.zeros(3, dtype=torch.bool))
    dense = sparse.dense_transition()
    assert dense[0, 0, 1] == 1.0 and dense[1, 1, 1] == 1.0 and dense[2, 0, 0] == 1.0
    torch.testing.assert_close(dense.sum(-1), torch.ones(3, 2))


@pytest.mark.parametrize(
    "make,match",
    [
        (lambda P, i: (P * 1.1, i), r"rows must sum to 1: row \[s=0, a=0\]"),
        (lambda P, i: (P[:, :, :2], i), r"'transition' must have shape \[S, A, S\]"),
        (lambda P, i: (P[0], i), r"'transition' must have shape \[S, A, S\]"),
        (lambda P, i: (P.index_put((torch.tensor(1), torch.tensor(0), torch.tensor(2)), torch.tensor(float("nan"))), i), "NaN"),
        (lambda P, i: (P, torch.full((4,), 0.25)), r"'initial' must have shape \[S\] = \[3\]"),
        (lambda P, i: (P, torch.tensor([0.5, 0.5, 0.5])), "'initial' must sum to 1"),
        (lambda P, i: (P, torch.tensor([float("nan"), 0.5, 0.5])), "'initial' must be finite"),
        (lambda P, i: ((P > 0.3).long(), i), "float"),
    ],
    ids=["rows", "shape_last", "shape_ndim", "nan", "initial_shape", "initial_sum", "initial_nan", "int"],
)
def test_mdp_validation_errors_name_the_problem(make, match):
    P, init = good_dense()
    P, init = make(P, init)
    with pytest.raises(MDPValidationError, match=match):
        TabularMDP.from_dense(P, init)


def test_mdp_validation_more_errors():
    P, init = good_dense()
    neg = P.clone()
    neg[0, 0, 0] -= 0.5
    neg[0, 0, 1] += 0.5
    with pytest.raises(MDPValidationError, match="negative"):
        TabularMDP.from_dense(neg, init)
    with pytest.raises(MDPValidationError, match="'reward' must have shape"):
        TabularMDP.from_dense(P, init, reward=torch.zeros(3, 3))
    with pytest.raises(MDPValidationError, match="terminal state"):
        TabularMDP.from_dense(P, init, terminal=torch.tensor([True, False, False]))
    with pytest.raises(MDPValidationError, match="'terminal' must have shape"):
        TabularMDP.from_dense(P, init, terminal=torch.tensor([False, True]))
    succ = torch.arange(3).expand(3, 2, 3).clone()
    succ[0, 0, 0] = 7
    with pytest.raises(MDPValidationError, match=r"'successors' must index states in \[0, 3\)"):
        TabularMDP(succ, P, torch.zeros_like(P), init, torch.zeros(3, dtype=torch.bool))
    with pytest.raises(MDPValidationError, match="'rewards' must have the shape"):
        TabularMDP(torch.arange(3).expand(3, 2, 3), P, torch.zeros(3, 2), init, torch.zeros(3, dtype=torch.bool))


# ------------------------------------------------------------ environment
def fixed_action_policy(num_actions, seed):
    """A policy with its own generator, so a rollout depends only on the seeds."""
    gen = torch.Generator().manual_seed(seed)

    def policy(td):
        td.set("action", torch.randint(0, num_actions, td.batch_size, generator=gen))
        return td

    return policy


def test_tabular_env_check_specs():
    mdp, _ = random_mdp(5, 3, seed=0)
    env = TabularEnv(mdp, num_envs=4, seed=0)
    check_env_specs(env)
    r = env.rollout(6, fixed_action_policy(3, 0))
    assert r.batch_size == (4, 6)
    assert r["observation"].dtype == torch.int64
    assert r["next", "reward"].shape == (4, 6, 1)
    # the next state of step t is the state of step t + 1
    assert (r["next", "observation"][:, :-1] == r["observation"][:, 1:]).all()


def test_tabular_env_reproducible_under_set_seed():
    mdp, _ = random_mdp(6, 3, seed=0)
    env = TabularEnv(mdp, num_envs=8)
    outs = []
    for seed in (3, 3, 4):
        env.set_seed(seed)
        outs.append(env.rollout(30, fixed_action_policy(3, 0))["next", "observation"])
    assert torch.equal(outs[0], outs[1])
    assert not torch.equal(outs[0], outs[2])
    other = TabularEnv(mdp, num_envs=8, seed=3)
    assert torch.equal(other.rollout(30, fixed_action_policy(3, 0))["next", "observation"], outs[0])


def chi_square(counts: torch.Tensor, probs: torch.Tensor) -> tuple[float, int]:
    """Pearson statistic over rows of ``counts`` against ``probs`` and its degrees of freedom."""
    n = counts.sum(-1, keepdim=True)
    expected = n * probs
    keep = expected > 0
    stat = ((counts - expected) ** 2 / torch.where(keep, expected, torch.ones_like(expected)))[keep].sum()
    # observed mass where the model has none is a hard failure
    assert counts[~keep].sum() == 0
    dof = int(keep.sum()) - counts.shape[0]
    return float(stat), dof


def test_tabular_env_transition_frequencies_match_model():
    S, A = 5, 2
    mdp, _ = random_mdp(S, A, seed=7)
    env = TabularEnv(mdp, num_envs=64, seed=1)
    r = env.rollout(400, fixed_action_policy(A, 1))
    s = r["observation"].reshape(-1)
    a = r["action"].reshape(-1)
    sn = r["next", "observation"].reshape(-1)
    counts = torch.zeros(S * A, S, dtype=torch.float64)
    counts.index_put_((s * A + a, sn), torch.ones_like(s, dtype=torch.float64), accumulate=True)
    assert counts.sum(-1).min() > 500
    P = dense64(mdp).reshape(S * A, S)
    stat, dof = chi_square(counts, P)
    # chi2(dof) has mean dof and sd sqrt(2 dof): 5 sd is a generous, still tight, bound
    assert stat < dof + 5 * (2 * dof) ** 0.5, (stat, dof)
    # a wrong model is rejected by the same statistic
    wrong_stat, _ = chi_square(counts, torch.roll(P, 1, dims=0))
    assert wrong_stat > dof + 5 * (2 * dof) ** 0.5


def test_tabular_env_initial_distribution_and_terminal():
    # 0 -> {1, 2}; 1 -> terminal 3; 2 -> 0; restart from initial (0.7 on 0, 0.3 on 2)
    P = torch.zeros(4, 1, 4)
    P[0, 0, 1] = P[0, 0, 2] = 0.5
    P[1, 0, 3] = 1.0
    P[2, 0, 0] = 1.0
    P[3, 0, 3] = 1.0
    init = torch.tensor([0.7, 0.0, 0.3, 0.0])
    terminal = torch.tensor([False, False, False, True])
    mdp = TabularMDP.from_dense(P, init, reward=torch.tensor([[0.0], [1.0], [0.0], [0.0]]), terminal=terminal)
    env = TabularEnv(mdp, num_envs=2000, seed=0)
    td = env.reset()
    counts = torch.bincount(td["observation"], minlength=4).double()
    stat, dof = chi_square(counts[None], init.double()[None])
    assert stat < dof + 5 * (2 * dof) ** 0.5
    r = env.rollout(10, fixed_action_policy(1, 0), break_when_any_done=False)
    nxt = r["next", "observation"]
    term = r["next", "terminated"].squeeze(-1)
    assert torch.equal(term, nxt == 3)
    assert torch.equal(r["next", "done"].squeeze(-1), term)
    assert term.any()
    # reward +1 exactly on the transitions out of state 1
    torch.testing.assert_close(r["next", "reward"].squeeze(-1), (r["observation"] == 1).float())
    # after a termination the env restarts from the initial distribution
    after = r["observation"][:, 1:][term[:, :-1]]
    assert after.numel() > 100 and set(after.unique().tolist()) <= {0, 2}


def test_finite_horizon_return_matches_dense_dynamic_programming():
    """The sparse policy-chain DP against the textbook dense recursion over (s, a, s')."""
    from torchrl_sail.tabular import TabularMDP, finite_horizon_return

    g = torch.Generator().manual_seed(4)
    S, A = 7, 3
    P = torch.softmax(2 * torch.randn(S, A, S, generator=g, dtype=torch.float64), -1)
    terminal = torch.tensor([False] * 5 + [True, True])
    initial = torch.tensor([0.4, 0.3, 0.3, 0.0, 0.0, 0.0, 0.0], dtype=torch.float64)
    reward = torch.randn(S, A, generator=g, dtype=torch.float64)
    mdp = TabularMDP.from_dense(P, initial, reward=reward, terminal=terminal)
    pi = torch.softmax(torch.randn(S, A, generator=g, dtype=torch.float64), -1)
    for horizon in (1, 4, 30):
        V = torch.zeros(S, dtype=torch.float64)
        for _ in range(horizon):
            Q = mdp.expected_reward().double() + torch.einsum("sat,t->sa", P, V * ~terminal)
            V = torch.where(terminal, 0.0, (pi * Q).sum(-1))
        assert finite_horizon_return(mdp, pi, horizon) == pytest.approx(float(initial @ V), rel=1e-12, abs=1e-12)
