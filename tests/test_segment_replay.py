"""Neural off-policy SAIL's replay: SegmentReplayBuffer (restart link, capacity, state) and SegmentReplaySource."""
import pytest
import torch
from tensordict import TensorDict

from torchrl_sail.data import OffPolicyWeights, SegmentReplayBuffer
from torchrl_sail.trainer import SegmentReplaySource


def _batch(obs, term, action=None):
    """A collector batch [N, T]: ("next", obs) = obs + 0.5, so a linked step is recognisable."""
    obs = torch.tensor(obs, dtype=torch.float32)
    t = torch.tensor(term)[..., None]
    N, T = obs.shape
    return TensorDict({"observation": obs[..., None], "action": torch.zeros(N, T, 2) if action is None else action,
                       "action_log_prob": torch.zeros(N, T), "extra": torch.ones(N, T),
                       "next": {"observation": obs[..., None] + 0.5, "terminated": t, "done": t,
                                "truncated": torch.zeros_like(t), "reward": torch.ones(N, T, 1)}}, [N, T])


def test_restart_link_inside_a_row_and_across_batches():
    rb = SegmentReplayBuffer(12)
    # row 0 ends an episode inside the batch (at t=1) and at its last step; row 1 never ends
    rb.extend(_batch([[0, 1, 2], [10, 11, 12]], [[False, True, True], [False, False, False]]))
    rows = rb.storage_rows(torch.tensor([0, 1]))
    assert rows["next", "observation"][0, :, 0].tolist() == [0.5, 2.0, 2.5]  # t=1 -> the reset state 2
    assert rows["next", "restart"][0, :, 0].tolist() == [False, True, False]
    assert rows["valid"].tolist() == [[True, True, False], [True, True, True]]  # t=2 awaits its successor
    assert "extra" not in rows.keys() and ("next", "reward") not in rows.keys(True)  # only what SAIL reads
    rb.extend(_batch([[5, 6, 7], [13, 14, 15]], [[False] * 3, [False] * 3]))
    assert len(rb) == 4  # linking a stored row in place does not count as storing one
    rows = rb.storage_rows(torch.tensor([0]))
    assert rows["next", "observation"][0, :, 0].tolist() == [0.5, 2.0, 5.0]  # linked to the next batch's start
    assert rows["valid"].all() and rows["next", "restart"][0, :, 0].tolist() == [False, True, True]
    flat = rb.transitions(rb.storage_rows(torch.tensor([1, 0])))
    assert flat["observation"][:, 0].tolist() == [10, 11, 12, 0, 1, 2]  # row by row, each in time order


def test_capacity_is_in_frames_and_the_oldest_rows_go_first():
    with pytest.raises(ValueError, match="at least two batches"):
        SegmentReplayBuffer(8).extend(_batch([[0, 1, 2], [3, 4, 5]], [[False] * 3] * 2))
    rb = SegmentReplayBuffer(13, seed=0)  # 4 rows of 3 frames
    for k in range(4):
        rb.extend(_batch([[10 * k, 10 * k + 1, 10 * k + 2], [10 * k + 5] * 3], [[False] * 3] * 2))
    assert len(rb) == 4 and rb.frames == 12
    firsts = set(rb.sample(200)["observation"][:, 0, 0].tolist())
    assert firsts == {20.0, 25.0, 30.0, 35.0}  # batches 2 and 3 only
    with pytest.raises(ValueError, match="rows of 4 frames after rows of 3"):
        rb.extend(_batch([[0, 1, 2, 3]] * 2, [[False] * 4] * 2))
    with pytest.raises(KeyError, match="action_log_prob"):
        rb.extend(_batch([[0, 1, 2]] * 2, [[False] * 3] * 2).exclude("action_log_prob"))


def test_state_dict_restores_rows_pending_links_and_sampling():
    a = SegmentReplayBuffer(12, seed=3)
    a.extend(_batch([[0, 1, 2], [10, 11, 12]], [[False, False, True], [False] * 3]))
    b = SegmentReplayBuffer(12, seed=99)
    b.load_state_dict(a.state_dict())
    nxt = _batch([[7, 8, 9], [13, 14, 15]], [[False] * 3] * 2)
    a.extend(nxt)
    b.extend(nxt)
    sa, sb = a.sample(5), b.sample(5)
    assert torch.equal(sa["observation"], sb["observation"])
    assert b.storage_rows(torch.tensor([0]))["next", "observation"][0, -1, 0] == 7.0  # the pending link survived


def _stream_batch(obs, truncate_at=None):
    """A batch [N, T] whose ("next", obs) is the row's next observation (obs[:, T] the successor of the last column),
    except a truncated step, whose successor is its own final observation (here -obs)."""
    obs = torch.tensor(obs, dtype=torch.float32)[..., None]
    nxt = obs[:, 1:].clone()
    cur = obs[:, :-1]
    trunc = torch.zeros(*cur.shape[:2], 1, dtype=torch.bool)
    if truncate_at is not None:
        trunc[truncate_at] = True
        nxt[truncate_at] = -cur[truncate_at]
    N, T = cur.shape[:2]
    return TensorDict({"observation": cur, "action": torch.zeros(N, T, 2), "action_log_prob": torch.zeros(N, T),
                       "next": {"observation": nxt, "terminated": torch.zeros_like(trunc), "done": trunc,
                                "truncated": trunc}}, [N, T])


def test_state_dict_leaves_out_successors_that_are_the_next_frame_and_rebuilds_them_bit_for_bit():
    a = SegmentReplayBuffer(24, seed=1)
    a.extend(_stream_batch([[0, 1, 2, 3, 4], [10, 11, 12, 13, 14]], truncate_at=(1, 2)))
    b2 = _stream_batch([[5, 6, 7, 8, 9], [15, 16, 17, 18, 19]])
    b2["observation"][0, 1] = -0.0  # the step before's stored successor is 6.0: differs
    b2["next", "observation"][0, 0] = 0.0  # and +0.0 against the next frame's -0.0: differs by its bits only
    a.extend(b2)
    def bits(rows):  # each entry's bytes (TensorDict.clone would turn -0.0 into 0.0: torch.clone per entry)
        return {k: (v.clone().view(torch.uint8) if v.is_floating_point() else v.clone())
                for k, v in rows.items(True, True)}
    before = bits(a.storage_rows(torch.arange(len(a))))
    state = a.state_dict()
    flat = state["storage"]["_storage"]["_storage"]
    assert "next.observation" not in flat  # kept only where it is not the next frame's observation
    part = state["successors"]["parts"]["next.observation"]
    assert part["differs"].sum().item() == 2 and part["values"].flatten().tolist() == [-12.0, 0.0]
    assert part["values"].flatten()[1].item() == 0.0 and not torch.signbit(part["values"].flatten()[1])
    live = bits(a.storage_rows(torch.arange(len(a))))
    assert all(torch.equal(live[k], before[k]) for k in before)  # the live rows are untouched
    b = SegmentReplayBuffer(24, seed=5)
    b.load_state_dict(state)
    after = b.storage_rows(torch.arange(len(b)))
    assert after.batch_size == torch.Size([4, 4]) and list(bits(after)) == list(before)
    for key, value in bits(after).items():  # bit for bit: the stored -0.0 stays -0.0, its successor 0.0
        assert torch.equal(value, before[key]), key
    assert torch.equal(a.sample(4)["observation"], b.sample(4)["observation"])  # the sampler's generator too


def test_state_dict_without_its_successor_record_is_refused():
    """A state must carry the ("next", obs) record its stored rows were compacted with."""
    a = SegmentReplayBuffer(12, seed=3)
    a.extend(_batch([[0, 1, 2], [10, 11, 12]], [[False, True, False], [False] * 3]))
    state = {k: v for k, v in a.state_dict().items() if k != "successors"}
    with pytest.raises(KeyError, match="successors"):
        SegmentReplayBuffer(12).load_state_dict(state)


class _Stream:
    """A stand-in collector: yields the given batches, records weight updates."""

    def __init__(self, batches):
        self.batches, self.updates = list(batches), 0

    def __iter__(self):
        return iter(self.batches)

    def update_policy_weights_(self):
        self.updates += 1

    def shutdown(self):
        pass


def test_weights_are_one_for_the_behaviour_policy_itself_and_the_ratio_after_it_moves():
    """The behaviour log-probability HeldGaussianExploration stores is the policy's own Gaussian marginal:
    replayed under the unchanged policy every weight is exactly 1; after the policy moves, mode 'rho' gives
    pi_new(a|s) / pi_old(a|s), truncated at c."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from torchrl_sail.domains.walker import make_exploration_policy
    from torchrl_sail.modules import make_gaussian_actor

    torch.manual_seed(0)
    actor = make_gaussian_actor(3, 2, hidden=(8,), std=0.3)
    explore = make_exploration_policy(actor, hold=4, seed=0)
    batches = []
    with set_exploration_type(ExplorationType.RANDOM):
        for k in range(3):
            obs = torch.randn(4, 6, 3)
            steps = [explore(TensorDict({"observation": obs[:, t], "step_count": torch.full((4, 1), t + 6 * k)}, [4]))
                     for t in range(6)]
            td = torch.stack(steps, 1)
            term = torch.zeros(4, 6, 1, dtype=torch.bool)
            td.set("next", TensorDict({"observation": obs + 0.1, "terminated": term, "done": term}, [4, 6]))
            batches.append(td)
    weigher = OffPolicyWeights(actor, mode="trace")
    source = SegmentReplaySource(SegmentReplayBuffer(48, transform=weigher, seed=0), _Stream(batches), replay_ratio=2.0)
    part = next(source.iteration())
    assert part.frames == 24 and part.transitions.batch_size.numel() == 48  # 2 TD transitions per new frame
    torch.testing.assert_close(part.weights, torch.ones(48), rtol=0, atol=1e-5)
    assert float(part.metrics["weight_ess"]) == pytest.approx(1.0, abs=1e-6)
    with torch.no_grad():
        for p in actor.parameters():
            p.add_(0.2 * torch.randn_like(p))
    weigher.mode = "rho"
    part = next(source.iteration())
    dist = actor.get_dist(part.transitions.select("observation").copy())
    expected = (dist.log_prob(part.transitions["action"]) - part.transitions["action_log_prob"]).exp().clamp_max(10.0)
    torch.testing.assert_close(part.weights, expected, rtol=1e-4, atol=1e-6)
    assert not torch.allclose(part.weights, torch.ones_like(part.weights), atol=1e-3)
    assert len(source.replay) == 8  # two batches of 4 rows


@pytest.mark.slow
def test_weighted_replay_recovers_the_target_policys_exact_gradient_better_than_unweighted():
    """On a random MDP whose exact grad log d^pi is known, a tabular f trained by TD from SegmentReplaySource on
    a DIFFERENT behaviour policy's stream, weighted by OffPolicyWeights, lands near the target policy's exact
    gradient; unweighted it converges to the behaviour policy's instead."""
    from torchrl.collectors import Collector

    from torchrl_sail.modules import make_tabular_actor, make_tabular_grad_net
    from torchrl_sail.objectives import StateDistGradLoss
    from torchrl_sail.tabular import TabularEnv, grad_log_stationary, random_mdp, stationary_distribution
    from torchrl_sail.updaters import SequentialTabularTD

    S, A = 6, 2
    mdp, target = random_mdp(S, A, seed=0)
    behaviour = target + 0.7 * torch.randn(S, A, generator=torch.Generator().manual_seed(5))
    ref = grad_log_stationary(mdp, target).float()
    d = stationary_distribution(mdp, target).float()
    errs = {}
    for mode in ("none", "trace"):
        actor = make_tabular_actor(S, A, target)
        f = make_tabular_grad_net(S, S * A)
        loss = StateDistGradLoss(f, actor)
        weigher = OffPolicyWeights(actor, mode=mode)
        loss.set_keys(weight=weigher.out_key)
        td = SequentialTabularTD(loss, lr=0.05, lr_decay=(0.002 / 0.05) ** (1 / 150))
        collector = Collector(TabularEnv(mdp, num_envs=8, seed=1), make_tabular_actor(S, A, behaviour),
                              frames_per_batch=8 * 25, total_frames=-1)
        source = SegmentReplaySource(SegmentReplayBuffer(4000, transform=weigher, seed=2), collector, replay_ratio=2.0)
        for _ in range(150):  # 30k frames, 60k TD transitions
            for part in source.iteration():
                td(part.transitions)
            td.end_iteration()
        source.shutdown()
        table = f.module.table.detach()
        errs[mode] = float(((table - d @ table) - ref).norm() / ref.norm())
    # measured: trace 0.21, none 0.52 (on-policy data from the target itself: 0.17; the two policies' exact
    # gradients differ by 0.15 of its norm)
    assert errs["trace"] < 0.3, errs
    assert errs["trace"] < 0.6 * errs["none"], errs


def test_walker_sail_reuse_through_the_app_replays_and_resumes(tmp_path):
    """`sail domain=walker algo=sail_reuse` on a tiny setting: each iteration adds one batch (2 walkers x 10
    frames) and takes replay_ratio x 20 TD transitions; a resumed run continues the replay buffer and f's
    optimiser from the checkpoint."""
    from test_app import app

    walker = ["domain=walker", "domain.bc_epochs=1", "eval.episodes=1", "domain.eval_num_envs=1",
              "domain.eval_workers=1", "algo=sail_reuse", "algo.policy_start_episodes=0", "domain.num_envs=2",
              "domain.collector=local", "domain.steps_per_batch=10", "algo.replay_ratio=1.6",
              "algo.replay_frames=1000", "trainer.eval_interval=0", "trainer.checkpoint_interval=1",
              "trainer.progress=false", "logger.backend=none"]
    run_dir = tmp_path / "run"
    app(run_dir, *walker, "trainer.iterations=2")
    first = torch.load(run_dir / "checkpoint.pt", weights_only=False)
    resumed = app(run_dir, *walker, "trainer.iterations=3", "resume=true")
    second = torch.load(run_dir / "checkpoint.pt", weights_only=False)
    assert resumed["timings"]["iterations"] == 3 and resumed["timings"]["frames"] == 60
    buffers = [SegmentReplayBuffer(1000) for _ in range(2)]
    for buf, c in zip(buffers, (first, second)):
        buf.load_state_dict(c["source"]["replay"])
    assert [len(b) for b in buffers] == [4, 6]  # rows of 10 frames: 2 per iteration, carried across the resume
    assert torch.equal(buffers[0].storage_rows(torch.arange(4))["observation"],
                       buffers[1].storage_rows(torch.arange(4))["observation"])
    # weights.hold follows domain.exploration_hold (8): the step counter is stored for the block trace
    assert resumed["config"]["algo"]["weights"]["hold"] == 8
    assert "step_count" in buffers[1].storage_rows(torch.arange(1)).keys()
    steps = [c["step"]["td_updater"]["optimizer"]["state"][0]["step"].item() for c in (first, second)]
    assert steps == [4, 6]  # 1.6 x 20 = 32 transitions per iteration: 2 minibatches of 16
