"""domain=gym: demonstrations from python -m torchrl_sail.demos, SAIL on a continuous and a discrete env,
the policy files and the learning curve a run writes, mode=eval on them."""
import contextlib
import io
import json

import pytest

from torchrl_sail.app import compose_config, run_app
from torchrl_sail.config import ConfigError
from torchrl_sail.data import DemonstrationError
from torchrl_sail.demos import main as record_main
from torchrl_sail.domains.gym import GymPolicyError, load_gym_policy

EXPERTS = {"Pendulum-v1": "torchrl_sail.demos:pendulum_swingup",
           "LunarLander-v3": "gymnasium.envs.box2d.lunar_lander:heuristic"}


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    out = tmp_path_factory.mktemp("demos")
    paths = {}
    for env_id, n in (("Pendulum-v1", 3), ("LunarLander-v3", 2)):
        path = out / env_id
        printed = io.StringIO()
        with contextlib.redirect_stdout(printed):
            record_main(["--env", env_id, "--expert", EXPERTS[env_id], "--episodes", str(n), "--out", str(path)])
        assert "return mean" in printed.getvalue()
        paths[env_id] = path
    return paths


def gym_app(tmp_path, *overrides):
    cfg = compose_config(["domain=gym", "trainer.progress=false", "logger.backend=none", *overrides])
    return run_app(cfg, str(tmp_path))


@pytest.mark.slow
@pytest.mark.parametrize("env_id", ["Pendulum-v1", "LunarLander-v3"])
def test_gym_domain_trains_and_evaluates(env_id, demos, tmp_path):
    res = gym_app(tmp_path, f"domain.env_id={env_id}", f"demos.path={demos[env_id]}", "trainer.iterations=4",
                  "trainer.eval_interval=2", "eval.episodes=2", "domain.bc_epochs=5")
    assert res["env_id"] == env_id and set(res["policies"]) == {"supervised", "sail"}
    for pol in res["policies"].values():
        assert pol["episodes"] == 2 and pol["return_mean"] == pol["return_mean"]  # finite, not NaN
    assert res["timings"]["iterations"] == 4 and res["timings"]["frames"] == 4 * 8 * 25
    assert [h["iteration"] for h in res["history"]] == [0, 2, 4]
    assert (tmp_path / "checkpoint.pt").exists()  # trainer.checkpoint_interval is read on gym too
    # the policy files and the learning curve
    assert res["figure"] == str(tmp_path / "curve.png") and (tmp_path / "curve.png").stat().st_size > 1000
    for name in ("bc", "sail"):
        actor, meta = load_gym_policy(str(tmp_path / f"{name}_policy.pt"), env_id=env_id)
        assert meta["env_id"] == env_id and meta["seed"] == 0
    assert meta["iteration"] == 4 and meta["frames"] == 4 * 8 * 25
    for pol in res["policies"].values():
        lo, hi = pol["return_ci95"]
        assert lo <= pol["return_mean"] <= hi


@pytest.mark.slow
def test_mode_eval_evaluates_the_saved_policies(demos, tmp_path, capsys):
    run = tmp_path / "train"
    res = gym_app(run, f"demos.path={demos['Pendulum-v1']}", "trainer.iterations=1", "trainer.eval_interval=0",
                  "eval.episodes=3", "domain.bc_epochs=5")
    capsys.readouterr()
    out = gym_app(tmp_path / "eval", "mode=eval", f"domain.checkpoints.sail={run / 'sail_policy.pt'}",
                  f"domain.checkpoints.bc={run / 'bc_policy.pt'}", "eval.episodes=3")
    printed = capsys.readouterr().out
    assert out["mode"] == "eval" and list(out["policies"]) == ["bc", "sail"]
    # mode=eval replays the training run's final evaluation (the same seeds, the same policies)
    assert out["policies"]["sail"]["return_mean"] == pytest.approx(res["policies"]["sail"]["return_mean"])
    assert out["policies"]["bc"]["return_mean"] == pytest.approx(res["policies"]["supervised"]["return_mean"])
    lo, hi = out["policies"]["sail"]["return_ci95"]
    half = (hi - lo) / 2  # the closing table: one row per policy, mean +- the 95% half-width, episodes
    assert f"{out['policies']['sail']['return_mean']:.3f} +- {half:.3f}" in printed and printed.count("\nsail ") == 1
    assert json.load(open(tmp_path / "eval" / "results.json"))["checkpoints"]["sail"] == str(run / "sail_policy.pt")
    with pytest.raises(ConfigError, match="mode=eval on domain=gym needs a policy file: domain.checkpoints.sail="):
        gym_app(tmp_path / "none", "mode=eval")
    with pytest.raises(GymPolicyError, match="is a policy for Pendulum-v1, not for domain.env_id=LunarLander-v3"):
        gym_app(tmp_path / "other", "mode=eval", "domain.env_id=LunarLander-v3",
                f"domain.checkpoints.sail={run / 'sail_policy.pt'}")
    with pytest.raises(GymPolicyError, match="no gym policy at"):
        gym_app(tmp_path / "missing", "mode=eval", f"domain.checkpoints.sail={tmp_path / 'nothing.pt'}")


def test_gym_domain_rejects_wrong_or_missing_demonstrations(demos, tmp_path):
    with pytest.raises(DemonstrationError, match="per-step shape"):
        gym_app(tmp_path, "domain.env_id=LunarLander-v3", f"demos.path={demos['Pendulum-v1']}")
    with pytest.raises(ConfigError, match="needs demos.path"):
        gym_app(tmp_path)
    with pytest.raises(ConfigError, match="domain.env_id='NoSuchEnv-v0'"):
        gym_app(tmp_path, "domain.env_id=NoSuchEnv-v0", f"demos.path={demos['Pendulum-v1']}")
