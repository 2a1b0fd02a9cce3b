"""Multirun sweeps through the joblib and submitit (local executor) launchers, then `aggregate`."""
import json
import subprocess
import sys

import pytest

pytest.importorskip("hydra_plugins.hydra_joblib_launcher")
pytest.importorskip("hydra_plugins.hydra_submitit_launcher")

# the supervised baseline on a small racetrack (the oracle's exact return there: 4.8018)
QUICK = ["algo=bc", "eval.episodes=20", "demos.episodes=5", "trainer.progress=false", "domain=racetrack",
         "domain.track.width=7", "domain.track.height=8", "domain.track.off_x_max=5", "domain.track.inner_x=[2,5]",
         "domain.track.max_steps=60"]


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


@pytest.mark.slow
def test_joblib_sweep_and_aggregate(tmp_path, capsys):
    from torchrl_sail.reporting.aggregate import main

    sweep("local_parallel", tmp_path)
    assert main([str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "| bc | " in out and "| 0,1 |" in out and "optimal return_exact" in out
    rows = json.loads((tmp_path / "aggregate.json").read_text())
    assert len(rows) == 1 and rows[0]["seeds"] == [0, 1]
    mean, ci = rows[0]["metrics"]["optimal"]
    assert mean == pytest.approx(4.8018, abs=1e-3) and ci == pytest.approx(0.0, abs=1e-9)


@pytest.mark.slow
def test_slurm_config_through_submitit_local_executor(tmp_path):
    sweep("slurm_local", tmp_path)
    assert list(tmp_path.rglob("*_submitted.pkl")) or list(tmp_path.rglob(".submitit"))
