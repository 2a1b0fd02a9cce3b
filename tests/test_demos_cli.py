"""python -m torchrl_sail.demos: every kind of expert records demonstrations the package loads; bad input is one line."""
import numpy as np
import pytest
import torch

from torchrl_sail.data import load_demonstrations
from torchrl_sail.demos import ExpertError, load_expert, main, record_demonstrations
from torchrl_sail.envs import make_gym_env

PENDULUM = "Pendulum-v1"
SWINGUP = "torchrl_sail.demos:pendulum_swingup"


def run_cli(capsys, *argv):
    main(list(argv))
    return capsys.readouterr().out


def cli_error(capsys, *argv) -> str:
    with pytest.raises(SystemExit) as exit_:
        main(list(argv))
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err, err
    return err


def loads_for(env_id, path, steps=None):
    env = make_gym_env(env_id, 1)
    demos = load_demonstrations(str(path), action_spec=env.action_spec,
                                observation_shapes={"observation": tuple(env.observation_spec["observation"].shape[-1:])})
    if steps is not None:
        assert demos.batch_size.numel() == steps
    return demos


def test_help_describes_every_option(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    for option in ("--env", "--expert", "--episodes", "--seed", "--out", "--min-return"):
        assert option in out
    assert "minari:DATASET_ID" in out and "Stable-Baselines3" in out


def test_heuristic_expert_records_the_package_format(tmp_path, capsys):
    out = run_cli(capsys, "--env", PENDULUM, "--expert", SWINGUP, "--episodes", "2", "--out", str(tmp_path / "d"))
    assert out.startswith("2 episodes, 400 steps, return mean")
    demos = loads_for(PENDULUM, tmp_path / "d", steps=400)
    assert demos["observation"].dtype == torch.float32 and demos["action"].shape == (400, 1)
    assert demos["episode"].tolist() == [0] * 200 + [1] * 200
    assert demos["next", "done"].squeeze(-1).nonzero().squeeze(-1).tolist() == [199, 399]
    assert demos["next", "truncated"].all(-1).sum() == 2 and not demos["next", "terminated"].any()
    # the successor of a step is the next step's observation within an episode
    assert torch.equal(demos["next", "observation"][:199], demos["observation"][1:200])


def test_gymnasium_heuristic_on_a_discrete_and_a_continuous_lander(tmp_path):
    heuristic = "gymnasium.envs.box2d.lunar_lander:heuristic"
    for env_id in ("LunarLander-v3", "LunarLanderContinuous-v3"):
        demos, returns, tried = record_demonstrations(env_id, heuristic, episodes=1, seed=3)
        assert tried == 1 and returns[0] > 200  # the heuristic lands
        assert demos["action"].dtype == (torch.int64 if env_id == "LunarLander-v3" else torch.float32)
        assert demos["next", "terminated"][-1].item()


def test_package_policy_file_and_torchrl_modules_as_experts(tmp_path, capsys, monkeypatch):
    from torchrl_sail.domains.gym import save_gym_policy
    from torchrl_sail.modules import make_gaussian_actor

    torch.manual_seed(0)
    actor = make_gaussian_actor(3, 1, (8,), std=0.3)
    save_gym_policy(actor, str(tmp_path / "sail_policy.pt"), env_id=PENDULUM)
    torch.save(actor, tmp_path / "module.pt")  # a whole TorchRL module
    (tmp_path / "my_experts.py").write_text(
        "import torch\nfrom torchrl_sail.modules import make_gaussian_actor\n"
        "def make_actor():\n    torch.manual_seed(0)\n    return make_gaussian_actor(3, 1, (8,), std=0.3)\n"
        "ACTOR = make_actor()\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    recorded = {}
    for name, spec in (("file", tmp_path / "sail_policy.pt"), ("module", tmp_path / "module.pt"),
                       ("factory", "my_experts:make_actor"), ("instance", "my_experts:ACTOR")):
        out = tmp_path / name
        run_cli(capsys, "--env", PENDULUM, "--expert", str(spec), "--episodes", "1", "--seed", "5", "--out", str(out))
        recorded[name] = loads_for(PENDULUM, out, steps=200)
    # one network, four ways to name it: the same deterministic actions, clipped to Pendulum's [-2, 2]
    for name in ("module", "factory", "instance"):
        assert torch.equal(recorded[name]["action"], recorded["file"]["action"]), name
    assert recorded["file"]["action"].abs().max() <= 2.0


def test_stable_baselines3_zip(tmp_path, capsys):
    sb3 = pytest.importorskip("stable_baselines3", reason="the [sb3] extra (stable-baselines3) is not installed")
    model = sb3.SAC("MlpPolicy", PENDULUM, seed=0, device="cpu")
    model.save(tmp_path / "sac_pendulum.zip")
    out = run_cli(capsys, "--env", PENDULUM, "--expert", str(tmp_path / "sac_pendulum.zip"), "--episodes", "1",
                  "--out", str(tmp_path / "d"))
    assert out.startswith("1 episodes, 200 steps")
    demos = loads_for(PENDULUM, tmp_path / "d", steps=200)
    obs = demos["observation"][:5].numpy()
    assert np.allclose(demos["action"][:5].numpy(), model.predict(obs, deterministic=True)[0], atol=1e-6)


@pytest.mark.filterwarnings("ignore::UserWarning")  # minari asks for author and description metadata
def test_minari_dataset_is_converted_and_filtered(tmp_path, capsys, monkeypatch):
    minari = pytest.importorskip("minari", reason="the [minari] extra is not installed")
    import gymnasium
    from minari.data_collector.episode_buffer import EpisodeBuffer

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    rng = np.random.default_rng(0)
    episodes = [EpisodeBuffer(id=k, observations=rng.normal(size=(6, 3)).astype(np.float32),
                              actions=rng.uniform(-2, 2, (5, 1)).astype(np.float32), rewards=np.full(5, float(k)),
                              terminations=np.array([False] * 4 + [True]), truncations=np.zeros(5, bool), infos={})
                for k in range(4)]
    minari.create_dataset_from_buffers("test/pendulum-v0", episodes, env=gymnasium.make(PENDULUM),
                                       algorithm_name="random")
    out = run_cli(capsys, "--env", PENDULUM, "--expert", "minari:test/pendulum-v0", "--episodes", "2",
                  "--min-return", "5", "--out", str(tmp_path / "d"))
    assert out.startswith("2 of 4 episodes, 10 steps, return mean 7.5")  # returns 0, 5, 10, 15: the first two >= 5
    demos = loads_for(PENDULUM, tmp_path / "d", steps=10)
    assert demos["episode"].tolist() == [0] * 5 + [1] * 5
    assert torch.allclose(demos["observation"][:5], torch.as_tensor(episodes[1].observations[:-1]))
    err = cli_error(capsys, "--env", "CartPole-v1", "--expert", "minari:test/pendulum-v0", "--out", str(tmp_path / "e"))
    assert "CartPole-v1's observation space" in err


def test_min_return_keeps_only_successful_episodes(tmp_path):
    demos, returns, tried = record_demonstrations(PENDULUM, SWINGUP, episodes=2, seed=0, min_return=-235.0)
    assert len(returns) == 2 and min(returns) >= -235.0 and tried > 2
    assert demos["episode"].unique().tolist() == [0, 1]
    with pytest.raises(ExpertError, match="reached --min-return 0.0"):
        record_demonstrations(PENDULUM, SWINGUP, episodes=1, min_return=0.0)


@pytest.mark.parametrize("argv, message", [
    (["--env", "NoSuchEnv-v0", "--expert", SWINGUP], "--env 'NoSuchEnv-v0' is not a registered gymnasium env"),
    (["--env", PENDULUM, "--expert", "no_such_module:act"], "cannot import 'no_such_module'"),
    (["--env", PENDULUM, "--expert", "torchrl_sail.demos:no_such_function"], "has no attribute 'no_such_function'"),
    (["--env", PENDULUM, "--expert", "torchrl_sail.demos:MAX_EPISODE_STEPS"], "not a callable or a TorchRL module"),
    (["--env", PENDULUM, "--expert", "missing_policy.pt"], "'missing_policy.pt': no such file"),
    (["--env", PENDULUM, "--expert", "missing.zip"], "'missing.zip': no such file"),
    (["--env", PENDULUM, "--expert", "heuristic"], "is not a policy file (.pt), a Stable-Baselines3 .zip"),
    (["--env", "LunarLanderContinuous-v3", "--expert", SWINGUP],
     "the expert's action has shape (1,), but LunarLanderContinuous-v3's action space Box(-1.0, 1.0, (2,), float32) "
     "wants (2,)"),
    (["--env", "CartPole-v1", "--expert", SWINGUP], "CartPole-v1's action space Discrete(2) wants one integer"),
    (["--env", PENDULUM, "--expert", "gymnasium.envs.box2d.lunar_lander:heuristic"],
     "the expert failed on Pendulum-v1 (step 0 of episode 0): IndexError"),
    (["--expert", SWINGUP], "--env is required"),
])
def test_bad_input_is_one_line_naming_the_problem(argv, message, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    err = cli_error(capsys, *argv, "--out", str(tmp_path / "d"))
    assert message in err
    assert not (tmp_path / "d").exists()


def test_a_file_that_is_no_policy_is_refused(tmp_path):
    torch.save({"weights": torch.zeros(3)}, tmp_path / "weights.pt")
    with pytest.raises(ExpertError, match="holds no policy this package wrote"):
        load_expert(str(tmp_path / "weights.pt"))
    (tmp_path / "notes.pt").write_text("not a torch file")
    with pytest.raises(ExpertError, match="is not a torch.save file"):
        load_expert(str(tmp_path / "notes.pt"))
