"""The racetrack domain: every rule of the note, the env wrapper and the oracle."""
from __future__ import annotations

import time

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from torchrl_sail.envs import ACTION_NAMES, RacetrackConfig, make_racetrack, optimal_policy
from torchrl_sail.tabular import TabularMDP, finite_horizon_return

torch.set_num_threads(1)

VXP, VXM, VYP, VYM, KEEP = range(5)
T = 7425  # the terminal state


@pytest.fixture(scope="module")
def track():
    return make_racetrack()


@pytest.fixture(scope="module")
def oracle(track):
    return optimal_policy(track, 0.99)


def outcomes(track, x, y, vx, vy, a):
    """``{next (x, y, vx, vy) or 'T': (prob, reward)}`` of one state-action pair."""
    s = int(track.encode(x, y, vx, vy))
    out = {}
    for k in range(2):
        p = float(track.mdp.probs[s, a, k])
        if p == 0:
            continue
        n = int(track.mdp.successors[s, a, k])
        key = "T" if n == T else tuple(int(v) for v in track.decode(n))
        r = float(track.mdp.rewards[s, a, k])
        assert key not in out
        out[key] = (p, r)
    return out


def approx(out):
    return {k: (pytest.approx(p), pytest.approx(r)) for k, (p, r) in out.items()}


# ------------------------------------------------------------------ structure
def test_sizes_and_terminal(track):
    mdp = track.mdp
    assert isinstance(mdp, TabularMDP)
    assert (mdp.num_states, mdp.num_actions, mdp.successors.shape[-1]) == (7426, 5, 2)
    assert track.num_grid_states == 7425 and track.terminal_state == T
    assert len(ACTION_NAMES) == 5 and ACTION_NAMES[KEEP] == "keep"
    assert mdp.terminal.nonzero().flatten().tolist() == [T]
    # the terminal state is absorbing with zero reward
    assert (mdp.successors[T] == T).all()
    assert torch.allclose(mdp.probs[T].sum(-1), torch.ones(5, dtype=mdp.probs.dtype))
    assert (mdp.rewards[T] == 0).all()


def test_rows_sum_to_one(track):
    mdp = track.mdp
    assert (mdp.probs >= 0).all()
    assert torch.allclose(mdp.probs.sum(-1), torch.ones(7426, 5, dtype=mdp.probs.dtype), atol=1e-12)
    dense = mdp.dense_transition()
    assert torch.allclose(dense.sum(-1), torch.ones(7426, 5, dtype=dense.dtype), atol=1e-12)
    # failure slots hold exactly 0, 0.1 or 0.8
    vals = torch.unique(mdp.probs[..., 1])
    assert torch.allclose(vals, torch.tensor([0.0, 0.1, 0.8], dtype=vals.dtype))


def test_encode_decode(track):
    idx = torch.arange(7425)
    x, y, vx, vy = track.decode(idx)
    assert (track.encode(x, y, vx, vy) == idx).all()
    assert x.min() == 0 and x.max() == 32 and y.min() == 0 and y.max() == 8
    assert vx.min() == -2 and vx.max() == 2 and vy.min() == -2 and vy.max() == 2
    # the documented formula
    assert int(track.encode(4, 7, -1, 2)) == ((4 * 9 + 7) * 5 + 1) * 5 + 4
    # vectorised over broadcast tensors
    e = track.encode(torch.tensor([1, 2]), 6, 0, torch.tensor([[0], [1]]))
    assert e.shape == (2, 2)
    with pytest.raises(ValueError, match="terminal"):
        track.decode(T)
    with pytest.raises(ValueError):
        track.decode(torch.tensor([-1]))


def test_start_state(track):
    s = track.start_state
    assert s == int(track.encode(1, 6, 0, 0))
    assert tuple(int(v) for v in track.decode(s)) == (1, 6, 0, 0)
    init = track.mdp.initial
    assert init[s] == 1.0 and init.sum() == 1.0
    assert not bool(track.off_track(1, 6))


def test_build_is_fast():
    t0 = time.perf_counter()
    make_racetrack()
    assert time.perf_counter() - t0 < 1.0


def test_config_validation():
    with pytest.raises(ValueError, match="fail_prob_fast"):
        RacetrackConfig(fail_prob_fast=1.5)
    with pytest.raises(ValueError, match="start"):
        RacetrackConfig(start=(40, 1))
    with pytest.raises(ValueError, match="max_steps"):
        RacetrackConfig(max_steps=0)
    with pytest.raises(ValueError, match="max_speed"):
        RacetrackConfig(max_speed=0)


# ------------------------------------------------------------------- dynamics
@pytest.mark.parametrize("a", [VXP, VXM, VYP, VYM])
def test_failure_probabilities(track, a):
    # slow: max(|vx|, |vy|) < 2 -> fails with 0.1
    for v in [(0, 0), (1, -1), (-1, 0), (0, 1)]:
        out = outcomes(track, 10, 1, *v, a)
        probs = sorted(p for p, _ in out.values())
        assert probs == [pytest.approx(0.1), pytest.approx(0.9)], (v, out)
        fail = (10 + v[0], 1 + v[1]) + v
        assert out[fail][0] == pytest.approx(0.1)  # failure keeps the velocity
    # fast: |vx| == 2 or |vy| == 2 -> fails with 0.8 (where the action changes anything)
    for v in [(2, 0), (-2, 1), (1, 2), (0, -2)]:
        out = outcomes(track, 15, 4, *v, a)
        dv = [(1, 0), (-1, 0), (0, 1), (0, -1)][a]
        new_v = (max(-2, min(2, v[0] + dv[0])), max(-2, min(2, v[1] + dv[1])))
        pos = (15 + v[0], 4 + v[1])
        if new_v == v:  # saturated: success and failure coincide
            assert out == approx({pos + v: (1.0, out[pos + v][1])})
        else:
            assert out[pos + new_v][0] == pytest.approx(0.2)
            assert out[pos + v][0] == pytest.approx(0.8)


def test_keep_always_succeeds(track):
    for v in [(0, 0), (2, 0), (-2, -2), (1, 1), (0, 2)]:
        out = outcomes(track, 16, 4, *v, KEEP)
        pos = (16 + v[0], 4 + v[1])
        assert list(out) == [pos + v] and out[pos + v][0] == 1.0
    s = int(track.encode(16, 4, 2, 2))
    assert track.mdp.probs[s, KEEP].tolist() == [1.0, 0.0]


def test_move_then_accelerate(track):
    # position moves by the OLD velocity; the action only changes the velocity
    assert outcomes(track, 5, 1, 1, 0, VXP) == approx({(6, 1, 2, 0): (0.9, 0.0), (6, 1, 1, 0): (0.1, 0.0)})
    assert outcomes(track, 5, 1, 0, 0, VXP) == approx({(5, 1, 1, 0): (0.9, 0.0), (5, 1, 0, 0): (0.1, 0.0)})
    assert outcomes(track, 10, 2, -1, 0, VYM) == approx({(9, 2, -1, -1): (0.9, 0.0), (9, 2, -1, 0): (0.1, 0.0)})
    # at speed 2 the success probability is 0.2
    assert outcomes(track, 10, 1, 2, 1, VXM) == approx({(12, 2, 1, 1): (0.2, 0.0), (12, 2, 2, 1): (0.8, 0.0)})


def test_grid_border_clips_position_not_velocity(track):
    # x clipped at 32, velocity kept (no walls); landing at x=32 is off-track
    assert outcomes(track, 32, 4, 2, 0, KEEP) == approx({(32, 4, 2, 0): (1.0, -0.1)})
    assert outcomes(track, 31, 1, 2, 0, KEEP) == approx({(32, 1, 2, 0): (1.0, -0.1)})
    # y clipped at 8
    assert outcomes(track, 10, 7, 0, 2, KEEP) == approx({(10, 8, 0, 2): (1.0, -0.1)})
    # clipped at 0 in both axes
    assert outcomes(track, 1, 1, -2, -2, KEEP) == approx({(0, 0, -2, -2): (1.0, -0.1)})
    # the action still applies after a clipped move
    assert outcomes(track, 32, 8, 2, 2, VXM) == approx({(32, 8, 1, 2): (0.2, -0.1), (32, 8, 2, 2): (0.8, -0.1)})


def test_velocity_clipped(track):
    assert outcomes(track, 10, 1, 2, 0, VXP) == approx({(12, 1, 2, 0): (1.0, 0.0)})
    assert outcomes(track, 20, 2, -2, 0, VXM) == approx({(18, 2, -2, 0): (1.0, 0.0)})
    assert outcomes(track, 10, 6, 0, 2, VYP) == approx({(10, 8, 0, 2): (1.0, -0.1)})
    assert outcomes(track, 10, 2, 1, -2, VYM) == approx({(11, 0, 1, -2): (1.0, -0.1)})
    s = int(track.encode(10, 1, 2, 0))
    assert track.mdp.probs[s, VXP].tolist() == [1.0, 0.0]


# --------------------------------------------------------------- track, score
ON_TRACK = [(1, 1), (1, 6), (2, 6), (31, 1), (31, 6), (31, 4), (2, 4), (1, 3), (16, 1), (16, 2),
            (16, 6), (2, 5), (30, 2), (3, 6), (30, 6)]
OFF_TRACK = [(0, 3), (0, 6), (5, 0), (32, 3), (32, 6), (5, 7), (5, 8), (3, 3), (3, 5), (30, 5),
             (30, 3), (16, 4), (0, 0), (32, 8)]


@pytest.mark.parametrize("x,y", ON_TRACK)
def test_on_track_cells(track, x, y):
    assert not bool(track.off_track(x, y))


@pytest.mark.parametrize("x,y", OFF_TRACK)
def test_off_track_cells(track, x, y):
    assert bool(track.off_track(x, y))


def test_track_shape(track):
    xs, ys = torch.meshgrid(torch.arange(33), torch.arange(9), indexing="ij")
    on = ~track.off_track(xs, ys)
    # bottom strip y=1,2 (x=1..31), top row y=6, left x=1,2 and right x=31 for y=3..5
    assert int(on.sum()) == 2 * 31 + 31 + 2 * 3 + 3
    ascii_ = track.track_ascii().splitlines()
    assert len(ascii_) == 9 and all(len(r) == 33 for r in ascii_)
    assert ascii_[8 - 6][1] == "S" and ascii_[8 - 5][1:3] == "FF"
    assert sum(r.count(".") + r.count("S") + r.count("F") for r in ascii_) == 102


def test_author_code_bounds_are_parameters():
    code = make_racetrack(RacetrackConfig(off_x_max=30, inner_x=(2, 30)))
    assert bool(code.off_track(31, 1)) and bool(code.off_track(31, 6))  # x >= 31 off
    assert not bool(code.off_track(30, 4)) and not bool(code.off_track(2, 4))  # 3 <= x < 30 inner
    assert bool(code.off_track(29, 4)) and bool(code.off_track(3, 4))


def test_off_track_penalty(track):
    # landing in the infield / on track; the reward is the same for success and failure
    assert outcomes(track, 10, 2, 0, 1, VXP) == approx({(10, 3, 1, 1): (0.9, -0.1), (10, 3, 0, 1): (0.1, -0.1)})
    assert outcomes(track, 10, 1, 0, 1, VXP) == approx({(10, 2, 1, 1): (0.9, 0.0), (10, 2, 0, 1): (0.1, 0.0)})
    # leaving the track and landing back on it scores 0 (only the landing cell counts)
    assert outcomes(track, 10, 3, 0, -1, KEEP) == approx({(10, 2, 0, -1): (1.0, 0.0)})
    # every grid state-action pair gives the same reward in both slots
    r = track.mdp.rewards[:T]
    assert torch.equal(r[..., 0], r[..., 1])


def test_finish_line_completes_lap(track):
    for a in range(5):  # whatever the action and its outcome
        assert outcomes(track, 1, 5, 0, 1, a) == approx({"T": (1.0, 5.0)})
        assert outcomes(track, 2, 4, 0, 2, a) == approx({"T": (1.0, 5.0)})
    # the finish columns are tested on the landing x: (4, 5) -> (2, 6) finishes ...
    assert outcomes(track, 4, 5, -2, 1, KEEP) == approx({"T": (1.0, 5.0)})
    # ... and (2, 5) -> (3, 6) does not
    assert outcomes(track, 2, 5, 1, 1, KEEP) == approx({(3, 6, 1, 1): (1.0, 0.0)})
    # moving along y = 6 or staying below the line is no crossing
    assert outcomes(track, 1, 6, 1, 0, KEEP) == approx({(2, 6, 1, 0): (1.0, 0.0)})
    assert outcomes(track, 1, 4, 0, 1, KEEP) == approx({(1, 5, 0, 1): (1.0, 0.0)})
    s = int(track.encode(1, 5, 0, 1))
    assert (track.mdp.successors[s] == T).all() and track.mdp.terminal[T]


def test_wrong_way(track):
    # crossing downwards in the finish columns: -5 and the episode goes on
    out = outcomes(track, 1, 6, 0, -1, KEEP)
    assert out == approx({(1, 5, 0, -1): (1.0, -5.0)})
    out = outcomes(track, 2, 7, 1, -2, VXM)  # crosses downwards but lands at x = 3: no wrong way
    assert out == approx({(3, 5, 0, -2): (0.2, -0.1), (3, 5, 1, -2): (0.8, -0.1)})
    out = outcomes(track, 3, 6, -1, -1, VYP)  # lands (2, 5): wrong way
    assert out == approx({(2, 5, -1, 0): (0.9, -5.0), (2, 5, -1, -1): (0.1, -5.0)})
    # downwards outside the finish columns is only the infield penalty
    assert outcomes(track, 3, 6, 0, -1, KEEP) == approx({(3, 5, 0, -1): (1.0, -0.1)})
    # wrong way landing off-track: min(-5, -0.1) = -5
    assert outcomes(track, 1, 6, -1, -1, KEEP) == approx({(0, 5, -1, -1): (1.0, -5.0)})


def test_finish_landing_off_track():
    # min(+5, -0.1) = -0.1; by default (the author's code) the episode goes on
    track = make_racetrack()
    assert outcomes(track, 1, 5, -1, 1, KEEP) == approx({(0, 6, -1, 1): (1.0, -0.1)})
    # optionally the crossing still ends the episode (and still scores -0.1)
    alt = make_racetrack(RacetrackConfig(off_track_finish_ends=True))
    assert outcomes(alt, 1, 5, -1, 1, KEEP) == approx({"T": (1.0, -0.1)})
    assert outcomes(alt, 1, 5, 0, 1, KEEP) == approx({"T": (1.0, 5.0)})


# ----------------------------------------------- the whole table vs a reference
def _reference(x, y, vx, vy, a):
    """The note's rules written out plainly, one state-action pair at a time."""
    nx, ny = min(32, max(0, x + vx)), min(8, max(0, y + vy))
    off = nx == 0 or ny == 0 or nx > 31 or ny > 6 or (2 < nx < 31 and 2 < ny < 6)
    rewards = []
    if off:
        rewards.append(-0.1)
    finish = nx < 3 and y <= 5 and ny >= 6
    if finish:
        rewards.append(5.0)
    if nx < 3 and y >= 6 and ny <= 5:
        rewards.append(-5.0)
    r = min(rewards) if rewards else 0.0
    if finish and not off:
        return {"T": (1.0, r)}
    dvx, dvy = [(1, 0), (-1, 0), (0, 1), (0, -1), (0, 0)][a]
    sv = (min(2, max(-2, vx + dvx)), min(2, max(-2, vy + dvy)))
    p_fail = 0.0 if a == KEEP else (0.8 if max(abs(vx), abs(vy)) == 2 else 0.1)
    out = {}
    for v, p in ((sv, 1 - p_fail), ((vx, vy), p_fail)):
        if p > 0:
            key = (nx, ny) + v
            out[key] = (out.get(key, (0.0, r))[0] + p, r)
    return out


def test_whole_table_matches_reference(track):
    succ, probs, rew = track.mdp.successors.tolist(), track.mdp.probs.tolist(), track.mdp.rewards.tolist()
    dec = [tuple(int(v) for v in t) for t in zip(*(c.tolist() for c in track.decode(torch.arange(T))))]
    for s in range(T):
        for a in range(5):
            got = {}
            for k in range(2):
                if probs[s][a][k] > 0:
                    n = succ[s][a][k]
                    got["T" if n == T else dec[n]] = (probs[s][a][k], rew[s][a][k])
            want = _reference(*dec[s], a)
            assert got.keys() == want.keys(), (dec[s], a, got, want)
            for key in want:
                assert got[key][0] == pytest.approx(want[key][0]) and got[key][1] == pytest.approx(want[key][1])


# ------------------------------------------------------------------------ env
def test_env_specs(track):
    env = track.make_env(num_envs=3, seed=0)
    check_env_specs(env)
    assert env.batch_size == torch.Size([3])
    assert env.transform.max_steps == 500 == track.config.max_steps


def _random_rollout(track, seed, steps=60):
    env = track.make_env(num_envs=4, seed=seed)
    gen = torch.Generator().manual_seed(123)

    def policy(td):
        td["action"] = torch.randint(5, (4,), generator=gen)
        return td

    return env.rollout(steps, policy, break_when_any_done=False)


def test_seeded_rollouts_reproducible(track):
    a, b = _random_rollout(track, 7), _random_rollout(track, 7)
    assert torch.equal(a["next", "observation"], b["next", "observation"])
    assert torch.equal(a["next", "reward"], b["next", "reward"])
    c = _random_rollout(track, 8)
    assert not torch.equal(a["next", "observation"], c["next", "observation"])
    # every sampled transition is one the model allows, with the model's reward
    s, act, n = a["observation"], a["action"], a["next", "observation"]
    slot = (track.mdp.successors[s, act] == n[..., None]) & (track.mdp.probs[s, act] > 0)
    assert slot.any(-1).all()
    assert (a["observation"][:, 0] == track.start_state).all()


def test_env_step_matches_model(track):
    env = track.make_env(num_envs=2000, seed=0)
    td = env.reset()
    td["action"] = torch.full((2000,), VXP)
    nxt = env.step(td)["next", "observation"]
    ok = nxt == int(track.encode(1, 6, 1, 0))
    assert ((nxt == int(track.encode(1, 6, 0, 0))) | ok).all()
    assert abs(ok.float().mean().item() - 0.9) < 0.03


def test_step_limit_truncates(track):
    env = track.make_env(num_envs=2, seed=0, max_steps=5)

    def keep(td):  # standing still at the start never finishes
        td["action"] = torch.full((2,), KEEP)
        return td

    ro = env.rollout(20, keep)
    assert ro.shape == (2, 5)
    trunc = ro["next", "truncated"].squeeze(-1)
    assert trunc[:, -1].all() and not trunc[:, :-1].any()
    assert ro["next", "done"].squeeze(-1)[:, -1].all()
    assert not ro["next", "terminated"].any()
    with pytest.raises(ValueError):
        track.make_env(1, max_steps=0)


def test_episode_terminates_at_finish(track):
    env = track.make_env(num_envs=1, seed=0)
    td = env.reset()
    # teleport the env into a state one step before the line
    env.base_env._state = torch.tensor([int(track.encode(1, 5, 0, 1))])
    td["observation"] = env.base_env._state.clone()
    td["action"] = torch.tensor([KEEP])
    out = env.step(td)["next"]
    assert int(out["observation"]) == T and bool(out["terminated"]) and float(out["reward"]) == 5.0


# --------------------------------------------------------------------- oracle
def test_oracle_exact_score(track, oracle):
    actions, Q = oracle
    assert actions.shape == (7426,) and actions.dtype == torch.int64 and Q.shape == (7426, 5)
    probs = torch.nn.functional.one_hot(actions, 5).double()
    score = finite_horizon_return(track.mdp, probs, 500)
    assert score == pytest.approx(4.795, abs=0.01)  # sail-math.md: oracle 4.795
    assert score == pytest.approx(4.79459, abs=1e-4)  # measured here


def test_oracle_takes_the_shortcut(track, oracle):
    """With no action failing the oracle finishes in 8 steps through the infield."""
    actions, _ = oracle
    s, score, path = track.start_state, 0.0, []
    for _ in range(50):
        a = int(actions[s])
        score += float(track.mdp.rewards[s, a, 0])
        s = int(track.mdp.successors[s, a, 0])  # slot 0: the action succeeds
        if s == T:
            break
        path.append(tuple(int(v) for v in track.decode(s)))
    assert s == T
    assert len(path) + 1 == 8 and score == pytest.approx(4.8)
    assert max(p[0] for p in path) == 3  # never further right than x = 3: no lap
    assert any(track.off_track(p[0], p[1]) for p in path)  # dips into the infield
    assert (3, 5) in [p[:2] for p in path]


def test_random_policy_matches_note(track):
    """Note: a random policy finishes ~5% within 500 steps, mean score ~ -53."""
    mdp = track.mdp
    uniform = torch.full((7426, 5), 0.2, dtype=torch.float64)
    score = finite_horizon_return(mdp, uniform, 500)
    assert -55.0 < score < -51.0, score
    into_terminal = (mdp.successors == T).double()
    into_terminal[T] = 0.0
    finished = TabularMDP(mdp.successors, mdp.probs, into_terminal, mdp.initial, mdp.terminal)
    p_finish = finite_horizon_return(finished, uniform, 500)
    assert 0.03 < p_finish < 0.08, p_finish
