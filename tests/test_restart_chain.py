"""RestartChain (one LU, racetrack scale) against the whole exact Jacobian and finite differences;
StateTermDiagnostics against known answers."""
from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from torchrl_sail.modules import make_tabular_actor, make_tabular_grad_net
from torchrl_sail.tabular import ChainError, RestartChain, TabularMDP, grad_log_stationary, random_mdp
from torchrl_sail.tabular.diagnostics import StateTermDiagnostics
from torchrl_sail.updaters import StateDistMean


def episodic_mdp(S: int, A: int, seed: int) -> tuple[TabularMDP, torch.Tensor]:
    """A random MDP whose last state is terminal (restarts), starting on the first half of the states."""
    gen = torch.Generator().manual_seed(seed)
    P = torch._standard_gamma(torch.ones(S, A, S, dtype=torch.float64), generator=gen)
    P = P / P.sum(-1, keepdim=True)
    initial = torch.zeros(S, dtype=torch.float64)
    initial[: S // 2] = 1.0 / (S // 2)
    terminal = torch.zeros(S, dtype=torch.bool)
    terminal[-1] = True
    return TabularMDP.from_dense(P.float(), initial.float(), terminal=terminal), torch.randn(S, A, generator=gen)


CASES = [("ergodic", 7, 3, 0), ("ergodic", 5, 4, 1), ("episodic", 8, 3, 2), ("episodic", 6, 2, 3)]


def make(kind, S, A, seed):
    return random_mdp(S, A, seed=seed) if kind == "ergodic" else episodic_mdp(S, A, seed)


@pytest.mark.parametrize("kind,S,A,seed", CASES)
def test_restart_chain_matches_whole_jacobian(kind, S, A, seed):
    mdp, logits = make(kind, S, A, seed)
    chain = RestartChain(mdp, logits)
    F = grad_log_stationary(mdp, logits)  # [S, S*A], the reference
    gen = torch.Generator().manual_seed(seed)
    c = torch.rand(S, generator=gen, dtype=torch.float64)
    c[mdp.terminal] = 0.0
    torch.testing.assert_close(chain.log_stationary_grad(c).reshape(-1), c @ F, atol=1e-8, rtol=1e-6)
    z = torch.randn(3, S, A, generator=gen, dtype=torch.float64)
    torch.testing.assert_close(chain.log_stationary_jvp(z), (F @ z.reshape(3, -1).T).T, atol=1e-8, rtol=1e-6)
    assert chain.d[mdp.terminal].eq(0).all() and abs(float(chain.d.sum()) - 1) < 1e-12


def test_restart_chain_matches_finite_differences():
    mdp, logits = episodic_mdp(9, 3, seed=4)
    logits = logits.double()
    chain = RestartChain(mdp, logits)
    z = torch.randn(9, 3, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    eps = 1e-6
    fd = (torch.log(RestartChain(mdp, logits + eps * z).d[:-1]) - torch.log(RestartChain(mdp, logits - eps * z).d[:-1])) / (2 * eps)
    torch.testing.assert_close(chain.log_stationary_jvp(z)[:-1], fd, atol=1e-7, rtol=1e-6)


def test_restart_chain_bad_input():
    mdp, logits = random_mdp(4, 2, seed=0)
    with pytest.raises(ValueError, match=r"logits must be \[S, A\] = \[4, 2\]"):
        RestartChain(mdp, logits[:3])
    with pytest.raises(ValueError, match="NaN or inf"):
        RestartChain(mdp, torch.full((4, 2), float("nan")))
    chain = RestartChain(mdp, logits)
    with pytest.raises(ValueError, match="3 weights for 4 states"):
        chain.log_stationary_grad(torch.ones(3))
    with pytest.raises(ValueError, match="non-negative"):
        chain.log_stationary_grad(torch.tensor([1.0, -1.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match=r"must end in \[S, A\]"):
        chain.log_stationary_jvp(torch.zeros(4, 3))
    emdp, elogits = episodic_mdp(5, 2, seed=1)
    with pytest.raises(ChainError, match="zero stationary probability"):
        RestartChain(emdp, elogits).log_stationary_grad(torch.tensor([0.0, 0, 0, 0, 1.0]))  # the terminal state
    # two closed classes: 0 and 1 absorb
    P = torch.zeros(2, 1, 2)
    P[0, 0, 0] = P[1, 0, 1] = 1.0
    with pytest.raises(ChainError, match="no unique stationary distribution"):
        RestartChain(TabularMDP.from_dense(P, torch.tensor([0.5, 0.5])), torch.zeros(2, 1))


# ------------------------------------------------------------- the diagnostics hook
class _Counters:
    def __init__(self, iteration):
        self.state = type("S", (), {"iteration": iteration, "episodes": 0, "frames": 0})()


def _setup(exact_f: bool, cover: int | None = None):
    S, A = 7, 3
    mdp, logits = random_mdp(S, A, seed=5)
    actor = make_tabular_actor(S, A, logits.clone())
    f = make_tabular_grad_net(S, S * A)
    F = grad_log_stationary(mdp, logits)
    if exact_f:
        f.module.table.data.copy_((F + 3.0).float())  # plus a constant: the centring must remove it
        if cover is not None:
            f.module.table.data[cover:] = 0.0  # states never updated
    mu = StateDistMean(f)
    demos = TensorDict({"observation": torch.tensor([0, 1, 1, 2, 5]), "action": torch.tensor([0, 2, 1, 0, 1])}, [5])
    return mdp, actor, f, mu, demos, F


def test_diagnostics_of_the_exact_f_are_exact():
    mdp, actor, f, mu, demos, F = _setup(exact_f=True)
    from torchrl_sail.tabular import stationary_distribution

    d = stationary_distribution(mdp, random_mdp(7, 3, seed=5)[1])
    mu.update(TensorDict({"observation": torch.arange(7)}, [7]), weights=d.float())  # mu = E_d f exactly
    hook = StateTermDiagnostics(mdp, actor, f, mu, demos, interval=2, directions=16, horizon=None)
    metrics = {}
    hook.after_iteration(_Counters(2), metrics)
    m = hook.history[-1]
    assert m["iteration"] == 2 and metrics["diag/state_cos"] == pytest.approx(1.0, abs=1e-5)
    assert m["state_rel_err"] < 1e-4 and m["state_rel_err_exact_mu"] < 1e-4 and m["mu_err"] < 1e-4
    assert m["f_err_demo"] < 1e-8 and m["demo_coverage"] == pytest.approx(1.0)
    assert m["step_cos"] == pytest.approx(1.0, abs=1e-6)
    assert m["logit_rms_move"] == 0.0 and m["kl_from_start"] == pytest.approx(0.0, abs=1e-12)
    hook.after_iteration(_Counters(3), {})  # not a multiple of the interval
    assert len(hook.history) == 1


def test_diagnostics_see_uncovered_states_a_wrong_mu_and_movement():
    mdp, actor, f, mu, demos, F = _setup(exact_f=True, cover=2)  # demonstrated states 2 and 5 are zero rows
    mu.update(TensorDict({"observation": torch.tensor([0, 1])}, [2]))  # an off-policy-like mean of two states
    hook = StateTermDiagnostics(mdp, actor, f, mu, demos, interval=1, directions=16)
    m = hook.measure()
    assert m["demo_coverage"] == pytest.approx(3 / 5)  # 0, 1, 1 of 0, 1, 1, 2, 5
    # the state-by-state error, by brute force from the whole Jacobian and the hook's own directions
    from torchrl_sail.tabular import stationary_distribution

    d = stationary_distribution(mdp, random_mdp(7, 3, seed=5)[1])
    table = f.module.table.detach().double()
    Z = hook.z.reshape(hook.z.shape[0], -1).T
    err = ((table - d @ table) @ Z - F @ Z).pow(2).sum(-1)
    ref = (F @ Z).pow(2).sum(-1)
    c = torch.bincount(demos["observation"], minlength=7).double() / 5
    for states, key in (([0, 1], "f_err_covered"), ([2, 5], "f_err_uncovered"), ([0, 1, 2, 5], "f_err_demo")):
        expected = float((c[states] * err[states]).sum() / (c[states] * ref[states]).sum())
        assert m[key] == pytest.approx(expected, rel=1e-4)
    assert m["mu_err"] > 0.1 and m["state_rel_err"] > 0.1
    with torch.no_grad():
        for p in actor.parameters():
            p.add_(1.0 * (torch.arange(p.numel()).reshape(p.shape) % 2))
    m2 = hook.measure()
    assert m2["logit_rms_move"] > 0.1 and m2["kl_from_start"] > 0.0
    state = hook.state_dict()
    other = StateTermDiagnostics(mdp, actor, f, mu, demos, interval=1)
    other.load_state_dict(state)
    assert other.history == hook.history and torch.equal(other.start_logits, hook.start_logits)


def test_diagnostics_bad_input():
    mdp, actor, f, mu, demos, F = _setup(exact_f=False)
    with pytest.raises(ValueError, match="interval must be >= 1"):
        StateTermDiagnostics(mdp, actor, f, mu, demos, interval=0)
    with pytest.raises(ValueError, match="demonstrations are empty"):
        StateTermDiagnostics(mdp, actor, f, mu, demos[:0], interval=1)
    from torchrl_sail.modules import make_mlp_grad_net

    with pytest.raises(TypeError, match="tabular grad net"):
        StateTermDiagnostics(mdp, actor, make_mlp_grad_net(2, 5, hidden=(4,)), mu, demos, interval=1)
