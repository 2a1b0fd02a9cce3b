"""The neural path runs with parameters and data on the configured device.

Every piece built with ``device=`` (or moved there) gives outputs on that device, equal to
what the default (CPU) build gives: bit-identical on an explicit CPU device, equal up to
float tolerance on CUDA.
"""
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictSequential
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_sail.data import OffPolicyWeights, emphatic_trace
from torchrl_sail.modules import (
    HeldGaussianExploration,
    make_gaussian_actor,
    make_mlp_grad_net,
    make_tabular_actor,
    make_tabular_grad_net,
)
from torchrl_sail.scores import FuncScore, GaussianMLPScore, TabularSoftmaxScore

DEVICES = [
    pytest.param(torch.device("cpu"), id="cpu"),
    pytest.param(torch.device("cuda"), id="cuda",
                 marks=pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device on this machine")),
]


def check(out: torch.Tensor, ref: torch.Tensor, device: torch.device) -> None:
    """``out`` lies on ``device`` and equals the default-device ``ref``."""
    assert out.device.type == device.type, (out.device, device)
    assert ref.device.type == "cpu"
    assert out.dtype == ref.dtype and out.shape == ref.shape
    if device.type == "cpu":
        assert torch.equal(out, ref)
    else:
        assert torch.allclose(out.cpu(), ref, rtol=1e-4, atol=1e-5)


def gaussian_batch(n=6, obs=5, act=2, seed=0):
    gen = torch.Generator().manual_seed(seed)
    return TensorDict({"observation": torch.randn(n, obs, generator=gen),
                       "action": torch.randn(n, act, generator=gen)}, [n])


def tabular_batch(n=12, S=4, A=3, seed=0):
    gen = torch.Generator().manual_seed(seed)
    s = torch.randint(S, (n,), generator=gen)
    a = torch.randint(A, (n,), generator=gen)
    done = torch.zeros(n, 1, dtype=torch.bool)
    done[n // 2 - 1] = True
    return TensorDict({"observation": s, "action": a, "action_log_prob": torch.full((n,), -1.0986),
                       "next": {"observation": torch.roll(s, -1), "done": done}}, [n])


@pytest.mark.parametrize("device", DEVICES)
def test_gaussian_actor_scores_and_grad_net_follow_the_device(device):
    torch.manual_seed(3)
    actor_ref = make_gaussian_actor(5, 2, hidden=(8,), std=0.3, learn_std=True)
    torch.manual_seed(3)
    actor = make_gaussian_actor(5, 2, hidden=(8,), std=0.3, learn_std=True, device=device)
    assert all(p.device.type == device.type for p in actor.parameters())
    assert all(b.device.type == device.type for b in actor.buffers())
    assert actor.spec.device.type == device.type
    actor.module[0].module.input_norm.set_(torch.tensor([0.1] * 5), torch.tensor([2.0] * 5))  # CPU statistics
    actor_ref.module[0].module.input_norm.set_(torch.tensor([0.1] * 5), torch.tensor([2.0] * 5))

    td_ref = gaussian_batch()
    td = td_ref.to(device)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        check(actor(td.clone())["action"], actor_ref(td_ref.clone())["action"], device)
    check(actor.get_dist(td.clone()).log_prob(td["action"]), actor_ref.get_dist(td_ref.clone()).log_prob(td_ref["action"]),
          device)

    closed = GaussianMLPScore(actor)(td)
    check(closed, GaussianMLPScore(actor_ref)(td_ref), device)
    check(FuncScore(actor)(td), FuncScore(actor_ref)(td_ref), device)
    assert closed.shape == (6, (5 * 8 + 8) + (8 * 2 + 2) + 2)

    torch.manual_seed(4)
    f_ref = make_mlp_grad_net(5, closed.shape[-1], hidden=(16,), zero_last=False, input_norm=True)
    torch.manual_seed(4)
    f = make_mlp_grad_net(5, closed.shape[-1], hidden=(16,), zero_last=False, input_norm=True, device=device)
    for norm in (f.module[0], f_ref.module[0]):
        norm.set_(torch.linspace(-1, 1, 5), torch.full((5,), 0.5))
    check(f(td.clone())["state_dist_grad"], f_ref(td_ref.clone())["state_dist_grad"], device)


@pytest.mark.parametrize("device", DEVICES)
def test_held_exploration_follows_the_device(device):
    torch.manual_seed(5)
    actor_ref = make_gaussian_actor(5, 2, hidden=(8,), std=0.5)
    torch.manual_seed(5)
    actor = make_gaussian_actor(5, 2, hidden=(8,), std=0.5, device=device)
    policy_ref = TensorDictSequential(actor_ref.module[0], HeldGaussianExploration(hold=2, seed=7))
    policy = TensorDictSequential(actor.module[0], HeldGaussianExploration(hold=2, seed=7))
    obs = torch.randn(4, 5)
    with set_exploration_type(ExplorationType.RANDOM):
        for t in range(3):
            td_ref = TensorDict({"observation": obs, "step_count": torch.full((4, 1), t)}, [4])
            check(policy(td_ref.to(device))["action"], policy_ref(td_ref)["action"], device)
    assert policy[1].held_noise.device.type == device.type


@pytest.mark.parametrize("device", DEVICES)
def test_tabular_pieces_and_offpolicy_weights_follow_the_device(device):
    logits = torch.randn(4, 3, generator=torch.Generator().manual_seed(1))
    target_ref = make_tabular_actor(4, 3, logits)
    target = make_tabular_actor(4, 3, logits, device=device)
    td_ref = tabular_batch()
    td = td_ref.to(device)

    check(TabularSoftmaxScore(target)(td), TabularSoftmaxScore(target_ref)(td_ref), device)
    for kwargs in ({}, {"mode": "rho", "truncation": 1.5}, {"mode": "none"}, {"beta": 0.8, "trace_clip": None}):
        check(OffPolicyWeights(target, **kwargs).weights(td), OffPolicyWeights(target_ref, **kwargs).weights(td_ref),
              device)
    # a collector stream [N, T] carried across two calls
    td2_ref, td2 = td_ref.reshape(2, 6), td.reshape(2, 6)
    stream_ref, stream = OffPolicyWeights(target_ref, carry=True), OffPolicyWeights(target, carry=True)
    for sl in (slice(0, 4), slice(4, 6)):
        check(stream.weights(td2[:, sl]), stream_ref.weights(td2_ref[:, sl]), device)
    check(emphatic_trace(torch.full((2, 4), 2.0, device=device), torch.eye(2, 4, dtype=torch.bool), beta=0.5),
          emphatic_trace(torch.full((2, 4), 2.0), torch.eye(2, 4, dtype=torch.bool), beta=0.5), device)

    f_ref = make_tabular_grad_net(4, 12)
    f = make_tabular_grad_net(4, 12, device=device)
    with torch.no_grad():
        table = torch.randn(4, 12, generator=torch.Generator().manual_seed(2))
        f_ref.module.table.copy_(table)
        f.module.table.copy_(table)
    check(f(td.clone())["state_dist_grad"], f_ref(td_ref.clone())["state_dist_grad"], device)
    weights = torch.rand(12, generator=torch.Generator().manual_seed(3))
    check(f.module.weighted_mean(td["observation"]), f_ref.module.weighted_mean(td_ref["observation"]), device)
    check(f.module.weighted_mean(td["observation"], weights.to(device)),
          f_ref.module.weighted_mean(td_ref["observation"], weights), device)


def test_no_tensor_is_left_on_the_cpu_meta_device():
    """Without a GPU: on the ``meta`` device a tensor created on the CPU inside a module
    meets meta tensors and raises, so this catches a missing ``device=`` on any machine.
    (Only the pieces without data-dependent checks, which meta tensors cannot answer.)"""
    meta = torch.device("meta")
    actor = make_gaussian_actor(5, 2, hidden=(8,), learn_std=True, device=meta)
    td = gaussian_batch().to(meta)
    for score in (GaussianMLPScore(actor), FuncScore(actor)):
        out = score(td)
        assert out.device == meta and out.shape == (6, 68)
    assert make_mlp_grad_net(5, 10, input_norm=True, device=meta)(td.clone())["state_dist_grad"].device == meta

    target = make_tabular_actor(4, 3, device=meta)
    ttd = tabular_batch().to(meta)
    assert TabularSoftmaxScore(target)(ttd).device == meta
    assert OffPolicyWeights(target, mode="none").weights(ttd).device == meta
    f = make_tabular_grad_net(4, 12, device=meta)
    assert f.module.weighted_mean(ttd["observation"]).device == meta
    assert f.module.weighted_mean(ttd["observation"], torch.ones(12, device=meta)).device == meta
    ratio = torch.ones(2, 4, device=meta)
    assert emphatic_trace(ratio, torch.eye(2, 4, dtype=torch.bool), beta=0.5).device == meta
    assert emphatic_trace(ratio, torch.eye(2, 4, dtype=torch.bool), beta=0.5,
                          initial_trace=torch.ones(2), initial_ratio=torch.ones(2)).device == meta
