"""domain=mujoco: float64 observations cast to float32, the preset composes for every algorithm and reads every
option it composes, a short run of each algorithm on Hopper-v5, the normalised return, mode=eval on saved policies."""
from __future__ import annotations

import json
import math
import os

import pytest
import torch

pytest.importorskip("mujoco", reason="MuJoCo is an optional extra: pip install -e '.[mujoco]'")

from torchrl_sail.app import compose_config, run_experiment, summary_table  # noqa: E402
from torchrl_sail.config import ConfigError, MujocoOptions, load_config, unread_keys  # noqa: E402
from torchrl_sail.domains.mujoco import ASSETS, normalised_return, reference_returns  # noqa: E402

ALGOS = ("bc", "sail", "sail_reuse", "gail", "sqil")
QUIET = ["trainer.progress=false", "logger.backend=none"]
SMALL = ["domain=mujoco", "domain.env_id=Hopper-v5", "demos=hopper_1", "domain.bc_epochs=1", "eval.episodes=2"]
LOOP = ["trainer.iterations=2", "trainer.eval_interval=1", "trainer.checkpoint_interval=1"]
#: A few iterations of each algorithm (a few seconds each): tiny batches, the preset's networks.
RUNS = {
    "bc": ["algo=bc"],
    "sail": ["algo=sail", "domain.num_envs=2", "domain.steps_per_batch=8", *LOOP],
    "sail_reuse": ["algo=sail_reuse", "domain.num_envs=2", "domain.steps_per_batch=8", "algo.replay_frames=64", *LOOP],
    "gail": ["algo=gail", "domain.num_envs=2", "domain.steps_per_batch=8", "algo.disc_batch=8",
             "algo.ppo_minibatch=8", *LOOP],
    "sqil": ["algo=sqil", "domain.num_envs=2", "domain.steps_per_batch=4", "algo.batch_size=8",
             "algo.updates_per_round=2", *LOOP],
}


def typed(*overrides):
    return load_config(compose_config(list(overrides)))


# ----------------------------------------------------------- float64 observations
def test_make_gym_env_casts_mujoco_float64_observations_to_float32():
    from torchrl_sail.envs import make_gym_env

    env = make_gym_env("Hopper-v5", 2, seed=0)
    assert env.observation_spec["observation"].dtype == torch.float32
    roll = env.rollout(3)
    assert roll["observation"].dtype == roll["next", "observation"].dtype == torch.float32
    # an env that is float32 already gets no cast
    assert "DoubleToFloat" not in repr(make_gym_env("Pendulum-v1", 1).transform)


def test_gym_domain_reads_float64_demonstrations_as_float32(tmp_path):
    """Demonstrations recorded from the raw float64 env match the (cast) env: both float32."""
    from tensordict import TensorDict

    from torchrl_sail.data import save_demonstrations
    from torchrl_sail.domains.gym import GymDomain

    n = 20
    td = TensorDict({"observation": torch.randn(n, 11, dtype=torch.float64), "action": torch.rand(n, 3) * 2 - 1,
                     "next": TensorDict({"observation": torch.randn(n, 11, dtype=torch.float64),
                                         "terminated": torch.zeros(n, 1, dtype=torch.bool)}, [n])}, [n])
    save_demonstrations(td, str(tmp_path / "d"))
    cfg = typed("domain=gym", "domain.env_id=Hopper-v5", "algo=sqil", f"demos.path={tmp_path / 'd'}", *QUIET)
    demos = GymDomain(cfg, str(tmp_path / "run")).demonstrations()
    assert demos["observation"].dtype == demos["next", "observation"].dtype == torch.float32


def test_gym_domain_trains_and_evaluates_on_a_mujoco_env(tmp_path):
    """domain=gym on Hopper-v5: BC and its evaluation run (float64 observations used to fail in the policy)."""
    demos = os.path.join(ASSETS, "hopper", "demos_1")
    cfg = typed("domain=gym", "domain.env_id=Hopper-v5", "algo=bc", f"demos.path={demos}", "domain.bc_epochs=1",
                "eval.episodes=1", *QUIET)
    results = run_experiment(cfg, str(tmp_path))
    assert math.isfinite(results["policies"]["supervised"]["return_mean"])


# ------------------------------------------------------------------ the preset
@pytest.mark.parametrize("algo", ALGOS)
def test_the_preset_composes_for_every_algorithm(algo):
    cfg = typed("domain=mujoco", "domain.env_id=Hopper-v5", f"algo={algo}", "demos=hopper_1")
    d = object.__getattribute__(cfg, "domain")
    assert isinstance(d, MujocoOptions) and d.name == "mujoco" and d.env_id == "Hopper-v5"
    assert list(d.hidden) == [64, 64] and d.obs_norm is True
    assert os.path.isdir(cfg.demos.path) and cfg.demos.path.endswith(os.path.join("mujoco", "hopper", "demos_1"))
    if algo in ("sail", "sail_reuse"):
        # the policy rate measured on Hopper: at 1e-5 the policy's steps undo a one-demonstration BC start
        assert cfg.algo.policy_lr == pytest.approx(1e-6)


@pytest.mark.parametrize("env_id, name, obs_dim", [("Hopper-v5", "hopper", 11), ("Walker2d-v5", "walker2d", 17),
                                                    ("HalfCheetah-v5", "halfcheetah", 17)])
@pytest.mark.parametrize("n", [1, 4, 25])
def test_shipped_demonstration_sets_load_with_their_episodes(n, env_id, name, obs_dim, tmp_path):
    from torchrl_sail.domains.mujoco import MujocoDomain

    cfg = typed("domain=mujoco", f"domain.env_id={env_id}", "algo=bc", f"demos={name}_{n}", *QUIET)
    demos = MujocoDomain(cfg, str(tmp_path)).demonstrations()
    assert demos.batch_size == torch.Size([1000 * n]) and demos["observation"].shape[-1] == obs_dim
    # the stored set: n episodes of 1000 steps, each as good as the expert's evaluation that normalises returns
    from torchrl_sail.data import load_demonstrations

    stored = load_demonstrations(os.path.join(ASSETS, name, f"demos_{n}")).reshape(-1)
    assert stored["episode"].unique().numel() == n and int(stored["next", "done"].sum()) == n
    with open(os.path.join(ASSETS, name, "eval.json")) as fh:
        ev = json.load(fh)
    assert ev["env_id"] == env_id and ev["episodes"] == 100
    per_episode = stored["next", "reward"].reshape(n, 1000).sum(-1).tolist()
    assert all(r > ev["return_mean"] - 4 * ev["return_std"] for r in per_episode), per_episode


def test_demonstrations_of_another_env_are_refused(tmp_path):
    from torchrl_sail.domains.mujoco import MujocoDomain

    cfg = typed("domain=mujoco", "domain.env_id=Hopper-v5", "algo=bc", "demos=walker2d_1", *QUIET)
    with pytest.raises(Exception, match=r"per-step shape \[17\], expected \[11\]"):
        MujocoDomain(cfg, str(tmp_path)).demonstrations()


def test_every_algorithm_of_the_domain_has_a_preset_and_a_run():
    assert set(MujocoOptions.algorithms) == set(ALGOS) == set(RUNS)
    from torchrl_sail.conf import __file__ as conf_init

    conf = os.path.dirname(conf_init)
    for algo in ALGOS:
        text = open(os.path.join(conf, "algo_domain", f"{algo}_mujoco.yaml")).read()
        # each preset says how far it was measured: untuned, or what the study measured it on
        assert any(says in text for says in ("a starting point, not tuned", "measured on Hopper-v5",
                                              "not measured here")), algo


def test_training_needs_demonstrations_and_eval_needs_a_policy(tmp_path):
    from torchrl_sail.domains.mujoco import MujocoDomain

    with pytest.raises(ConfigError, match="demos=hopper_1"):
        MujocoDomain(typed("domain=mujoco", "algo=sail"), str(tmp_path))
    domain = MujocoDomain(typed("domain=mujoco", "domain.env_id=HalfCheetah-v5", "algo=sail", "mode=eval"),
                          str(tmp_path))
    with pytest.raises(ConfigError, match="domain.checkpoints.sail"):  # nothing shipped for HalfCheetah-v5
        domain.evaluate_checkpoints()


# bc_rel: how closely BC's return repeats its record. Hopper's BC falls within about 100 steps and repeats to
# round-off; Walker2d's walks for hundreds of steps, long enough for the round-off of another thread count or
# CPU to move the return by about 1e-4 of it, so it is held to the normalised tolerance below like the others.
@pytest.mark.parametrize("env_id, name, bc_rel", [("Hopper-v5", "hopper", 1e-6), ("Walker2d-v5", "walker2d", None)])
def test_eval_without_checkpoints_evaluates_the_shipped_policies_as_recorded(env_id, name, bc_rel, tmp_path):
    """`sail domain=mujoco domain.env_id=<env> mode=eval`: the policies shipped for the env, each giving the
    evaluation its policies.json records (same episodes, same seed)."""
    from torchrl_sail.domains.mujoco import shipped_policies

    shipped = shipped_policies(env_id)
    assert {"bc", "gail", "sail_reuse"} <= set(shipped) and all(os.path.isfile(p) for p in shipped.values())
    with open(os.path.join(ASSETS, name, "policies", "policies.json")) as fh:
        recorded = json.load(fh)
    assert set(recorded) == set(shipped)
    episodes = recorded["bc"]["evaluation"]["episodes"]
    res = run_experiment(compose_config(["domain=mujoco", f"domain.env_id={env_id}", "algo=sail", "mode=eval",
                                         f"eval.episodes={episodes}", *QUIET]), str(tmp_path))
    assert set(res["policies"]) == set(shipped)
    got, want = res["policies"]["bc"], recorded["bc"]["evaluation"]
    if bc_rel is not None:
        assert got["return_mean"] == pytest.approx(want["return_mean"], rel=bc_rel)
        assert got["normalised_return"] == pytest.approx(want["normalised_return"], rel=bc_rel)
    # every other shipped policy: its recorded evaluation, to the precision a 1000-step MuJoCo rollout keeps
    # across CPUs (a hopping policy's episodes run ten times longer than BC's)
    for name, entry in recorded.items():
        assert entry["evaluation"]["episodes"] == episodes and entry["evaluation"]["eval_seed"] == 10000
        got = res["policies"][name]
        assert got["normalised_return"] == pytest.approx(entry["evaluation"]["normalised_return"], abs=0.01), name


# ------------------------------------------------------------ the normalised return
def test_normalised_return_is_zero_for_random_and_one_for_the_expert():
    assert normalised_return(20.0, expert=3620.0, random=20.0) == 0.0
    assert normalised_return(3620.0, expert=3620.0, random=20.0) == 1.0
    assert normalised_return(1820.0, expert=3620.0, random=20.0) == pytest.approx(0.5)
    assert normalised_return(-340.0, expert=3620.0, random=20.0) == pytest.approx(-0.1)


def test_reference_returns_are_the_shipped_evaluation_or_the_given_ones():
    with open(os.path.join(ASSETS, "hopper", "eval.json")) as fh:
        ev = json.load(fh)
    ref = reference_returns("Hopper-v5")
    assert ref["expert_return"] == ev["return_mean"] and ref["random_return"] == ev["random_return_mean"]
    assert reference_returns("Hopper-v5", 100.0, 0.0)["expert_return"] == 100.0
    assert reference_returns("Ant-v5") is None
    assert reference_returns("Ant-v5", 5000.0, 1.0)["random_return"] == 1.0
    with pytest.raises(ConfigError, match="expert_return > random_return"):
        reference_returns("Ant-v5", 1.0, 5.0)


def test_evaluations_carry_the_normalised_return_and_interval(tmp_path):
    from torchrl_sail.domains.mujoco import MujocoDomain

    cfg = typed("domain=mujoco", "algo=bc", "demos=hopper_1", "domain.expert_return=1020",
                "domain.random_return=20", *QUIET)
    out = MujocoDomain(cfg, str(tmp_path))._normalise({"return_mean": 520.0, "return_ci95": [420.0, 620.0]})
    assert out["normalised_return"] == pytest.approx(0.5)
    assert out["normalised_return_ci95"] == pytest.approx([0.4, 0.6])


def test_the_closing_table_shows_the_normalised_return():
    results = {"domain": "mujoco", "env_id": "Hopper-v5",
               "normalisation": {"expert_return": 1020.0, "random_return": 20.0, "source": "given"},
               "policies": {"sail": {"return_mean": 520.0, "return_ci95": [420.0, 620.0], "episodes": 20,
                                     "normalised_return": 0.5, "normalised_return_ci95": [0.4, 0.6]}}}
    table = summary_table(results)
    assert "normalised return (95%)" in table.splitlines()[0]
    assert "0.500 +- 0.100" in table and "520.000 +- 100.000" in table and "expert 1020.0, random 20.0" in table


# --------------------------------------------------- a short run per algorithm, then mode=eval
@pytest.mark.parametrize("algo", ALGOS)
def test_a_short_run_then_mode_eval_reads_every_composed_option(algo, tmp_path):
    """A few iterations on Hopper-v5 with the shipped demonstration, then mode=eval on the policy files it
    wrote; the two runs together read every key the preset composes (as tests/test_config.py checks for the
    other domains)."""
    name = "sail" if algo == "sail_reuse" else algo  # the file a run writes: <algo>_policy.pt (SAIL's: sail_)
    ck = [f"domain.checkpoints.bc={tmp_path / 'train' / 'bc_policy.pt'}"]
    if algo != "bc":
        ck.append(f"domain.checkpoints.{algo}={tmp_path / 'train' / f'{name}_policy.pt'}")
    cfg = typed(*SMALL, *RUNS[algo], *ck, *QUIET)
    results = run_experiment(cfg, str(tmp_path / "train"))
    pols = results["policies"]
    assert results["domain"] == "mujoco" and results["normalisation"]["expert_return"] > 3000
    for pol in pols.values():
        assert math.isfinite(pol["normalised_return"]) and len(pol["normalised_return_ci95"]) == 2
        assert pol["eval_seed"] == 10_000 and pol["episodes"] == 2
    eval_cfg = typed(*SMALL, *RUNS[algo], *ck, *QUIET, "mode=eval")
    object.__setattr__(cfg, "mode", eval_cfg.mode)  # the same options object: the reads of both runs add up
    evaluated = run_experiment(cfg, str(tmp_path / "eval"))
    assert set(evaluated["policies"]) == ({"bc"} if algo == "bc" else {"bc", algo})
    # the saved BC policy evaluates to the training run's own BC evaluation (same episodes, same policy)
    assert evaluated["policies"]["bc"]["return_mean"] == pytest.approx(pols["supervised"]["return_mean"])
    assert "normalised_return" in evaluated["policies"]["bc"]
    assert unread_keys(cfg) == []
