"""What SAIL's pieces converge to, against exact references.

a. Restart-linked per-transition TD on an EPISODIC MDP (package: TabularEnv, a TorchRL
   Collector, RestartLinker, SequentialTabularTD) converges to grad log d^pi of the
   restart chain (terminal -> initial); without the link it does not.
b. With f = the exact grad log d^pi (plus any constant), SAILLoss's state term is the
   gradient of the demonstrated states' log-likelihood, mean_D log d^pi(s).
c. A short SAIL run from a supervised start raises sum_D log d^pi(s).
"""
import torch
from reference_sail import ReferenceSAIL, SAILConfig
from tensordict import TensorDict
from torchrl.collectors import Collector

from torchrl_sail.data import RestartLinker
from torchrl_sail.modules import make_tabular_actor, make_tabular_grad_net
from torchrl_sail.objectives import SAILLoss, StateDistGradLoss
from torchrl_sail.tabular import (
    TabularEnv,
    TabularMDP,
    grad_log_stationary,
    random_mdp,
    stationary_distribution,
)
from torchrl_sail.updaters import SequentialTabularTD, StateDistMean


def episodic_random_mdp(seed, S=7, A=2, p_terminal=0.25):
    """A Dirichlet-random MDP in which every step ends the episode with probability
    ``p_terminal`` (entering state S-1, terminal); episodes start in state 0."""
    base, logits = random_mdp(S, A, seed=seed, concentration=0.5)
    P = (1 - p_terminal) * base.dense_transition(torch.float64)
    P[:, :, S - 1] += p_terminal
    initial = torch.zeros(S, dtype=torch.float64)
    initial[0] = 1.0
    terminal = torch.zeros(S, dtype=torch.bool)
    terminal[S - 1] = True
    return TabularMDP.from_dense(P, initial, terminal=terminal), logits


def exact_restart_chain_gradient(mdp, logits):
    """grad_theta log d^pi(s) on the non-terminal states of the restart chain, [S_nt, S*A].

    ``grad_log_stationary`` needs d^pi > 0 everywhere and a terminal state has d^pi = 0, so it
    is applied to the chain restricted to the non-terminal states (terminal mass already moved
    to ``initial`` by ``chain_transition``); the terminal state's block of theta has zero gradient.
    """
    nt = ~mdp.terminal
    S, A = logits.shape
    sub = TabularMDP.from_dense(mdp.chain_transition()[nt][:, :, nt], mdp.initial[nt].to(torch.float64))
    g = grad_log_stationary(sub, logits[nt]).reshape(-1, int(nt.sum()), A)
    full = torch.zeros(int(nt.sum()), S, A, dtype=torch.float64)
    full[:, nt] = g
    return full.reshape(-1, S * A)


# -------------------------------------------------------------- a. restart-linked TD
def test_restart_linked_td_converges_on_an_episodic_mdp():
    """Fixed policy, 41k transitions, lr 0.01, Polyak average every 256 transitions, centred by
    the visit-weighted mean. Measured: linked 0.031 (seeds 0-5 at 31k transitions: 0.03-0.09), unlinked
    0.317 (0.35-2.7 over those seeds)."""
    mdp, logits = episodic_random_mdp(seed=0)
    S, A = logits.shape
    exact = exact_restart_chain_gradient(mdp, logits)
    # the restricted-chain reference is the autograd Jacobian of log d^pi of the full chain
    jac = torch.autograd.functional.jacobian(
        lambda lg: stationary_distribution(mdp, lg)[~mdp.terminal].log(), logits.double())
    assert torch.allclose(jac.reshape(S - 1, S * A), exact, atol=1e-10)

    torch.manual_seed(0)
    actor = make_tabular_actor(S, A, logits)
    f_linked, f_plain = make_tabular_grad_net(S, S * A), make_tabular_grad_net(S, S * A)
    td_linked = SequentialTabularTD(StateDistGradLoss(f_linked, actor), lr=0.01)
    td_plain = SequentialTabularTD(StateDistGradLoss(f_plain, actor), lr=0.01)
    n_batches, N, T, chunk = 8, 256, 20, 256
    collector = Collector(TabularEnv(mdp, N, seed=0), actor, frames_per_batch=N * T, total_frames=n_batches * N * T)
    linker = RestartLinker()
    sums = [torch.zeros(S, S * A, dtype=torch.float64) for _ in range(2)]
    n_avg, episodes = 0, 0
    visits = torch.zeros(S, dtype=torch.float64)
    try:
        for b, batch in enumerate(collector):
            visits += torch.bincount(batch["observation"].reshape(-1), minlength=S)
            episodes += int(batch["next", "done"].sum())
            for linked, plain in zip(linker(batch).split(chunk), batch.reshape(-1).split(chunk)):
                td_linked(linked)
                td_plain(plain)
                if b >= n_batches // 4:
                    for acc, f in zip(sums, (f_linked, f_plain)):
                        acc += f.module.table.detach()
                    n_avg += 1
    finally:
        collector.shutdown()
    assert episodes > 5000  # ~4 steps per episode: restarts are a quarter of the transitions
    assert visits[mdp.terminal].sum() == 0  # a terminal state is never a root state
    weights = visits / visits.sum()
    errors = []
    for acc in sums:
        f_bar = acc / n_avg
        centred = f_bar - weights @ f_bar
        errors.append(float((centred[~mdp.terminal] - exact).norm() / exact.norm()))
    linked, unlinked = errors
    assert linked < 0.12, f"restart-linked TD is {linked:.3f} from the exact gradient"
    assert unlinked > 0.2, f"without the link TD should be far off, got {unlinked:.3f}"
    assert unlinked > 4 * linked, (linked, unlinked)


# ------------------------------------------- b. the state term is grad mean_D log d^pi
def test_state_term_is_the_gradient_of_the_demo_state_log_likelihood():
    mdp, logits = random_mdp(6, 3, seed=3, logit_scale=1.5)
    S, A = logits.shape
    logits = logits.double()
    exact = grad_log_stationary(mdp, logits)
    d = stationary_distribution(mdp, logits)
    shift = torch.randn(S * A, generator=torch.Generator().manual_seed(0), dtype=torch.float64)

    actor = make_tabular_actor(S, A, logits).double()
    f = make_tabular_grad_net(S, S * A).double()
    with torch.no_grad():
        f.module.table.copy_(exact + shift)  # f is only known up to a constant vector
    mu = StateDistMean(f).double()
    mu.update(TensorDict({"observation": torch.arange(S)}, [S]), weights=d)  # mu = E_{d^pi}[f]
    assert torch.allclose(mu.mu, shift, atol=1e-6)
    objective = SAILLoss(actor, f, state_dist_mean=mu, state_coef=1.0)

    ds = torch.tensor([0, 2, 2, 5, 1, 2, 4])  # repeated states count with their multiplicity
    da = torch.tensor([1, 0, 0, 2, 1, 1, 0])
    theta = actor.module[0].module.logits
    assert theta.dtype == torch.float64
    objective(TensorDict({"observation": ds, "action": da}, [ds.numel()]))["loss_state"].backward()
    state_term = -theta.grad.reshape(-1)

    lg = logits.clone().requires_grad_()
    stationary_distribution(mdp, lg)[ds].log().mean().backward()  # (1/|D|) sum_D log d^pi(s)
    want = lg.grad.reshape(-1)
    rel = float((state_term - want).norm() / want.norm())
    assert rel < 1e-6, rel
    assert float(want.norm()) > 0.01  # not a vanishing gradient (its norm is 0.059; the shift's is ~4)


# ------------------------------------- c. a short SAIL run raises sum_D log d^pi(s)
def test_short_sail_run_raises_the_demo_state_log_likelihood():
    """12 states, 20 demonstrated pairs of a deterministic expert (6 distinct states), the
    supervised start (logit 5 on demonstrated actions, uniform elsewhere), 40 iterations of
    the reference. Measured: sum_D log d^pi -45.91 -> -43.59 (expert -43.12); the likelihood
    term alone (state_coef 0): -45.90."""
    S, A = 12, 3
    mdp, expert_logits = random_mdp(S, A, seed=1, concentration=0.3)
    expert_action = expert_logits.argmax(-1)
    expert = torch.full((S, A), -20.0).scatter(1, expert_action[:, None], 20.0)
    d_expert = stationary_distribution(mdp, expert)
    ds = torch.multinomial(d_expert.float(), 20, True, generator=torch.Generator().manual_seed(1))
    da = expert_action[ds]
    logits0 = torch.zeros(S, A)
    logits0[ds, da] = 5.0

    def demo_log_likelihood(lg):
        return float(stationary_distribution(mdp, lg.double())[ds].log().sum())

    final = {}
    for coef in (1.0, 0.0):
        torch.manual_seed(1)
        cfg = SAILConfig(num_envs=16, steps_per_batch=25, episodes_per_iteration=None, td_lr=0.1,
                         policy_lr=0.01, state_coef=coef, env_seed=1)
        final[coef] = demo_log_likelihood(ReferenceSAIL(mdp, logits0, ds, da, cfg).train(40))
    start = demo_log_likelihood(logits0)
    assert final[1.0] > start + 1.0, (start, final)
    assert final[1.0] > final[0.0] + 1.0, (start, final)  # the gain comes from the state term
    assert final[1.0] < demo_log_likelihood(expert) + 0.5  # and stays plausible
