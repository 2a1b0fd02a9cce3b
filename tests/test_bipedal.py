"""The noisy BipedalWalker domain: held torque noise, the env factory, the fall detector."""
from __future__ import annotations

import os

import pytest
import torch
from tensordict import TensorDict

from torchrl_sail.envs.bipedal import (
    FELL,
    REACHED_END,
    RUNNING,
    TIMEOUT,
    WALKER_ORACLE_PATH,
    HeldTorqueNoise,
    load_walker_oracle,
    make_walker_env,
    walker_failed,
    walker_fell,
    walker_outcome,
    walker_reached_end,
)

ORACLE = WALKER_ORACLE_PATH


def _record_executed(env):
    """Wrap the base env's ``_step`` to record the action it actually receives."""
    executed = []
    base = env.base_env
    orig = base._step

    def _step(td):
        executed.append(td.get("action").clone())
        return orig(td)

    base._step = _step
    return executed


def _const_policy(action):
    action = torch.as_tensor(action, dtype=torch.float32)

    def policy(td):
        td.set("action", action.expand(*td.batch_size, 4).clone())
        return td

    return policy


def _zeros(n_envs=None, dim=4):
    shape = (dim,) if n_envs is None else (n_envs, dim)
    return TensorDict({"action": torch.zeros(shape)}, batch_size=shape[:-1])


# ------------------------------------------------------------------ the transform
def test_noise_held_for_exactly_hold_frames_then_resampled():
    hold = 5
    t = HeldTorqueNoise(std=0.1, hold=hold, seed=3)
    noises = torch.stack([t._inv_call(_zeros())["action"] for _ in range(4 * hold + 2)])
    blocks = noises[: 4 * hold].reshape(4, hold, 4)
    assert torch.equal(blocks, blocks[:, :1].expand_as(blocks))  # constant within a block
    firsts = blocks[:, 0]
    for i in range(3):
        assert (firsts[i] != firsts[i + 1]).all()  # a fresh sample every `hold` frames
    assert torch.equal(noises[4 * hold], noises[4 * hold + 1])
    assert (noises[4 * hold] != firsts[-1]).all()


def test_noise_in_env_clean_action_stored_and_executed_is_noisy():
    env = make_walker_env(1, noise_std=0.1, noise_hold=5, seed=0, noise_key="torque_noise")
    executed = _record_executed(env)
    td = env.rollout(12, _const_policy([0.3, -0.2, 0.1, 0.0]))
    assert td.shape == (12,)
    # The collected data keeps the clean policy action...
    assert torch.equal(td["action"], torch.tensor([0.3, -0.2, 0.1, 0.0]).expand(12, 4))
    # ...the env executed clip(action + held noise), and the noise key records the noise.
    executed = torch.stack(executed)
    noise = td["next", "torque_noise"]
    assert torch.allclose(executed, (td["action"] + noise).clamp(-1, 1))
    assert torch.equal(noise[:5], noise[:1].expand(5, 4))
    assert torch.equal(noise[5:10], noise[5:6].expand(5, 4))
    assert (noise[0] != noise[5]).all() and (noise[5] != noise[10]).all()
    assert torch.equal(td["torque_noise"][0], torch.zeros(4))  # reset value


def test_noisy_action_is_clipped_to_bounds():
    t = HeldTorqueNoise(std=0.5, hold=2, seed=0)
    td = TensorDict({"action": torch.full((1000, 4), 0.9)}, [1000])
    out = t._inv_call(td)["action"]
    assert out.max() <= 1.0 and out.min() >= -1.0
    assert (out == 1.0).any()  # some were clipped
    assert ((out < 0.9) & (out > -1)).any()


def test_noise_std_and_independence_statistically():
    std, n = 0.1, 4000
    t = HeldTorqueNoise(std=std, hold=5, seed=1)
    first = t._inv_call(_zeros(n))["action"]
    for _ in range(4):
        same = t._inv_call(_zeros(n))["action"]
    assert torch.equal(first, same)
    second = t._inv_call(_zeros(n))["action"]
    for x in (first, second):
        assert abs(x.std().item() - std) < 0.05 * std
        assert abs(x.mean().item()) < 0.05 * std
    # Across envs, joints and successive samples: uncorrelated.
    corr = torch.corrcoef(torch.stack([first.flatten(), second.flatten()]))[0, 1]
    assert abs(corr) < 0.05
    joint_corr = torch.corrcoef(first.T)
    assert (joint_corr - torch.eye(4)).abs().max() < 0.08


def test_partial_reset_restarts_only_reset_envs():
    env = make_walker_env(3, noise_std=0.1, noise_hold=5, seed=0)
    t = env.torque_noise
    td = env.reset()
    policy = _const_policy([0.0, 0.0, 0.0, 0.0])
    for _ in range(3):
        td = env.step(policy(td))
        td = td["next"].clone()  # no env is done after 3 steps
    assert t.frame_count.tolist() == [3, 3, 3]
    before = t.noise.clone()
    # Envs draw different samples (independent per env).
    assert (before[0] != before[1]).all() and (before[1] != before[2]).all()
    reset_td = td.clone()
    reset_td.set("_reset", torch.tensor([[False], [True], [False]]))
    td = env.reset(reset_td)
    assert t.frame_count.tolist() == [3, 0, 3]
    td = env.step(policy(td))["next"].clone()
    after = t.noise.clone()
    assert torch.equal(after[[0, 2]], before[[0, 2]])  # still held
    assert (after[1] != before[1]).all()  # env 1 drew a fresh sample at its first step
    assert t.frame_count.tolist() == [4, 1, 4]
    td = env.step(policy(td))["next"].clone()  # envs 0 and 2 reach frame 5 -> resample next
    assert t.frame_count.tolist() == [0, 2, 0]
    td = env.step(policy(td))["next"].clone()
    assert torch.equal(t.noise[1], after[1])
    assert (t.noise[[0, 2]] != after[[0, 2]]).all()
    env.close()


def test_seeding_reproduces_and_differs():
    def run(seed):
        env = make_walker_env(1, noise_std=0.1, seed=seed, noise_key="torque_noise")
        td = env.rollout(20, _const_policy([0.2, 0.2, -0.2, -0.2]))
        env.close()
        return td

    a, b, c = run(7), run(7), run(8)
    assert torch.equal(a["next", "torque_noise"], b["next", "torque_noise"])
    assert torch.equal(a["next", "observation"], b["next", "observation"])
    assert not torch.equal(a["next", "torque_noise"], c["next", "torque_noise"])
    t1, t2 = HeldTorqueNoise(seed=5), HeldTorqueNoise(seed=0)
    t2.set_seed(5)
    assert torch.equal(t1._inv_call(_zeros())["action"], t2._inv_call(_zeros())["action"])


def test_unseeded_transform_follows_torch_manual_seed():
    torch.manual_seed(11)
    a = HeldTorqueNoise()._inv_call(_zeros())["action"]
    torch.manual_seed(11)
    b = HeldTorqueNoise()._inv_call(_zeros())["action"]
    assert torch.equal(a, b)


def test_invalid_arguments():
    with pytest.raises(ValueError):
        HeldTorqueNoise(std=-1.0)
    with pytest.raises(ValueError):
        HeldTorqueNoise(hold=0)
    with pytest.raises(ValueError):
        make_walker_env(0)


# -------------------------------------------------------------------- the factory
@pytest.mark.parametrize(
    "kwargs",
    [
        dict(num_envs=1),
        dict(num_envs=1, noise_std=0.0),
        dict(num_envs=2),
        dict(num_envs=2, noise_key="torque_noise"),
        dict(num_envs=2, vectorized=False),
    ],
)
def test_check_env_specs(kwargs):
    from torchrl.envs.utils import check_env_specs

    env = make_walker_env(seed=0, **kwargs)
    n = kwargs["num_envs"]
    assert env.batch_size == (() if n == 1 else (n,))
    check_env_specs(env, seed=0)
    env.close()


def test_noise_free_factory_adds_no_noise():
    env = make_walker_env(1, noise_std=0.0, seed=0)
    assert env.torque_noise is None
    assert not any(isinstance(t, HeldTorqueNoise) for t in env.transform)
    executed = _record_executed(env)
    td = env.rollout(10, _const_policy([0.5, -0.5, 0.25, -0.25]))
    assert torch.equal(torch.stack(executed), td["action"])


def test_vectorized_rollout_resets_fallen_walkers():
    env = make_walker_env(2, noise_std=0.1, seed=0)
    td = env.rollout(120, _const_policy([-1.0, 1.0, -1.0, 1.0]), break_when_any_done=False)
    assert td.shape == (2, 120)
    assert walker_fell(td).any(-1).all()  # both fell (about 60 steps) and were reset
    assert (td["step_count"][:, -1] < 120).all()
    env.close()


# ------------------------------------------------------------------ fall detector
def _episode(rewards, terminated, truncated):
    n = len(rewards)
    return TensorDict(
        {
            "next": {
                "reward": torch.tensor(rewards, dtype=torch.float32).reshape(n, 1),
                "terminated": torch.tensor(terminated).reshape(n, 1),
                "truncated": torch.tensor(truncated).reshape(n, 1),
                "done": (torch.tensor(terminated) | torch.tensor(truncated)).reshape(n, 1),
            }
        },
        [n],
    )


def test_fall_detector_crafted():
    fell = _episode([0.1, 0.2, -100.0], [False, False, True], [False, False, False])
    end = _episode([0.1, 0.2, 0.3], [False, False, True], [False, False, False])
    timeout = _episode([0.1, -0.2, 0.3], [False, False, False], [False, False, True])
    running = _episode([0.1, 0.2, 0.3], [False, False, False], [False, False, False])
    # -100 without termination is not a fall (cannot happen in gymnasium; the rule is exact).
    odd = _episode([0.1, -100.0, 0.3], [False, False, False], [False, False, False])
    eps = [fell, end, timeout, running, odd]
    assert [bool(walker_failed(e)) for e in eps] == [True, False, False, False, False]
    assert [bool(walker_reached_end(e)) for e in eps] == [False, True, False, False, False]
    assert [int(walker_outcome(e)) for e in eps] == [FELL, REACHED_END, TIMEOUT, RUNNING, RUNNING]
    assert walker_fell(fell).tolist() == [False, False, True]
    batch = torch.stack([fell, end, timeout], 0)  # [B, T]
    assert walker_failed(batch).tolist() == [True, False, False]
    assert walker_outcome(batch).tolist() == [FELL, REACHED_END, TIMEOUT]
    assert bool(walker_failed(fell[-1]))  # one step


def test_fall_detector_real_fall():
    env = make_walker_env(1, noise_std=0.1, seed=0)
    td = env.rollout(1600, _const_policy([-1.0, 1.0, -1.0, 1.0]))
    assert td.shape[0] < 200
    assert td["next", "terminated"][-1].item() and td["next", "reward"][-1].item() == -100.0
    assert bool(walker_failed(td)) and int(walker_outcome(td)) == FELL
    assert walker_fell(td).sum() == 1


@pytest.mark.slow
@pytest.mark.skipif(not os.path.exists(ORACLE), reason="oracle not trained yet")
def test_oracle_reaches_end_without_noise():
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    actor = load_walker_oracle(ORACLE)
    env = make_walker_env(1, noise_std=0.0, seed=123)
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        td = env.rollout(1600, actor)
    assert int(walker_outcome(td)) == REACHED_END
    assert not bool(walker_failed(td)) and bool(walker_reached_end(td))


def test_collector_with_partial_resets_keeps_per_env_hold_phase():
    from torchrl.collectors import Collector

    env = make_walker_env(3, seed=0, noise_key="torque_noise")
    collector = Collector(env, _const_policy([-1.0, 1.0, -1.0, 1.0]), frames_per_batch=3 * 130,
                          total_frames=3 * 130)
    batch = next(iter(collector))
    collector.shutdown()
    torch.set_num_threads(1)
    assert walker_fell(batch).any(-1).all()  # every walker fell and was reset mid-batch
    assert torch.equal(batch["action"], torch.tensor([-1.0, 1.0, -1.0, 1.0]).expand(3, 130, 4))
    noise = batch["next", "torque_noise"]
    step = batch["step_count"].squeeze(-1)  # steps since the env's reset, before this step
    same = (noise[:, 1:] == noise[:, :-1]).all(-1)
    assert torch.equal(same, step[:, 1:] % 5 != 0)  # a new sample exactly at steps 0, 5, 10, ...
