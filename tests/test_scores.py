"""Per-sample score functions against a per-sample autograd loop."""
from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal

from torchrl_sail.modules import make_gaussian_actor, make_tabular_actor
from torchrl_sail.scores import (
    FuncScore,
    GaussianMLPScore,
    TabularSoftmaxScore,
    make_score_function,
    num_parameters,
)


# --------------------------------------------------------------- helpers
def autograd_scores(actor, td, in_keys, action_key="action"):
    """``[B, P]``: one ``torch.autograd.grad`` of ``log pi(a|s)`` per sample."""
    params = [p for p in actor.parameters() if p.requires_grad]
    rows = []
    for i in range(td.shape[0]):
        tdi = td[i : i + 1].select(*in_keys, action_key).clone()
        dist = actor.get_dist(tdi)
        lp = dist.log_prob(tdi.get(action_key)).sum()
        grads = torch.autograd.grad(lp, params, allow_unused=True)
        rows.append(
            torch.cat([(g if g is not None else torch.zeros_like(p)).reshape(-1) for g, p in zip(grads, params)])
        )
    return torch.stack(rows)


def sample(actor, obs):
    """Actions drawn from the policy (RANDOM exploration, not the mode)."""
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        return actor(TensorDict({"observation": obs}, obs.shape[:1]))


def tanh_normal_actor(in_features=3, action_dim=2, hidden=(8,)):
    net = nn.Sequential(
        MLP(in_features=in_features, out_features=2 * action_dim, num_cells=list(hidden)),
        NormalParamExtractor(),
    )
    module = TensorDictModule(net, in_keys=["observation"], out_keys=["loc", "scale"])
    return ProbabilisticActor(
        module,
        in_keys=["loc", "scale"],
        out_keys=["action"],
        distribution_class=TanhNormal,
        return_log_prob=True,
    )


def mlp_categorical_actor(in_features=3, num_actions=4, hidden=(8,)):
    module = TensorDictModule(
        MLP(in_features=in_features, out_features=num_actions, num_cells=list(hidden)),
        in_keys=["observation"],
        out_keys=["logits"],
    )
    return ProbabilisticActor(
        module,
        in_keys=["logits"],
        out_keys=["action"],
        distribution_class=torch.distributions.Categorical,
        return_log_prob=True,
    )


def assert_scores_close(got, ref, atol):
    assert got.shape == ref.shape
    # the reference must not be trivially zero, or the comparison proves nothing
    assert ref.abs().max() > 1e-2
    torch.testing.assert_close(got, ref, atol=atol, rtol=1e-6 if got.dtype == torch.float64 else 1e-4)


# --------------------------------------------------------------- Categorical
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_tabular_scores_match_autograd(dtype):
    S, A, B = 5, 3, 12
    actor = make_tabular_actor(S, A, torch.randn(S, A)).to(dtype)
    obs = torch.randint(0, S, (B,))
    td = sample(actor, obs)
    ref = autograd_scores(actor, td, ["observation"])
    atol = 1e-10 if dtype == torch.float64 else 1e-6
    closed = TabularSoftmaxScore(actor)(td)
    func = FuncScore(actor)(td)
    assert closed.shape == (B, S * A) == func.shape
    assert_scores_close(closed, ref, atol)
    assert_scores_close(func, ref, atol)
    # only block s is non-zero, and each block sums to 0 (e_a - pi)
    blocks = closed.reshape(B, S, A)
    mask = torch.zeros(B, S, dtype=torch.bool)
    mask[torch.arange(B), obs] = True
    assert blocks[~mask].abs().max() == 0
    torch.testing.assert_close(blocks.sum(-1), torch.zeros(B, S, dtype=dtype), atol=1e-6, rtol=0)


def test_tabular_blocks_agree_with_dense():
    S, A, B = 6, 4, 9
    actor = make_tabular_actor(S, A, torch.randn(S, A))
    td = sample(actor, torch.randint(0, S, (B,)))
    score = TabularSoftmaxScore(actor)
    s, vals = score.blocks(td)
    dense = score(td)
    for i in range(B):
        torch.testing.assert_close(dense[i, s[i] * A : (s[i] + 1) * A], vals[i])
    pi = torch.softmax(_tabular_logits(actor), -1)
    expected = -pi[s]
    expected[torch.arange(B), td["action"]] += 1
    torch.testing.assert_close(vals, expected)


def _tabular_logits(actor):
    from torchrl_sail.modules import TabularSoftmaxPolicy

    (pol,) = [m for m in actor.modules() if isinstance(m, TabularSoftmaxPolicy)]
    return pol.logits.detach()


def test_mlp_categorical_func_score_matches_autograd():
    actor = mlp_categorical_actor().double()
    td = sample(actor, torch.randn(10, 3, dtype=torch.float64))
    assert td["action"].unique().numel() > 1  # actions are sampled, not the mode
    ref = autograd_scores(actor, td, ["observation"])
    got = FuncScore(actor)(td)
    assert got.shape == (10, num_parameters(actor))
    assert_scores_close(got, ref, 1e-10)


# --------------------------------------------------------------- Gaussian
@pytest.mark.parametrize("hidden", [(7,), (6, 5)], ids=["1hidden", "2hidden"])
@pytest.mark.parametrize("activation", ["tanh", "relu"])
@pytest.mark.parametrize("learn_std", [False, True], ids=["fixed_std", "learned_std"])
def test_gaussian_scores_match_autograd(hidden, activation, learn_std):
    in_f, out_f, B = 4, 3, 9
    actor = make_gaussian_actor(in_f, out_f, hidden, activation=activation, std=0.5, learn_std=learn_std).double()
    td = sample(actor, torch.randn(B, in_f, dtype=torch.float64))
    ref = autograd_scores(actor, td, ["observation"])
    closed = GaussianMLPScore(actor)(td)
    func = FuncScore(actor)(td)
    expected_p = sum(p.numel() for p in actor.parameters())
    assert closed.shape == (B, expected_p) == func.shape
    assert_scores_close(closed, ref, 1e-9)
    assert_scores_close(func, ref, 1e-9)
    if learn_std:
        # the log_std columns hold z^2 / sigma^2 - 1, wherever parameters() puts them
        off = 0
        for name, p in actor.named_parameters():
            if name.endswith("log_std"):
                break
            off += p.numel()
        else:
            raise AssertionError("log_std is not a parameter")
        loc, scale = td["loc"], td["scale"]
        z2 = ((td["action"] - loc) / scale) ** 2
        torch.testing.assert_close(closed[:, off : off + out_f], z2 - 1)
    else:
        # a fixed scale is a buffer, not a parameter
        assert all("log_std" not in n for n, _ in actor.named_parameters())


def test_gaussian_closed_form_float32():
    actor = make_gaussian_actor(5, 2, (16, 16), std=0.3, learn_std=True)
    td = sample(actor, torch.randn(32, 5))
    ref = autograd_scores(actor, td, ["observation"])
    assert_scores_close(GaussianMLPScore(actor)(td), ref, 1e-4)


def test_gaussian_closed_form_skips_frozen_parameters():
    actor = make_gaussian_actor(4, 2, (6,), learn_std=True).double()
    first = [m for m in actor.modules() if isinstance(m, nn.Linear)][0]
    first.bias.requires_grad_(False)
    td = sample(actor, torch.randn(7, 4, dtype=torch.float64))
    ref = autograd_scores(actor, td, ["observation"])
    assert ref.shape[-1] == num_parameters(actor)
    assert_scores_close(GaussianMLPScore(actor)(td), ref, 1e-9)
    assert_scores_close(FuncScore(actor)(td), ref, 1e-9)


# --------------------------------------------------------------- TanhNormal
def test_tanh_normal_func_score_matches_autograd():
    actor = tanh_normal_actor().double()
    td = sample(actor, torch.randn(10, 3, dtype=torch.float64))
    assert td["action"].abs().max() < 1
    ref = autograd_scores(actor, td, ["observation"])
    got = FuncScore(actor)(td)
    assert got.shape == (10, num_parameters(actor))
    assert_scores_close(got, ref, 1e-8)


# --------------------------------------------------------------- batch dims
@pytest.mark.parametrize("kind", ["tabular", "gaussian", "tanh"])
def test_leading_batch_dims(kind):
    B1, B2 = 3, 4
    if kind == "tabular":
        actor = make_tabular_actor(5, 3, torch.randn(5, 3))
        obs = torch.randint(0, 5, (B1 * B2,))
    elif kind == "gaussian":
        actor = make_gaussian_actor(4, 2, (6,), learn_std=True)
        obs = torch.randn(B1 * B2, 4)
    else:
        actor = tanh_normal_actor(in_features=4)
        obs = torch.randn(B1 * B2, 4)
    flat = sample(actor, obs).select("observation", "action")
    score = make_score_function(actor)
    P = score.num_params
    out2d = score(flat.reshape(B1, B2))
    assert out2d.shape == (B1, B2, P)
    ref = autograd_scores(actor, flat, ["observation"])
    torch.testing.assert_close(out2d.reshape(B1 * B2, P), ref, atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(out2d[1, 2], ref[1 * B2 + 2], atol=1e-4, rtol=1e-4)
    # a single transition with batch size []
    single = score(flat[5])
    assert single.shape == (P,)
    torch.testing.assert_close(single, ref[5], atol=1e-4, rtol=1e-4)


# --------------------------------------------------------------- dispatch
def test_make_score_function_dispatch():
    assert isinstance(make_score_function(make_tabular_actor(3, 2)), TabularSoftmaxScore)
    assert isinstance(make_score_function(make_gaussian_actor(3, 2, (4,))), GaussianMLPScore)
    assert isinstance(make_score_function(make_gaussian_actor(3, 2, (4,), learn_std=True)), GaussianMLPScore)
    assert type(make_score_function(tanh_normal_actor())) is FuncScore
    assert type(make_score_function(mlp_categorical_actor())) is FuncScore
    assert type(make_score_function(make_tabular_actor(3, 2), method="func")) is FuncScore
    assert type(make_score_function(make_gaussian_actor(3, 2, (4,)), method="func")) is FuncScore
    assert isinstance(make_score_function(make_gaussian_actor(3, 2, (4,)), method="closed_form"), GaussianMLPScore)
    with pytest.raises(TypeError, match="closed-form"):
        make_score_function(tanh_normal_actor(), method="closed_form")
    with pytest.raises(ValueError, match="method"):
        make_score_function(make_tabular_actor(3, 2), method="exact")


def test_closed_forms_reject_other_actors():
    with pytest.raises(TypeError, match="TabularSoftmaxPolicy"):
        TabularSoftmaxScore(make_gaussian_actor(3, 2, (4,)))
    with pytest.raises(TypeError, match="GaussianMLP"):
        GaussianMLPScore(tanh_normal_actor())


@pytest.mark.parametrize("kind", ["tabular", "gaussian", "tanh"])
def test_missing_action_key_raises(kind):
    if kind == "tabular":
        actor, obs = make_tabular_actor(4, 2), torch.tensor([0, 1, 2])
    elif kind == "gaussian":
        actor, obs = make_gaussian_actor(3, 2, (4,)), torch.randn(3, 3)
    else:
        actor, obs = tanh_normal_actor(), torch.randn(3, 3)
    td = TensorDict({"observation": obs}, [3])
    with pytest.raises(KeyError, match="'action'"):
        make_score_function(actor)(td)
    if kind == "tabular":
        with pytest.raises(KeyError, match="'action'"):
            TabularSoftmaxScore(actor).blocks(td)
    with pytest.raises(KeyError, match="'my_action'"):
        make_score_function(actor, action_key="my_action")(td.set("action", torch.zeros(3)))


@pytest.mark.parametrize("kind", ["gaussian", "tabular", "func"])
def test_scores_written_into_a_given_buffer_equal_fresh_ones(kind):
    """``score(td, out=buf)`` fills ``buf`` (even one holding other numbers) and returns it, with the same values as
    a call without it; a buffer of the wrong shape is refused by name."""
    from tensordict import TensorDict

    from torchrl_sail.modules import make_gaussian_actor, make_tabular_actor
    from torchrl_sail.scores import FuncScore, make_score_function

    torch.manual_seed(0)
    if kind == "tabular":
        actor = make_tabular_actor(5, 3)
        td = TensorDict({"observation": torch.tensor([[0, 4, 2], [1, 1, 3]]),
                         "action": torch.tensor([[2, 0, 1], [1, 1, 0]])}, [2, 3])
    else:
        actor = make_gaussian_actor(4, 2, hidden=(8, 8), std=0.3)
        td = TensorDict({"observation": torch.randn(2, 3, 4), "action": torch.randn(2, 3, 2)}, [2, 3])
    score = FuncScore(actor) if kind == "func" else make_score_function(actor)
    fresh = score(td)
    buf = torch.full((6, score.num_params), 7.0)
    got = score(td, out=buf)
    assert got.shape == fresh.shape and got.data_ptr() == buf.data_ptr()
    torch.testing.assert_close(got, fresh, rtol=0, atol=0)
    with pytest.raises(ValueError, match=r"out must have shape \[6, "):
        score(td, out=torch.empty(5, score.num_params))
