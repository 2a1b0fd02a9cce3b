"""domain=gym: demonstrations from the provided script, SAIL on a continuous and a discrete env."""
import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run(cmd, check=True):
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=ROOT)
    if check:
        assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    out = tmp_path_factory.mktemp("demos")
    paths = {}
    for env_id, n in (("Pendulum-v1", 3), ("LunarLander-v3", 2)):
        path = out / env_id
        proc = run([sys.executable, "scripts/make_gym_demos.py", "--env", env_id, "--episodes", str(n), "--out", str(path)])
        assert "mean return" in proc.stdout
        paths[env_id] = path
    return paths


@pytest.mark.parametrize("env_id", ["Pendulum-v1", "LunarLander-v3"])
def test_gym_domain_trains_and_evaluates(env_id, demos, tmp_path):
    run([sys.executable, "-m", "torchrl_sail", "domain=gym", f"domain.env_id={env_id}", f"demos.path={demos[env_id]}",
         "trainer.iterations=4", "trainer.eval_interval=2", "eval.episodes=2", "domain.bc_epochs=5",
         "trainer.progress=false", f"hydra.run.dir={tmp_path}"])
    res = json.loads((tmp_path / "results.json").read_text())
    assert res["env_id"] == env_id and set(res["policies"]) == {"supervised", "sail"}
    for pol in res["policies"].values():
        assert pol["episodes"] == 2 and pol["return_mean"] == pol["return_mean"]  # finite, not NaN
    assert res["timings"]["iterations"] == 4 and res["timings"]["frames"] == 4 * 8 * 25
    assert [h["iteration"] for h in res["history"]] == [0, 2, 4]


def test_gym_domain_rejects_wrong_or_missing_demonstrations(demos, tmp_path):
    proc = run([sys.executable, "-m", "torchrl_sail", "domain=gym", "domain.env_id=LunarLander-v3",
                f"demos.path={demos['Pendulum-v1']}", f"hydra.run.dir={tmp_path}"], check=False)
    assert proc.returncode != 0 and "per-step shape" in proc.stderr
    proc = run([sys.executable, "-m", "torchrl_sail", "domain=gym", f"hydra.run.dir={tmp_path}"], check=False)
    assert proc.returncode != 0 and "needs demos.path" in proc.stderr
    proc = run([sys.executable, "-m", "torchrl_sail", "domain=gym", "domain.env_id=NoSuchEnv-v0",
                f"demos.path={demos['Pendulum-v1']}", f"hydra.run.dir={tmp_path}"], check=False)
    assert proc.returncode != 0 and "NoSuchEnv-v0" in proc.stderr
