"""The trainer pieces follow Algorithm 1 (on-policy and replay), are reproducible, and gate as configured."""
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import StepCounter, TransformedEnv

from torchrl_sail.data import EpisodeReplayBuffer, OffPolicyWeights, RestartLinker
from torchrl_sail.modules import make_tabular_actor, make_tabular_grad_net
from torchrl_sail.objectives import SAILLoss, StateDistGradLoss
from torchrl_sail.tabular import TabularEnv, TabularMDP
from torchrl_sail.trainer import (CheckpointError, CheckpointHook, EpisodeReplaySource, EvaluationHook,
                                  OnPolicySource, ResumableCollector, SAILStep, SAILTrainer)
from torchrl_sail.updaters import SequentialTabularTD, StateDistMean, TDDivergenceError


def episodic_mdp(seed=0, S=6, A=2):
    gen = torch.Generator().manual_seed(seed)
    P = torch.rand(S, A, S, generator=gen) + 0.05
    P = P / P.sum(-1, keepdim=True)
    initial = torch.zeros(S)
    initial[0] = 1.0
    terminal = torch.zeros(S, dtype=torch.bool)
    terminal[S - 1] = True
    return TabularMDP.from_dense(P, initial, terminal=terminal)


def demos_for(S):
    return TensorDict({"observation": torch.tensor([0, 1, 2, 2]), "action": torch.tensor([1, 0, 1, 1])}, [4])


def make_parts(*, lr=0.05, gamma=1.0, td_lr=0.1, td_lr_decay=1.0, mu_mode="batch", prior=0.1,
               demo_batch_size=None, seed=0, policy_lr_decay=None):
    mdp = episodic_mdp()
    S, A = mdp.num_states, mdp.num_actions
    actor = make_tabular_actor(S, A, torch.randn(S, A, generator=torch.Generator().manual_seed(1)))
    f = make_tabular_grad_net(S, S * A)
    td_loss = StateDistGradLoss(f, actor, gamma=gamma)
    mu = StateDistMean(f, mode=mu_mode, decay=0.5)
    objective = SAILLoss(actor, f, state_dist_mean=mu, prior_weight=prior)
    opt = torch.optim.SGD(objective.parameters(), lr=lr)
    schedule = None if policy_lr_decay is None else torch.optim.lr_scheduler.ExponentialLR(opt, gamma=policy_lr_decay)
    step = SAILStep(SequentialTabularTD(td_loss, lr=td_lr, lr_decay=td_lr_decay), objective, opt, demos_for(S),
                    grad_net=f, demo_batch_size=demo_batch_size, generator=torch.Generator().manual_seed(seed),
                    policy_scheduler=schedule)
    return mdp, actor, f, td_loss, step


def make_trainer(seed, iterations=3, collector=None, episodes=4, policy_start_episodes=0, hooks=(), **kw):
    torch.manual_seed(seed)
    mdp, actor, f, td_loss, step = make_parts(seed=seed, **kw)
    if collector is None:
        env = TransformedEnv(TabularEnv(mdp, 4, seed=seed), StepCounter(30))
        collector = ResumableCollector(env, actor, frames_per_batch=4 * 5, total_frames=-1)
    source = OnPolicySource(collector, episodes_per_iteration=episodes)
    trainer = SAILTrainer(source, step, iterations=iterations, policy_start_episodes=policy_start_episodes,
                          hooks=hooks)
    return trainer, actor, f


def logits_of(actor):
    return actor.module[0].module.logits.detach().clone()


class _FixedBatches:
    """A collector stand-in that hands out given batches (and counts weight syncs)."""

    def __init__(self, batches):
        self.batches, self.syncs = list(batches), 0

    def __iter__(self):
        return iter(self.batches)

    def update_policy_weights_(self):
        self.syncs += 1

    def shutdown(self):
        pass


def fixed_batch(mdp, seed=3, steps=20):
    env = TransformedEnv(TabularEnv(mdp, 3, seed=seed), StepCounter(20))
    torch.manual_seed(0)
    batch = env.rollout(steps, make_tabular_actor(mdp.num_states, mdp.num_actions), break_when_any_done=False)
    assert batch["next", "terminated"].any()
    return batch


def by_hand_td(table, transitions, pi, A, lr, gamma=1.0):
    for s, a, sn in zip(transitions["observation"].tolist(), transitions["action"].tolist(),
                        transitions["next", "observation"].tolist()):
        g = torch.zeros(table.shape[1])
        g[s * A : (s + 1) * A] = -pi[s]
        g[s * A + a] += 1
        table[sn] = table[sn] + lr * (gamma * table[s] + g - table[sn])
    return table


def by_hand_policy(logits0, table, mu, demos, A, lr, prior):
    pi = torch.softmax(logits0, -1)
    gbar = torch.zeros(logits0.numel())
    for s, a in zip(demos["observation"].tolist(), demos["action"].tolist()):
        gbar[s * A : (s + 1) * A] -= pi[s]
        gbar[s * A + a] += 1
    gbar /= demos.numel()
    direction = gbar + table[demos["observation"]].mean(0) - mu - prior * logits0.flatten()
    return logits0.flatten() + lr * direction


# ------------------------------------------------------------ on-policy
@pytest.mark.parametrize("gamma", [1.0, 0.8])
def test_one_iteration_matches_algorithm_1_by_hand(gamma):
    """After one iteration: f from per-transition TD on the batch, mu from its states,
    theta moved by lr * (mean_D g + mean_D f - mu - prior * theta); gamma < 1 is eq. 6."""
    mdp = episodic_mdp()
    S, A = mdp.num_states, mdp.num_actions
    batch = fixed_batch(mdp)
    coll = _FixedBatches([batch])
    trainer, actor, f = make_trainer(0, iterations=1, collector=coll, episodes=None, gamma=gamma)
    logits0 = logits_of(actor)
    trainer.train()
    pi = torch.softmax(logits0, -1)
    linked = RestartLinker()(batch)
    # a terminating step is linked to the reset state that follows it
    for n, t in batch["next", "terminated"].squeeze(-1)[:, :-1].nonzero().tolist():
        assert int(batch["observation"][n, t + 1]) in linked["next", "observation"].tolist()
    table = by_hand_td(torch.zeros(S, S * A), linked, pi, A, 0.1, gamma)
    torch.testing.assert_close(f.module.table.detach(), table, atol=1e-6, rtol=1e-6)
    mu = table[batch["observation"].reshape(-1)].mean(0)
    expected = by_hand_policy(logits0, table, mu, demos_for(S), A, 0.05, 0.1)
    torch.testing.assert_close(logits_of(actor).flatten(), expected, atol=1e-6, rtol=1e-6)
    assert trainer.state.iteration == 1
    assert trainer.state.episodes == int(batch["next", "done"].sum())
    assert coll.syncs == 1  # the new weights went to the collector


def test_same_seed_same_result_and_other_seed_differs():
    results = []
    for seed in (5, 5, 6):
        trainer, actor, f = make_trainer(seed, iterations=4)
        trainer.train()
        trainer.source.shutdown()
        results.append((logits_of(actor), f.module.table.detach().clone()))
    assert torch.equal(results[0][0], results[1][0])
    assert torch.equal(results[0][1], results[1][1])
    assert not torch.equal(results[0][1], results[2][1])


def test_collector_sees_policy_updates():
    """The collector acts with the CURRENT policy (Algorithm 1 is on-policy)."""
    trainer, actor, f = make_trainer(0, iterations=1, lr=0.5)
    trainer.train()
    policy = actor.module[0].module
    with torch.no_grad():
        policy.logits.zero_()
        policy.logits[:, 0] = 50.0  # deterministic action 0 everywhere
    stream = iter(trainer.source.collector)
    fractions = [float((next(stream)["action"] == 0).double().mean()) for _ in range(4)]
    trainer.source.shutdown()
    assert fractions[-1] == 1.0, fractions


def test_empty_or_non_finite_demonstrations_rejected():
    _, actor, f, td_loss, step = make_parts()
    empty = TensorDict({"observation": torch.zeros(0, dtype=torch.long), "action": torch.zeros(0, dtype=torch.long)}, [0])
    with pytest.raises(ValueError, match="empty"):
        SAILStep(step.td_updater, step.objective, step.policy_optimizer, empty)
    g_demos = TensorDict({"observation": torch.tensor([0, 1]), "action": torch.tensor([0, 1])}, [2])
    g_demos["observation"] = g_demos["observation"].float()
    g_demos["observation"][1] = float("nan")
    with pytest.raises(ValueError, match="'observation' holds 1 NaN"):
        SAILStep(step.td_updater, step.objective, step.policy_optimizer, g_demos)


def test_stacked_worker_batches_train_like_one_batch():
    """[W, N/W, T] batches are flattened to [N, T] in order: the same run as one collector."""
    class Stacked(_FixedBatches):
        def __iter__(self):
            for b in self.batches:
                yield b.reshape(2, b.shape[0] // 2, b.shape[1])

    mdp = episodic_mdp()
    env = TransformedEnv(TabularEnv(mdp, 4, seed=5), StepCounter(30))
    torch.manual_seed(5)
    batches = [env.rollout(5, make_tabular_actor(mdp.num_states, mdp.num_actions), break_when_any_done=False)
               for _ in range(3)]
    plain, actor_a, f_a = make_trainer(5, iterations=3, collector=_FixedBatches(batches), episodes=None)
    plain.train()
    stacked, actor_b, f_b = make_trainer(5, iterations=3, collector=Stacked(batches), episodes=None)
    stacked.train()
    assert torch.equal(f_a.module.table, f_b.module.table)
    assert torch.equal(logits_of(actor_a), logits_of(actor_b))
    assert plain.state.frames == stacked.state.frames > 0


def test_policy_start_episodes_gates_the_on_policy_step():
    trainer, actor, f = make_trainer(0, iterations=3, policy_start_episodes=10**6)
    before = logits_of(actor)
    trainer.train()
    trainer.source.shutdown()
    assert torch.equal(logits_of(actor), before)  # f learned, the policy did not move
    assert f.module.table.abs().sum() > 0
    trainer, actor, f = make_trainer(0, iterations=3, policy_start_episodes=0)
    trainer.train()
    trainer.source.shutdown()
    assert not torch.equal(logits_of(actor), before)


def test_demo_batch_size_draws_from_the_generator():
    mdp = episodic_mdp()
    _, actor, f, td_loss, step = make_parts(demo_batch_size=2, seed=9)
    gen = torch.Generator().manual_seed(9)
    for _ in range(3):
        idx = torch.randint(4, (2,), generator=gen)
        assert torch.equal(step.demo_batch()["observation"], demos_for(mdp.num_states)["observation"][idx])
    _, _, _, _, full = make_parts(demo_batch_size=None)
    assert full.demo_batch().numel() == 4


def test_td_lr_decay_inside_the_loop():
    mdp = episodic_mdp()
    batches = [fixed_batch(mdp, seed=s) for s in (3, 4)]
    trainer, actor, f = make_trainer(0, iterations=2, collector=_FixedBatches(batches), episodes=None,
                                     td_lr_decay=0.5, policy_start_episodes=10**6)
    pi = torch.softmax(logits_of(actor), -1)
    trainer.train()
    linker = RestartLinker()
    S, A = mdp.num_states, mdp.num_actions
    table = by_hand_td(torch.zeros(S, S * A), linker(batches[0]), pi, A, 0.1)
    table = by_hand_td(table, linker(batches[1]), pi, A, 0.05)  # decayed once
    torch.testing.assert_close(f.module.table.detach(), table, atol=1e-6, rtol=1e-6)
    assert trainer.step.td_updater.lr == pytest.approx(0.025)


def _trained_f(step, mdp, seed=3):
    step.td_step(RestartLinker()(fixed_batch(mdp, seed=seed)))
    step.end_td()
    step.refresh_mu(fixed_batch(mdp, seed=seed)[..., 0].select("observation"))


def test_policy_lr_decay_scales_each_policy_step():
    """With a decaying schedule each policy step is SGD at lr * decay**k: the same parameters as
    constant-rate steps whose rate is set by hand before each, and the step reports the rate it took."""
    mdp, actor, _, _, step = make_parts(lr=0.2, policy_lr_decay=0.5)
    mdp, actor_ref, _, _, ref = make_parts(lr=0.2)
    for s in (step, ref):
        _trained_f(s, mdp)
    start, reported = logits_of(actor), []
    for k in range(3):
        reported.append(step.policy_step()["policy_lr"])
        ref.policy_optimizer.param_groups[0]["lr"] = 0.2 * 0.5 ** k
        assert "policy_lr" not in ref.policy_step()
        torch.testing.assert_close(logits_of(actor), logits_of(actor_ref), atol=0, rtol=0)
    assert reported == pytest.approx([0.2, 0.1, 0.05])
    assert step.policy_optimizer.param_groups[0]["lr"] == pytest.approx(0.025)
    assert not torch.equal(logits_of(actor), start)  # the steps moved the policy


def test_policy_lr_schedule_is_checkpointed_and_a_mismatch_refused():
    mdp, _, _, _, step = make_parts(lr=0.2, policy_lr_decay=0.5)
    _trained_f(step, mdp)
    step.policy_step()
    step.policy_step()
    state = step.state_dict()
    _, _, _, _, fresh = make_parts(lr=0.2, policy_lr_decay=0.5)
    fresh.load_state_dict(state)
    assert fresh.policy_step()["policy_lr"] == pytest.approx(0.05)  # the third step's rate
    _, _, _, _, constant = make_parts(lr=0.2)
    with pytest.raises(ValueError, match="written with a policy learning-rate schedule and this step has none"):
        constant.load_state_dict(state)
    with pytest.raises(ValueError, match="written without a policy learning-rate schedule"):
        fresh.load_state_dict(constant.state_dict())
    other = torch.optim.SGD([torch.nn.Parameter(torch.zeros(1))], lr=0.1)
    with pytest.raises(ValueError, match="schedules another optimiser"):
        SAILStep(step.td_updater, step.objective, step.policy_optimizer, demos_for(mdp.num_states),
                 policy_scheduler=torch.optim.lr_scheduler.ExponentialLR(other, gamma=0.5))


def test_ema_mu_inside_the_loop():
    mdp = episodic_mdp()
    batches = [fixed_batch(mdp, seed=s) for s in (3, 4)]
    trainer, actor, f = make_trainer(0, iterations=2, collector=_FixedBatches(batches), episodes=None,
                                     mu_mode="ema", policy_start_episodes=10**6)
    pi = torch.softmax(logits_of(actor), -1)
    trainer.train()
    S, A = mdp.num_states, mdp.num_actions
    linker = RestartLinker()
    t1 = by_hand_td(torch.zeros(S, S * A), linker(batches[0]), pi, A, 0.1)
    m1 = t1[batches[0]["observation"].reshape(-1)].mean(0)
    t2 = by_hand_td(t1.clone(), linker(batches[1]), pi, A, 0.1)
    m2 = t2[batches[1]["observation"].reshape(-1)].mean(0)
    torch.testing.assert_close(trainer.step.objective.mu, 0.5 * m1 + 0.5 * m2, atol=1e-6, rtol=1e-6)


# ------------------------------------------------------------ replay
def replay_setup(policy_start_episodes=0, weights="trace"):
    mdp = episodic_mdp()
    S, A = mdp.num_states, mdp.num_actions
    _, actor, f, td_loss, step = make_parts()
    behaviour = make_tabular_actor(S, A)  # uniform
    env = TransformedEnv(TabularEnv(mdp, 2, seed=1), StepCounter(30))
    weigher = OffPolicyWeights(actor, mode=weights)
    td_loss.set_keys(weight=weigher.out_key)
    replay = EpisodeReplayBuffer(50, 30, transform=weigher, seed=0)
    collector = ResumableCollector(env, behaviour, frames_per_batch=10, total_frames=-1)
    source = EpisodeReplaySource(replay, collector=collector, new_episodes=2, sample_episodes=3)
    trainer = SAILTrainer(source, step, iterations=2, policy_start_episodes=policy_start_episodes)
    return trainer, actor, f, replay, weigher


def test_replay_iteration_matches_by_hand():
    """Replay: new episodes go in, sampled episodes are TD'd with their weights, mu is the
    weighted mean of f over their next states, then one policy step."""
    torch.manual_seed(0)
    trainer, actor, f, replay, weigher = replay_setup()
    S, A = 6, 2
    logits0 = logits_of(actor)
    pi = torch.softmax(logits0, -1)
    trainer.run_iteration()
    assert len(replay) >= 2 and trainer.state.episodes >= 2
    # reproduce the sample: same generator state as the buffer had before sampling
    frozen = OffPolicyWeights(make_tabular_actor(S, A, logits0))  # the weights the TD update saw
    probe = EpisodeReplayBuffer(50, 30, transform=frozen, seed=0)
    probe.load_state_dict({"storage": replay.rb.state_dict(), "generator": torch.Generator().manual_seed(0).get_state()})
    sample = probe.transitions(probe.sample(3))
    table = torch.zeros(S, S * A)
    for s, a, sn, w in zip(sample["observation"].tolist(), sample["action"].tolist(),
                           sample["next", "observation"].tolist(), sample[weigher.out_key].tolist()):
        g = torch.zeros(S * A)
        g[s * A : (s + 1) * A] = -pi[s]
        g[s * A + a] += 1
        c = min(0.1 * w, 1.0)
        table[sn] = table[sn] + c * (table[s] + g - table[sn])
    torch.testing.assert_close(f.module.table.detach(), table, atol=1e-5, rtol=1e-5)
    w = sample[weigher.out_key]
    mu = (w[:, None] * table[sample["next", "observation"]]).sum(0) / w.sum()
    torch.testing.assert_close(trainer.step.objective.mu, mu, atol=1e-5, rtol=1e-5)
    expected = by_hand_policy(logits0, table, mu, demos_for(S), A, 0.05, 0.1)
    torch.testing.assert_close(logits_of(actor).flatten(), expected, atol=1e-5, rtol=1e-5)
    trainer.source.shutdown()


def test_policy_start_episodes_gates_the_replay_step():
    """Regression: the replay path used to move the policy from the first iteration regardless."""
    torch.manual_seed(0)
    trainer, actor, f, _, _ = replay_setup(policy_start_episodes=10**6)
    before = logits_of(actor)
    trainer.train()
    trainer.source.shutdown()
    assert torch.equal(logits_of(actor), before)
    assert f.module.table.abs().sum() > 0


# ------------------------------------------------------------ hooks and state
def test_evaluation_hook_history_and_checkpoint_roundtrip(tmp_path):
    calls = []
    ev = EvaluationHook(lambda it: calls.append(it) or {"score": float(it)}, interval=2)
    ck = CheckpointHook(str(tmp_path / "ck.pt"), interval=2)
    trainer, actor, f = make_trainer(0, iterations=5, hooks=[ev, ck])
    trainer.train()
    assert calls == [0, 2, 4, 5]  # start, every 2, end
    assert [h["iteration"] for h in ev.history] == [0, 2, 4, 5]
    final_logits = logits_of(actor)
    # the end-of-run checkpoint restores a fresh trainer exactly
    ev2 = EvaluationHook(lambda it: {"score": float(it)}, interval=2)
    fresh, actor2, f2 = make_trainer(0, iterations=5, hooks=[ev2, CheckpointHook(ck.path, 2)])
    CheckpointHook(ck.path, 2).load(fresh)
    assert fresh.state.iteration == 5 and ev2.history == ev.history
    assert torch.equal(logits_of(actor2), final_logits)
    assert torch.equal(f2.module.table, f.module.table)
    trainer.source.shutdown()
    fresh.source.shutdown()


def test_hook_states_are_saved_by_name_and_found_by_name(tmp_path):
    """Each stateful hook's state is stored under its class name (a second one of a class under
    "#2"), so a resume restores it wherever the hook sits in the list."""
    from torchrl_sail.trainer import PolicySelectionHook

    ev_a = EvaluationHook(lambda it: {"score": float(it), "state_distance": 10.0 - it}, interval=2)
    ev_b = EvaluationHook(lambda it: {"score": -float(it)}, interval=3)
    trainer, actor, _ = make_trainer(0, iterations=4, hooks=[ev_a, ev_b])
    sel = PolicySelectionHook(ev_a, actor, key="state_distance")
    trainer.hooks.append(sel)
    trainer.train()
    saved = trainer.state_dict()["hooks"]
    assert set(saved) == {"EvaluationHook", "EvaluationHook#2", "PolicySelectionHook"}
    assert saved["EvaluationHook#2"]["history"] == ev_b.history
    # another order of the same hooks: each gets its own state back
    ev_a2 = EvaluationHook(lambda it: {}, interval=2)
    ev_b2 = EvaluationHook(lambda it: {}, interval=3)
    fresh, actor2, _ = make_trainer(0, iterations=4, hooks=[ev_a2, ev_b2])
    sel2 = PolicySelectionHook(ev_a2, actor2, key="state_distance")
    fresh.hooks.insert(0, sel2)
    fresh.load_state_dict(trainer.state_dict())
    assert ev_a2.history == ev_a.history and ev_b2.history == ev_b.history
    assert sel2.selected == sel.selected == {"iteration": 4, "frames": sel.selected["frames"],
                                             "episodes": sel.selected["episodes"], "state_distance": 6.0}
    trainer.source.shutdown()
    fresh.source.shutdown()


def test_resuming_with_other_stateful_hooks_is_refused_with_both_lists():
    """A checkpoint written with a policy selection does not load into a run without one (nor the
    reverse): the error names the hooks on each side instead of dropping a state unnoticed."""
    from torchrl_sail.trainer import PolicySelectionHook

    ev = EvaluationHook(lambda it: {"state_distance": 1.0}, interval=2)
    trainer, actor, _ = make_trainer(0, iterations=2, hooks=[ev])
    trainer.hooks.append(PolicySelectionHook(ev, actor, key="state_distance"))
    trainer.train()
    state = trainer.state_dict()
    plain, _, _ = make_trainer(0, iterations=2, hooks=[EvaluationHook(lambda it: {}, interval=2)])
    with pytest.raises(CheckpointError, match=r"\[EvaluationHook, PolicySelectionHook\] and this run has "
                                              r"\[EvaluationHook\]"):
        plain.load_state_dict(state)
    none, _, _ = make_trainer(0, iterations=2)
    with pytest.raises(CheckpointError, match=r"and this run has \[none\]"):
        none.load_state_dict(state)
    for t in (trainer, plain, none):
        t.source.shutdown()


def test_hook_states_of_an_older_checkpoint_load_by_position():
    """Checkpoints written before the states were named hold a list, one entry per hook (None for a
    hook without state): it still loads, by position."""
    ev = EvaluationHook(lambda it: {"score": float(it)}, interval=1)
    trainer, _, _ = make_trainer(0, iterations=2, hooks=[ev])
    trainer.train()
    state = trainer.state_dict()
    state["hooks"] = [ev.state_dict(), None]
    ev2 = EvaluationHook(lambda it: {}, interval=1)
    fresh, _, _ = make_trainer(0, iterations=2, hooks=[ev2, CheckpointHook("unused.pt", 1)])
    fresh.load_state_dict(state)
    assert ev2.history == ev.history and len(ev2.history) == 3
    trainer.source.shutdown()
    fresh.source.shutdown()


def test_divergence_stops_safely_and_keeps_the_last_good_checkpoint(tmp_path):
    path = str(tmp_path / "ck.pt")

    class BlowUp:
        def after_iteration(self, trainer, metrics):
            if trainer.state.iteration == 3:
                trainer.step.td_updater.max_gain = 1e30
                trainer.step.td_updater.base_lr = 1e30  # the next TD step overflows

    trainer, actor, f = make_trainer(0, iterations=50, hooks=[CheckpointHook(path, 1), BlowUp()])
    with pytest.raises(TDDivergenceError, match="non-finite"):
        trainer.train()
    trainer.source.shutdown()
    state = torch.load(path, weights_only=True)
    assert state["state"]["iteration"] == 3
    assert all(torch.isfinite(v).all() for v in state["step"]["grad_net"].values() if v.is_floating_point())
    with pytest.raises(CheckpointError, match="format"):
        torch.save({"format": "something else"}, tmp_path / "other.pt")
        CheckpointHook(str(tmp_path / "other.pt"), 1).load(trainer)


def test_checkpoint_with_a_pickled_callable_is_refused(tmp_path):
    import pickle

    marker = tmp_path / "ran"

    class Evil:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    path = tmp_path / "evil.pt"
    with open(path, "wb") as fh:
        pickle.dump({"format": "torchrl_sail.SAILTrainer/2", "x": Evil()}, fh)
    trainer, _, _ = make_trainer(0, iterations=1)
    with pytest.raises(CheckpointError, match="evil.pt is not a tensor file this package wrote"):
        CheckpointHook(str(path), 1).load(trainer)
    assert not marker.exists()
    trainer.source.shutdown()


@pytest.mark.parametrize("kind", ["on_policy", "replay"])
def test_resume_mid_run_continues_exactly(tmp_path, kind):
    """Stop after 3 iterations, restore a fresh trainer from the checkpoint, run 3 more: the same
    policy, f, mu, counters as 6 uninterrupted iterations (collector, env, linker, replay, RNG)."""
    def build(iterations):
        torch.manual_seed(11)
        if kind == "on_policy":
            trainer, actor, f = make_trainer(11, iterations=iterations, episodes=3)
        else:
            trainer, actor, f, _, _ = replay_setup()
            trainer.iterations = iterations
        return trainer, actor, f

    full, actor_a, f_a = build(6)
    full.train()
    full.source.shutdown()
    part, _, _ = build(3)
    path = str(tmp_path / "ck.pt")
    part.hooks.append(CheckpointHook(path, 3))
    part.train()
    part.source.shutdown()
    torch.manual_seed(12345)  # a different global RNG state: the checkpoint restores it
    resumed, actor_b, f_b = build(6)
    CheckpointHook(path, 3).load(resumed)
    assert resumed.state.iteration == 3
    resumed.train()
    resumed.source.shutdown()
    assert resumed.state == full.state
    assert torch.equal(logits_of(actor_a), logits_of(actor_b))
    assert torch.equal(f_a.module.table, f_b.module.table)
    assert torch.equal(full.step.objective.mu, resumed.step.objective.mu)


def test_on_policy_source_transition_keys_keep_what_td_reads():
    """transition_keys: the linked transitions carry only the TD's keys and the flags, with the
    same values as with every key kept; a key the batch lacks is a KeyError that names it."""
    mdp = episodic_mdp()
    batches = [fixed_batch(mdp, seed=s) for s in (3, 4, 5)]
    actor = make_tabular_actor(mdp.num_states, mdp.num_actions)
    td_loss = StateDistGradLoss(make_tabular_grad_net(mdp.num_states, mdp.num_states * mdp.num_actions), actor)
    full = OnPolicySource(_FixedBatches(batches))
    lean = OnPolicySource(_FixedBatches(batches), transition_keys=td_loss.in_keys)
    n_parts = 0
    for a, b in zip(full.iteration(), lean.iteration()):
        keys = set(b.transitions.keys(True, True))
        assert keys == {"observation", "action", ("next", "observation"), ("next", "done"),
                        ("next", "terminated"), ("next", "restart")}
        assert len(set(a.transitions.keys(True, True))) > len(keys)  # the env writes more (reward, step_count, ...)
        for k in keys:
            assert torch.equal(a.transitions.get(k), b.transitions.get(k)), k
        assert torch.equal(a.states.get("observation"), b.states.get("observation"))
        assert (a.episodes, a.frames) == (b.episodes, b.frames)
        n_parts += 1
    assert n_parts == 1
    for a, b in zip(full.iteration(), lean.iteration()):  # the held transitions link across batches too
        assert torch.equal(a.transitions.get(("next", "observation")), b.transitions.get(("next", "observation")))
    bad = OnPolicySource(_FixedBatches(batches), transition_keys=["observation", "sail_weight"])
    with pytest.raises(KeyError, match="has no .*sail_weight.* \\(transition_keys\\)"):
        next(bad.iteration())
