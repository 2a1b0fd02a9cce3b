"""TabularModelCollector: TorchRL's Collector over TabularEnv + StepCounter, stepped on the model."""
import pytest
import torch
from torchrl.collectors import Collector
from torchrl.envs import StepCounter, TransformedEnv

from torchrl_sail.modules import make_categorical_mlp_actor, make_tabular_actor
from torchrl_sail.tabular import TabularEnv, TabularMDP
from torchrl_sail.tabular.collector import TabularModelCollector

S, A, N, MAX_STEPS = 5, 2, 8, 6


def small_mdp() -> TabularMDP:
    """5 states, 2 actions, state 4 terminal; episodes end by termination or by the 6-step limit."""
    g = torch.Generator().manual_seed(3)
    P = torch.softmax(2 * torch.randn(S, A, S, generator=g), -1)
    initial = torch.tensor([0.5, 0.3, 0.2, 0.0, 0.0])
    reward = torch.randn(S, A, generator=g)
    return TabularMDP.from_dense(P, initial, reward=reward, terminal=torch.tensor([False] * 4 + [True]))


def actor_with(logits: torch.Tensor):
    return make_tabular_actor(S, A, logits)


LOGITS = torch.tensor([[0.0, 1.0], [1.0, -1.0], [0.3, 0.0], [-2.0, 0.5], [0.0, 0.0]])


def torchrl_batches(mdp, actor, frames: int, steps: int = 4, seed: int = 0, envs: int = N):
    env = TransformedEnv(TabularEnv(mdp, envs, seed=seed), StepCounter(max_steps=MAX_STEPS))
    collector = Collector(env, actor, frames_per_batch=envs * steps, total_frames=frames)
    out = torch.cat([b for b in collector], 1)
    collector.shutdown()
    return out


def model_batches(mdp, actor, frames: int, steps: int = 4, seed: int = 0, envs: int = N):
    collector = TabularModelCollector(mdp, actor, num_envs=envs, frames_per_batch=envs * steps, max_steps=MAX_STEPS,
                                      total_frames=frames, seed=seed)
    return torch.cat([b for b in collector], 1)


def leaves(td):
    return {k: (tuple(v.shape), v.dtype) for k, v in td.items(True, True)}


def test_same_keys_shapes_and_dtypes_as_torchrl_collector():
    mdp, actor = small_mdp(), actor_with(LOGITS)
    ours = next(iter(TabularModelCollector(mdp, actor, num_envs=N, frames_per_batch=4 * N, max_steps=MAX_STEPS)))
    env = TransformedEnv(TabularEnv(mdp, N, seed=0), StepCounter(max_steps=MAX_STEPS))
    theirs = next(iter(Collector(env, actor, frames_per_batch=4 * N, total_frames=-1)))
    assert leaves(ours) == leaves(theirs)


def _transition_freq(batch) -> torch.Tensor:
    s, a, s2 = batch["observation"].reshape(-1), batch["action"].reshape(-1), batch["next", "observation"].reshape(-1)
    counts = torch.bincount((s * A + a) * S + s2, minlength=S * A * S).double()
    return counts / counts.sum()


@pytest.mark.slow
def test_same_distribution_as_torchrl_collector():
    """Transition frequencies, episode endings and rewards agree within sampling noise (40k frames each)."""
    mdp, actor = small_mdp(), actor_with(LOGITS)
    frames = 40_000
    ours = model_batches(mdp, actor, frames, steps=25, envs=32)
    theirs = torchrl_batches(mdp, actor, frames, steps=25, envs=32)
    tv = 0.5 * (_transition_freq(ours) - _transition_freq(theirs)).abs().sum().item()
    # measured: two seeds of either collector differ by 0.011-0.014; the policy's logits scaled by 1.3
    # (a wrong sampler of that size) by 0.047
    assert tv < 0.025, tv
    for key in (("next", "terminated"), ("next", "truncated"), ("next", "done")):
        r_ours, r_theirs = ours[key].float().mean().item(), theirs[key].float().mean().item()
        assert r_ours == pytest.approx(r_theirs, abs=0.01), key
    assert ours["next", "reward"].mean().item() == pytest.approx(theirs["next", "reward"].mean().item(), abs=0.02)
    # the exact action probabilities of the visited states are recorded as TorchRL's actor records them
    logp = torch.log_softmax(LOGITS, -1)
    assert torch.allclose(ours["action_log_prob"], logp[ours["observation"], ours["action"]])
    assert torch.equal(ours["logits"], LOGITS[ours["observation"]])


def test_episode_bookkeeping_follows_step_counter():
    batch = model_batches(small_mdp(), actor_with(LOGITS), 2_000)
    done = batch["next", "done"].squeeze(-1)
    assert not batch["done"].any() and not batch["terminated"].any() and not batch["truncated"].any()
    assert torch.equal(done, batch["next", "terminated"].squeeze(-1) | batch["next", "truncated"].squeeze(-1))
    count, ids = batch["step_count"].squeeze(-1), batch["collector", "traj_ids"]
    assert torch.equal(batch["next", "step_count"].squeeze(-1), count + 1)
    assert torch.equal(batch["next", "truncated"].squeeze(-1), count + 1 >= MAX_STEPS)
    assert done.any(), "the test MDP must end episodes"
    # after a done step: a fresh episode (step 0, a new id, an initial state); otherwise the chain continues
    prev_done = done[:, :-1]
    assert torch.equal(count[:, 1:] == 0, prev_done)
    assert torch.equal(ids[:, 1:] != ids[:, :-1], prev_done)
    cont = ~prev_done
    assert torch.equal(batch["observation"][:, 1:][cont], batch["next", "observation"][:, :-1][cont])
    assert (batch["observation"][:, 1:][prev_done] <= 2).all()  # the initial distribution's support
    new_ids = ids[:, 1:][prev_done]
    assert new_ids.unique().numel() == new_ids.numel()


def test_resume_continues_exactly_and_seeds_fix_the_stream():
    mdp, actor = small_mdp(), actor_with(LOGITS)

    def make(seed=0):
        return TabularModelCollector(mdp, actor, num_envs=N, frames_per_batch=3 * N, max_steps=MAX_STEPS, seed=seed)

    first = make()
    it = iter(first)
    for _ in range(3):
        next(it)
    state = first.state_dict()
    expected = [next(it) for _ in range(2)]
    resumed = make(seed=123)
    resumed.load_state_dict(state)
    it2 = iter(resumed)
    for want in expected:
        got = next(it2)
        assert all(torch.equal(got[k], want[k]) for k in want.keys(True, True))
    a, b, c = (next(iter(make(seed))) for seed in (5, 5, 6))
    assert torch.equal(a["action"], b["action"]) and torch.equal(a["next", "observation"], b["next", "observation"])
    assert not torch.equal(a["next", "observation"], c["next", "observation"])


def test_reads_the_current_policy_at_every_batch():
    mdp = small_mdp()
    actor = actor_with(torch.zeros(S, A))
    collector = TabularModelCollector(mdp, actor, num_envs=N, frames_per_batch=50 * N, max_steps=MAX_STEPS)
    it = iter(collector)
    assert 0 < next(it)["action"].float().mean().item() < 1
    policy = next(m for m in actor.modules() if hasattr(m, "logits"))
    with torch.no_grad():
        policy.logits[:, 1] = 50.0  # always action 1
    collector.update_policy_weights_()
    assert (next(it)["action"] == 1).all()


def test_bad_input_is_named():
    mdp = small_mdp()
    with pytest.raises(TypeError, match="tabular actor"):
        TabularModelCollector(mdp, make_categorical_mlp_actor(3, A), num_envs=2, frames_per_batch=4, max_steps=5)
    with pytest.raises(ValueError, match="multiple of num_envs"):
        TabularModelCollector(mdp, actor_with(LOGITS), num_envs=3, frames_per_batch=4, max_steps=5)
    with pytest.raises(ValueError, match=r"table is \[3, 2\]"):
        TabularModelCollector(mdp, make_tabular_actor(3, A), num_envs=2, frames_per_batch=4, max_steps=5)
    c = TabularModelCollector(mdp, actor_with(LOGITS), num_envs=2, frames_per_batch=4, max_steps=5)
    other = TabularModelCollector(mdp, actor_with(LOGITS), num_envs=3, frames_per_batch=6, max_steps=5)
    with pytest.raises(ValueError, match="for \\[3\\] envs"):
        c.load_state_dict(other.state_dict())


def test_without_a_step_limit_episodes_end_only_in_terminal_states_and_postproc_runs():
    seen = []

    def postproc(batch):
        seen.append(batch.shape)
        return batch.set("marked", torch.ones(batch.shape))

    collector = TabularModelCollector(small_mdp(), actor_with(LOGITS), num_envs=N, frames_per_batch=25 * N,
                                      max_steps=None, total_frames=100 * N, postproc=postproc)
    batches = list(collector)
    batch = torch.cat(batches, 1)
    assert len(batches) == 4 and seen == [torch.Size([N, 25])] * 4 and (batch["marked"] == 1).all()
    assert not batch["next", "truncated"].any()
    assert torch.equal(batch["next", "done"], batch["next", "terminated"])
    assert (batch["next", "step_count"] > MAX_STEPS).any()  # no limit: some episodes run past 6 steps


# --------------------------------------------------- an epsilon-uniform behaviour
PEAKED = torch.tensor([[8.0, -8.0], [-6.0, 6.0], [5.0, -5.0], [-7.0, 7.0], [0.0, 0.0]])


@pytest.mark.slow
def test_epsilon_uniform_behaviour_is_sampled_and_recorded_by_both_collectors():
    """An actor from make_epsilon_uniform_actor: both collectors draw from, and record, the mixture."""
    from torchrl_sail.modules import make_epsilon_uniform_actor

    mdp, eps = small_mdp(), 0.3
    behavior = make_epsilon_uniform_actor(actor_with(PEAKED), eps)
    mix = (1 - eps) * torch.softmax(PEAKED, -1) + eps / A
    ours = model_batches(mdp, behavior, 40_000, steps=25, envs=32)
    theirs = torchrl_batches(mdp, behavior, 40_000, steps=25, envs=32)
    for batch in (ours, theirs):
        s, a = batch["observation"], batch["action"]
        assert torch.allclose(batch["action_log_prob"], mix.log()[s, a], atol=1e-5)
        assert torch.allclose(batch["logits"].softmax(-1), mix[s], atol=1e-6)
        # the off-policy actions are taken: state 0 (policy 1 - 3e-7 on action 0) takes action 1 at rate eps / 2
        at0 = a[s == 0]
        assert at0.numel() > 2000
        assert (at0 == 1).double().mean().item() == pytest.approx(eps / A, abs=0.02)
    tv = 0.5 * (_transition_freq(ours) - _transition_freq(theirs)).abs().sum().item()
    assert tv < 0.025, tv
    # without the mixture the same state almost never tries action 1
    plain = model_batches(mdp, actor_with(PEAKED), 4000, steps=25, envs=32)
    assert (plain["action"][plain["observation"] == 0] == 1).sum() <= 2


def test_epsilon_zero_behaviour_gives_the_plain_actors_batches_bit_for_bit():
    from torchrl_sail.modules import make_epsilon_uniform_actor

    mdp = small_mdp()
    plain = model_batches(mdp, actor_with(LOGITS), 320, seed=4)
    mixed = model_batches(mdp, make_epsilon_uniform_actor(actor_with(LOGITS), 0.0), 320, seed=4)
    assert (plain == mixed).all()


def test_epsilon_behaviour_follows_the_learning_actor_and_bad_mixtures_are_named():
    from torchrl_sail.modules import EpsilonUniformLogits, make_epsilon_uniform_actor, make_gaussian_actor

    mdp, actor = small_mdp(), actor_with(LOGITS)
    collector = TabularModelCollector(mdp, make_epsilon_uniform_actor(actor, 0.2), num_envs=N,
                                      frames_per_batch=4 * N, max_steps=MAX_STEPS)
    with torch.no_grad():
        actor.module[0].module.logits.copy_(PEAKED)  # an update of the learning policy
    batch = collector.rollout()
    mix = 0.8 * torch.softmax(PEAKED, -1) + 0.2 / A
    assert torch.allclose(batch["action_log_prob"], mix.log()[batch["observation"], batch["action"]], atol=1e-5)
    twice = make_epsilon_uniform_actor(make_epsilon_uniform_actor(actor, 0.1), 0.1)
    with pytest.raises(ValueError, match="2 EpsilonUniformLogits"):
        TabularModelCollector(mdp, twice, num_envs=N, frames_per_batch=4 * N, max_steps=MAX_STEPS)
    for bad in (1.5, -0.1, float("nan")):
        with pytest.raises(ValueError, match="epsilon must be in"):
            EpsilonUniformLogits(bad)
    with pytest.raises(TypeError, match="Categorical ProbabilisticActor"):
        make_epsilon_uniform_actor(make_gaussian_actor(3, 2, hidden=(4,)), 0.1)
