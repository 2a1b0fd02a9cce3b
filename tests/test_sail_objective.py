"""SAILLoss: its gradient is Algorithm 1, line 7, computed by hand."""
from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torch.nn.utils import parameters_to_vector
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_sail.modules import make_gaussian_actor, make_mlp_grad_net, make_tabular_actor, make_tabular_grad_net
from torchrl_sail.objectives import SAILLoss
from torchrl_sail.updaters import StateDistMean
from torchrl_sail.scores import make_score_function


def total_grad(objective, td):
    losses = objective(td)
    assert set(losses.keys()) == {"loss_likelihood", "loss_state", "loss_prior"}
    total = sum(v for k, v in losses.items() if k.startswith("loss"))
    params = list(objective.parameters())
    grads = torch.autograd.grad(total, params)
    return torch.cat([g.reshape(-1) for g in grads]), losses


def tabular_setup(S=5, A=3, *, state_coef=0.7, prior_weight=0.05, mu_mode="batch", mu_decay=0.99):
    gen = torch.Generator().manual_seed(0)
    logits = torch.randn(S, A, generator=gen)
    actor = make_tabular_actor(S, A, logits)
    f = make_tabular_grad_net(S, S * A)
    with torch.no_grad():
        f.module.table.copy_(torch.randn(S, S * A, generator=gen))
    mu = StateDistMean(f, mode=mu_mode, decay=mu_decay)
    objective = SAILLoss(actor, f, state_dist_mean=mu, state_coef=state_coef, prior_weight=prior_weight)
    demos = TensorDict(
        {"observation": torch.tensor([0, 1, 1, 3, 4, 0]), "action": torch.tensor([2, 0, 1, 1, 0, 2])}, [6]
    )
    sampled = TensorDict({"observation": torch.tensor([0, 2, 2, 3, 4, 4, 4, 1])}, [8])
    return actor, f, objective, demos, sampled, logits


def test_tabular_gradient_by_hand():
    c, pw = 0.7, 0.05
    actor, f, objective, demos, sampled, logits = tabular_setup(state_coef=c, prior_weight=pw)
    table = f.module.table.detach()
    mu = objective.state_dist_mean.update(sampled)
    torch.testing.assert_close(mu, table[sampled["observation"]].mean(0))
    grad, losses = total_grad(objective, demos)
    # hand-written softmax score: e_s (x) (e_a - pi(.|s))
    S, A = logits.shape
    pi = torch.softmax(logits, -1)
    g = torch.zeros(demos.shape[0], S, A)
    for i, (s, a) in enumerate(zip(demos["observation"].tolist(), demos["action"].tolist())):
        g[i, s] = -pi[s]
        g[i, s, a] += 1
    mean_g = g.reshape(-1, S * A).mean(0)
    mean_f = table[demos["observation"]].mean(0)
    theta = logits.reshape(-1)
    expected = -(mean_g + c * (mean_f - mu) - pw * theta)
    assert (mean_f - mu).abs().max() > 0.1  # the state term is not trivially zero
    torch.testing.assert_close(grad, expected, atol=1e-6, rtol=1e-5)
    # each term on its own
    lp = torch.log_softmax(logits, -1)[demos["observation"], demos["action"]]
    torch.testing.assert_close(losses["loss_likelihood"], -lp.mean())
    torch.testing.assert_close(losses["loss_prior"], 0.5 * pw * theta.pow(2).sum())
    torch.testing.assert_close(losses["loss_state"], -c * ((mean_f - mu) * theta).sum())
    # f is read, never trained
    assert f.module.table.grad is None


def test_gaussian_gradient_by_hand_with_mlp_f():
    obs_dim, act_dim, c, pw = 4, 2, 1.3, 0.01
    actor = make_gaussian_actor(obs_dim, act_dim, (6,), std=0.4, learn_std=True)
    P = sum(p.numel() for p in actor.parameters())
    f = make_mlp_grad_net(obs_dim, P, (16,), zero_last=False)
    objective = SAILLoss(actor, f, state_dist_mean=StateDistMean(f), state_coef=c, prior_weight=pw)
    gen = torch.Generator().manual_seed(1)
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        demos = actor(TensorDict({"observation": torch.randn(10, obs_dim, generator=gen)}, [10]))
    demos = demos.select("observation", "action")
    sampled = TensorDict({"observation": torch.randn(15, obs_dim, generator=gen)}, [15])
    mu = objective.state_dist_mean.update(sampled)
    with torch.no_grad():
        f_sampled = f(sampled.clone())["state_dist_grad"]
        f_demo = f(demos.clone())["state_dist_grad"]
    torch.testing.assert_close(mu, f_sampled.mean(0))
    grad, _ = total_grad(objective, demos)
    # mean_D g by one autograd call on the mean log-likelihood
    params = list(actor.parameters())
    lp = actor.get_dist(demos.clone()).log_prob(demos["action"]).mean()
    mean_g = torch.cat([x.reshape(-1) for x in torch.autograd.grad(lp, params)])
    torch.testing.assert_close(mean_g, make_score_function(actor)(demos).mean(0), atol=1e-5, rtol=1e-5)
    theta = parameters_to_vector(params).detach()
    expected = -(mean_g + c * (f_demo.mean(0) - mu) - pw * theta)
    assert (f_demo.mean(0) - mu).abs().max() > 1e-3  # the state term is not trivially zero
    torch.testing.assert_close(grad, expected, atol=1e-5, rtol=1e-5)
    assert all(p.grad is None for p in f.parameters())


def test_descent_on_objective_raises_demo_likelihood():
    actor, f, objective, demos, sampled, _ = tabular_setup(state_coef=0.0, prior_weight=0.0)
    objective.state_dist_mean.update(sampled)
    opt = torch.optim.SGD(objective.parameters(), lr=0.5)
    before = objective(demos)["loss_likelihood"].item()
    for _ in range(20):
        opt.zero_grad()
        sum(v for k, v in objective(demos).items() if k.startswith("loss")).backward()
        opt.step()
    after = objective(demos)["loss_likelihood"].item()
    assert after < before - 0.1
    # the optimiser moved the actor's own logits (shared, not copied)
    with torch.no_grad():
        lp = actor.get_dist(demos.clone()).log_prob(demos["action"]).mean()
    torch.testing.assert_close(-lp, torch.tensor(after), atol=1e-5, rtol=1e-5)


# ------------------------------------------------------------ mu
def test_update_mu_batch_and_ema():
    _, f, batch_obj, _, sampled, _ = tabular_setup(mu_mode="batch")
    _, _, ema_obj, _, _, _ = tabular_setup(mu_mode="ema", mu_decay=0.9)
    table = f.module.table.detach()
    other = TensorDict({"observation": torch.tensor([1, 1, 2])}, [3])
    m1 = table[sampled["observation"]].mean(0)
    m2 = table[other["observation"]].mean(0)
    assert not batch_obj.state_dist_mean.is_set
    for obj in (batch_obj, ema_obj):
        torch.testing.assert_close(obj.state_dist_mean.update(sampled), m1)  # the first call copies
        assert obj.state_dist_mean.is_set
    torch.testing.assert_close(batch_obj.state_dist_mean.update(other), m2)
    torch.testing.assert_close(ema_obj.state_dist_mean.update(other), 0.9 * m1 + 0.1 * m2)
    torch.testing.assert_close(ema_obj.state_dist_mean.update(other), 0.81 * m1 + 0.19 * m2)
    # mu lives in its estimator's state dict (checkpointing), and a restored estimator is set
    state = ema_obj.state_dist_mean.state_dict()
    assert sorted(state) == ["initialized", "mu"]
    _, _, fresh, _, _, _ = tabular_setup(mu_mode="ema", mu_decay=0.9)
    fresh.state_dist_mean.load_state_dict(state)
    assert fresh.state_dist_mean.is_set
    torch.testing.assert_close(fresh.mu, ema_obj.mu)


def test_forward_before_mu_reads_zero():
    """A fresh loss is self-contained: mu is zero until a StateDistMean (or the input) sets it."""
    actor, f, objective, demos, _, logits = tabular_setup(state_coef=1.0)
    assert not objective.state_dist_mean.is_set
    mean_f = f.module.table.detach()[demos["observation"]].mean(0)
    torch.testing.assert_close(objective(demos)["loss_state"], -(mean_f * logits.reshape(-1)).sum())


def test_empty_demonstrations_raise():
    _, _, objective, demos, sampled, _ = tabular_setup()
    objective.state_dist_mean.update(sampled)
    with pytest.raises(ValueError, match="empty"):
        objective(demos[:0])
    with pytest.raises(ValueError, match="zero states"):
        objective.state_dist_mean.update(sampled[:0])


def test_bad_arguments_and_inputs():
    actor = make_tabular_actor(3, 2)
    f = make_tabular_grad_net(3, 6)
    with pytest.raises(ValueError, match="mode"):
        StateDistMean(f, mode="mean")
    with pytest.raises(ValueError, match="decay"):
        StateDistMean(f, mode="ema", decay=1.0)
    with pytest.raises(ValueError, match="reduction"):
        SAILLoss(actor, f, reduction="max")
    g_actor = make_gaussian_actor(3, 2, (4,))
    P = sum(p.numel() for p in g_actor.parameters())
    demos = TensorDict({"observation": torch.randn(4, 3), "action": torch.randn(4, 2)}, [4])
    obj = SAILLoss(g_actor, make_mlp_grad_net(3, P + 2, (4,)))
    with pytest.raises(ValueError, match=rf"{P + 2} entries.*\|theta\| = {P}"):
        obj(demos)
    obj = SAILLoss(g_actor, make_mlp_grad_net(3, P, (4,)))
    with pytest.raises(KeyError) as excinfo:
        obj(demos.exclude("action"))
    assert "'action'" in excinfo.value.args[0]


# ------------------------------------------------------------ parameters
@pytest.mark.parametrize("kind", ["tabular", "gaussian"])
def test_parameters_are_only_the_policy(kind):
    if kind == "tabular":
        actor = make_tabular_actor(4, 2)
        f = make_tabular_grad_net(4, 8)
    else:
        actor = make_gaussian_actor(3, 2, (5,), learn_std=True)
        f = make_mlp_grad_net(3, sum(p.numel() for p in actor.parameters()), (4,))
    objective = SAILLoss(actor, f)
    assert [id(p) for p in objective.parameters()] == [id(p) for p in actor.parameters()]
    f_ids = {id(p) for p in f.parameters()}
    assert not f_ids & {id(p) for p in objective.parameters()}
    assert objective.num_params == sum(p.numel() for p in actor.parameters())


# ------------------------------------------------------------ purity
def test_forward_is_pure():
    """forward reads mu and the parameters and writes nothing: same inputs, same outputs, same state."""
    actor, f, objective, demos, sampled, _ = tabular_setup(state_coef=0.7, prior_weight=0.05)
    objective.state_dist_mean.update(sampled)
    before = {k: v.clone() for k, v in objective.state_dict().items()}
    mu_before = objective.state_dist_mean.state_dict()["mu"].clone()
    table_before = f.module.table.detach().clone()
    first = objective(demos)
    second = objective(demos)
    for k in first.keys():
        torch.testing.assert_close(first[k], second[k], rtol=0, atol=0)
    after = objective.state_dict()
    assert sorted(after) == sorted(before)
    for k, v in before.items():
        torch.testing.assert_close(after[k], v, rtol=0, atol=0)
    torch.testing.assert_close(objective.mu, mu_before, rtol=0, atol=0)
    torch.testing.assert_close(f.module.table.detach(), table_before, rtol=0, atol=0)


def test_shared_state_dist_mean_is_read_not_copied():
    actor, f, _, demos, sampled, _ = tabular_setup()
    mu = StateDistMean(f)
    objective = SAILLoss(actor, f, state_dist_mean=mu)
    mu.update(sampled)
    torch.testing.assert_close(objective.mu, mu.mu)
    mu.update(sampled[:3])  # a later refresh is seen by the next forward
    torch.testing.assert_close(objective.mu, f.module.table.detach()[sampled["observation"][:3]].mean(0))
    with pytest.raises(ValueError, match="entries"):
        SAILLoss(actor, f, state_dist_mean=StateDistMean(f, num_params=3))


def test_batched_demonstrations_are_flattened():
    actor, f, objective, demos, sampled, _ = tabular_setup()
    objective.state_dist_mean.update(sampled)
    g_flat, _ = total_grad(objective, demos)
    g_2d, _ = total_grad(objective, demos.reshape(2, 3))
    torch.testing.assert_close(g_2d, g_flat)


@pytest.mark.parametrize("weighted", [False, True])
def test_tabular_mean_reads_repeated_states_once_with_their_weight(weighted):
    # TabularGradNet.weighted_mean folds repeated states into one weighted row: the same mean as
    # averaging the gathered rows (float64, so only the summation order differs)
    gen = torch.Generator().manual_seed(3)
    f = make_tabular_grad_net(6, 4).double()
    with torch.no_grad():
        f.module.table.copy_(torch.randn(6, 4, generator=gen, dtype=torch.float64))
    states = torch.tensor([5, 0, 5, 5, 2, 0, 1, 5])
    w = torch.rand(8, generator=gen, dtype=torch.float64) if weighted else torch.ones(8, dtype=torch.float64)
    rows = f.module.table.detach()[states]
    expected = (w[:, None] * rows).sum(0) / w.sum()
    got = f.module.weighted_mean(states, w if weighted else None)
    torch.testing.assert_close(got, expected, rtol=1e-12, atol=1e-12)
    # all distinct, and a single state: no folding, the same answer
    torch.testing.assert_close(f.module.weighted_mean(torch.tensor([3, 1])), rows.new_tensor(
        f.module.table.detach()[[3, 1]].mean(0)), rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(f.module.weighted_mean(torch.tensor([4])), f.module.table.detach()[4])
