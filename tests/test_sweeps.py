"""Multirun sweeps through the joblib and submitit (local executor) launchers, then `aggregate`."""
import json
import subprocess
import sys

import pytest

pytest.importorskip("hydra_plugins.hydra_joblib_launcher")
pytest.importorskip("hydra_plugins.hydra_submitit_launcher")

QUICK = ["algo=supervised", "eval.episodes=20", "demos.episodes=5", "trainer.progress=false"]


def sweep(launcher, tmp_path):
    cmd = [sys.executable, "-m", "torchrl_sail", "-m", f"hydra/launcher={launcher}", "seed=0,1", *QUICK,
           f"hydra.sweep.dir={tmp_path}"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    results = sorted(tmp_path.rglob("results.json"))
    assert len(results) == 2
    seeds = sorted(json.loads(p.read_text())["config"]["seed"] for p in results)
    assert seeds == [0, 1]
    return results


def test_joblib_sweep_and_aggregate(tmp_path):
    sweep("local_parallel", tmp_path)
    proc = subprocess.run([sys.executable, "-m", "torchrl_sail.aggregate", str(tmp_path)], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "| supervised | " in proc.stdout and "| 0,1 |" in proc.stdout
    rows = json.loads((tmp_path / "aggregate.json").read_text())
    assert len(rows) == 1 and rows[0]["seeds"] == [0, 1]
    mean, ci = rows[0]["metrics"]["optimal"]
    assert mean == pytest.approx(4.7946, abs=1e-3) and ci == pytest.approx(0.0, abs=1e-9)


def test_slurm_config_through_submitit_local_executor(tmp_path):
    sweep("slurm_local", tmp_path)
    assert list(tmp_path.rglob("*_submitted.pkl")) or list(tmp_path.rglob(".submitit"))


def test_aggregate_errors(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "torchrl_sail.aggregate", str(tmp_path / "nope")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "not a directory" in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "torchrl_sail.aggregate", str(tmp_path)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "no results.json" in proc.stderr
