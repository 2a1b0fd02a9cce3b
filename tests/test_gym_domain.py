"""domain=gym: demonstrations from the provided script, SAIL on a continuous and a discrete env."""
import contextlib
import io
import os
import runpy
import sys

import pytest

from torchrl_sail.app import compose_config, run_app
from torchrl_sail.config import ConfigError
from torchrl_sail.data import DemonstrationError

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    out = tmp_path_factory.mktemp("demos")
    paths = {}
    for env_id, n in (("Pendulum-v1", 3), ("LunarLander-v3", 2)):
        path = out / env_id
        argv, printed = sys.argv, io.StringIO()
        sys.argv = ["make_gym_demos.py", "--env", env_id, "--episodes", str(n), "--out", str(path)]
        try:
            with contextlib.redirect_stdout(printed):
                runpy.run_path(os.path.join(ROOT, "scripts", "make_gym_demos.py"), run_name="__main__")
        finally:
            sys.argv = argv
        assert "mean return" in printed.getvalue()
        paths[env_id] = path
    return paths


def gym_app(tmp_path, *overrides):
    cfg = compose_config(["domain=gym", "trainer.progress=false", "logger.backend=none", *overrides])
    return run_app(cfg, str(tmp_path))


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


def test_gym_domain_rejects_wrong_or_missing_demonstrations(demos, tmp_path):
    with pytest.raises(DemonstrationError, match="per-step shape"):
        gym_app(tmp_path, "domain.env_id=LunarLander-v3", f"demos.path={demos['Pendulum-v1']}")
    with pytest.raises(ConfigError, match="needs demos.path"):
        gym_app(tmp_path)
    with pytest.raises(ConfigError, match="domain.env_id='NoSuchEnv-v0'"):
        gym_app(tmp_path, "domain.env_id=NoSuchEnv-v0", f"demos.path={demos['Pendulum-v1']}")
