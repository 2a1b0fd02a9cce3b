"""GAIL: the reward formulas, the discriminator's labels, the PPO wiring, bad input, the app."""
from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from test_app import TINY, app
from torchrl_sail.baselines import GAILUpdater, discriminator_reward
from torchrl_sail.modules import (make_mlp_discriminator, make_mlp_value, make_tabular_actor,
                                  make_tabular_discriminator, make_tabular_value)
from torchrl_sail.tabular import TabularEnv, random_mdp

S, A = 6, 3


def _demos(action: int = 0) -> TensorDict:
    return TensorDict({"observation": torch.arange(S), "action": torch.full((S,), action, dtype=torch.long)}, [S])


def _batch(actor, mdp, steps: int = 10, envs: int = 4, seed: int = 0):
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        return TabularEnv(mdp, num_envs=envs, seed=seed).rollout(steps, actor, break_when_any_done=False)


def _updater(actor, **kw):
    kw = {"disc_batch": 6, "ppo_minibatch": 10, "policy_lr": 0.05, "disc_lr": 0.1, **kw}
    return GAILUpdater(actor, make_tabular_value(S), make_tabular_discriminator(S, A), _demos(), **kw)


def test_rewards_are_the_published_formulas_of_d():
    logit = torch.linspace(-30, 30, 61, dtype=torch.float64)
    d = torch.sigmoid(logit)
    survival = discriminator_reward(logit, "survival")
    torch.testing.assert_close(survival[20:41], -torch.log1p(-d[20:41]), rtol=1e-10, atol=1e-12)
    assert (survival > 0).all()  # never negative: the survival bonus
    torch.testing.assert_close(discriminator_reward(logit, "logit")[20:41], (torch.log(d) - torch.log1p(-d))[20:41],
                               rtol=1e-8, atol=1e-10)
    assert torch.isfinite(survival).all()  # exact from the logit, where 1 - D underflows
    with pytest.raises(ValueError, match="reward must be one of"):
        discriminator_reward(logit, "airl")


def test_discriminator_labels_demonstrations_one_and_agent_zero():
    """The agent never takes the demonstrated action: D learns expert pairs -> 1, the agent's -> 0."""
    mdp, _ = random_mdp(S, A, seed=1)
    logits = torch.zeros(S, A)
    logits[:, 0] = -30.0  # the agent avoids action 0, the demonstrated one
    actor = make_tabular_actor(S, A, logits)
    gail = _updater(actor, disc_steps=50, ppo_epochs=1)
    flat = _batch(actor, mdp).reshape(-1)
    for _ in range(200):
        gail.discriminator_step(flat)
    d = gail.discriminator
    expert = d(_demos())["d_logits"]
    agent = d(flat.select("observation", "action"))["d_logits"]
    assert expert.min() > 0.9 and agent.max() < 0.1
    # so the logit reward is positive on demonstrated pairs and negative on the agent's
    labelled = gail.relabel(_batch(actor, mdp))
    assert (labelled["next", "reward"] < 0).all()


def test_relabel_keeps_the_env_reward_and_writes_current_log_probs_and_advantages():
    mdp, _ = random_mdp(S, A, seed=2)
    actor = make_tabular_actor(S, A, torch.randn(S, A))
    gail = _updater(actor, reward="survival")
    batch = _batch(actor, mdp)
    labelled = gail.relabel(batch)
    torch.testing.assert_close(labelled["next", "env_reward"], batch["next", "reward"])
    assert labelled["next", "reward"].shape == batch["next", "reward"].shape
    assert (labelled["next", "reward"] > 0).all()
    expected = torch.log_softmax(actor.module[0].module.logits.detach(), -1)[batch["observation"], batch["action"]]
    torch.testing.assert_close(labelled[gail.ppo_loss.tensor_keys.sample_log_prob], expected)
    assert labelled["advantage"].shape == batch["next", "reward"].shape
    assert ("next", "env_reward") not in batch.keys(True) and "advantage" not in batch.keys()  # input untouched


@pytest.mark.slow
def test_gail_rounds_pull_the_policy_toward_the_demonstrated_actions():
    mdp, _ = random_mdp(S, A, seed=3)
    actor = make_tabular_actor(S, A)
    gail = _updater(actor, disc_steps=2, ppo_epochs=2, reward="logit")
    before = actor.module[0].module.probs()[:, 0].mean()
    for r in range(30):
        gail(_batch(actor, mdp, seed=r))
    after = actor.module[0].module.probs()[:, 0].mean()
    assert before == pytest.approx(1 / 3)
    assert after > 0.8


def test_gail_state_dict_restores_an_exact_continuation():
    mdp, _ = random_mdp(S, A, seed=4)
    batches = [_batch(make_tabular_actor(S, A), mdp, seed=s) for s in range(4)]

    def run(split: bool):
        torch.manual_seed(0)
        actor = make_tabular_actor(S, A)
        gail = _updater(actor, generator=torch.Generator().manual_seed(5))
        for b in batches[:2]:
            gail(b)
        if split:
            state = gail.state_dict()
            actor = make_tabular_actor(S, A)
            gail = _updater(actor, generator=torch.Generator().manual_seed(99))
            gail.load_state_dict(state)
        for b in batches[2:]:
            gail(b)
        return actor.module[0].module.logits.detach().clone(), gail.discriminator.module.logits.detach().clone()

    (a1, d1), (a2, d2) = run(False), run(True)
    torch.testing.assert_close(a1, a2, rtol=0, atol=0)
    torch.testing.assert_close(d1, d2, rtol=0, atol=0)


def test_bad_input_is_named():
    actor = make_tabular_actor(S, A)
    disc, value = make_tabular_discriminator(S, A), make_tabular_value(S)
    with pytest.raises(ValueError, match="demonstrations are empty"):
        GAILUpdater(actor, value, disc, _demos()[:0])
    with pytest.raises(KeyError, match="missing key 'action'"):
        GAILUpdater(actor, value, disc, _demos().exclude("action"))
    with pytest.raises(ValueError, match="reward must be one of"):
        GAILUpdater(actor, value, disc, _demos(), reward="positive")
    with pytest.raises(ValueError, match="grad_penalty needs float"):
        GAILUpdater(actor, value, disc, _demos(), grad_penalty=10.0)
    with pytest.raises(ValueError, match="disc_steps must be >= 1"):
        GAILUpdater(actor, value, disc, _demos(), disc_steps=0)
    # a NaN in a collected continuous batch
    demos = TensorDict({"observation": torch.randn(8, 3), "action": torch.randn(8, 2)}, [8])
    from torchrl_sail.modules import make_gaussian_actor

    g = GAILUpdater(make_gaussian_actor(3, 2, (8,)), make_mlp_value(3, (8,)), make_mlp_discriminator(3, 2, (8,)),
                    demos, grad_penalty=1.0, disc_batch=4, ppo_minibatch=4)
    bad = demos.clone()
    bad["observation"][2, 1] = float("nan")
    with pytest.raises(ValueError, match="'observation' holds 1 NaN"):
        g(bad)


def test_gradient_penalty_runs_on_a_continuous_discriminator():
    from torchrl_sail.modules import make_gaussian_actor

    demos = TensorDict({"observation": torch.randn(16, 3), "action": torch.randn(16, 2)}, [16])
    g = GAILUpdater(make_gaussian_actor(3, 2, (8,)), make_mlp_value(3, (8,)),
                    make_mlp_discriminator(3, 2, (8,), demonstrations=demos), demos, grad_penalty=10.0, disc_batch=8)
    agent = TensorDict({"observation": torch.randn(16, 3) + 3.0, "action": torch.randn(16, 2)}, [16])
    losses = [g.discriminator_step(agent)["loss_discriminator"] for _ in range(30)]
    assert float(losses[-1]) < float(losses[0])  # the penalised loss still separates the two sets


# ----------------------------------------------------------------- the app
GAIL_TINY = TINY + ["algo=gail", "demos.episodes=5", "eval.episodes=20", "trainer.progress=false",
                    "domain.num_envs=4", "domain.steps_per_batch=25", "algo.disc_batch=50", "algo.ppo_minibatch=50"]


@pytest.mark.slow
def test_app_gail_on_the_racetrack_improves_on_its_start_and_resumes_exactly(tmp_path):
    full = app(tmp_path / "full", *GAIL_TINY, "trainer.iterations=8", "trainer.eval_interval=4",
               "trainer.checkpoint_interval=4")
    hist = full["history"]
    assert [h["iteration"] for h in hist] == [0, 4, 8]
    assert full["timings"]["frames"] == 8 * 100
    assert full["policies"]["gail"]["return_exact"] > hist[0]["return_exact"]
    assert full["gail_reward"] == "logit" and full["gail_start"] == "bc"
    part = app(tmp_path / "resumed", *GAIL_TINY, "trainer.iterations=4", "trainer.eval_interval=4",
               "trainer.checkpoint_interval=4")
    assert part["timings"]["iterations"] == 4
    resumed = app(tmp_path / "resumed", *GAIL_TINY, "trainer.iterations=8", "trainer.eval_interval=4",
                  "trainer.checkpoint_interval=4", "resume=true")
    assert resumed["policies"]["gail"] == full["policies"]["gail"]


def test_app_gail_from_scratch_starts_uniform(tmp_path):
    res = app(tmp_path / "s", *GAIL_TINY, "algo.start=scratch", "algo.reward=survival", "trainer.iterations=1",
              "trainer.eval_interval=1")
    assert res["gail_start"] == "scratch"
    assert res["history"][0]["return_exact"] < res["policies"]["supervised"]["return_exact"]


def test_walker_eval_of_a_gail_policy_needs_its_path(tmp_path):
    from torchrl_sail.domains.walker import WalkerCheckpointError

    with pytest.raises(WalkerCheckpointError, match=r"domain.checkpoints.gail is empty: give the path of a gail_policy"):
        app(tmp_path / "e", "domain=walker", "algo=gail", "mode=eval", "domain.eval_policies=[gail]", "eval.episodes=1",
            "trainer.progress=false")


def test_dagger_with_the_oracle_reaches_the_oracle_on_a_small_track(tmp_path):
    """DAgger is the upper reference: with the oracle labelling every visited state it matches the oracle."""
    res = app(tmp_path / "d", *TINY, "algo=dagger", "algo.rounds=90", "algo.episodes_per_round=10",
              "demos.episodes=2", "eval.episodes=20", "trainer.progress=false", "trainer.eval_interval=30")
    opt, start = res["policies"]["optimal"]["return_exact"], res["history"][0]["return_exact"]
    assert res["policies"]["dagger"]["return_exact"] == pytest.approx(opt, abs=0.02) and start < opt - 0.5
    assert [h["iteration"] for h in res["history"]] == [0, 30, 60, 90]
    frames = [h["frames"] for h in res["history"]]
    assert frames == sorted(frames) and res["timings"]["frames"] == frames[-1] > 0


def test_critic_warmup_rounds_leave_the_actor_and_then_train_it():
    """critic_warmup_rounds=2: two rounds move V and D but not the policy; the third moves the policy; the count is
    part of the state."""
    mdp, _ = random_mdp(S, A, seed=3)
    actor = make_tabular_actor(S, A)
    gail = _updater(actor, critic_warmup_rounds=2, ppo_epochs=2)
    logits0 = actor.module[0].module.logits.detach().clone()
    values0 = gail.critic.module.values.detach().clone()
    d0 = gail.discriminator.module.logits.detach().clone()
    for r in range(2):
        gail(_batch(actor, mdp, seed=r))
    assert torch.equal(actor.module[0].module.logits.detach(), logits0)
    assert not torch.equal(gail.critic.module.values.detach(), values0)
    assert not torch.equal(gail.discriminator.module.logits.detach(), d0)
    assert gail.state_dict()["rounds"] == 2
    gail(_batch(actor, mdp, seed=2))
    assert not torch.equal(actor.module[0].module.logits.detach(), logits0)
    restored = _updater(make_tabular_actor(S, A), critic_warmup_rounds=5)
    restored.load_state_dict(gail.state_dict())
    assert restored.rounds == 3
    with pytest.raises(ValueError, match="critic_warmup_rounds must be >= 0"):
        _updater(make_tabular_actor(S, A), critic_warmup_rounds=-1)
