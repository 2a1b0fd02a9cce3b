"""The plain-torch reference of Algorithm 1 (tests/reference_sail.py) and the package against it.

* the reference's pieces on hand-checked inputs (one TD step, the restart link);
* its TD part alone converges to the exact ``grad log d^pi`` (``grad_log_stationary``);
* THE ORACLE: the package's trainer (TabularEnv + ResumableCollector, OnPolicySource,
  SequentialTabularTD, StateDistMean, SAILLoss, RMSprop) and the reference, started
  from the same logits with the same seeds, end with the same policy, f and mu.
"""
import pytest
import torch
from reference_sail import (
    ReferenceSAIL,
    RestartLink,
    SAILConfig,
    TabularEnvs,
    collect_batch,
    state_mean,
    td_update_,
)
from tensordict import TensorDict
from torchrl.envs import StepCounter, TransformedEnv

from torchrl_sail.data import RestartLinker
from torchrl_sail.modules import make_tabular_actor, make_tabular_grad_net
from torchrl_sail.objectives import SAILLoss, StateDistGradLoss
from torchrl_sail.tabular import TabularEnv, TabularMDP, grad_log_stationary, random_mdp
from torchrl_sail.trainer import OnPolicySource, ResumableCollector, SAILStep, SAILTrainer
from torchrl_sail.updaters import SequentialTabularTD, StateDistMean


def episodic_mdp(seed=0, S=6, A=2):
    """Dense random MDP; state S-1 is terminal, episodes start in 0 or 1 (mean length ~ 5)."""
    gen = torch.Generator().manual_seed(seed)
    P = torch.rand(S, A, S, generator=gen) + 0.05
    P = P / P.sum(-1, keepdim=True)
    initial = torch.zeros(S)
    initial[0], initial[1] = 0.6, 0.4
    terminal = torch.zeros(S, dtype=torch.bool)
    terminal[S - 1] = True
    return TabularMDP.from_dense(P, initial, terminal=terminal)


# ----------------------------------------------------------------- the reference's pieces
def test_td_update_one_transition_by_hand():
    logits = torch.tensor([[0.0, 1.0], [2.0, -1.0], [0.5, 0.5]])
    pi = torch.softmax(logits, -1)
    f = torch.zeros(3, 6)
    f[0] = torch.arange(6.0)
    td_update_(f, [(0, 1, 2)], logits, lr=0.1)
    want = 0.1 * torch.arange(6.0)  # (1 - c) f[2] + c f[0] ...
    want[0:2] += 0.1 * (torch.tensor([0.0, 1.0]) - pi[0])  # ... + c g(0, 1), block 0
    assert torch.allclose(f[2], want, atol=1e-7)
    assert torch.equal(f[1], torch.zeros(6)) and torch.equal(f[0], torch.arange(6.0))
    # the gain is capped at max_gain = 1: f[s'] <- f[s] + g(s, a)
    f2 = f.clone()
    td_update_(f2, [(2, 0, 1)], logits, lr=5.0)
    want = f[2].clone()
    want[4:6] += torch.tensor([1.0, 0.0]) - pi[2]
    assert torch.allclose(f2[1], want, atol=1e-7)
    # a self-loop with gamma = 1 only adds c g
    f3 = f.clone()
    td_update_(f3, [(0, 0, 0)], logits, lr=0.5)
    want = f[0].clone()
    want[0:2] += 0.5 * (torch.tensor([1.0, 0.0]) - pi[0])
    assert torch.allclose(f3[0], want, atol=1e-7)


def test_restart_link_order_by_hand():
    """Held transitions first (linked to the env's first root state), then env-major; a
    terminated transition is linked to the next root state of its env."""
    def batch(obs, act, nxt, term):
        return {"observation": torch.tensor(obs), "action": torch.tensor(act),
                "next_observation": torch.tensor(nxt), "terminated": torch.tensor(term)}

    link = RestartLink()
    out = link(batch([[0, 1, 2], [3, 4, 0]], [[1, 0, 1], [0, 0, 1]], [[1, 9, 9], [4, 0, 9]],
                     [[False, True, True], [False, False, True]]))
    # env 0: (0,1)->1, (1,0)->terminal linked to the reset state 2; (2,1)->terminal held;
    # env 1: (3,0)->4, (4,0)->0; (0,1)->terminal held
    assert out == [(0, 1, 1), (1, 0, 2), (3, 0, 4), (4, 0, 0)]
    out = link(batch([[5, 6, 7], [8, 1, 2]], [[0, 0, 0], [1, 1, 1]], [[6, 7, 1], [1, 2, 3]],
                     [[False, False, False], [False, False, False]]))
    assert out[:2] == [(2, 1, 5), (0, 1, 8)]  # the held ones, linked to each env's first state
    assert out[2:] == [(5, 0, 6), (6, 0, 7), (7, 0, 1), (8, 1, 1), (1, 1, 2), (2, 1, 3)]
    assert (link.restarts, link.held_over) == (3, 2)


def test_restart_link_matches_the_package_linker():
    """On a real stream (short episodes, many terminations in the last column) the reference's
    transitions are the package's RestartLinker output, in the same order."""
    mdp = episodic_mdp(seed=2)
    torch.manual_seed(0)
    envs = TabularEnvs(mdp, 5, seed=1)
    logits = torch.zeros(mdp.num_states, mdp.num_actions)
    ours, theirs = RestartLink(), RestartLinker()
    for _ in range(6):
        b = collect_batch(envs, logits, 3)
        t = b["terminated"][..., None]
        td = TensorDict({"observation": b["observation"], "action": b["action"],
                         "next": {"observation": b["next_observation"], "terminated": t, "done": t}}, [5, 3])
        got = theirs(td)
        want = ours(b)
        assert list(zip(got["observation"].tolist(), got["action"].tolist(), got["next", "observation"].tolist())) == want
    assert ours.held_over > 0 and ours.restarts > ours.held_over


# --------------------------------------------------- task a: the TD part alone converges
def test_reference_td_converges_to_exact_grad_log_stationary():
    """Fixed policy on an ergodic random MDP: the Polyak average of f (eq. 5, lr 0.01, 61k
    transitions), centred by the mean over the sampled states (line 6), is grad log d^pi.

    Measured: relative Frobenius error 0.028 (seeds 0-5: 0.028-0.048); uncentred 0.76.
    """
    mdp, logits = random_mdp(6, 2, seed=1, concentration=0.5)
    exact = grad_log_stationary(mdp, logits)  # [S, S*A], E_d[exact] = 0
    S, A = logits.shape
    torch.manual_seed(1)
    envs, link = TabularEnvs(mdp, 256, seed=1), RestartLink()
    f = torch.zeros(S, S * A)
    avg, n_avg, seen = torch.zeros(S, S * A, dtype=torch.float64), 0, 0
    visits = torch.zeros(S, dtype=torch.float64)
    n_batches, chunk = 12, 256
    total = n_batches * 256 * 20
    for _ in range(n_batches):
        batch = collect_batch(envs, logits, 20)
        visits += torch.bincount(batch["observation"].reshape(-1), minlength=S)
        transitions = link(batch)
        for i in range(0, len(transitions), chunk):  # Polyak average every 256 transitions
            td_update_(f, transitions[i:i + chunk], logits, lr=0.01)
            seen += len(transitions[i:i + chunk])
            if seen > total // 4:
                avg += f
                n_avg += 1
    f_bar = avg / n_avg
    mu = (visits / visits.sum()) @ f_bar  # = state_mean(f_bar, all sampled states)
    assert torch.allclose(mu.float(), state_mean(f_bar.float(), torch.repeat_interleave(
        torch.arange(S), visits.long())), atol=1e-5)
    err = float((f_bar - mu - exact).norm() / exact.norm())
    assert err < 0.1, f"centred TD estimate is {err:.3f} away from grad log d^pi"
    uncentred = float((f_bar - exact).norm() / exact.norm())
    assert uncentred > 0.3, f"the constant of f should drift (uncentred error {uncentred:.3f})"
    # the last iterate alone is much noisier at this learning rate, and still not divergent
    last = f.double() - (visits / visits.sum()) @ f.double()
    assert float((last - exact).norm() / exact.norm()) < 0.5


# ------------------------------------------------------------------- task b: the oracle
def package_run(mdp, logits0, demos, *, num_envs, steps, episodes, iterations, max_steps, td_lr, td_lr_decay,
                policy_lr, prior_weight, env_seed):
    S, A = mdp.num_states, mdp.num_actions
    actor = make_tabular_actor(S, A, logits0)
    f = make_tabular_grad_net(S, S * A)
    mu = StateDistMean(f)
    objective = SAILLoss(actor, f, state_dist_mean=mu, prior_weight=prior_weight)
    td = SequentialTabularTD(StateDistGradLoss(f, actor), lr=td_lr, lr_decay=td_lr_decay)
    step = SAILStep(td, objective, torch.optim.RMSprop(objective.parameters(), lr=policy_lr), demos, grad_net=f)
    env = TabularEnv(mdp, num_envs, seed=env_seed)
    if max_steps is not None:
        env = TransformedEnv(env, StepCounter(max_steps))
    collector = ResumableCollector(env, actor, frames_per_batch=num_envs * steps, total_frames=-1)
    trainer = SAILTrainer(OnPolicySource(collector, episodes_per_iteration=episodes), step, iterations=iterations)
    try:
        state = trainer.train()
    finally:
        collector.shutdown()
    logits = actor.module[0].module.logits.detach().clone()
    return logits, f.module.table.detach().clone(), mu.mu.detach().clone(), state


ORACLE = dict(num_envs=4, steps=5, episodes=6, iterations=6, td_lr=0.1, td_lr_decay=0.9, policy_lr=0.01,
              prior_weight=0.05, env_seed=3)


def oracle_problem():
    mdp = episodic_mdp()
    logits0 = torch.randn(mdp.num_states, mdp.num_actions, generator=torch.Generator().manual_seed(1))
    ds, da = torch.tensor([0, 1, 2, 2, 3]), torch.tensor([1, 0, 1, 1, 0])
    return mdp, logits0, ds, da


def reference_config(max_steps, **overrides):
    o = dict(ORACLE, **overrides)
    return SAILConfig(num_envs=o["num_envs"], steps_per_batch=o["steps"], episodes_per_iteration=o["episodes"],
                      max_steps=max_steps, td_lr=o["td_lr"], td_lr_decay=o["td_lr_decay"], policy_lr=o["policy_lr"],
                      prior_weight=o["prior_weight"], env_seed=o["env_seed"],
                      restart_link=o.get("restart_link", True))


@pytest.mark.parametrize("max_steps", [None, 4], ids=["terminations", "terminations+truncation"])
def test_package_trainer_matches_reference(max_steps):
    mdp, logits0, ds, da = oracle_problem()
    demos = TensorDict({"observation": ds, "action": da}, [ds.numel()])
    torch.manual_seed(5)
    logits, f, mu, state = package_run(mdp, logits0, demos, max_steps=max_steps, **ORACLE)

    torch.manual_seed(5)  # the actions come from the global RNG, in both
    ref = ReferenceSAIL(mdp, logits0, ds, da, reference_config(max_steps))
    ref_logits = ref.train(ORACLE["iterations"])

    assert (state.episodes, state.frames) == (ref.episodes, ref.frames)
    assert ref.link.held_over > 0  # a terminated transition waited for the next batch
    assert float((logits - logits0).abs().max()) > 0.1  # the policy moved: the comparison is not vacuous
    assert torch.allclose(logits, ref_logits, atol=1e-5, rtol=0), float((logits - ref_logits).abs().max())
    assert torch.allclose(f, ref.f, atol=1e-5, rtol=0)
    assert torch.allclose(mu, ref.mu, atol=1e-5, rtol=0)


def test_oracle_tells_variants_apart():
    """The oracle comparison is sensitive: without the restart link, or with another TD
    step size, the reference ends measurably far from the package's policy."""
    mdp, logits0, ds, da = oracle_problem()
    demos = TensorDict({"observation": ds, "action": da}, [ds.numel()])
    torch.manual_seed(5)
    logits, *_ = package_run(mdp, logits0, demos, max_steps=None, **ORACLE)
    for variant in ({"restart_link": False}, {"td_lr": 0.11}):
        torch.manual_seed(5)
        other = ReferenceSAIL(mdp, logits0, ds, da, reference_config(None, **variant)).train(ORACLE["iterations"])
        assert float((other - logits).abs().max()) > 1e-3, variant
