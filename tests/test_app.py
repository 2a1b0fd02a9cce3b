"""The Hydra app: overrides, results.json, figures, reproducibility, config errors."""
import json
import os
import subprocess
import sys

import pytest
import torch


def run_sail(*overrides, cwd=None, check=True):
    cmd = [sys.executable, "-m", "torchrl_sail", *overrides]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, timeout=600)
    if check and proc.returncode != 0:
        raise AssertionError(f"{cmd} failed ({proc.returncode}):\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}")
    return proc


QUICK = ["trainer.iterations=4", "trainer.episodes_per_iteration=4", "trainer.eval_interval=2",
         "eval.episodes=50", "trainer.progress=false", "demos.episodes=10"]


@pytest.fixture(scope="module")
def sail_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("sail")
    proc = run_sail(*QUICK, "seed=3", f"hydra.run.dir={out}")
    return out, proc


def test_sail_run_writes_results_and_figure(sail_run):
    out, proc = sail_run
    res = json.loads((out / "results.json").read_text())
    assert set(res["policies"]) == {"optimal", "supervised", "sail"}
    for name, pol in res["policies"].items():
        for key in ("score_mean", "score_std", "episodes", "optimal_action_mass_all", "optimal_action_mass_visited"):
            assert key in pol, (name, key)
        assert pol["episodes"] == 50
        assert pol["optimal_action_mass_visited"] <= pol["optimal_action_mass_all"] + 1e-9
    # the oracle agrees with itself everywhere, and scores best
    assert res["policies"]["optimal"]["optimal_action_mass_all"] == pytest.approx(7425)
    assert res["policies"]["optimal"]["score_exact"] == pytest.approx(4.7946, abs=1e-3)
    assert res["config"]["seed"] == 3
    assert res["config"]["trainer"]["iterations"] == 4
    assert res["timings"]["iterations"] == 4
    assert res["timings"]["episodes"] >= 4 * 4
    assert (out / "fig1.png").stat().st_size > 1000
    assert str(out / "results.json") in proc.stdout
    # the demonstrations it generated are a reusable dataset
    assert (out / "demos").is_dir()


def test_same_seed_same_results_and_given_demos(sail_run, tmp_path):
    out, _ = sail_run
    first = json.loads((out / "results.json").read_text())
    again = tmp_path / "again"
    run_sail(*QUICK, "seed=3", f"hydra.run.dir={again}", f"demos.path={out / 'demos'}")
    second = json.loads((again / "results.json").read_text())
    assert second["demonstrations"] == str(out / "demos")
    for name in ("supervised", "sail"):
        assert second["policies"][name] == first["policies"][name]


def test_supervised_algo_only_evaluates_baselines(tmp_path):
    run_sail("algo=supervised", "eval.episodes=30", "demos.episodes=10", f"hydra.run.dir={tmp_path}")
    res = json.loads((tmp_path / "results.json").read_text())
    assert set(res["policies"]) == {"optimal", "supervised"}
    assert res["algo"] == "supervised"
    assert (tmp_path / "fig1.png").exists()


def test_config_typo_and_unknown_value_fail_loudly(tmp_path):
    proc = run_sail("trainer.iteratons=3", f"hydra.run.dir={tmp_path}", check=False)
    assert proc.returncode != 0
    assert "iteratons" in proc.stderr
    proc = run_sail("algo=sial", f"hydra.run.dir={tmp_path}", check=False)
    assert proc.returncode != 0
    assert "sial" in proc.stderr
    proc = run_sail(*QUICK, "algo.mu_mode=median", f"hydra.run.dir={tmp_path}", check=False)
    assert proc.returncode != 0
    assert "mu_mode" in proc.stderr
    assert not (tmp_path / "results.json").exists()


def test_bad_demonstrations_path_is_named(tmp_path):
    bad = tmp_path / "demos.pt"
    torch.save({"observation": torch.tensor([1, 2]), "action": torch.tensor([7, 0])}, bad)
    proc = run_sail(*QUICK, f"demos.path={bad}", f"hydra.run.dir={tmp_path / 'r'}", check=False)
    assert proc.returncode != 0
    assert "outside the action spec" in proc.stderr


def test_unknown_logger_backend_is_named(tmp_path):
    proc = run_sail(*QUICK, "logger.backend=mlflow", f"hydra.run.dir={tmp_path}", check=False)
    assert proc.returncode != 0
    assert "logger.backend='mlflow'" in proc.stderr


def test_csv_logger_records_training_curves(sail_run):
    out, _ = sail_run
    curve = out / "logs" / "scalars" / "eval" / "score_exact.csv"
    rows = [line.split(",") for line in curve.read_text().split()]
    assert [int(r[0]) for r in rows] == [0, 2, 4]
    assert all(-60 <= float(r[1]) <= 5 for r in rows)


def test_tensorboard_logger_writes_events(tmp_path):
    pytest.importorskip("tensorboard")
    run_sail(*QUICK, "logger.backend=tensorboard", f"hydra.run.dir={tmp_path}")
    events = list((tmp_path / "tensorboard").rglob("events.out.tfevents.*"))
    assert events and events[0].stat().st_size > 0


def test_wandb_logger_offline(tmp_path):
    pytest.importorskip("wandb")  # an optional extra: pip install 'torchrl-sail[wandb]'
    run_sail(*QUICK, "logger.backend=wandb", f"hydra.run.dir={tmp_path}")
    assert list((tmp_path / "wandb").rglob("*.wandb"))


def test_relent_irl_and_off_policy_algos_run_through_the_app(tmp_path):
    run_sail("algo=relent_irl", "algo.sample_episodes=5", "algo.trials=2", "algo.iterations=50", "eval.episodes=20",
             "demos.episodes=10", "trainer.progress=false", f"hydra.run.dir={tmp_path / 'irl'}")
    res = json.loads((tmp_path / "irl" / "results.json").read_text())
    irl = res["policies"]["relent_irl"]
    assert irl["trials"] == 2 and res["sample_episodes"] == 5
    assert irl["score_exact"] >= res["policies"]["supervised"]["score_exact"] - 1e-9  # bounded below, as the paper
    for algo, extra in (("sail_reuse", ["algo.sample_episodes=3"]),
                        ("sail_uniform", ["algo.sample_episodes=3", "algo.iterations=3", "algo.replay_episodes=2"])):
        out = tmp_path / algo
        run_sail(f"algo={algo}", *extra, "eval.episodes=20", "demos.episodes=10", "trainer.progress=false",
                 "trainer.eval_interval=0", f"hydra.run.dir={out}")
        res = json.loads((out / "results.json").read_text())
        assert res["timings"]["iterations"] == 3 and "sail" in res["policies"]
