"""Off-policy weights, the episode replay buffer and off-policy verification."""
import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, SliceSampler, TensorDictReplayBuffer

from torchrl_sail.data import EpisodeAssembler, EpisodeReplayBuffer, OffPolicyWeights, emphatic_trace
from torchrl_sail.modules import make_tabular_actor
from torchrl_sail.tabular import grad_log_stationary, random_mdp
from torchrl_sail.verify import estimate_state_dist_grad


def test_emphatic_trace_by_hand():
    r = torch.tensor([[2.0, 0.5, 3.0, 1.0]])
    starts = torch.tensor([[True, False, True, False]])
    F = emphatic_trace(r, starts, beta=0.9, trace_clip=None)
    f1 = 0.9 * 2.0 * 1.0 + 0.1
    assert torch.allclose(F, torch.tensor([[1.0, f1, 1.0, 0.9 * 3.0 + 0.1]]))
    Fc = emphatic_trace(torch.full((1, 6), 5.0), torch.tensor([[True] + [False] * 5]), beta=0.9, trace_clip=3.0)
    assert Fc.max() == 3.0


def _reference_trace(ratio, starts, beta, trace_clip, initial_trace=None, initial_ratio=None):
    """The trace's rule written out column by column, as the docstring states it."""
    N, T = ratio.shape
    F = torch.empty_like(ratio)
    prev_F = torch.ones(N) if initial_trace is None else initial_trace
    prev_r = torch.ones(N) if initial_trace is None else initial_ratio
    for t in range(T):
        f = beta * prev_r * prev_F + (1.0 - beta)
        if trace_clip is not None:
            f = f.clamp_max(trace_clip)
        if t == 0 and initial_trace is None:
            f = torch.ones(N)
        F[:, t] = torch.where(starts[:, t], torch.ones(N), f)
        prev_F, prev_r = F[:, t], ratio[:, t]
    return F


@pytest.mark.parametrize("trace_clip", [None, 3.0])
def test_emphatic_trace_equals_the_rule_written_out_exactly(trace_clip):
    """The vectorised loop (beta * r for all columns at once, restarts only where a column has one) gives
    the column-by-column rule's values bit for bit, with and without a carried trace."""
    gen = torch.Generator().manual_seed(1)
    for N, T in ((1, 200), (20, 120), (8, 48)):
        ratio = torch.rand(N, T, generator=gen) * 4
        starts = torch.rand(N, T, generator=gen) < 0.03
        starts[:, 0] = True
        assert torch.equal(emphatic_trace(ratio, starts, beta=0.9, trace_clip=trace_clip),
                           _reference_trace(ratio, starts, 0.9, trace_clip))
        starts[:, 0] = torch.rand(N, generator=gen) < 0.5  # carried rows continue from the last batch
        F0, r0 = 1 + 3 * torch.rand(N, generator=gen), 2 * torch.rand(N, generator=gen)
        assert torch.equal(emphatic_trace(ratio, starts, beta=0.8, trace_clip=trace_clip, initial_trace=F0,
                                          initial_ratio=r0),
                           _reference_trace(ratio, starts, 0.8, trace_clip, F0, r0))
    assert emphatic_trace(torch.ones(3, 0), torch.ones(3, 0, dtype=torch.bool), beta=0.9).shape == (3, 0)


@pytest.mark.parametrize("trace_clip", [None, 3.0])
def test_trace_by_segment_equals_the_row_loop_exactly(trace_clip):
    """The flat-sample path (episodes side by side, a loop over the longest one) gives emphatic_trace's
    values bit for bit, with ratios large enough that the clip binds."""
    from torchrl_sail.data.offpolicy import _trace_by_segment

    gen = torch.Generator().manual_seed(0)
    for N, T in ((1, 300), (3, 50)):
        ratio = torch.rand(N, T, generator=gen) * 4
        starts = torch.rand(N, T, generator=gen) < 0.05
        starts[:, 0] = True
        expected = emphatic_trace(ratio, starts, beta=0.9, trace_clip=trace_clip)
        got = _trace_by_segment(ratio, starts, beta=0.9, trace_clip=trace_clip)
        assert torch.equal(got, expected)
        if trace_clip is not None:
            assert expected.max() == trace_clip
    one_segment = torch.zeros(1, 20, dtype=torch.bool)
    one_segment[0, 0] = True  # nothing to gain: the row loop itself
    ratio = torch.rand(1, 20, generator=gen)
    assert torch.equal(_trace_by_segment(ratio, one_segment, beta=0.5, trace_clip=None),
                       emphatic_trace(ratio, one_segment, beta=0.5))


def transitions(logits_behavior, n=40, seed=0, S=4, A=3):
    gen = torch.Generator().manual_seed(seed)
    s = torch.randint(S, (n,), generator=gen)
    pb = torch.softmax(logits_behavior, -1)
    a = torch.multinomial(pb[s], 1, generator=gen).squeeze(-1)
    done = torch.zeros(n, 1, dtype=torch.bool)
    done[n // 2 - 1] = True
    return TensorDict({"observation": s, "action": a, "action_log_prob": pb[s, a].log(),
                       "next": {"observation": torch.roll(s, -1), "done": done}}, [n])


def test_weight_modes_and_rule():
    target = make_tabular_actor(4, 3, torch.randn(4, 3, generator=torch.Generator().manual_seed(1)))
    beh = torch.randn(4, 3, generator=torch.Generator().manual_seed(2))
    td = transitions(beh)
    pt = torch.softmax(target.module[0].module.logits.detach(), -1)
    rho = pt[td["observation"], td["action"]] / torch.softmax(beh, -1)[td["observation"], td["action"]]
    w_none = OffPolicyWeights(target, mode="none").weights(td)
    assert torch.equal(w_none, torch.ones(40))
    w_rho = OffPolicyWeights(target, mode="rho", truncation=1.5).weights(td)
    assert torch.allclose(w_rho, rho.clamp_max(1.5), rtol=1e-5)
    w = OffPolicyWeights(target, beta=0.8, truncation=2.0, trace_clip=None).weights(td)
    starts = torch.zeros(1, 40, dtype=torch.bool)
    starts[0, 0] = starts[0, 20] = True  # the episode boundary after step 19
    F = emphatic_trace(rho.clamp_max(2.0)[None], starts, beta=0.8)
    assert torch.allclose(w, (F * rho.clamp_max(2.0))[0], rtol=1e-5)


def test_held_exploration_trace_takes_one_ratio_per_block():
    """hold=k: the trace multiplies by the ratio of the frames that redrew the noise (step_count % k == 0)
    only; the weight keeps each frame's own ratio."""
    target = make_tabular_actor(4, 3, torch.randn(4, 3, generator=torch.Generator().manual_seed(1)))
    beh = torch.randn(4, 3, generator=torch.Generator().manual_seed(2))
    td = transitions(beh, n=12)
    td["next", "done"][:] = False
    td.set("step_count", (torch.arange(12) + 1)[:, None])  # redraws at steps 2, 4, 6, ... (hold 2)
    r = OffPolicyWeights(target, mode="rho", truncation=3.0).weights(td)
    w = OffPolicyWeights(target, beta=0.5, truncation=3.0, trace_clip=None, hold=2).weights(td)
    F = [1.0]
    for t in range(1, 12):
        prev = float(r[t - 1]) if int(td["step_count"][t - 1]) % 2 == 0 else 1.0
        F.append(0.5 * prev * F[-1] + 0.5)
    assert torch.allclose(w, torch.tensor(F) * r, rtol=1e-5)
    per_frame = OffPolicyWeights(target, beta=0.5, truncation=3.0, trace_clip=None).weights(td)
    assert not torch.allclose(w, per_frame)
    assert torch.allclose(OffPolicyWeights(target, beta=0.5, truncation=3.0, trace_clip=None, hold=1).weights(td),
                          per_frame)
    with pytest.raises(KeyError, match="step_count"):
        OffPolicyWeights(target, hold=2).weights(td.exclude("step_count"))
    with pytest.raises(ValueError, match="hold must be >= 1"):
        OffPolicyWeights(target, hold=0)


def test_carry_matches_one_pass():
    target = make_tabular_actor(4, 3, torch.randn(4, 3))
    td = transitions(torch.zeros(4, 3), n=40).reshape(2, 20)
    td["next", "done"][:] = False
    whole = OffPolicyWeights(target).weights(td)
    streamer = OffPolicyWeights(target, carry=True)
    parts = torch.cat([streamer.weights(td[:, :7]), streamer.weights(td[:, 7:])], 1)
    assert torch.allclose(whole, parts, rtol=1e-5)


def test_transform_in_a_replay_buffer_and_errors():
    target = make_tabular_actor(4, 3)
    td = transitions(torch.randn(4, 3), n=40)
    td["episode"] = (torch.arange(40) >= 20).long()
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100), sampler=SliceSampler(slice_len=10, traj_key="episode"),
                                batch_size=20)
    rb.extend(td)
    weigher = OffPolicyWeights(target, slice_len=10)
    rb.append_transform(weigher)
    sample = rb.sample()
    assert sample["sail_weight"].shape == (20,) and (sample["sail_weight"] > 0).all()
    # the live policy is not part of the buffer's modules: not put in eval mode, not saved
    assert target.training
    assert not any("logits" in k for k in rb.state_dict().get("_transform", {}).keys())
    with pytest.raises(KeyError, match="action_log_prob"):
        OffPolicyWeights(target).weights(td.exclude("action_log_prob"))
    with pytest.raises(ValueError, match="beta"):
        OffPolicyWeights(target, beta=1.0)
    with pytest.raises(ValueError, match="mode"):
        OffPolicyWeights(target, mode="retrace")


def test_episode_assembler_and_buffer():
    asm = EpisodeAssembler()
    done = torch.tensor([[False, True, False, False], [False, False, False, True]])[..., None]
    b = TensorDict({"observation": torch.arange(8).reshape(2, 4), "action": torch.zeros(2, 4, dtype=torch.long),
                    "next": {"observation": torch.arange(8).reshape(2, 4) + 1, "done": done, "terminated": done}}, [2, 4])
    eps = asm(b)
    assert [e["observation"].tolist() for e in eps] == [[0, 1], [4, 5, 6, 7]]
    rb = EpisodeReplayBuffer(capacity=2, max_steps=5)
    rb.extend(eps + [eps[0]])
    assert len(rb) == 2  # the oldest episode went first
    assert rb.sample(5).shape == (2, 4)  # padded to the longest sampled episode, not to max_steps
    flat = rb.transitions(rb.sample(5))  # both stored episodes: [4, 5, 6, 7] and [0, 1]
    assert sorted(flat["observation"].tolist()) == [0, 1, 4, 5, 6, 7]
    # each stored terminating step leads to its own episode's first state
    for i in range(2):
        ep = rb.transitions(rb.rb.storage[torch.tensor([i])])
        assert ep["next", "observation"][-1] == ep["observation"][0]
    with pytest.raises(ValueError, match="max_steps"):
        EpisodeReplayBuffer(1, 2).extend([eps[1]])


def _relative_errors(mdp, logits, behavior, seed) -> dict:
    """Relative error of the centred estimate from 200k transitions of ``behavior``, unweighted and trace-weighted."""
    ref = grad_log_stationary(mdp, logits)
    errs = {}
    for name, w in (("none", {"mode": "none"}), ("trace", {})):
        est = estimate_state_dist_grad(mdp, logits, transitions=200_000, seed=seed, behavior_logits=behavior,
                                       weighting=w, lr=0.02)
        errs[name] = float((est.centred.double() - ref).norm() / ref.norm())
    return errs


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0])  # ~40 s a seed on a slow 2-core machine; seed 1 passed too when last run
def test_weighted_off_policy_estimate_beats_unweighted(seed):
    mdp, logits = random_mdp(8, 3, seed=seed)
    behavior = logits + 1.0 * torch.randn(8, 3, generator=torch.Generator().manual_seed(50 + seed))
    errs = _relative_errors(mdp, logits, behavior, seed)
    assert errs["trace"] < 0.5 * errs["none"], errs
    assert errs["trace"] < 0.2, errs
    assert math.isfinite(errs["none"])


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_epsilon_uniform_behaviour_is_corrected_by_the_weights(seed):
    """Data of (1 - 0.3) pi + 0.3 uniform around a peaked pi (the racetrack's algo.behavior_epsilon):
    the trace-weighted estimate is near the exact gradient, the unweighted one is not.
    Measured (200k transitions): trace 0.059 / 0.119, unweighted 0.36 / 1.44, on-policy data 0.041 / 0.088."""
    from torchrl_sail.modules import epsilon_uniform_logits

    mdp, logits = random_mdp(8, 3, seed=seed)
    logits = 3.0 * logits  # most states put 0.8-0.99 on one action
    behavior = epsilon_uniform_logits(logits, 0.3)
    errs = _relative_errors(mdp, logits, behavior, seed)
    assert errs["trace"] < 0.2, errs
    assert errs["trace"] < 0.35 * errs["none"], errs
