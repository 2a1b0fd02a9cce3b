"""FlatMLPTD computes MinibatchTD + torch.optim.RMSprop's update, and fails as loudly."""
from __future__ import annotations

import shutil

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn

from torchrl_sail.modules import make_gaussian_actor, make_mlp_grad_net
from torchrl_sail.objectives import StateDistGradLoss
from torchrl_sail.scores import num_parameters
from torchrl_sail.updaters import FlatMLPTD, MinibatchTD, TDDivergenceError, flat_mlp_support, make_minibatch_td

DT = torch.float64
OBS, ACT = 6, 2


@pytest.fixture(scope="module")
def actor():
    torch.manual_seed(0)
    return make_gaussian_actor(OBS, ACT, hidden=(10,), std=0.3).to(DT)


def grad_net(actor, seed=1, hidden=(12, 9), input_norm=True, activation=None):
    torch.manual_seed(seed)
    f = make_mlp_grad_net(OBS, num_parameters(actor), hidden, input_norm=input_norm, zero_last=False).to(DT)
    if input_norm:
        f.module[0].set_(torch.randn(OBS, dtype=DT), torch.rand(OBS, dtype=DT) + 0.5)
    if activation is not None:
        mlp = f.module[1] if input_norm else f.module
        for i, layer in enumerate(mlp):
            if isinstance(layer, nn.ReLU):
                mlp[i] = activation()
    return f


def transitions(n=37, seed=0):
    g = torch.Generator().manual_seed(seed)
    return TensorDict({
        "observation": torch.randn(n, OBS, generator=g, dtype=DT),
        "action": torch.randn(n, ACT, generator=g, dtype=DT),
        "next": {"observation": torch.randn(n, OBS, generator=g, dtype=DT)},
        "w": torch.rand(n, generator=g, dtype=DT) * 2,
        "valid": torch.rand(n, generator=g) > 0.2,
    }, [n])


def pair(actor, keys=None, gamma=1.0, reduction="mean", minibatch=8, lr_decay=0.9, **net_kwargs):
    """(MinibatchTD + RMSprop, FlatMLPTD) on two copies of the same f."""
    out = []
    for flat in (False, True):
        f = grad_net(actor, **net_kwargs)
        loss = StateDistGradLoss(f, actor, gamma=gamma, reduction=reduction)
        if keys:
            loss.set_keys(**keys)
        if flat:
            out.append((f, FlatMLPTD(loss, lr=1e-2, minibatch=minibatch, lr_decay=lr_decay)))
        else:
            opt = torch.optim.RMSprop(loss.parameters(), lr=1e-2)
            out.append((f, MinibatchTD(loss, opt, minibatch=minibatch, lr_decay=lr_decay)))
    return out


def max_diff(f1, f2) -> float:
    return max((p - q).abs().max().item() for p, q in zip(f1.parameters(), f2.parameters()))


@pytest.mark.parametrize("gamma", [1.0, 0.9])
@pytest.mark.parametrize("keys", [None, {"weight": "w"}, {"weight": "w", "mask": "valid"}, {"mask": "valid"}])
@pytest.mark.parametrize("reduction", ["mean", "sum"])
def test_same_update_as_minibatch_td_with_rmsprop(actor, gamma, keys, reduction):
    (f1, ref), (f2, flat) = pair(actor, keys, gamma, reduction)
    before = max_diff(f1, f2)
    batch = transitions()
    for _ in range(3):  # 37 transitions: four minibatches of 8 and one of 5, three iterations
        assert ref(batch) == flat(batch) == {"td_steps": 5}
        m_ref, m_flat = ref.end_iteration(), flat.end_iteration()
        assert m_flat["td_error"] == pytest.approx(m_ref["td_error"], rel=1e-12)
    assert before == 0.0
    moved = max((p - q).abs().max().item() for p, q in zip(f1.parameters(), grad_net(actor).parameters()))
    assert moved > 1e-3  # the update did something
    assert max_diff(f1, f2) < 1e-12


@pytest.mark.parametrize("net_kwargs", [{"activation": nn.Tanh}, {"input_norm": False, "hidden": (7,)}])
@pytest.mark.parametrize("minibatch", [None, 1, 16])
def test_other_layers_and_minibatch_sizes(actor, net_kwargs, minibatch):
    (f1, ref), (f2, flat) = pair(actor, minibatch=minibatch, **net_kwargs)
    batch = transitions(23)
    for _ in range(2):
        ref(batch), flat(batch)
        ref.end_iteration(), flat.end_iteration()
    assert max_diff(f1, f2) < 1e-12


def test_parameters_become_views_of_one_buffer_with_their_values(actor):
    f = grad_net(actor)
    values = [p.detach().clone() for p in f.parameters()]
    params = list(f.parameters())
    FlatMLPTD(StateDistGradLoss(f, actor), lr=1e-3)
    assert all(p is q for p, q in zip(params, f.parameters()))
    assert all(torch.equal(p, v) for p, v in zip(f.parameters(), values))
    storages = {p.untyped_storage().data_ptr() for p in f.parameters()}
    assert len(storages) == 1


def test_a_checkpoint_resumes_across_the_two_updaters(actor):
    batch = transitions()
    (f1, ref), (f2, flat) = pair(actor)
    ref(batch), ref.end_iteration()
    flat(batch), flat.end_iteration()
    # swap their optimiser states: each continues from the other's
    ref_state, flat_state = ref.state_dict(), flat.state_dict()
    flat.load_state_dict(ref_state)
    ref.load_state_dict(flat_state)
    assert flat.lr == pytest.approx(ref.optimizer.param_groups[0]["lr"])
    for _ in range(2):
        ref(batch), flat(batch)
        ref.end_iteration(), flat.end_iteration()
    assert max_diff(f1, f2) < 1e-12
    # a round trip through torch.save keeps the step count and the averages
    flat2 = FlatMLPTD(StateDistGradLoss(grad_net(actor), actor), lr=1.0)
    flat2.load_state_dict(flat.state_dict())
    assert flat2.steps == flat.steps == ref.optimizer.state[next(iter(ref.optimizer.state))]["step"].item()


def test_moving_f_after_building_is_an_error(actor):
    f = grad_net(actor)
    td = FlatMLPTD(StateDistGradLoss(f, actor), lr=1e-3)
    with torch.no_grad():
        f.module[1][0].weight.data = f.module[1][0].weight.detach().clone()
    with pytest.raises(RuntimeError, match="moved or replaced"):
        td(transitions())


def test_unsupported_networks_name_why_and_auto_falls_back(actor):
    P = num_parameters(actor)
    f = TensorDictModule(nn.Sequential(nn.Linear(OBS, 8), nn.LayerNorm(8), nn.Linear(8, P)).to(DT),
                         in_keys=["observation"], out_keys=["state_dist_grad"])
    loss = StateDistGradLoss(f, actor)
    assert "LayerNorm" in flat_mlp_support(loss)
    with pytest.raises(TypeError, match="LayerNorm"):
        FlatMLPTD(loss, lr=1e-3)
    with pytest.raises(TypeError, match="LayerNorm"):
        make_minibatch_td(loss, lr=1e-3, implementation="flat")
    assert isinstance(make_minibatch_td(loss, lr=1e-3), MinibatchTD)
    assert isinstance(make_minibatch_td(StateDistGradLoss(grad_net(actor), actor), lr=1e-3), FlatMLPTD)
    assert isinstance(make_minibatch_td(StateDistGradLoss(grad_net(actor), actor), lr=1e-3,
                                        implementation="autograd"), MinibatchTD)
    with pytest.raises(ValueError, match="compile=True needs the flat"):
        make_minibatch_td(loss, lr=1e-3, compile=True)
    assert "reduction" in flat_mlp_support(StateDistGradLoss(grad_net(actor), actor, reduction="none"))


@pytest.mark.parametrize("bad, error, match", [
    ("nan_obs", ValueError, "'observation' holds 1 NaN"),
    ("nan_next", ValueError, r"\('next', 'observation'\) holds 1 NaN"),
    ("negative_weight", ValueError, "'w' holds negative"),
    ("no_next", KeyError, "next"),
    ("wrong_shape", ValueError, r"must have shape \[37, 6\]"),
])
def test_bad_input_is_named(actor, bad, error, match):
    f = grad_net(actor)
    loss = StateDistGradLoss(f, actor)
    loss.set_keys(weight="w")
    td = FlatMLPTD(loss, lr=1e-3, minibatch=8)
    batch = transitions()
    if bad == "nan_obs":
        batch["observation"][3, 2] = float("nan")
    elif bad == "nan_next":
        batch["next", "observation"][30, 0] = float("nan")
    elif bad == "negative_weight":
        batch["w"][5] = -1.0
    elif bad == "no_next":
        del batch["next"]
    elif bad == "wrong_shape":
        batch["observation"] = batch["observation"][:, :1].expand(37, 6)[:, :5].contiguous()
        batch["next", "observation"] = batch["observation"]
    with pytest.raises(error, match=match):
        td(batch)
        td.end_iteration()


def test_divergence_raises_at_the_end_of_the_iteration(actor):
    f = grad_net(actor)
    td = FlatMLPTD(StateDistGradLoss(f, actor), lr=1e6, minibatch=2)
    batch = transitions()
    batch["observation"] *= 1e200
    batch["next", "observation"] *= 1e200
    td(batch)  # no host sync inside the loop: the check comes once, here
    with pytest.raises(TDDivergenceError, match="diverged"):
        td.end_iteration()


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("g++") is None and shutil.which("cc") is None, reason="no C++ compiler")
def test_compiled_step_agrees_with_the_eager_one(actor):
    batch = transitions(40)
    fs, tds = [], []
    for compile in (False, True):
        f = grad_net(actor, hidden=(6,))
        loss = StateDistGradLoss(f, actor)
        loss.set_keys(weight="w")
        fs.append(f)
        tds.append(FlatMLPTD(loss, lr=1e-2, minibatch=8, lr_decay=0.5, compile=compile))
    for _ in range(2):
        for td in tds:
            td(batch)
        m = [td.end_iteration()["td_error"] for td in tds]
        assert m[1] == pytest.approx(m[0], rel=1e-10)
    assert tds[1].lr == tds[0].lr == pytest.approx(0.0025)
    assert max_diff(*fs) < 1e-10


def test_strided_inputs_give_the_same_update(actor):
    """Observations, weights and masks that are views with strides (a column slice, a transpose) work."""
    (f1, ref), (f2, flat) = pair(actor, {"weight": "w", "mask": "valid"}, input_norm=False)
    batch = transitions(21)
    wide = torch.randn(21, 2 * OBS, dtype=DT)
    batch["observation"] = wide[:, ::2]
    batch["next", "observation"] = torch.randn(OBS, 21, dtype=DT).t()
    batch["w"] = torch.rand(21, 2, dtype=DT)[:, 0]
    assert not batch["observation"].is_contiguous() and not batch["w"].is_contiguous()
    ref(batch), flat(batch)
    ref.end_iteration(), flat.end_iteration()
    assert max_diff(f1, f2) < 1e-12


def _captured_pair(actor, device="cpu"):
    fs, tds = [], []
    for graph in (False, True):
        f = grad_net(actor, hidden=(6,)).to(device)
        loss = StateDistGradLoss(f, actor.to(device))
        loss.set_keys(weight="w", mask="valid")
        fs.append(f)
        tds.append(FlatMLPTD(loss, lr=1e-2, minibatch=8, lr_decay=0.5, cuda_graph=graph))
    return fs, tds


@pytest.mark.parametrize("device", ["cpu", pytest.param("cuda", marks=pytest.mark.skipif(
    not torch.cuda.is_available(), reason="no CUDA device"))])
def test_recorded_step_agrees_with_the_eager_one(actor, device):
    """cuda_graph=True: full minibatches through CapturedStep's static buffers (recorded on CUDA), the short
    last one eager, the learning rate from a device tensor; three iterations with a decaying rate."""
    fs, tds = _captured_pair(actor, device)
    batch = transitions(37).to(device)  # 4 full minibatches (through the recorded step) and one of 5
    for _ in range(3):
        assert tds[0](batch) == tds[1](batch) == {"td_steps": 5}
        m = [td.end_iteration()["td_error"] for td in tds]
        assert m[1] == pytest.approx(m[0], rel=1e-10)
    assert tds[1].lr == tds[0].lr == pytest.approx(0.00125)
    assert tds[1].steps == tds[0].steps == 15
    moved = max((p - q).abs().max().item() for p, q in zip(fs[0].parameters(), grad_net(actor, hidden=(6,)).parameters()))
    assert moved > 1e-3
    assert max_diff(*fs) < 1e-12
    captured = tds[1]._captured[8]
    assert captured.calls == 12 and captured.captured == (device == "cuda")
    # the step count and the averages survive a checkpoint into a fresh recorded updater
    fresh = FlatMLPTD(StateDistGradLoss(grad_net(actor, hidden=(6,)).to(device), actor), lr=1.0, cuda_graph=True)
    fresh.load_state_dict(tds[1].state_dict())
    assert fresh.steps == 15 and fresh.lr == pytest.approx(0.00125)
    assert fresh._lr_tensor.item() == pytest.approx(0.00125)


def test_captured_step_names_a_changed_input():
    from torchrl_sail.updaters.captured_step import CapturedStep

    w = torch.zeros(3)
    step = CapturedStep(lambda x, y: w.add_(x), [torch.empty(3), None])
    step(torch.ones(3), None)
    assert w.tolist() == [1.0, 1.0, 1.0]
    with pytest.raises(ValueError, match=r"input 0 has shape \[4\]"):
        step(torch.ones(4), None)
    with pytest.raises(ValueError, match="input 1 was None when the step was built"):
        step(torch.ones(3), torch.ones(3))
    with pytest.raises(TypeError, match="expected 2 inputs"):
        step(torch.ones(3))
    with pytest.raises(ValueError, match="compile and cuda_graph"):
        FlatMLPTD(StateDistGradLoss(grad_net(make_gaussian_actor(OBS, ACT, hidden=(4,)).to(DT)),
                                    make_gaussian_actor(OBS, ACT, hidden=(4,)).to(DT)), lr=1e-3,
                  compile=True, cuda_graph=True)
