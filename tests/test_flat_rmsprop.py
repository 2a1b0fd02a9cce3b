"""FlatRMSprop: the same update as torch.optim.RMSprop, on one flat buffer, with loud errors."""
from __future__ import annotations

import copy
import shutil

import pytest
import torch
from tensordict import TensorDict
from torch import nn

from torchrl_sail.modules import make_gaussian_actor, make_mlp_grad_net
from torchrl_sail.objectives import StateDistGradLoss
from torchrl_sail.optim import FlatRMSprop
from torchrl_sail.scores import GaussianMLPScore

has_compiler = shutil.which("g++") is not None or shutil.which("cc") is not None


def _net(seed: int = 0) -> nn.Module:
    torch.manual_seed(seed)
    return nn.Sequential(nn.Linear(5, 7), nn.Tanh(), nn.Linear(7, 3)).double()


def _steps(net, opt, xs, zero=lambda opt, net: opt.zero_grad()):
    for x in xs:
        zero(opt, net)
        net(x).pow(2).sum().backward()
        opt.step()


def _max_diff(a: nn.Module, b: nn.Module) -> float:
    return max((p - q).abs().max().item() for p, q in zip(a.parameters(), b.parameters()))


@pytest.mark.parametrize("lr,alpha,eps", [(1e-2, 0.99, 1e-8), (3e-1, 0.5, 1e-3)])
def test_same_update_as_torch_rmsprop(lr, alpha, eps):
    xs = [torch.randn(4, 5, dtype=torch.float64, generator=torch.Generator().manual_seed(i)) for i in range(20)]
    a, b = _net(), _net()
    ref, flat = torch.optim.RMSprop(a.parameters(), lr=lr, alpha=alpha, eps=eps), FlatRMSprop(b.parameters(), lr=lr, alpha=alpha, eps=eps)
    _steps(a, ref, xs[:10])
    _steps(b, flat, xs[:10])
    for opt in (ref, flat):  # a scheduler's way of changing lr
        opt.param_groups[0]["lr"] = lr / 3
    _steps(a, ref, xs[10:])
    _steps(b, flat, xs[10:])
    assert _max_diff(a, b) < 1e-13
    assert _max_diff(_net(), a) > 1e-3  # they moved
    for p, q in zip(a.parameters(), b.parameters()):
        assert torch.allclose(ref.state[p]["square_avg"], flat.state[q]["square_avg"], rtol=1e-12, atol=0)


def test_parameters_and_gradients_live_in_one_buffer():
    net = _net()
    before = [p.detach().clone() for p in net.parameters()]
    opt = FlatRMSprop(net.parameters(), lr=0.1)
    for p, q in zip(net.parameters(), before):
        assert torch.equal(p, q)  # moving into the buffer keeps the values
    net(torch.randn(3, 5, dtype=torch.float64)).sum().backward()
    ptrs = sorted(p.grad.data_ptr() for p in net.parameters())
    item = torch.finfo(torch.float64).bits // 8
    sizes = [p.numel() for p in sorted(net.parameters(), key=lambda p: p.grad.data_ptr())]
    assert all(ptrs[i + 1] - ptrs[i] == sizes[i] * item for i in range(len(ptrs) - 1))  # contiguous, in order
    opt.zero_grad(set_to_none=True)
    assert all(p.grad is not None and not p.grad.any() for p in net.parameters())


def test_module_zero_grad_replacing_grad_is_tolerated():
    """module.zero_grad() sets .grad to None; backward then makes new tensors: step copies them in."""
    xs = [torch.randn(4, 5, dtype=torch.float64, generator=torch.Generator().manual_seed(i)) for i in range(6)]
    a, b = _net(), _net()
    ref, flat = torch.optim.RMSprop(a.parameters(), lr=0.05), FlatRMSprop(b.parameters(), lr=0.05)
    _steps(a, ref, xs, zero=lambda opt, net: net.zero_grad())
    _steps(b, flat, xs, zero=lambda opt, net: net.zero_grad())
    assert _max_diff(a, b) < 1e-13


def test_state_dict_moves_between_flat_and_torch_rmsprop():
    xs = [torch.randn(4, 5, dtype=torch.float64, generator=torch.Generator().manual_seed(i)) for i in range(12)]
    ref_net = _net()
    ref = torch.optim.RMSprop(ref_net.parameters(), lr=0.02)
    _steps(ref_net, ref, xs)
    # FlatRMSprop for 6 steps, its state into torch.optim.RMSprop for 3, back into a new FlatRMSprop for 3
    n1 = _net()
    o1 = FlatRMSprop(n1.parameters(), lr=0.02)
    _steps(n1, o1, xs[:6])
    sd = copy.deepcopy(o1.state_dict())
    assert set(sd["state"][0]) == {"step", "square_avg"} and float(sd["state"][0]["step"]) == 6
    assert sd["state"][0]["step"] is not sd["state"][1]["step"]  # torch.optim.RMSprop increments each in place
    n2 = copy.deepcopy(n1)
    o2 = torch.optim.RMSprop(n2.parameters(), lr=0.02)
    o2.load_state_dict(sd)
    _steps(n2, o2, xs[6:9])
    n3 = copy.deepcopy(n2)
    o3 = FlatRMSprop(n3.parameters(), lr=0.02)
    o3.load_state_dict(o2.state_dict())
    assert float(o3.state_dict()["state"][2]["step"]) == 9
    _steps(n3, o3, xs[9:])
    assert _max_diff(ref_net, n3) < 1e-13


def test_readme_path_with_state_dist_grad_loss_matches_torch_rmsprop():
    """StateDistGradLoss + FlatRMSprop computes the same TD update as with torch.optim.RMSprop (float64)."""
    torch.manual_seed(0)
    actor = make_gaussian_actor(6, 2, hidden=(8,), std=0.3).double()
    nets, opts, losses = [], [], []
    for flat in (False, True):
        torch.manual_seed(1)
        f = make_mlp_grad_net(6, 8 * 6 + 8 + 2 * 8 + 2, hidden=(16, 16), zero_last=False).double()
        loss = StateDistGradLoss(f, actor)
        opts.append((FlatRMSprop if flat else torch.optim.RMSprop)(loss.parameters(), lr=1e-3))
        nets.append(f)
        losses.append(loss)
    g = torch.Generator().manual_seed(2)
    for _ in range(8):
        x = torch.randn(16, 6, dtype=torch.float64, generator=g)
        td = TensorDict({"observation": x, "action": torch.randn(16, 2, dtype=torch.float64, generator=g),
                         "next": {"observation": x + 0.1}}, [16])
        for loss, opt in zip(losses, opts):
            opt.zero_grad()
            loss(td)["loss_state_dist_grad"].backward()
            opt.step()
    assert _max_diff(*nets) < 1e-12
    assert _max_diff(nets[1], make_mlp_grad_net(6, 74, hidden=(16, 16), zero_last=False).double()) > 0


def test_errors_name_the_problem():
    with pytest.raises(ValueError, match="one parameter group"):
        FlatRMSprop([{"params": [nn.Parameter(torch.ones(2))]}, {"params": [nn.Parameter(torch.ones(2))]}])
    with pytest.raises(ValueError, match="one dtype and device"):
        FlatRMSprop([nn.Parameter(torch.ones(2)), nn.Parameter(torch.ones(2, dtype=torch.float64))])
    with pytest.raises(ValueError, match="empty parameter list"):  # torch.optim.Optimizer's own check
        FlatRMSprop([])
    with pytest.raises(ValueError, match="lr must be"):
        FlatRMSprop(_net().parameters(), lr=-1.0)
    with pytest.raises(ValueError, match="alpha must be"):
        FlatRMSprop(_net().parameters(), alpha=1.5)
    with pytest.raises(TypeError):
        FlatRMSprop(_net().parameters(), momentum=0.9)  # not implemented: no silent ignore
    net = _net()
    opt = FlatRMSprop(net.parameters())
    with pytest.raises(ValueError, match="one fixed parameter group"):
        opt.add_param_group({"params": [nn.Parameter(torch.ones(1, dtype=torch.float64))]})
    # a parameter without a gradient
    net[0](torch.randn(2, 5, dtype=torch.float64)).sum().backward()
    net[2].weight.grad = None
    with pytest.raises(RuntimeError, match=r"parameter 2 \(3, 7\) has no gradient"):
        opt.step()
    # a parameter moved out of the buffer
    net2 = _net()
    opt2 = FlatRMSprop(net2.parameters())
    net2[0].weight.data = net2[0].weight.data.clone()
    with pytest.raises(RuntimeError, match="no longer lives in the optimiser's buffer"):
        opt2.step()
    # momentum / centred state
    net3 = _net()
    mom = torch.optim.RMSprop(net3.parameters(), momentum=0.9)
    _steps(net3, mom, [torch.randn(2, 5, dtype=torch.float64)])
    with pytest.raises(ValueError, match="does not implement"):
        FlatRMSprop(_net().parameters()).load_state_dict(mom.state_dict())


@pytest.mark.slow
@pytest.mark.skipif(not has_compiler, reason="no C++ compiler")
def test_compiled_update_agrees_with_the_eager_one():
    """torch.compile of the whole update (TorchRL's sota-script style) gives the eager weights."""
    actor = make_gaussian_actor(6, 2, hidden=(8,), std=0.3)
    P = 8 * 6 + 8 + 2 * 8 + 2
    nets, updates = [], []
    for compiled in (False, True):
        torch.manual_seed(1)
        f = make_mlp_grad_net(6, P, hidden=(16, 16), zero_last=False)
        loss = StateDistGradLoss(f, actor)
        opt = FlatRMSprop(loss.parameters(), lr=1e-3)

        def update(td, loss=loss, opt=opt):
            out = loss(td)
            out["loss_state_dist_grad"].backward()
            opt.step()
            opt.zero_grad()
            return out["td_error"].detach()

        nets.append(f)
        updates.append(torch.compile(update) if compiled else update)
    g = torch.Generator().manual_seed(2)
    for _ in range(5):
        x = torch.randn(16, 6, generator=g)
        td = TensorDict({"observation": x, "action": torch.randn(16, 2, generator=g),
                         "next": {"observation": x + 0.1}}, [16])
        errs = [u(td) for u in updates]
        assert torch.allclose(errs[0], errs[1], rtol=1e-5)
    assert _max_diff(*nets) < 1e-6


@pytest.mark.skipif(not has_compiler, reason="no C++ compiler")
def test_gaussian_mlp_score_compiles_without_graph_breaks():
    actor = make_gaussian_actor(6, 2, hidden=(8,), std=0.3)
    score = GaussianMLPScore(actor)
    td = TensorDict({"observation": torch.randn(5, 6), "action": torch.randn(5, 2)}, [5])
    compiled = torch.compile(score, fullgraph=True)
    assert torch.allclose(compiled(td), score(td), atol=1e-6)
