"""StateDistGradLoss (the pure TD loss), the TD updaters that apply it, and their convergence."""
from __future__ import annotations

import copy

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_sail.modules import make_gaussian_actor, make_mlp_grad_net, make_tabular_actor, make_tabular_grad_net
from torchrl_sail.objectives import StateDistGradLoss
from torchrl_sail.updaters import FusedTDLoss, MinibatchTD, SequentialTabularTD, TDDivergenceError
from torchrl_sail.scores import make_score_function
from torchrl_sail.tabular import grad_log_stationary, random_mdp, td_fixed_point
from torchrl_sail.verify import estimate_state_dist_grad


def tabular_batch(S, A, B, *, seed=0, self_loops=0):
    gen = torch.Generator().manual_seed(seed)
    s = torch.randint(0, S, (B,), generator=gen)
    sn = torch.randint(0, S, (B,), generator=gen)
    sn[:self_loops] = s[:self_loops]
    a = torch.randint(0, A, (B,), generator=gen)
    return TensorDict({"observation": s, "action": a, "next": {"observation": sn}}, [B])


def weighted(loss, key):
    """``loss`` reading per-transition weights from ``key`` (``set_keys`` returns None)."""
    loss.set_keys(weight=key)
    return loss


def key_error_names(excinfo, key):
    """The KeyError's message (not its repr) names ``key``."""
    assert excinfo.type is KeyError
    msg = excinfo.value.args[0]
    assert repr(key) in msg, msg


def random_table_(f, seed=0):
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        f.module.table.copy_(torch.randn(f.module.table.shape, generator=gen))
    return f


# ------------------------------------------------------------ forward
@pytest.mark.parametrize("gamma", [1.0, 0.7])
def test_forward_gradient_by_hand(gamma):
    S, A, B = 6, 2, 4
    actor = make_tabular_actor(S, A, torch.randn(S, A))
    f = random_table_(make_tabular_grad_net(S, S * A, sparse_grad=False))
    loss = StateDistGradLoss(f, actor, gamma=gamma)
    # distinct next states, one of which (s'=3) is also a previous state
    td = TensorDict(
        {"observation": torch.tensor([0, 3, 1, 0]), "action": torch.tensor([1, 0, 1, 0]),
         "next": {"observation": torch.tensor([3, 2, 4, 5])}},
        [B],
    )
    g = make_score_function(actor)(td)
    table = f.module.table.detach().clone()
    s, sn = td["observation"], td["next", "observation"]
    err = gamma * table[s] + g - table[sn]
    out = loss(td)
    torch.testing.assert_close(out["loss_state_dist_grad"], 0.5 * err.pow(2).sum(-1).mean())
    torch.testing.assert_close(out["td_error"], err.norm(dim=-1).mean())
    out["loss_state_dist_grad"].backward()
    grad = f.module.table.grad
    expected = torch.zeros_like(table)
    expected[sn] = -err / B  # semi-gradient: only f(s') gets a gradient
    torch.testing.assert_close(grad, expected)
    assert grad[0].abs().max() == 0 and grad[1].abs().max() == 0  # previous states only
    assert not out["td_error"].requires_grad


def test_forward_repeated_next_state_accumulates_and_reductions():
    S, A, B = 5, 3, 12
    actor = make_tabular_actor(S, A, torch.randn(S, A))
    f = random_table_(make_tabular_grad_net(S, S * A, sparse_grad=False), seed=1)
    td = tabular_batch(S, A, B, seed=2)
    g = make_score_function(actor)(td)
    table = f.module.table.detach().clone()
    err = table[td["observation"]] + g - table[td["next", "observation"]]
    per = 0.5 * err.pow(2).sum(-1)
    for red, want in (("mean", per.mean()), ("sum", per.sum()), ("none", per)):
        out = StateDistGradLoss(f, actor, reduction=red)(td)["loss_state_dist_grad"]
        torch.testing.assert_close(out, want)
    f.module.table.grad = None
    StateDistGradLoss(f, actor, reduction="sum")(td)["loss_state_dist_grad"].backward()
    expected = torch.zeros_like(table).index_add_(0, td["next", "observation"], -err)
    torch.testing.assert_close(f.module.table.grad, expected)


def test_weights_scale_the_loss():
    S, A, B = 5, 2, 8
    actor = make_tabular_actor(S, A, torch.randn(S, A))
    f = random_table_(make_tabular_grad_net(S, S * A))
    td = tabular_batch(S, A, B)
    w = torch.rand(B) * 3
    td["w"] = w
    plain = StateDistGradLoss(f, actor, reduction="none")(td)["loss_state_dist_grad"]
    scaled = weighted(StateDistGradLoss(f, actor, reduction="none"), "w")(td)["loss_state_dist_grad"]
    torch.testing.assert_close(scaled, plain * w)
    mean = weighted(StateDistGradLoss(f, actor), "w")(td)["loss_state_dist_grad"]
    torch.testing.assert_close(mean, (plain * w).mean())
    td["w"] = w[:, None]  # [B, 1] is accepted too
    torch.testing.assert_close(weighted(StateDistGradLoss(f, actor), "w")(td)["loss_state_dist_grad"], mean)


def test_precomputed_score_key_is_used():
    S, A, B = 4, 2, 6
    P = S * A
    f = random_table_(make_tabular_grad_net(S, P, sparse_grad=False))
    td = tabular_batch(S, A, B)
    td["score"] = torch.randn(B, P)
    loss = StateDistGradLoss(f, num_params=P)
    table = f.module.table.detach()
    err = table[td["observation"]] + td["score"] - table[td["next", "observation"]]
    torch.testing.assert_close(loss(td)["loss_state_dist_grad"], 0.5 * err.pow(2).sum(-1).mean())
    with pytest.raises(KeyError) as excinfo:
        loss(td.exclude("score"))
    key_error_names(excinfo, 'score')


# ------------------------------------------------------------ online update
def sgd_reference(f, actor, td, lr, gamma, weight_key=None):
    """One torch.optim.SGD step of forward(reduction='sum') per transition, in order."""
    loss = StateDistGradLoss(f, actor, gamma=gamma, reduction="sum")
    if weight_key is not None:
        weighted(loss, weight_key)
    opt = torch.optim.SGD(loss.parameters(), lr=lr)
    for i in range(td.shape[0]):
        opt.zero_grad()
        loss(td[i : i + 1])["loss_state_dist_grad"].backward()
        assert f.module.table.grad.is_sparse
        opt.step()
    return f.module.table.detach()


@pytest.mark.parametrize("gamma", [1.0, 0.8])
@pytest.mark.parametrize("precomputed_score", [False, True])
def test_online_update_equals_per_transition_sgd(gamma, precomputed_score):
    S, A, B, lr = 5, 3, 40, 0.3
    actor = make_tabular_actor(S, A, torch.randn(S, A))
    td = tabular_batch(S, A, B, seed=3, self_loops=6)
    assert (td["observation"] == td["next", "observation"]).sum() >= 6
    if precomputed_score:
        td["score"] = make_score_function(actor)(td)
    f_ref = random_table_(make_tabular_grad_net(S, S * A), seed=4)
    f_fast = copy.deepcopy(f_ref)
    start = f_ref.module.table.detach().clone()
    ref = sgd_reference(f_ref, actor, td, lr, gamma)
    SequentialTabularTD(StateDistGradLoss(f_fast, actor, gamma=gamma), lr=lr)(td)
    got = f_fast.module.table.detach()
    assert (got - start).abs().max() > 0.1
    torch.testing.assert_close(got, ref, atol=1e-5, rtol=1e-5)


def test_online_update_self_loop_by_hand():
    S, A, lr, gamma = 3, 2, 0.25, 0.9
    actor = make_tabular_actor(S, A, torch.tensor([[0.0, 1.0], [0.5, -0.5], [2.0, 0.0]]))
    f = random_table_(make_tabular_grad_net(S, S * A), seed=5)
    before = f.module.table.detach().clone()
    td = TensorDict({"observation": torch.tensor([1]), "action": torch.tensor([0]), "next": {"observation": torch.tensor([1])}}, [1])
    g = make_score_function(actor)(td)[0]
    SequentialTabularTD(StateDistGradLoss(f, actor, gamma=gamma), lr=lr)(td)
    want = before.clone()
    want[1] = before[1] + lr * (gamma * before[1] + g - before[1])
    torch.testing.assert_close(f.module.table.detach(), want)


def test_online_update_with_weights_and_gain_cap():
    S, A, B, lr = 4, 2, 20, 0.2
    actor = make_tabular_actor(S, A, torch.randn(S, A))
    td = tabular_batch(S, A, B, seed=6, self_loops=3)
    td["w"] = torch.rand(B) * 2  # lr * w <= 0.4 < max_gain
    f_ref = random_table_(make_tabular_grad_net(S, S * A), seed=7)
    f_fast = copy.deepcopy(f_ref)
    ref = sgd_reference(f_ref, actor, td, lr, 1.0, weight_key="w")
    SequentialTabularTD(weighted(StateDistGradLoss(f_fast, actor), "w"), lr=lr)(td)
    torch.testing.assert_close(f_fast.module.table.detach(), ref, atol=1e-5, rtol=1e-5)
    # a huge weight is capped at max_gain = 1: f(s') becomes the target exactly
    f = random_table_(make_tabular_grad_net(S, S * A), seed=8)
    one = TensorDict({"observation": torch.tensor([0]), "action": torch.tensor([1]),
                      "next": {"observation": torch.tensor([2])}, "w": torch.tensor([1e6])}, [1])
    before = f.module.table.detach().clone()
    g = make_score_function(actor)(one)[0]
    SequentialTabularTD(weighted(StateDistGradLoss(f, actor, gamma=0.5), "w"), lr=lr)(one)
    torch.testing.assert_close(f.module.table.detach()[2], 0.5 * before[0] + g)


def test_online_update_divergence_and_range_errors():
    S, A = 3, 2
    actor = make_tabular_actor(S, A)
    f = make_tabular_grad_net(S, S * A)
    loss = StateDistGradLoss(f, actor)
    bad = TensorDict({"observation": torch.tensor([0]), "action": torch.tensor([0]), "next": {"observation": torch.tensor([3])}}, [1])
    with pytest.raises(IndexError, match="next state"):
        SequentialTabularTD(loss, lr=0.1)(bad)
    with torch.no_grad():
        f.module.table[0, 0] = float("inf")
    td = TensorDict({"observation": torch.tensor([0]), "action": torch.tensor([0]), "next": {"observation": torch.tensor([1])}}, [1])
    with pytest.raises(TDDivergenceError):
        SequentialTabularTD(loss, lr=0.1)(td)


def test_a_non_finite_row_anywhere_is_caught():
    """Regression: the check looked only at the last row written, so a non-finite row spread silently."""
    S, A = 5, 2
    actor = make_tabular_actor(S, A)
    f = make_tabular_grad_net(S, S * A)
    with torch.no_grad():
        f.module.table[0, 3] = float("inf")
    # 0 -> 1 spreads the inf into row 1; the last row written (4) stays finite
    td = TensorDict({"observation": torch.tensor([0, 2]), "action": torch.tensor([0, 1]),
                     "next": {"observation": torch.tensor([1, 4])}}, [2])
    before = f.module.table.detach().clone()
    with pytest.raises(TDDivergenceError, match="non-finite"):
        SequentialTabularTD(StateDistGradLoss(f, actor), lr=0.1)(td)
    # caught before anything was written: row 1 did not receive the inf
    assert torch.equal(f.module.table.detach().isfinite(), before.isfinite())
    assert torch.isfinite(f.module.table[1]).all()


def test_a_gain_above_one_is_checked_after_every_call():
    """With max_gain > 1 an update can overflow a finite table: each call checks the rows it wrote."""
    S, A = 3, 2
    actor = make_tabular_actor(S, A)
    f = make_tabular_grad_net(S, S * A)
    with torch.no_grad():
        f.module.table.fill_(1e37)
    # c = 5: 0 -> 1 gives f[1] = -4e37 + 5e37 (finite); 2 -> 0 gives f[0] = -4e37 + 5 * (-8e37) = -4.4e38: -inf
    td = TensorDict({"observation": torch.tensor([0, 2]), "action": torch.tensor([0, 1]),
                     "next": {"observation": torch.tensor([1, 0])}}, [2])
    f.module.table.data[2] = -8e37
    updater = SequentialTabularTD(StateDistGradLoss(f, actor), lr=5.0, max_gain=5.0)
    with pytest.raises(TDDivergenceError, match="diverged"):
        updater(td)


def test_td_lr_decay_per_iteration():
    S, A = 3, 2
    actor = make_tabular_actor(S, A)
    updater = SequentialTabularTD(StateDistGradLoss(make_tabular_grad_net(S, S * A), actor), lr=0.1, lr_decay=0.5)
    rates = []
    for _ in range(3):
        rates.append(updater.lr)
        updater.end_iteration()
    assert rates == pytest.approx([0.1, 0.05, 0.025])
    restored = SequentialTabularTD(StateDistGradLoss(make_tabular_grad_net(S, S * A), actor), lr=0.1, lr_decay=0.5)
    restored.load_state_dict(updater.state_dict())
    assert restored.lr == pytest.approx(0.0125)
    # the neural updater decays its optimiser's learning rate the same way
    P = sum(p.numel() for p in make_gaussian_actor(3, 2, (4,)).parameters())
    loss = StateDistGradLoss(make_mlp_grad_net(3, P, (8,)), make_gaussian_actor(3, 2, (4,)))
    opt = torch.optim.SGD(loss.parameters(), lr=1.0)
    mb = MinibatchTD(loss, opt, lr_decay=0.9)
    mb.end_iteration()
    mb.end_iteration()
    assert opt.param_groups[0]["lr"] == pytest.approx(0.81)


def test_online_update_rejects_non_tabular_f():
    actor = make_gaussian_actor(3, 2, (4,))
    P = sum(p.numel() for p in actor.parameters())
    loss = StateDistGradLoss(make_mlp_grad_net(3, P, (8,)), actor)
    td = TensorDict({"observation": torch.randn(2, 3), "action": torch.randn(2, 2), "next": {"observation": torch.randn(2, 3)}}, [2])
    with pytest.raises(TypeError, match="TabularGradNet"):
        SequentialTabularTD(loss, lr=0.1)(td)


# ------------------------------------------------------------ neural f
def gaussian_transitions(actor, B, obs_dim, seed=0):
    gen = torch.Generator().manual_seed(seed)
    obs = torch.randn(B, obs_dim, generator=gen)
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        td = actor(TensorDict({"observation": obs}, [B]))
    td["next"] = TensorDict({"observation": 0.8 * obs + 0.3 * torch.randn(B, obs_dim, generator=gen)}, [B])
    return td.select("observation", "action", ("next", "observation"))


def test_mlp_f_with_gaussian_actor_learns():
    obs_dim, act_dim, B = 4, 2, 64
    actor = make_gaussian_actor(obs_dim, act_dim, (8,), std=0.5)
    P = sum(p.numel() for p in actor.parameters())
    f = make_mlp_grad_net(obs_dim, P, (32,))
    loss = StateDistGradLoss(f, actor, gamma=0.5)
    # only f is trained by this loss: the policy is not among its parameters
    assert {id(p) for p in loss.parameters()} == {id(p) for p in f.parameters()}
    td = gaussian_transitions(actor, B, obs_dim)
    opt = torch.optim.Adam(loss.parameters(), lr=3e-2)
    values = []
    for _ in range(100):
        opt.zero_grad()
        out = loss(td)
        out["loss_state_dist_grad"].backward()
        opt.step()
        values.append(out["loss_state_dist_grad"].item())
    assert values[0] > 1.0
    assert values[-1] < 0.5 * values[0], values[::10]
    # the actor was not touched
    assert all(p.grad is None for p in actor.parameters())


# ------------------------------------------------------------ the fused MLP path (in the updaters)
def fused_and_autograd(actor, obs_dim, *, gamma=1.0, reduction="mean", hidden=(7, 5), activation=None,
                       input_norm=True, keys=None, seed=3):
    """Two StateDistGradLoss on copies of one random float64 MLP f: one run by FusedTDLoss, one plain."""
    torch.manual_seed(seed)
    P = sum(p.numel() for p in actor.parameters())
    f = make_mlp_grad_net(obs_dim, P, hidden, input_norm=input_norm, zero_last=False).to(torch.float64)
    if input_norm:
        f.module[0].set_(torch.randn(obs_dim, dtype=torch.float64), torch.rand(obs_dim, dtype=torch.float64) + 0.5)
    if activation is not None:
        mlp = f.module[1] if input_norm else f.module
        for i, layer in enumerate(mlp):
            if isinstance(layer, nn.ReLU):
                mlp[i] = activation()
    losses = []
    for fused in (True, False):
        loss = StateDistGradLoss(copy.deepcopy(f), actor, gamma=gamma, reduction=reduction)
        if keys:
            loss.set_keys(**keys)
        losses.append(FusedTDLoss(loss) if fused else loss)
    return losses


def loss_and_grads(loss, td):
    out = loss(td)
    value = out["loss_state_dist_grad"]
    value.sum().backward()  # reduction="none" gives one loss per transition
    grads = [None if p.grad is None else p.grad.clone() for p in getattr(loss, "td_loss", loss).parameters()]
    return value.detach(), out["td_error"], grads


@pytest.mark.parametrize("gamma,reduction,activation,input_norm,weighted_masked", [
    (1.0, "mean", None, True, False),
    (0.8, "mean", nn.Tanh, True, True),
    (1.0, "sum", None, False, True),
    (0.5, "none", nn.Tanh, False, False),
])
def test_fused_mlp_path_equals_autograd_at_float64(gamma, reduction, activation, input_norm, weighted_masked):
    obs_dim = 3
    actor = make_gaussian_actor(obs_dim, 2, (4,), std=0.4).to(torch.float64)
    keys = {"weight": "w", "mask": "valid"} if weighted_masked else None
    fused, ref = fused_and_autograd(actor, obs_dim, gamma=gamma, reduction=reduction, activation=activation,
                                    input_norm=input_norm, keys=keys)
    assert isinstance(fused, FusedTDLoss) and isinstance(ref, StateDistGradLoss)
    td = gaussian_transitions(actor.float(), 12, obs_dim).to(torch.float64).reshape(3, 4)  # batch dims too
    actor.double()
    gen = torch.Generator().manual_seed(1)
    td["w"] = torch.rand(3, 4, generator=gen, dtype=torch.float64) * 2
    td["valid"] = torch.rand(3, 4, generator=gen) > 0.3
    (v1, e1, g1), (v2, e2, g2) = loss_and_grads(fused, td), loss_and_grads(ref, td)
    assert v1.shape == v2.shape
    torch.testing.assert_close(v1, v2, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(e1, e2, rtol=1e-12, atol=1e-12)
    assert all(a is not None for a in g1) and len(g1) == len(g2) == 6
    for a, b in zip(g1, g2):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-12)
        assert b.abs().max() > 0


def test_fused_path_frozen_layer_and_grad_requiring_states():
    obs_dim = 3
    actor = make_gaussian_actor(obs_dim, 2, (4,), std=0.4).to(torch.float64)
    fused, ref = fused_and_autograd(actor, obs_dim, input_norm=False)
    for loss in (fused.td_loss, ref):  # freeze the first layer: it gets no gradient, the others theirs
        loss.grad_net.module[0].weight.requires_grad_(False)
    td = gaussian_transitions(actor.float(), 6, obs_dim).to(torch.float64)
    actor.double()
    (_, _, g1), (_, _, g2) = loss_and_grads(fused, td), loss_and_grads(ref, td)
    assert g1[0] is None and g2[0] is None
    for a, b in zip(g1[1:], g2[1:]):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-12)
    # a next state that requires grad runs on autograd, which gives it its gradient
    xn = td["next", "observation"].clone().requires_grad_(True)
    td["next", "observation"] = xn
    fused(td)["loss_state_dist_grad"].backward()
    assert xn.grad is not None and xn.grad.abs().max() > 0


def test_fused_path_follows_the_parameters_when_the_loss_moves():
    obs_dim = 3
    actor = make_gaussian_actor(obs_dim, 2, (4,), std=0.4)
    loss = StateDistGradLoss(make_mlp_grad_net(obs_dim, 26, (5,), zero_last=False), actor)
    fused = FusedTDLoss(loss)
    ref = StateDistGradLoss(make_mlp_grad_net(obs_dim, 26, (5,), zero_last=False), actor)
    ref.load_state_dict(loss.state_dict())
    td = gaussian_transitions(actor, 6, obs_dim).to(torch.float64)
    loss.double()  # moves the shared actor too
    ref.double()
    with torch.no_grad():  # new weights through the state dict: the fused path reads the loss's current ones
        loss.load_state_dict({k: v * 1.5 if k.startswith("grad_net") else v for k, v in loss.state_dict().items()})
        ref.load_state_dict(loss.state_dict())
    torch.testing.assert_close(fused(td)["loss_state_dist_grad"], ref(td)["loss_state_dist_grad"], rtol=1e-12, atol=0)


def test_implementation_option_errors():
    actor = make_gaussian_actor(3, 2, (4,))
    P = sum(p.numel() for p in actor.parameters())
    loss = StateDistGradLoss(make_mlp_grad_net(3, P, (8,)), actor)
    opt = torch.optim.SGD(loss.parameters(), lr=0.1)
    with pytest.raises(ValueError, match="implementation must be 'auto', 'fused' or 'autograd', got 'fast'"):
        MinibatchTD(loss, opt, implementation="fast")
    assert isinstance(MinibatchTD(loss, opt).fused, FusedTDLoss)  # auto: fused for a plain MLP
    assert MinibatchTD(loss, opt, implementation="autograd").fused is None
    odd = StateDistGradLoss(TensorDictModule(nn.Sequential(nn.Linear(3, 8), nn.LayerNorm(8), nn.ReLU(),
                                                           nn.Linear(8, P)),
                                             in_keys=["observation"], out_keys=["state_dist_grad"]), actor)
    with pytest.raises(TypeError, match="implementation='fused'.*LayerNorm is not supported"):
        MinibatchTD(odd, opt, implementation="fused")
    assert MinibatchTD(odd, opt).fused is None  # auto: autograd for it
    t_actor = make_tabular_actor(4, 2)
    with pytest.raises(TypeError, match="TabularGradNet is not supported"):
        FusedTDLoss(StateDistGradLoss(make_tabular_grad_net(4, 8), t_actor))


# ------------------------------------------------------------ errors
def test_output_size_mismatch_at_construction():
    actor = make_tabular_actor(4, 2)
    with pytest.raises(ValueError, match=r"outputs 9 entries.*\|theta\| = 8"):
        StateDistGradLoss(make_tabular_grad_net(4, 9), actor)
    g_actor = make_gaussian_actor(3, 2, (4,))
    P = sum(p.numel() for p in g_actor.parameters())
    with pytest.raises(ValueError, match=f"outputs {P + 1} entries"):
        StateDistGradLoss(make_mlp_grad_net(3, P + 1, (8,)), g_actor)


def test_output_size_mismatch_at_forward():
    actor = make_gaussian_actor(3, 2, (4,))
    P = sum(p.numel() for p in actor.parameters())
    # an nn.Sequential has no out_features: the fused path reads its last weight at construction ...
    f = TensorDictModule(nn.Sequential(nn.Linear(3, P - 1)), in_keys=["observation"], out_keys=["state_dist_grad"])
    loss = StateDistGradLoss(f, actor)
    with pytest.raises(ValueError, match=rf"outputs {P - 1} entries.*\|theta\| = {P}"):
        FusedTDLoss(loss)
    # ... and the loss's forward tells
    td = gaussian_transitions(actor, 5, 3)
    with pytest.raises(ValueError, match=rf"output has {P - 1} entries.*\|theta\| = {P}"):
        loss(td)


def test_missing_keys_are_named():
    S, A = 4, 2
    actor = make_tabular_actor(S, A)
    loss = StateDistGradLoss(make_tabular_grad_net(S, S * A), actor)
    td = tabular_batch(S, A, 5)
    with pytest.raises(KeyError) as excinfo:
        loss(td.exclude("next"))
    key_error_names(excinfo, 'next')
    with pytest.raises(KeyError) as excinfo:
        loss(td.exclude(("next", "observation")))
    key_error_names(excinfo, 'observation')
    with pytest.raises(KeyError) as excinfo:
        loss(td.exclude("observation"))
    key_error_names(excinfo, 'observation')
    with pytest.raises(KeyError) as excinfo:
        loss(td.exclude("action"))
    key_error_names(excinfo, 'action')
    with pytest.raises(KeyError) as excinfo:
        weighted(StateDistGradLoss(make_tabular_grad_net(S, S * A), actor), "my_weight")(td)
    key_error_names(excinfo, 'my_weight')
    with pytest.raises(KeyError) as excinfo:
        SequentialTabularTD(loss, lr=0.1)(td.exclude("action"))
    key_error_names(excinfo, 'action')


@pytest.mark.parametrize("where", ["observation", "next", "score", "weight", "negative weight"])
@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_non_finite_inputs_are_named_once_per_iteration(where, bad):
    """The loss is pure (no host sync); MinibatchTD checks once per iteration and names the bad key."""
    obs_dim = 3
    actor = make_gaussian_actor(obs_dim, 2, (4,))
    P = sum(p.numel() for p in actor.parameters())
    loss = weighted(StateDistGradLoss(make_mlp_grad_net(obs_dim, P, (8,)), actor), "w")
    td = gaussian_transitions(actor, 6, obs_dim)
    td["w"] = torch.ones(6)
    td["score"] = make_score_function(actor)(td)
    updater = MinibatchTD(loss, torch.optim.SGD(loss.parameters(), lr=1e-3), minibatch=3)
    updater(td.clone())
    assert "td_error" in updater.end_iteration()  # clean input works
    if where == "observation":
        td["observation"][2, 1] = bad
        match = "'observation'"
    elif where == "next":
        td["next", "observation"][0, 0] = bad
        match = r"\('next', 'observation'\)"
    elif where == "score":
        td["score"][1, 3] = bad
        match = "'score'"
    elif where == "weight":
        td["w"][4] = bad
        match = "'w'"
    else:
        td["w"][4] = -1.0
        match = "'w' holds negative"
    updater(td)  # no error inside the loop: no host synchronisation per minibatch
    with pytest.raises(ValueError, match=match):
        updater.end_iteration()


def test_non_finite_tabular_score_and_weight_in_online_update():
    S, A = 4, 2
    actor = make_tabular_actor(S, A)
    td = tabular_batch(S, A, 5)
    td["score"] = torch.zeros(5, S * A)
    td["score"][3, 1] = float("nan")
    loss = StateDistGradLoss(make_tabular_grad_net(S, S * A), actor)
    with pytest.raises(ValueError, match="'score'"):
        SequentialTabularTD(loss, lr=0.1)(td)
    td = tabular_batch(S, A, 5)
    td["w"] = torch.tensor([1.0, float("nan"), 1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="'w'"):
        SequentialTabularTD(weighted(loss, "w"), lr=0.1)(td)
    td["w"] = torch.tensor([1.0, -1.0, 1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="negative"):
        SequentialTabularTD(weighted(loss, "w"), lr=0.1)(td)


def test_constructor_argument_errors():
    f = make_tabular_grad_net(3, 6)
    with pytest.raises(ValueError, match="gamma"):
        StateDistGradLoss(f, make_tabular_actor(3, 2), gamma=1.5)
    with pytest.raises(ValueError, match="reduction"):
        StateDistGradLoss(f, make_tabular_actor(3, 2), reduction="max")
    with pytest.raises(ValueError, match="num_params"):
        StateDistGradLoss(f)


# ------------------------------------------------------------ TD convergence
CASES = [(8, 2, 0), (10, 3, 1)]  # (tests/test_reference_sail.py and test_convergence.py check more MDPs, faster)
TRANSITIONS = 200_000  # measured: ~5-6% error, ~4-5 s per run on this machine


def relative_error(est, ref):
    return float((est.double() - ref).norm() / ref.norm())


@pytest.mark.slow
@pytest.mark.parametrize("S,A,seed", CASES)
@pytest.mark.parametrize("gamma", [1.0, 0.9])
def test_td_estimate_converges_to_exact(S, A, seed, gamma):
    mdp, logits = random_mdp(S, A, seed=seed)
    ref = grad_log_stationary(mdp, logits) if gamma == 1.0 else td_fixed_point(mdp, logits, gamma)
    est = estimate_state_dist_grad(mdp, logits, gamma=gamma, transitions=TRANSITIONS, seed=seed)
    assert est.centred.shape == (S, S * A)
    assert est.transitions >= TRANSITIONS
    err = relative_error(est.centred, ref)
    assert err < 0.10, err
    if gamma == 0.9:
        # the discounted estimate is measured against its own fixed point, not grad log d
        assert relative_error(td_fixed_point(mdp, logits, gamma), grad_log_stationary(mdp, logits)) > 0.01


def test_without_centring_the_constant_drifts():
    """gamma = 1 leaves the constant free: the raw table is far off, the centred one is not."""
    from torchrl.collectors import Collector

    from torchrl_sail.tabular import TabularEnv

    S, A, seed = 8, 2, 0
    mdp, logits = random_mdp(S, A, seed=seed)
    ref = grad_log_stationary(mdp, logits)
    env = TabularEnv(mdp, num_envs=64, seed=seed)
    actor = make_tabular_actor(S, A, logits)
    f = make_tabular_grad_net(S, S * A)
    loss = StateDistGradLoss(f, actor)
    visits = torch.zeros(S, dtype=torch.float64)
    collector = Collector(env, actor, frames_per_batch=64 * 250, total_frames=64 * 250 * 5)
    try:
        for batch in collector:
            SequentialTabularTD(loss, lr=0.05)(batch)
            visits += torch.bincount(batch["next", "observation"].reshape(-1), minlength=S).double()
    finally:
        collector.shutdown()
        torch.set_num_threads(1)
    raw = f.module.table.detach().double()
    centred = raw - (visits / visits.sum()) @ raw
    raw_err, centred_err = relative_error(raw, ref), relative_error(centred, ref)
    assert raw_err > 2.0, raw_err
    assert centred_err < 0.25 * raw_err, (raw_err, centred_err)
