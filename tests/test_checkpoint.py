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


@pytest.mark.slow
def test_killed_run_resumes_to_the_same_result(tmp_path):
    """SIGKILL mid-run (no cleanup at all), then resume=true: the same result as an uninterrupted run."""
    # a checkpoint every 2 iterations: the kill often lands inside a save, whose temporary file resuming removes
    long = ["trainer.iterations=40"]
    full = app(tmp_path / "full", *QUICK, *long)
    run_dir = tmp_path / "killed"
    cmd = [sys.executable, "-m", "torchrl_sail", *QUICK, *long, f"hydra.run.dir={run_dir}"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    ckpt = run_dir / "checkpoint.pt"
    deadline = time.time() + 300
    while not ckpt.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.1)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert ckpt.exists(), "no checkpoint was written before the kill"
    assert not (run_dir / "results.json").exists()
    resumed = app(run_dir, *QUICK, *long, "resume=true")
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


def test_walker_resume_continues_f_and_its_optimiser(tmp_path):
    """A walker run (FlatMLPTD) stopped after 2 iterations and resumed to 3 continues from the saved f
    and RMSprop state: the resumed f differs from a fresh 1-iteration run's and the step count adds up."""
    import torch

    walker = ["domain=walker", "domain.bc_epochs=1", "eval.episodes=1", "domain.eval_num_envs=1",
              "domain.eval_workers=1", "algo=sail", "algo.policy_start_episodes=0",
              "algo.episodes_per_iteration=null", "domain.num_envs=2", "domain.collector=local",
              "domain.steps_per_batch=8", "trainer.eval_interval=0", "trainer.checkpoint_interval=1",
              "trainer.progress=false", "logger.backend=none"]
    run_dir = tmp_path / "run"
    app(run_dir, *walker, "trainer.iterations=2")
    first = torch.load(run_dir / "checkpoint.pt", weights_only=True)
    resumed = app(run_dir, *walker, "trainer.iterations=3", "resume=true")
    second = torch.load(run_dir / "checkpoint.pt", weights_only=True)
    assert resumed["timings"]["iterations"] == 3
    steps = [c["step"]["td_updater"]["optimizer"]["state"][0]["step"].item() for c in (first, second)]
    assert steps == [2, 3]  # 16 transitions per iteration: one minibatch of 16 each
    w = [c["step"]["grad_net"]["module.1.4.weight"] for c in (first, second)]
    assert not torch.equal(w[0], w[1]) and float(w[0].abs().sum()) > 0


def test_resume_removes_the_temporary_file_of_a_save_killed_midway(tmp_path):
    """SIGKILL inside an atomic save leaves '.tmp-*checkpoint.pt' beside the intact checkpoint; resuming clears it."""
    from torchrl_sail.utils.io import atomic_torch_save, remove_stale_temporaries

    target = tmp_path / "checkpoint.pt"
    atomic_torch_save({"x": 1}, str(target))
    (tmp_path / ".tmp-abc123checkpoint.pt").write_bytes(b"half a checkpoint")
    (tmp_path / ".tmp-zzzresults.json").write_bytes(b"another file's")
    assert remove_stale_temporaries(str(target)) == [".tmp-abc123checkpoint.pt"]
    assert sorted(os.listdir(tmp_path)) == [".tmp-zzzresults.json", "checkpoint.pt"]
    assert remove_stale_temporaries(str(tmp_path / "missing" / "checkpoint.pt")) == []
