"""Both losses against TorchRL's loss conventions (the checks of TorchRL's ``test/test_cost.py``).

For each loss: default keys; every key renamed through ``set_keys`` on data stored under the new names
gives the same loss bit for bit; ``in_keys`` / ``out_keys`` list exactly what ``forward`` reads and
writes; the four reductions; a call without a TensorDict through ``@dispatch``; ``.double()`` (the CPU
stand-in for ``.to(device)``) and CUDA where one exists; ``deepcopy``; ``torch.compile``; ``vmap``; and
which parameters each loss's gradient reaches.
"""
from __future__ import annotations

import copy

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.objectives import BCLoss

from torchrl_sail.modules import (find_tabular_policy, make_gaussian_actor, make_mlp_grad_net, make_tabular_actor,
                                  make_tabular_grad_net)
from torchrl_sail.objectives import SAILLoss, StateDistGradLoss
from torchrl_sail.updaters import StateDistMean

OBS, ACT, HID = 3, 2, (6,)


def gaussian_actor(seed=0, obs_key="observation"):
    torch.manual_seed(seed)
    return make_gaussian_actor(OBS, ACT, hidden=HID, observation_key=obs_key)


def num_params(actor):
    return sum(p.numel() for p in actor.parameters())


def mlp_f(actor, seed=1, in_key="observation", out_key="state_dist_grad"):
    torch.manual_seed(seed)
    f = make_mlp_grad_net(OBS, num_params(actor), (5,), zero_last=False)
    if in_key != "observation" or out_key != "state_dist_grad":
        f = TensorDictModule(f.module, in_keys=[in_key], out_keys=[out_key])
    return f


def transitions(batch=(4,), seed=0, *, obs="observation", action="action", extra=True):
    gen = torch.Generator().manual_seed(seed)
    data = {obs: torch.randn(*batch, OBS, generator=gen), action: torch.randn(*batch, ACT, generator=gen),
            "next": {obs: torch.randn(*batch, OBS, generator=gen)}}
    td = TensorDict(data, list(batch))
    if extra:
        td["w"] = torch.rand(*batch, generator=gen) + 0.5
        td["m"] = torch.rand(*batch, generator=gen) > 0.3
        td["m"].view(-1)[0] = True
    return td


def demos(batch=(4,), seed=3, *, obs="observation", action="action"):
    gen = torch.Generator().manual_seed(seed)
    return TensorDict({obs: torch.randn(*batch, OBS, generator=gen),
                       action: torch.randn(*batch, ACT, generator=gen)}, list(batch))


def set_mu(loss, value):
    with torch.no_grad():
        loss.mu.copy_(value)


def total(out):
    return sum(v.sum() for k, v in out.items() if k.startswith("loss_"))


# =================================================================== defect 1: set_keys end to end
def test_td_set_keys_every_key_renamed_reads_the_new_names():
    actor = gaussian_actor()
    f = mlp_f(actor)
    ref = StateDistGradLoss(f, actor)
    ref.set_keys(weight="w", mask="m")
    data = transitions()
    expected = ref(data)

    f2 = TensorDictModule(f.module, in_keys=["observation"], out_keys=["my_grad"])
    renamed = StateDistGradLoss(f2, actor)
    renamed.set_keys(action="my_action", state_dist_grad="my_grad", weight="my_w", mask="my_m", score="my_score")
    moved = data.clone()
    moved.rename_key_("action", "my_action")
    moved.rename_key_("w", "my_w")
    moved.rename_key_("m", "my_m")
    out = renamed(moved)
    assert torch.equal(out["loss_state_dist_grad"], expected["loss_state_dist_grad"])
    assert torch.equal(out["td_error"], expected["td_error"])
    # the renamed score key is what is read when present
    moved["my_score"] = torch.zeros(4, num_params(actor))
    ref_scored = data.clone()
    ref_scored["score"] = torch.zeros(4, num_params(actor))
    assert torch.equal(renamed(moved)["loss_state_dist_grad"], ref(ref_scored)["loss_state_dist_grad"])
    # nothing reads the default action key any more
    assert "action" not in renamed.in_keys


def test_sail_set_keys_every_key_renamed_reads_the_new_names():
    actor = gaussian_actor()
    f = mlp_f(actor)
    ref = SAILLoss(actor, f, prior_weight=0.1)
    mu = torch.randn(num_params(actor))
    set_mu(ref, mu)
    data = demos()
    expected = ref(data)

    f2 = TensorDictModule(f.module, in_keys=["observation"], out_keys=["my_grad"])
    renamed = SAILLoss(actor, f2, prior_weight=0.1)
    renamed.set_keys(action="my_action", state_dist_grad="my_grad")
    set_mu(renamed, mu)
    moved = data.clone()
    moved.rename_key_("action", "my_action")
    out = renamed(moved)
    for k in ("loss_likelihood", "loss_state", "loss_prior"):
        assert torch.equal(out[k], expected[k]), k
    # mu read from a renamed entry of the input instead of the buffer
    entry = SAILLoss(actor, f2, prior_weight=0.1)
    entry.set_keys(action="my_action", state_dist_grad="my_grad", state_dist_mean="my_mu")
    moved["my_mu"] = mu.expand(4, -1)
    torch.testing.assert_close(entry(moved)["loss_state"], expected["loss_state"])
    assert "my_mu" in entry.in_keys and "action" not in entry.in_keys
    # a StateDistMean given to the loss reads f under the loss's key
    mean = StateDistMean(f2, out_key="state_dist_grad")
    shared = SAILLoss(actor, f2, state_dist_mean=mean)
    shared.set_keys(state_dist_grad="my_grad")
    assert mean.out_key == "my_grad"
    torch.testing.assert_close(mean.update(data), f.module(data["observation"]).mean(0).detach())


# =================================================================== defect 2: in_keys exact
def test_td_in_keys_are_exactly_what_forward_reads():
    actor = gaussian_actor(obs_key="policy_obs")
    f = mlp_f(actor)
    loss = StateDistGradLoss(f, actor)
    loss.set_keys(weight="w", mask="m")
    data = transitions()
    data["policy_obs"] = torch.randn(4, OBS)
    assert set(loss.in_keys) == {"observation", ("next", "observation"), "policy_obs", "action", "w", "m"}
    only = data.select(*loss.in_keys)
    out = loss(only)
    assert set(out.keys()) == set(loss.out_keys)
    for key in loss.in_keys:  # every listed key is needed
        with pytest.raises(KeyError):
            loss(only.exclude(key))
    # the setter of TorchRL's losses, and set_keys refreshing the cached list
    loss.in_keys = ["x"]
    assert loss.in_keys == ["x"]
    loss.set_keys(weight=None, mask=None)
    assert "w" not in loss.in_keys and "policy_obs" in loss.in_keys
    # with precomputed scores and no policy, the score is read instead
    scored = StateDistGradLoss(mlp_f(actor), num_params=num_params(actor))
    assert set(scored.in_keys) == {"observation", ("next", "observation"), "score"}


def test_sail_in_keys_are_exactly_what_forward_reads():
    actor = gaussian_actor()
    f = mlp_f(actor, in_key="f_obs")
    loss = SAILLoss(actor, f)
    data = demos()
    data["f_obs"] = torch.randn(4, OBS)
    assert set(loss.in_keys) == {"observation", "action", "f_obs"}
    only = data.select(*loss.in_keys)
    out = loss(only)
    assert set(out.keys()) == set(loss.out_keys)
    for key in loss.in_keys:
        with pytest.raises(KeyError):
            loss(only.exclude(key))
    loss.in_keys = ["x"]
    assert loss.in_keys == ["x"]
    loss.set_keys(state_dist_mean="mu")
    assert set(loss.in_keys) == {"observation", "action", "f_obs", "mu"}


# =================================================================== defect 3: registered networks
def _leaves(loss):
    return [*loss.parameters(), *loss.buffers()]


def _loss_and_data(which, *, with_mean=False, **sail_kwargs):
    """``(loss, data, actor, f)``: the TD loss on transitions, or the SAIL loss (mu set; with ``with_mean`` a
    ``StateDistMean`` holds it) on demonstrations."""
    actor = gaussian_actor()
    f = mlp_f(actor)
    if which == "td":
        return StateDistGradLoss(f, actor), transitions(extra=False), actor, f
    if with_mean:
        sail_kwargs["state_dist_mean"] = StateDistMean(f)
    loss = SAILLoss(actor, f, **sail_kwargs)
    set_mu(loss, torch.randn(num_params(actor)))
    return loss, demos(), actor, f


@pytest.mark.parametrize("which", ["td", "sail"])
def test_double_moves_every_tensor_the_loss_uses(which):
    loss, data, actor, f = _loss_and_data(which, prior_weight=0.1)
    loss.double()
    for t in [*loss.state_dict().values(), *actor.parameters(), *f.parameters()]:
        if t.is_floating_point():
            assert t.dtype == torch.float64
    out = loss(data.double())
    for k in loss.out_keys:
        assert out[k].dtype == torch.float64, k
    total(out).backward()


@pytest.mark.parametrize("which", ["td", "sail"])
def test_state_dict_and_deepcopy_hold_every_network(which):
    loss, data, _, _ = _loss_and_data(which, with_mean=True)
    keys = list(loss.state_dict())
    if which == "td":
        assert any(k.startswith("policy_params") for k in keys)
        assert any(k.startswith("grad_net_params") for k in keys)
    else:
        assert any(k.startswith("grad_net_params") for k in keys) and "state_dist_mean.mu" in keys
    before = {k: v.clone() for k, v in loss(data).items()}
    twin = copy.deepcopy(loss)
    if which == "sail":
        assert twin.state_dist_mean.grad_net is twin.grad_net
    for k, v in twin(data).items():
        assert torch.equal(v, before[k]), k
    with torch.no_grad():  # the copy is independent: changing it leaves the original alone
        for t in twin.state_dict().values():
            if t.is_floating_point():
                t.add_(1.0)
    for k, v in loss(data).items():
        assert torch.equal(v, before[k]), k
    # the copy's networks (read by its score function and its StateDistMean) are the copy's parameters
    for name in ("grad_net", "policy", "actor_network"):
        if f"{name}_params" in twin._modules:
            held = {id(p) for p in getattr(twin, f"{name}_params").values(True, True)}
            net = getattr(twin, name)
            assert {id(t) for t in [*net.parameters(), *net.buffers()]} == held, name


def test_td_gradient_reaches_only_f():
    actor = gaussian_actor()
    f = mlp_f(actor)
    loss = StateDistGradLoss(f, actor)
    assert {id(p) for p in loss.parameters()} == {id(p) for p in f.parameters()}
    loss(transitions(extra=False))["loss_state_dist_grad"].backward()
    assert all(p.grad is not None for p in f.parameters())
    assert all(p.grad is None for p in actor.parameters())


def test_sail_gradient_reaches_only_the_policy():
    actor = gaussian_actor()
    f = mlp_f(actor)
    loss = SAILLoss(actor, f, prior_weight=0.1)
    set_mu(loss, torch.randn(num_params(actor)))
    assert {id(p) for p in loss.parameters()} == {id(p) for p in actor.parameters()}
    total(loss(demos())).backward()
    assert all(p.grad is not None for p in actor.parameters())
    assert all(p.grad is None for p in f.parameters())


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no GPU")
@pytest.mark.parametrize("which", ["td", "sail"])
def test_cuda(which):
    actor = gaussian_actor()
    f = mlp_f(actor)
    loss = StateDistGradLoss(f, actor) if which == "td" else SAILLoss(actor, f)
    data = transitions(extra=False) if which == "td" else demos()
    ref = loss(data)
    loss.to("cuda")
    for t in loss.state_dict().values():
        assert t.device.type == "cuda"
    out = loss(data.to("cuda"))
    for k in loss.out_keys:
        torch.testing.assert_close(out[k].cpu(), ref[k], rtol=1e-4, atol=1e-5)


# =================================================================== defect 4: self-contained
def test_sail_fresh_loss_runs_without_an_updater():
    actor = gaussian_actor()
    f = mlp_f(actor)
    loss = SAILLoss(actor, f)
    data = demos()
    out = loss(data)  # mu starts at zero: no StateDistMean needed
    assert torch.equal(loss.mu, torch.zeros(num_params(actor)))
    theta = torch.cat([p.detach().reshape(-1) for p in actor.parameters()])
    with torch.no_grad():
        f_mean = f.module(data["observation"]).mean(0)
    torch.testing.assert_close(out["loss_state"], -(f_mean * theta).sum())
    # a StateDistMean given to the loss writes the loss's own mu buffer
    mean = StateDistMean(f)
    shared = SAILLoss(actor, f, state_dist_mean=mean)
    sampled = TensorDict({"observation": torch.randn(7, OBS)}, [7])
    mean.update(sampled)
    assert shared.mu is mean.mu and "state_dist_mean.mu" in shared.state_dict()
    torch.testing.assert_close(shared(data)["loss_state"], -((f_mean - mean.mu) * theta).sum())


# =================================================================== defect 5: reduction
@pytest.mark.parametrize("which", ["td", "sail"])
def test_reduction_none_mean_sum_and_default(which):
    actor = gaussian_actor()
    f = mlp_f(actor)
    batch = (2, 3)
    if which == "td":
        make = lambda r: StateDistGradLoss(f, actor, reduction=r)  # noqa: E731
        data = transitions(batch)
        keys = ["loss_state_dist_grad"]
    else:
        def make(r):
            loss = SAILLoss(actor, f, prior_weight=0.1, reduction=r)
            set_mu(loss, torch.ones(num_params(actor)))
            return loss
        data = demos(batch)
        keys = ["loss_likelihood", "loss_state", "loss_prior"]
    outs = {r: make(r)(data) for r in (None, "mean", "sum", "none")}
    for k in keys:
        assert torch.equal(outs[None][k], outs["mean"][k]), k
        assert outs["mean"][k].shape == () and outs["sum"][k].shape == ()
        per = outs["none"][k]
        assert per.shape == batch, (k, per.shape)
        torch.testing.assert_close(per.mean(), outs["mean"][k], rtol=1e-5, atol=1e-6)
        if k != "loss_prior":  # the prior is one term, not a sum over samples
            torch.testing.assert_close(per.sum(), outs["sum"][k], rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="reduction"):
        make("max")


def test_td_weighted_mean_is_not_normalised_and_masked_rows_are_zero():
    actor = gaussian_actor()
    loss = StateDistGradLoss(mlp_f(actor), actor, reduction="none")
    data = transitions()
    plain = loss(data)["loss_state_dist_grad"]
    loss.set_keys(weight="w", mask="m")
    per = loss(data)["loss_state_dist_grad"]
    w, m = data["w"], data["m"]
    torch.testing.assert_close(per, torch.where(m, plain * w, torch.zeros_like(plain)))
    loss_mean = StateDistGradLoss(loss.grad_net, actor)
    loss_mean.set_keys(weight="w", mask="m")
    # the mean divides the weighted sum by the count of valid transitions, not by the sum of weights
    torch.testing.assert_close(loss_mean(data)["loss_state_dist_grad"], (plain * w)[m].sum() / m.sum())


# =================================================================== dispatch, compile, vmap
def test_dispatch_without_a_tensordict():
    actor = gaussian_actor()
    f = mlp_f(actor)
    td_loss = StateDistGradLoss(f, actor)
    data = transitions(extra=False)
    loss, err = td_loss(observation=data["observation"], action=data["action"],
                        next_observation=data["next", "observation"])
    assert torch.equal(loss, td_loss(data)["loss_state_dist_grad"]) and torch.equal(err, td_loss(data)["td_error"])
    sail = SAILLoss(actor, f)
    d = demos()
    lik, state, prior = sail(observation=d["observation"], action=d["action"])
    assert torch.equal(lik, sail(d)["loss_likelihood"]) and torch.equal(state, sail(d)["loss_state"])


def _grads(loss, data, fn):
    for p in loss.parameters():
        p.grad = None
    fn(data).backward()
    return [p.grad.clone() for p in loss.parameters()]


@pytest.mark.parametrize("which", ["td", "sail"])
def test_compile_forward_backward_same_gradients(which):
    actor = gaussian_actor()
    f = mlp_f(actor)
    if which == "td":
        loss, data = StateDistGradLoss(f, actor), transitions(extra=False)
    else:
        loss, data = SAILLoss(actor, f, prior_weight=0.1), demos()
        set_mu(loss, torch.randn(num_params(actor)))

    def step(td):
        return total(loss(td))

    eager = _grads(loss, data, step)
    compiled = _grads(loss, data, torch.compile(step, backend="aot_eager"))
    for a, b in zip(eager, compiled):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


def test_vmap_over_a_batch_of_f_parameters():
    actor = gaussian_actor()
    fs = [mlp_f(actor, seed=s) for s in range(3)]
    loss = StateDistGradLoss(fs[0], actor)
    data = transitions(extra=False)
    data["score"] = loss.scores(data)  # the score function is not vmapped; f is
    per_f = torch.stack([StateDistGradLoss(f, actor)(data)["loss_state_dist_grad"] for f in fs])
    stacked = torch.stack([TensorDict.from_module(f) for f in fs])

    def one(params):  # the loss's own registered f parameters, swapped for one of the batch
        with TensorDict({"grad_net_params": params}).to_module(loss, preserve_module_state=False):
            return loss(data)["loss_state_dist_grad"]

    out = torch.vmap(one)(stacked)
    torch.testing.assert_close(out, per_f, rtol=1e-5, atol=1e-6)


# =================================================================== defect 7: name and likelihood
@pytest.mark.parametrize("reduction", ["mean", "sum", "none"])
def test_sail_likelihood_is_torchrl_bc_loss(reduction):
    actor = gaussian_actor()
    loss = SAILLoss(actor, mlp_f(actor), reduction=reduction)
    bc = BCLoss(actor, reduction=reduction)
    data = demos((5,))
    assert torch.equal(loss(data)["loss_likelihood"], bc(data)["loss_bc"])


def test_tabular_sail_default_keys():
    S, A = 4, 2
    actor = make_tabular_actor(S, A, torch.randn(S, A))
    f = make_tabular_grad_net(S, S * A)
    with torch.no_grad():
        f.module.table.copy_(torch.randn(S, S * A))
    loss = SAILLoss(actor, f, prior_weight=0.5)
    data = TensorDict({"observation": torch.tensor([0, 1, 1]), "action": torch.tensor([1, 0, 1])}, [3])
    out = loss(data)
    assert sorted(out.keys()) == sorted(loss.out_keys)
    logits = find_tabular_policy(actor).logits.detach()
    logp = torch.log_softmax(logits, -1)[data["observation"], data["action"]]
    torch.testing.assert_close(out["loss_likelihood"], -logp.mean())
    theta = logits.reshape(-1)
    f_mean = f.module.table.detach()[data["observation"]].mean(0)
    torch.testing.assert_close(out["loss_state"], -(f_mean * theta).sum())
    torch.testing.assert_close(out["loss_prior"], 0.25 * theta.pow(2).sum())
