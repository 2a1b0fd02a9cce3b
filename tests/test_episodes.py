"""link_episode_restarts: terminating transitions lead to their episode's first state."""
from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from torchrl_sail.data import episode_starts, link_episode_restarts


def make_batch(obs, nxt, terminated, truncated=None, *, extra_dim=None):
    obs, nxt = torch.as_tensor(obs), torch.as_tensor(nxt)
    term = torch.as_tensor(terminated, dtype=torch.bool)
    trunc = torch.zeros_like(term) if truncated is None else torch.as_tensor(truncated, dtype=torch.bool)
    shape = term.shape
    td = TensorDict(
        {
            "observation": obs,
            "next": {
                "observation": nxt,
                "terminated": term.unsqueeze(-1),
                "truncated": trunc.unsqueeze(-1),
                "done": (term | trunc).unsqueeze(-1),
            },
        },
        shape,
    )
    if extra_dim is not None:
        # a float observation with a feature dimension, a function of the index
        td["pixels"] = obs[..., None].float() * torch.arange(1, extra_dim + 1).float()
        td["next", "pixels"] = nxt[..., None].float() * torch.arange(1, extra_dim + 1).float()
    return td


def reference_link(obs, nxt, term, done):
    """Python loops over rows and steps."""
    out = nxt.clone()
    for row in range(obs.shape[0]):
        first = 0
        for t in range(obs.shape[1]):
            if t > 0 and done[row, t - 1]:
                first = t
            if term[row, t]:
                out[row, t] = obs[row, first]
    return out


def test_single_episode_terminated():
    # episode 0 -> 1 -> 2 -> (terminal 9)
    td = make_batch([[0, 1, 2]], [[1, 2, 9]], [[False, False, True]])
    out = link_episode_restarts(td)
    assert out["next", "observation"].tolist() == [[1, 2, 0]]
    assert out["next", "restart"].squeeze(-1).tolist() == [[False, False, True]]
    # a shallow copy: the input is unchanged
    assert td["next", "observation"].tolist() == [[1, 2, 9]]
    assert "restart" not in td["next"].keys()


def test_multiple_episodes_per_row_and_truncation():
    # ep A: 5 -> 6 -> T | ep B: 7 -> T | ep C: 3 -> 4 -> truncated | ep D: 8 -> 2 -> T
    obs = [[5, 6, 7, 3, 4, 8, 2]]
    nxt = [[6, 11, 12, 4, 13, 2, 14]]
    term = [[False, True, True, False, False, False, True]]
    trunc = [[False, False, False, False, True, False, False]]
    out = link_episode_restarts(make_batch(obs, nxt, term, trunc))
    assert out["next", "observation"].tolist() == [[6, 5, 7, 4, 13, 2, 8]]
    # the truncated transition keeps its real successor and is no restart
    restart = out["next", "restart"].squeeze(-1)
    assert restart.tolist() == term
    assert out["next", "observation"][0, 4] == 13


def test_rows_of_a_batch_are_independent():
    obs = torch.tensor([[0, 1, 2, 3], [4, 5, 6, 7], [8, 9, 10, 11]])
    nxt = obs + 100
    term = torch.tensor([[False, True, False, True], [True, True, True, True], [False, False, False, False]])
    trunc = torch.tensor([[False, False, False, False], [False, False, False, False], [False, True, False, False]])
    out = link_episode_restarts(make_batch(obs, nxt, term, trunc))
    assert out["next", "observation"].tolist() == [
        [100, 0, 102, 2],  # episodes start at t=0 and t=2 (t=1 terminated)
        [4, 5, 6, 7],  # one-step episodes: each restarts to itself
        [108, 109, 110, 111],  # a truncation only: nothing changes
    ]
    starts = episode_starts(make_batch(obs, nxt, term, trunc))
    assert starts.tolist() == [
        [True, False, True, False],
        [True, True, True, True],
        [True, False, True, False],
    ]


def test_random_batches_match_loop_reference_with_feature_dims():
    gen = torch.Generator().manual_seed(0)
    N, T = 6, 40
    obs = torch.randint(0, 50, (N, T), generator=gen)
    nxt = torch.randint(50, 100, (N, T), generator=gen)
    u = torch.rand(N, T, generator=gen)
    term, trunc = u < 0.15, (u >= 0.15) & (u < 0.25)
    td = make_batch(obs, nxt, term, trunc, extra_dim=3)
    out = link_episode_restarts(td, ["observation", "pixels"])
    want = reference_link(obs, nxt, term, term | trunc)
    assert torch.equal(out["next", "observation"], want)
    assert torch.equal(out["next", "pixels"], want[..., None].float() * torch.arange(1, 4).float())
    assert torch.equal(out["next", "restart"].squeeze(-1), term)
    assert term.sum() > 10 and trunc.sum() > 10
    # a key not listed is left alone
    only_obs = link_episode_restarts(td)
    assert torch.equal(only_obs["next", "pixels"], td["next", "pixels"])


def test_leading_batch_dims_beyond_two():
    gen = torch.Generator().manual_seed(1)
    obs = torch.randint(0, 20, (2, 3, 10), generator=gen)
    nxt = torch.randint(20, 40, (2, 3, 10), generator=gen)
    term = torch.rand(2, 3, 10, generator=gen) < 0.2
    out = link_episode_restarts(make_batch(obs, nxt, term))
    want = reference_link(obs.reshape(6, 10), nxt.reshape(6, 10), term.reshape(6, 10), term.reshape(6, 10))
    assert torch.equal(out["next", "observation"].reshape(6, 10), want)


def test_needs_a_time_dimension():
    td = TensorDict({"observation": torch.tensor(0), "next": {"observation": torch.tensor(1)}}, [])
    with pytest.raises(ValueError, match=r"\[\*B, T\]"):
        link_episode_restarts(td)


def test_on_env_rollout_with_terminal_state():
    """On a TabularEnv rollout every restart leads to the initial state of its episode."""
    from torchrl_sail.tabular import TabularEnv, TabularMDP

    P = torch.zeros(4, 1, 4)
    P[0, 0, 1] = P[0, 0, 2] = 0.5
    P[1, 0, 3] = 1.0
    P[2, 0, 0] = 1.0
    P[3, 0, 3] = 1.0
    mdp = TabularMDP.from_dense(P, torch.tensor([0.5, 0.0, 0.5, 0.0]), terminal=torch.tensor([False, False, False, True]))
    env = TabularEnv(mdp, num_envs=16, seed=0)
    def policy(td):
        td.set("action", torch.zeros(td.batch_size, dtype=torch.long))
        return td

    r = env.rollout(30, policy, break_when_any_done=False)
    out = link_episode_restarts(r)
    term = r["next", "terminated"].squeeze(-1)
    assert term.sum() > 20
    want = reference_link(r["observation"], r["next", "observation"], term, r["next", "done"].squeeze(-1))
    assert torch.equal(out["next", "observation"], want)
    # after linking no transition enters the terminal state, and restarts land on initial states
    assert not (out["next", "observation"] == 3).any()
    assert set(out["next", "observation"][term].unique().tolist()) <= {0, 2}


def test_restart_linker_stream_with_nested_keys_feature_dims_and_extra_leaves():
    """The streaming linker on random batches: every terminated transition's next state (a nested key with a
    feature dimension, and a flat one) becomes the following root state of its env, across batch boundaries;
    the other transitions and every other leaf pass through unchanged, in env-major, time-ordered order."""
    from torchrl_sail.data import RestartLinker

    gen = torch.Generator().manual_seed(0)
    N, T, n_batches = 4, 3, 12
    # one long stream per env: root states 0.., terminations at random
    stream_obs = torch.randint(0, 50, (N, T * n_batches + 1), generator=gen)
    stream_term = torch.rand(N, T * n_batches, generator=gen) < 0.3
    linker = RestartLinker(observation_keys=("observation", ("agent", "pos")))
    got = []
    for b in range(n_batches):
        sl = slice(b * T, (b + 1) * T)
        obs, term = stream_obs[:, sl], stream_term[:, sl]
        nxt = torch.where(term, 99, stream_obs[:, b * T + 1:(b + 1) * T + 1])  # a terminal "absorbing" state
        td = TensorDict({
            "observation": obs, "agent": {"pos": obs[..., None].float() * torch.tensor([1.0, -2.0])},
            "step": torch.arange(b * T, (b + 1) * T).expand(N, T), "env": torch.arange(N)[:, None].expand(N, T),
            "next": {"observation": nxt, "agent": {"pos": nxt[..., None].float() * torch.tensor([1.0, -2.0])},
                     "terminated": term[..., None], "done": term[..., None], "reward": torch.rand(N, T, 1, generator=gen)},
        }, [N, T])
        got.append(linker(td))
    # reference: per env, in time order; a terminated step's successor is the next root state
    want = {}
    for e in range(N):
        for t in range(T * n_batches - 1):  # the stream's last step has no successor batch: held at the end
            # terminated or not, the successor in the restart chain is the next root state (a
            # terminated step's own next state is the absorbing 99, which must not survive)
            want[(e, t)] = (int(stream_obs[e, t + 1]), bool(stream_term[e, t]))
    seen = {}
    order = []
    for out in got:
        assert set(out.keys(True, True)) >= {"observation", ("agent", "pos"), "step", "env", ("next", "observation"),
                                             ("next", "agent", "pos"), ("next", "restart"), ("next", "reward")}
        for i in range(out.shape[0]):
            key = (int(out["env"][i]), int(out["step"][i]))
            seen[key] = (int(out["next", "observation"][i]), bool(out["next", "restart"][i]))
            torch.testing.assert_close(out["next", "agent", "pos"][i], out["next", "observation"][i].float() * torch.tensor([1.0, -2.0]))
            order.append(key)
    for key, value in want.items():
        if key in seen:
            assert seen[key] == value, key
    assert not set(want) - set(seen)  # only the last batch's final-column terminations are still held
    assert len(seen) == len(order)  # each transition once
    assert sum(bool(stream_term[e, t]) for e, t in seen) > 10  # the test saw many restarts
