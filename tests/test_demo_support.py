"""The support-restricted state term: DemoStateSupport's weights, SAILLoss's weighted term, SAILStep's plumbing."""
from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from test_gym_domain import gym_app

from torchrl_sail.app import compose_config, run_app
from torchrl_sail.config import ConfigError
from torchrl_sail.modules import make_gaussian_actor, make_mlp_grad_net, make_tabular_actor, make_tabular_grad_net
from torchrl_sail.objectives import SAILLoss, StateDistGradLoss
from torchrl_sail.trainer import SAILStep
from torchrl_sail.updaters import DemoStateSupport, SequentialTabularTD, StateDistMean


def _obs(rows):
    return TensorDict({"observation": torch.tensor(rows, dtype=torch.float32)}, [len(rows)])


def test_weights_are_the_kernel_of_the_nearest_distance_in_demo_std_units():
    demos = _obs([[0.0, 0.0], [2.0, 0.0], [4.0, 4.0]])
    support = DemoStateSupport(demos, radius=0.5, decay=0.0)
    std = demos["observation"].std(0, unbiased=False)
    states = torch.tensor([[0.0, 0.0], [2.0, 1.0]])
    w = support.update(_obs(states.tolist()))
    expected = []
    for s in demos["observation"]:
        d = ((states - s) / std).norm(dim=1).min()
        expected.append(math.exp(-0.5 * float(d / 0.5) ** 2))
    torch.testing.assert_close(w, torch.tensor(expected), rtol=1e-5, atol=1e-7)
    assert w[0] == pytest.approx(1.0) and 0.1 < w[1] < 0.9 and w[2] < 1e-2


def test_running_average_starts_at_the_first_update_and_decays_toward_the_next():
    demos = _obs([[0.0], [1.0]])
    support = DemoStateSupport(demos, radius=0.1, decay=0.75)
    assert torch.equal(support(), torch.ones(2))  # before any update: the paper's term
    first = support.update(_obs([[0.0]])).clone()
    torch.testing.assert_close(first, torch.tensor([1.0, 0.0]))
    second = support.update(_obs([[1.0]]))
    torch.testing.assert_close(second, 0.75 * first + 0.25 * torch.tensor([0.0, 1.0]))
    torch.testing.assert_close(support(torch.tensor([1, 1, 0])), second[[1, 1, 0]])


def test_state_dict_round_trips():
    demos = _obs([[0.0], [1.0], [3.0]])
    support = DemoStateSupport(demos, radius=1.0)
    support.update(_obs([[0.5], [2.9]]))
    other = DemoStateSupport(demos, radius=1.0)
    other.load_state_dict(support.state_dict())
    assert torch.equal(other(), support())


@pytest.mark.parametrize("kwargs, match", [({"radius": 0.0}, "radius must be > 0"),
                                           ({"radius": 1.0, "decay": 1.0}, r"decay must lie in \[0, 1\)")])
def test_bad_options_are_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        DemoStateSupport(_obs([[0.0]]), **kwargs)


def test_bad_states_are_errors():
    support = DemoStateSupport(_obs([[0.0, 1.0], [1.0, 0.0]]), radius=1.0)
    with pytest.raises(KeyError, match="observation"):
        support.update(TensorDict({"obs": torch.zeros(3, 2)}, [3]))
    with pytest.raises(ValueError, match="NaN"):
        support.update(_obs([[float("nan"), 0.0]]))
    with pytest.raises(ValueError, match="empty"):
        DemoStateSupport(TensorDict({"observation": torch.zeros(0, 2)}, [0]), radius=1.0)


def _gaussian_loss(seed=0):
    gen = torch.Generator().manual_seed(seed)
    actor = make_gaussian_actor(3, 2, hidden=(8,), std=0.5)
    f = make_mlp_grad_net(3, sum(p.numel() for p in actor.parameters()), hidden=(8,))
    mu = StateDistMean(f)
    loss = SAILLoss(actor, f, state_dist_mean=mu)
    demos = TensorDict({"observation": torch.randn(6, 3, generator=gen),
                        "action": torch.rand(6, 2, generator=gen) * 2 - 1}, [6])
    mu.update(TensorDict({"observation": torch.randn(10, 3, generator=gen)}, [10]))
    return loss, demos


def _state_grad(loss, demos):
    state = loss(demos)["loss_state"]
    return torch.cat([g.reshape(-1) for g in torch.autograd.grad(state, list(loss.parameters()))])


def test_weighted_state_term_is_the_weighted_mean_of_the_rows():
    loss, demos = _gaussian_loss()
    plain = _state_grad(loss, demos)
    loss.set_keys(state_weight="w")
    assert "w" in loss.in_keys
    ones = _state_grad(loss, demos.set("w", torch.ones(6)))
    torch.testing.assert_close(ones, plain)
    w = torch.tensor([1.0, 0.0, 0.5, 0.0, 2.0, 0.25])
    weighted = _state_grad(loss, demos.set("w", w))
    with torch.no_grad():
        rows = loss.grad_net(demos.select("observation").copy())["state_dist_grad"] - loss.mu
    torch.testing.assert_close(weighted, -(w[:, None] * rows).mean(0), rtol=1e-5, atol=1e-6)
    # a zero weight removes that state: the term equals the kept states' sum over all N
    keep = torch.tensor([0, 2, 4, 5])
    loss.set_keys(state_weight=None)
    kept = _state_grad(loss, demos[keep].exclude("w")) * len(keep) / 6
    plain_lik = loss(demos.exclude("w"))["loss_likelihood"]
    loss.set_keys(state_weight="w")
    torch.testing.assert_close(_state_grad(loss, demos.set("w", (w > 0).float())), kept, rtol=1e-5, atol=1e-6)
    # the likelihood term does not see the weights
    torch.testing.assert_close(loss(demos)["loss_likelihood"], plain_lik)


@pytest.mark.parametrize("reduction", ["sum", "none"])
def test_weights_under_the_other_reductions(reduction):
    loss, demos = _gaussian_loss(1)
    loss.reduction = reduction
    w = torch.tensor([0.0, 1.0, 0.5, 0.0, 1.0, 0.3])
    loss.set_keys(state_weight="w")
    out = loss(demos.set("w", w))["loss_state"]
    with torch.no_grad():
        rows = loss.grad_net(demos.select("observation").copy())["state_dist_grad"] - loss.mu
        theta = torch.cat([p.reshape(-1) for p in loss.parameters()])
    per_row = -(w[:, None] * rows) @ theta
    torch.testing.assert_close(out, per_row.sum() if reduction == "sum" else per_row, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("value, match", [(torch.ones(6, 1), "one weight per demonstrated state"),
                                          (torch.full((6,), -1.0), "negative"),
                                          (torch.full((6,), float("nan")), "NaN")])
def test_bad_weights_are_errors(value, match):
    loss, demos = _gaussian_loss()
    loss.set_keys(state_weight="w")
    with pytest.raises(KeyError, match="'w'"):
        loss(demos)
    with pytest.raises(ValueError, match=match):
        loss(demos.set("w", value))


def _tabular_step(support=True):
    S, A = 4, 2
    actor = make_tabular_actor(S, A, torch.zeros(S, A))
    f = make_tabular_grad_net(S, S * A)
    mu = StateDistMean(f)
    objective = SAILLoss(actor, f, state_dist_mean=mu)
    td = SequentialTabularTD(StateDistGradLoss(f, actor), lr=0.5)
    demos = TensorDict({"observation": torch.tensor([0, 1, 2, 3]), "action": torch.tensor([0, 1, 0, 1])}, [4])
    sup = None
    if support:
        objective.set_keys(state_weight="support")
        sup = DemoStateSupport(TensorDict({"observation": demos["observation"].float()[:, None]}, [4]),
                               radius=0.1, decay=0.0)
    return SAILStep(td, objective, torch.optim.SGD(objective.parameters(), lr=1.0), demos, grad_net=f,
                    demo_support=sup), demos, f


def test_step_needs_the_weight_key_and_one_weight_per_pair():
    step, demos, f = _tabular_step(support=False)
    sup = DemoStateSupport(TensorDict({"observation": torch.zeros(4, 1)}, [4]), radius=1.0)
    with pytest.raises(ValueError, match="state_weight key"):
        SAILStep(step.td_updater, step.objective, step.policy_optimizer, demos, demo_support=sup)
    step.objective.set_keys(state_weight="support")
    short = DemoStateSupport(TensorDict({"observation": torch.zeros(3, 1)}, [3]), radius=1.0)
    with pytest.raises(ValueError, match="3 weights for 4"):
        SAILStep(step.td_updater, step.objective, step.policy_optimizer, demos, demo_support=short)


def test_step_writes_the_weights_into_the_batch_and_checkpoints_them():
    step, demos, f = _tabular_step()
    assert torch.equal(step.demo_batch()["support"], torch.ones(4))  # before any update
    # the f_w the objective reads is tabular with integer states; the support reads a float copy
    states = TensorDict({"observation": torch.tensor([[0.0], [3.0]])}, [2])
    step.demo_support.update(states)
    batch = step.demo_batch()
    torch.testing.assert_close(batch["support"], torch.tensor([1.0, 0.0, 0.0, 1.0]))
    assert "support" not in step.demonstrations.keys()  # the stored demonstrations are not written
    assert float(step.policy_step()["support_mass"]) == pytest.approx(0.5)
    fresh, _, _ = _tabular_step()
    fresh.load_state_dict(step.state_dict())
    assert torch.equal(fresh.demo_support(), step.demo_support())
    plain, _, _ = _tabular_step(support=False)
    with pytest.raises(ValueError, match="written with a demo_support"):
        plain.load_state_dict(step.state_dict())


def test_state_support_is_refused_on_a_tabular_domain(tmp_path):
    with pytest.raises(ConfigError, match="algo.state_support weighs demonstrated states by their distance"):
        run_app(compose_config(["domain=racetrack_quick", "algo=sail", "trainer.progress=false", "logger.backend=none",
                                "algo.state_support=1.0"]), str(tmp_path))


@pytest.mark.slow
def test_a_gym_run_restricts_its_state_term_and_checkpoints_the_weights(swingup_demos, tmp_path):
    gym_app(tmp_path, "algo=sail_reuse", f"demos.path={swingup_demos}", "trainer.iterations=3",
            "trainer.eval_interval=0", "eval.episodes=1", "domain.bc_epochs=5", "algo.state_support=0.5",
            "algo.state_support_decay=0.5", "trainer.checkpoint_interval=3")
    step = torch.load(tmp_path / "checkpoint.pt", weights_only=False)["step"]
    w = step["demo_support"]["weights"]
    assert bool(step["demo_support"]["initialised"]) and w.shape == (400,)  # 2 episodes of 200 steps
    assert 0.0 <= float(w.min()) and float(w.max()) <= 1.0 and float(w.max()) > 0.0


def test_a_decay_without_the_radius_is_an_error(tmp_path):
    with pytest.raises(ConfigError, match="state_support_decay=0.5 is read only with algo.state_support set"):
        run_app(compose_config(["domain=racetrack_quick", "algo=sail", "trainer.progress=false", "logger.backend=none",
                                "algo.state_support_decay=0.5"]), str(tmp_path))
