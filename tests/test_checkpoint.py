"""Checkpoint and resume through the app: exact continuation after a real kill, clear errors on bad files."""
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from test_app import TINY, app
from torchrl_sail.trainer import CheckpointError

QUICK = TINY + ["domain.num_envs=4", "algo.episodes_per_iteration=4", "trainer.eval_interval=0", "eval.episodes=30",
                "trainer.progress=false", "demos.episodes=10", "seed=4", "trainer.checkpoint_interval=2"]


def test_killed_run_resumes_to_the_same_result(tmp_path):
    """SIGKILL mid-run (no cleanup at all), then resume=true: the same result as an uninterrupted run."""
    full = app(tmp_path / "full", *QUICK, "trainer.iterations=40")
    run_dir = tmp_path / "killed"
    cmd = [sys.executable, "-m", "torchrl_sail", *QUICK, "trainer.iterations=40", f"hydra.run.dir={run_dir}"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    ckpt = run_dir / "checkpoint.pt"
    deadline = time.time() + 300
    while not ckpt.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.1)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert ckpt.exists(), "no checkpoint was written before the kill"
    assert not (run_dir / "results.json").exists()
    resumed = app(run_dir, *QUICK, "trainer.iterations=40", "resume=true")
    assert resumed["policies"]["sail"] == full["policies"]["sail"]
    assert resumed["timings"]["frames"] == full["timings"]["frames"]
    assert not [p for p in os.listdir(run_dir) if p.startswith(".tmp")]
    on_disk = json.loads((run_dir / "results.json").read_text())
    assert on_disk["policies"]["sail"] == full["policies"]["sail"]


def test_resume_errors_are_clear(tmp_path):
    (tmp_path / "garbage").mkdir()
    (tmp_path / "garbage" / "checkpoint.pt").write_bytes(b"\x00garbage")
    with pytest.raises(CheckpointError, match="cannot read checkpoint"):
        app(tmp_path / "garbage", *QUICK, "trainer.iterations=2", "resume=true")
    app(tmp_path / "a", *QUICK, "trainer.iterations=2")
    (tmp_path / "b").mkdir()
    os.replace(tmp_path / "a" / "checkpoint.pt", tmp_path / "b" / "checkpoint.pt")
    with pytest.raises(CheckpointError, match="does not match this run"):  # 3 envs, not 4
        app(tmp_path / "b", *QUICK, "trainer.iterations=4", "domain.num_envs=3", "resume=true")
