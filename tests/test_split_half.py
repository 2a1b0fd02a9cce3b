"""The split-half SAIL step (two half-data f_w, a policy step scaled by their agreement), its grouped
source, the app's algo.split_half and trainer.diagnose_interval, and RelEntIRL's paired samples."""
from __future__ import annotations

import json

import pytest
import torch
from tensordict import TensorDict

from torchrl_sail.modules import make_tabular_actor, make_tabular_grad_net
from torchrl_sail.objectives import SAILLoss, StateDistGradLoss
from torchrl_sail.trainer import AveragedStateDistMean, GroupedSource, SAILStep, SplitHalfSAILStep, Transitions
from torchrl_sail.trainer.split_half import AveragedGradNet
from torchrl_sail.updaters import SequentialTabularTD, StateDistMean

S, A = 4, 2


def _demos():
    return TensorDict({"observation": torch.tensor([0, 1, 2]), "action": torch.tensor([1, 0, 1])}, [3])


def _half(actor):
    f = make_tabular_grad_net(S, S * A)
    return f, SequentialTabularTD(StateDistGradLoss(f, actor), lr=0.1), StateDistMean(f)


def _split_step(rows_a, rows_b, shrink=True, lr=0.01):
    actor = make_tabular_actor(S, A)
    (fa, tda, mua), (fb, tdb, mub) = _half(actor), _half(actor)
    fa.module.table.data.copy_(rows_a)
    fb.module.table.data.copy_(rows_b)
    objective = SAILLoss(actor, AveragedGradNet([fa, fb]), state_dist_mean=AveragedStateDistMean([mua, mub]))
    opt = torch.optim.RMSprop(objective.parameters(), lr=lr)
    state_opt = torch.optim.RMSprop(objective.parameters(), lr=lr) if shrink else None
    step = SplitHalfSAILStep([tda, tdb], objective, opt, _demos(), grad_nets=[fa, fb], state_optimizer=state_opt,
                             shrink=shrink)
    states = TensorDict({"observation": torch.tensor([3, 3])}, [2])
    parts = [Transitions(TensorDict({}, [0]), states, None, 0, 0, group=k) for k in (0, 1)]
    step.refresh_mu_from(parts)
    return step, actor, state_opt


def _logits(actor):
    return next(actor.parameters()).detach().clone()


def _rmsprop_first_step(grad, lr=0.01, alpha=0.99, eps=1e-8):
    """torch.optim.RMSprop's first step from a zero running average, written out."""
    return -lr * grad / ((1 - alpha) * grad.pow(2)).sqrt().add(eps)


def _exact_grads(step):
    """The likelihood term's and the (averaged) state term's gradients with respect to the logits."""
    losses = step.objective(_demos())
    (p,) = list(step.objective.parameters())
    g_lik = torch.autograd.grad(losses["loss_likelihood"] + losses["loss_prior"], [p])[0]
    g_state = torch.autograd.grad(losses["loss_state"], [p])[0]
    return g_lik, g_state


def test_average_mode_with_agreeing_halves_is_plain_sail():
    rows = torch.randn(S, S * A, generator=torch.Generator().manual_seed(0))
    step, actor, _ = _split_step(rows, rows.clone(), shrink=False)
    info = step.agreement(_demos())
    assert info["step_scale"] == 1.0 and info["state_noise"] == 0.0 and info["state_signal"] > 0
    before = _logits(actor)
    step.policy_step()
    moved = _logits(actor) - before
    # plain SAIL with the same f takes exactly the same step
    actor2 = make_tabular_actor(S, A)
    f2 = make_tabular_grad_net(S, S * A)
    f2.module.table.data.copy_(rows)
    mu2 = StateDistMean(f2)
    mu2.update(TensorDict({"observation": torch.tensor([3, 3])}, [2]))
    obj2 = SAILLoss(actor2, f2, state_dist_mean=mu2)
    plain = SAILStep(SequentialTabularTD(StateDistGradLoss(f2, actor2), lr=0.1), obj2,
                     torch.optim.RMSprop(obj2.parameters(), lr=0.01), _demos(), grad_net=f2)
    plain.policy_step()
    torch.testing.assert_close(moved, _logits(actor2) - before, atol=1e-7, rtol=0)
    assert moved.abs().max() > 1e-3


def test_shrink_steps_the_likelihood_fully_and_the_state_term_by_kappa():
    gen = torch.Generator().manual_seed(1)
    signal, noise = torch.randn(S, S * A, generator=gen), torch.randn(S, S * A, generator=gen)
    # agreeing halves: kappa = 1, the likelihood step plus a full state step, each with its own RMSprop
    step, actor, _ = _split_step(signal, signal.clone())
    g_lik, g_state = _exact_grads(step)
    before = _logits(actor)
    assert float(step.policy_step()["step_scale"]) == 1.0
    torch.testing.assert_close(_logits(actor) - before, _rmsprop_first_step(g_lik) + _rmsprop_first_step(g_state),
                               atol=1e-6, rtol=1e-5)
    # v_A = -v_B: kappa = 0, only the likelihood moves the policy
    step, actor, _ = _split_step(noise, -noise)
    g_lik, _ = _exact_grads(step)
    before = _logits(actor)
    assert float(step.policy_step()["step_scale"]) == 0.0
    torch.testing.assert_close(_logits(actor) - before, _rmsprop_first_step(g_lik), atol=1e-6, rtol=1e-5)
    # halves that agree on a signal up to some noise: kappa = 1 - noise / signal, the state rate lr * kappa
    step, actor, state_opt = _split_step(signal + 0.5 * noise, signal - 0.5 * noise)
    demos = _demos()
    va = [m.mean(demos) - m.mu for m in step.means]
    v = 0.5 * (va[0] + va[1])
    expected = 1 - float((va[0] - va[1]).pow(2).sum()) / 4 / float(v.pow(2).sum())
    info = step.agreement(demos)
    assert 0 < info["step_scale"] < 1 and info["step_scale"] == pytest.approx(expected, rel=1e-6)
    g_lik, g_state = _exact_grads(step)
    before = _logits(actor)
    step.policy_step()
    assert state_opt.param_groups[0]["lr"] == pytest.approx(0.01 * expected, rel=1e-6)
    torch.testing.assert_close(_logits(actor) - before,
                               _rmsprop_first_step(g_lik) + _rmsprop_first_step(g_state, lr=0.01 * expected),
                               atol=1e-6, rtol=1e-5)
    with pytest.raises(ValueError, match="needs a state_optimizer"):
        SplitHalfSAILStep(step.td_updaters, step.objective, torch.optim.RMSprop(actor.parameters()), _demos(),
                          grad_nets=step.grad_nets, shrink=True)


def test_split_half_state_term_is_the_average_of_the_halves_bit_for_bit():
    """SAILLoss on AveragedGradNet reads mean_D f as the average of each half's own mean (as before)."""
    gen = torch.Generator().manual_seed(4)
    step, actor, _ = _split_step(torch.randn(S, S * A, generator=gen), torch.randn(S, S * A, generator=gen))
    demos = _demos()
    direction = torch.stack([m.mean(demos) for m in step.means]).mean(0) - step.state_dist_mean.mu
    theta = next(actor.parameters())
    assert torch.equal(step.objective(demos)["loss_state"], -1.0 * (direction.view_as(theta) * theta).sum())


def test_split_half_step_routes_parts_and_restores_its_state():
    rows = torch.zeros(S, S * A)
    step, actor, _ = _split_step(rows, rows)
    t = TensorDict({"observation": torch.tensor([0, 1]), "action": torch.tensor([1, 1]),
                    "next": {"observation": torch.tensor([1, 2])}}, [2])
    step.td_part(Transitions(t, t["next"], None, 0, 0, group=1))
    fa, fb = (g.module.table for g in step.grad_nets)
    assert fa.abs().sum() == 0 and fb.abs().sum() > 0  # only half 1 learnt
    with pytest.raises(ValueError, match="group 2"):
        step.td_part(Transitions(t, t["next"], None, 0, 0, group=2))
    with pytest.raises(ValueError, match="no part of group 1"):
        step.refresh_mu_from([Transitions(t, t["next"], None, 0, 0, group=0)])
    state = step.state_dict()
    other, _, other_state_opt = _split_step(torch.ones(S, S * A), torch.ones(S, S * A))
    other.load_state_dict(state)
    assert torch.equal(other.grad_nets[1].module.table, fb) and other.base_lrs == step.base_lrs
    assert other_state_opt.state_dict()["param_groups"] == step.state_optimizer.state_dict()["param_groups"]
    f, td, mu = _half(actor)
    with pytest.raises(ValueError, match="AveragedGradNet"):
        SplitHalfSAILStep([td, td], SAILLoss(actor, f, state_dist_mean=mu),
                          torch.optim.RMSprop(actor.parameters()), _demos(), grad_nets=[f, f])
    with pytest.raises(ValueError, match="AveragedStateDistMean"):
        SplitHalfSAILStep([td, td], SAILLoss(actor, AveragedGradNet([f, f]), state_dist_mean=mu),
                          torch.optim.RMSprop(actor.parameters()), _demos(), grad_nets=[f, f])
    with pytest.raises(TypeError, match="each StateDistMean"):
        step.state_dist_mean.update(t)


def test_grouped_source_labels_parts_and_round_trips():
    class Fixed:
        def __init__(self, tag):
            self.tag, self.n = tag, 0

        def iteration(self):
            self.n += 1
            yield Transitions(TensorDict({}, [0]), TensorDict({}, [0]), None, self.tag, 0)

        def policy_updated(self):
            pass

        def shutdown(self):
            pass

        def state_dict(self):
            return {"n": self.n}

        def load_state_dict(self, st):
            self.n = st["n"]

    src = GroupedSource([Fixed(7), Fixed(9)])
    parts = list(src.iteration())
    assert [(p.group, p.episodes) for p in parts] == [(0, 7), (1, 9)]
    other = GroupedSource([Fixed(7), Fixed(9)])
    other.load_state_dict(src.state_dict())
    assert [s.n for s in other.sources] == [1, 1]
    with pytest.raises(ValueError, match="2 sources for 1"):
        GroupedSource([Fixed(1)]).load_state_dict(src.state_dict())


# ------------------------------------------------------------------- through the app
TINY = ["domain=racetrack", "domain.track.width=7", "domain.track.height=8", "domain.track.off_x_max=5",
        "domain.track.inner_x=[2,5]", "domain.track.max_steps=60", "demos.episodes=10", "eval.episodes=20",
        "trainer.progress=false"]


def _app(tmp_path, *overrides):
    from torchrl_sail.app import compose_config, run_app

    run_app(compose_config(list(overrides)), str(tmp_path))
    return json.loads((tmp_path / "results.json").read_text())


@pytest.mark.slow
def test_split_half_through_the_app_resumes_exactly_and_is_diagnosed(tmp_path):
    common = [*TINY, "algo=sail_uniform", "algo.sample_episodes=6", "algo.replay_episodes=2",
              "algo.split_half=shrink", "trainer.eval_interval=2", "trainer.diagnose_interval=2"]
    full = _app(tmp_path / "full", *common, "algo.iterations=6", "trainer.checkpoint_interval=3")
    assert [h["iteration"] for h in full["diagnostics"]] == [2, 4, 6]
    for h in full["diagnostics"]:
        assert -1.0 <= h["state_cos"] <= 1.0 and 0.0 <= h["demo_coverage"] <= 1.0 and h["exact_state_norm"] > 0
    # stop after 3 iterations, then resume to 6: the same policy and the same diagnostics
    _app(tmp_path / "part", *common, "algo.iterations=3", "trainer.checkpoint_interval=3")
    resumed = _app(tmp_path / "part", *common, "algo.iterations=6", "trainer.checkpoint_interval=3", "resume=true")
    assert resumed["policies"]["sail"]["return_exact"] == full["policies"]["sail"]["return_exact"]
    # the first run's end (iteration 3) was measured too, and kept; the shared iterations agree exactly
    by_iteration = {h["iteration"]: h["state_cos"] for h in resumed["diagnostics"]}
    assert sorted(by_iteration) == [2, 3, 4, 6]
    assert all(by_iteration[h["iteration"]] == h["state_cos"] for h in full["diagnostics"])


def test_split_half_needs_two_episodes_per_half(tmp_path):
    from torchrl_sail.config import ConfigError

    with pytest.raises(ConfigError, match="replay_episodes >= 2"):
        _app(tmp_path, *TINY, "algo=sail_uniform", "algo.sample_episodes=6", "algo.replay_episodes=1",
             "algo.split_half=average", "algo.iterations=1")


def test_relent_irl_trial_zero_learns_from_sail_uniforms_episodes(tmp_path, monkeypatch):
    from torchrl_sail.baselines import relent_irl as irl
    from torchrl_sail.data.episodes import flat_episode_steps
    from torchrl_sail.domains.racetrack import RacetrackDomain

    drawn, learnt = {}, []
    real_draw, real_reward = RacetrackDomain.uniform_episodes, irl.relent_irl_reward

    def draw(self, episodes, seed):
        out = real_draw(self, episodes, seed)
        drawn.setdefault(seed, flat_episode_steps(out)["observation"])
        return out

    def reward(demos, samples, *args, **kwargs):
        learnt.append(samples["observation"].clone())
        return real_reward(demos, samples, *args, **kwargs)

    monkeypatch.setattr(RacetrackDomain, "uniform_episodes", draw)
    monkeypatch.setattr(irl, "relent_irl_reward", reward)
    _app(tmp_path / "sail", *TINY, "algo=sail_uniform", "algo.sample_episodes=4", "algo.iterations=1",
         "algo.replay_episodes=2", "seed=3")
    (sail_seed,) = drawn
    _app(tmp_path / "irl", *TINY, "algo=relent_irl", "algo.sample_episodes=4", "algo.trials=2", "algo.iterations=5",
         "seed=3")
    assert len(drawn) == 2 and len(learnt) == 2  # trial 0 drew sail_uniform's seed again
    assert torch.equal(learnt[0], drawn[sail_seed])  # trial 0: exactly sail_uniform's episodes
    assert not torch.equal(learnt[1], drawn[sail_seed])  # trial 1: another set
