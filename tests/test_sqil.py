"""SQIL: demonstration transitions, the half-and-half batch with rewards 1 and 0, learning, state, the app."""
from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_sail.baselines import SQILUpdater, demonstration_transitions
from torchrl_sail.modules import make_gaussian_actor, make_mlp_qvalue, with_learned_scale


def _demos(n: int = 64, action: float = 0.8) -> TensorDict:
    g = torch.Generator().manual_seed(1)
    return TensorDict({"observation": torch.randn(n, 2, generator=g), "action": torch.full((n, 1), action),
                       "next": {"observation": torch.randn(n, 2, generator=g)}}, [n])


def _agent_batch(actor, n: int = 32, seed: int = 0, env_reward: float = 5.0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        td = actor(TensorDict({"observation": torch.randn(n, 2, generator=g)}, [n]))
    td.set(("next", "observation"), torch.randn(n, 2, generator=g))
    td.set(("next", "reward"), torch.full((n, 1), env_reward))  # the env's reward, which SQIL must ignore
    td.set(("next", "done"), torch.zeros(n, 1, dtype=torch.bool))
    td.set(("next", "terminated"), torch.zeros(n, 1, dtype=torch.bool))
    return td


def _sqil(actor, **kw):
    kw = {"batch_size": 64, "updates_per_round": 20, "gamma": 0.0, "lr": 3e-3, "alpha_init": 0.01, **kw}
    return SQILUpdater(actor, make_mlp_qvalue(2, 1, (32, 32)), _demos(), **kw)


def test_demonstration_transitions_shift_within_episodes_or_use_stored_successors():
    obs = torch.arange(6.0)[:, None]
    by_episode = TensorDict({"observation": obs, "action": torch.zeros(6, 1),
                             "episode": torch.tensor([0, 0, 1, 1, 1, 2])}, [6])
    t = demonstration_transitions(by_episode)
    assert t["observation"].squeeze(-1).tolist() == [0.0, 2.0, 3.0]
    assert t["next", "observation"].squeeze(-1).tolist() == [1.0, 3.0, 4.0]
    assert not t["next", "terminated"].any()
    one = demonstration_transitions(by_episode.exclude("episode"))  # one ordered trajectory: the last step goes
    assert one["next", "observation"].squeeze(-1).tolist() == [1.0, 2.0, 3.0, 4.0, 5.0]
    stored = _demos(5)
    stored.set(("next", "terminated"), torch.tensor([[False], [False], [True], [False], [False]]))
    s = demonstration_transitions(stored)
    assert s.shape[0] == 5 and s["next", "done"].squeeze(-1).tolist() == [False, False, True, False, False]
    torch.testing.assert_close(s["next", "observation"], stored["next", "observation"])


def test_bad_demonstrations_are_named():
    with pytest.raises(ValueError, match="demonstrations are empty"):
        demonstration_transitions(_demos()[:0])
    with pytest.raises(ValueError, match="hold no transition"):
        demonstration_transitions(TensorDict({"observation": torch.zeros(1, 2), "action": torch.zeros(1, 1)}, [1]))
    bad = _demos()
    bad["next", "observation"][3, 0] = float("inf")
    with pytest.raises(ValueError, match=r"\('next', 'observation'\) holds 0 NaN and 1 inf"):
        demonstration_transitions(bad)
    with pytest.raises(KeyError, match=r"missing key \\*'action"):
        demonstration_transitions(_demos().exclude("action"))
    with pytest.raises(ValueError, match="batch_size must be >= 2"):
        _sqil(make_gaussian_actor(2, 1, (8,), learn_std=True), batch_size=1)


def test_batches_are_half_demonstrated_with_reward_one_and_half_agent_with_reward_zero():
    actor = make_gaussian_actor(2, 1, (8,), learn_std=True)
    sqil = _sqil(actor, batch_size=10)
    sqil.extend(_agent_batch(actor, env_reward=5.0))
    assert len(sqil.replay) == 32
    assert (sqil.replay[:]["next", "reward"] == 0).all()  # the env's reward is replaced, not kept
    batch = sqil.sample()
    assert batch.shape == torch.Size([10])
    assert batch["next", "reward"].squeeze(-1).tolist() == [1.0] * 5 + [0.0] * 5
    demo_actions = batch["action"][:5]
    assert (demo_actions == 0.8).all() and not (batch["action"][5:] == 0.8).any()


def test_sqil_pulls_the_actor_to_the_demonstrated_action():
    torch.manual_seed(0)
    actor = make_gaussian_actor(2, 1, (16,), std=0.3, learn_std=True)
    sqil = _sqil(actor)
    probe = TensorDict({"observation": torch.randn(200, 2)}, [200])
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        before = actor(probe.clone())["action"].mean()
    for r in range(15):
        sqil(_agent_batch(actor, seed=r))
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        after = actor(probe.clone())["action"].mean()
    assert abs(float(before)) < 0.3
    assert abs(float(after) - 0.8) < 0.2


def test_state_dict_continues_exactly():
    batches = [_agent_batch(make_gaussian_actor(2, 1, (8,), learn_std=True), seed=s) for s in range(4)]

    def run(split: bool):
        torch.manual_seed(0)
        actor = make_gaussian_actor(2, 1, (8,), learn_std=True)
        sqil = _sqil(actor, updates_per_round=3, generator=torch.Generator().manual_seed(3))
        for b in batches[:2]:
            sqil(b)
        if split:
            state = sqil.state_dict()
            rng = torch.get_rng_state()
            torch.manual_seed(123)
            actor = make_gaussian_actor(2, 1, (8,), learn_std=True)
            sqil = _sqil(actor, updates_per_round=3)
            sqil.load_state_dict(state)
            torch.set_rng_state(rng)
        for b in batches[2:]:
            sqil(b)
        return torch.cat([p.detach().flatten() for p in sqil.loss.parameters()])

    torch.testing.assert_close(run(False), run(True), rtol=0, atol=0)


def test_with_learned_scale_copies_the_policy_and_learns_its_scale():
    actor = make_gaussian_actor(2, 1, (8,), std=0.2)
    copy = with_learned_scale(actor)
    probe = TensorDict({"observation": torch.randn(5, 2)}, [5])
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        torch.testing.assert_close(copy(probe.clone())["action"], actor(probe.clone())["action"])
    names = [n for n, _ in copy.named_parameters()]
    assert any(n.endswith("log_std") for n in names)
    assert not any(n.endswith("log_std") for n, _ in actor.named_parameters())
    from torchrl_sail.modules import make_tabular_actor

    with pytest.raises(TypeError, match="needs a Gaussian actor"):
        with_learned_scale(make_tabular_actor(3, 2))


def test_critic_warmup_leaves_the_actor_unchanged_and_then_trains_it():
    actor = make_gaussian_actor(2, 1, (8,), learn_std=True)
    sqil = _sqil(actor, updates_per_round=5, critic_warmup_steps=10)
    start = [p.detach().clone() for p in actor.parameters()]
    q_start = [p.detach().clone() for n, p in sqil.loss.named_parameters() if "qvalue" in n]
    sqil(_agent_batch(actor, seed=0))
    sqil(_agent_batch(actor, seed=1))
    assert sqil.steps == 10
    assert all(torch.equal(a, b) for a, b in zip(start, actor.parameters()))
    q_now = [p for n, p in sqil.loss.named_parameters() if "qvalue" in n]
    assert any(not torch.equal(a, b) for a, b in zip(q_start, q_now))
    sqil(_agent_batch(actor, seed=2))
    assert any(not torch.equal(a, b) for a, b in zip(start, actor.parameters()))
    assert sqil.state_dict()["steps"] == 15


def test_q_reads_the_action_clipped_to_the_env_bounds(tmp_path):
    """Q(s, a) = Q(s, clip(a)) where the env clips its actions (walker: [-1, 1]; gym: the action spec's box),
    so an unbounded Gaussian actor gains nothing past the bounds (the SQIL walker divergence)."""
    import warnings

    from torchrl_sail.app import compose_config
    from torchrl_sail.config import load_config
    from torchrl_sail.domains import make_domain

    q = make_mlp_qvalue(2, 1, (8,), action_bounds=(-1.0, 1.0))
    s = torch.randn(5, 2)
    far, edge, inside = torch.full((5, 1), 7.0), torch.ones(5, 1), torch.full((5, 1), 0.5)
    assert torch.equal(q.module(s, far), q.module(s, edge))
    assert not torch.equal(q.module(s, inside), q.module(s, edge))
    assert "action_low" not in q.state_dict()  # rebuilt from the spec, not part of a checkpoint
    with pytest.raises(ValueError, match="need low < high"):
        make_mlp_qvalue(2, 1, (8,), action_bounds=(1.0, -1.0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        walker = make_domain(load_config(compose_config(["domain=walker", "algo=sqil"])), str(tmp_path / "w"))
        gym = make_domain(load_config(compose_config(["domain=gym", "algo=sqil", "demos.path=unused"])),
                          str(tmp_path / "g"))
    for domain, obs_dim, act_dim, bound in ((walker, 24, 4, 1.0), (gym, 3, 1, 2.0)):  # Pendulum: torque in [-2, 2]
        demos = TensorDict({"observation": torch.randn(30, obs_dim), "action": torch.rand(30, act_dim) - 0.5}, [30])
        net = domain.make_qvalue_net(demos).module
        x = torch.randn(4, obs_dim)
        torch.testing.assert_close(net(x, torch.full((4, act_dim), 10 * bound)), net(x, torch.full((4, act_dim), bound)))
        torch.testing.assert_close(net(x, torch.full((4, act_dim), -10 * bound)),
                                   net(x, torch.full((4, act_dim), -bound)))
        assert not torch.equal(net(x, torch.full((4, act_dim), 0.9 * bound)), net(x, torch.full((4, act_dim), bound)))


def test_actor_lr_sets_the_actors_step_alone():
    """actor_lr: the actor's Adam group moves at its own rate, the Q networks and the temperature at lr."""
    def moved(actor_lr):
        torch.manual_seed(0)
        actor = make_gaussian_actor(2, 1, (16,), std=0.3, learn_std=True)
        sqil = _sqil(actor, updates_per_round=5, actor_lr=actor_lr)
        a0 = [p.detach().clone() for p in sqil.loss.actor_network_params.values(True, True)]
        q0 = [p.detach().clone() for p in sqil.loss.qvalue_network_params.values(True, True)]
        sqil(_agent_batch(actor))
        da = max((p - q).abs().max().item() for p, q in zip(sqil.loss.actor_network_params.values(True, True), a0))
        dq = max((p - q).abs().max().item() for p, q in zip(sqil.loss.qvalue_network_params.values(True, True), q0))
        return da, dq, [g["lr"] for g in sqil.optimizer.param_groups]

    da, dq, lrs = moved(None)
    da_slow, dq_slow, lrs_slow = moved(3e-6)
    assert lrs == [3e-3, 3e-3] and lrs_slow == [3e-6, 3e-3]
    assert da_slow < da / 100  # Adam's step is about lr per step: 1000x smaller
    assert dq_slow == pytest.approx(dq, rel=0.5)  # the critic's rate is unchanged
    with pytest.raises(ValueError, match="actor_lr must be > 0"):
        _sqil(make_gaussian_actor(2, 1, (16,), learn_std=True), actor_lr=0.0)


def test_bc_weight_adds_the_demonstrated_actions_error_to_the_actors_loss():
    """SQIL + BC: loss_bc = w * ||mu(s) - a||^2 on the demonstrated half, only once the actor trains; it pulls the
    deterministic action to the demonstrated one faster than SQIL alone."""
    def run(bc_weight, rounds=3, **kw):
        torch.manual_seed(0)
        actor = make_gaussian_actor(2, 1, (16,), std=0.3, learn_std=True)
        sqil = _sqil(actor, updates_per_round=10, bc_weight=bc_weight, **kw)
        metrics = [sqil(_agent_batch(actor, seed=r)) for r in range(rounds)]
        probe = TensorDict({"observation": torch.randn(200, 2)}, [200])
        with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
            err = (actor(probe)["action"] - 0.8).abs().mean().item()
        return metrics, err

    plain, err_plain = run(0.0)
    bc, err_bc = run(10.0)
    assert "loss_bc" not in plain[0] and bc[-1]["loss_bc"] > 0
    assert err_bc < err_plain / 2
    warm, _ = run(10.0, rounds=1, critic_warmup_steps=10)  # critic-only steps: no BC term either
    assert "loss_bc" not in warm[0]
    with pytest.raises(ValueError, match="bc_weight must be >= 0"):
        _sqil(make_gaussian_actor(2, 1, (16,), learn_std=True), bc_weight=-1.0)
