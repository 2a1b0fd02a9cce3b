"""Checkpoint and resume through the app: exact continuation after a real kill, clear errors on bad files."""
import json
import os
import signal
import subprocess
import sys
import time

import pytest
import torch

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
    with pytest.raises(CheckpointError, match="is not a tensor file this package wrote"):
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


def _file_size_limit(limit):
    def apply():
        import resource

        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))  # as `ulimit -f`: a stand-in for a full disk
    return apply


@pytest.mark.slow
def test_a_failed_checkpoint_write_keeps_the_finished_runs_products(tmp_path):
    """A file-size limit the checkpoint exceeds and the products do not: results.json, the policy file and
    the figure are written and whole, the exit code is non-zero, and the last line names the checkpoint
    file and the OS error."""
    run_dir = tmp_path / "run"
    limit = 100_000  # this run's checkpoint is about 140 kB; its figure about 60 kB, results.json 6 kB
    cmd = [sys.executable, "-m", "torchrl_sail", *QUICK, "trainer.iterations=4", f"hydra.run.dir={run_dir}"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, preexec_fn=_file_size_limit(limit))
    assert proc.returncode == 1, proc.stderr[-2000:]
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("error: cannot write ") and str(run_dir / "checkpoint.pt") in last
    assert "File too large" in last and "intact: fig1.png, results.json, sail_policy.pt" in last
    assert "Traceback" not in proc.stderr
    results = json.loads((run_dir / "results.json").read_text())
    assert results["policies"]["sail"]["return_exact"] > 0
    policy = torch.load(run_dir / "sail_policy.pt", weights_only=True)
    assert torch.allclose(policy["probs"].sum(-1), torch.ones(policy["probs"].shape[0]))
    assert (run_dir / "fig1.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not (run_dir / "checkpoint.pt").exists() or (run_dir / "checkpoint.pt").stat().st_size <= limit
    assert not [p for p in os.listdir(run_dir) if p.startswith(".tmp")]


class _FakeTrainer:
    def __init__(self, iteration, iterations=10):
        self.state = type("State", (), {"iteration": iteration})()
        self.iterations = iterations

    def state_dict(self):
        return {"format": "x", "iteration": self.state.iteration, "t": torch.arange(3)}


def test_a_failed_periodic_checkpoint_is_kept_and_training_goes_on(tmp_path):
    from torchrl_sail.trainer import CheckpointHook
    from torchrl_sail.utils.io import WriteError

    (tmp_path / "file").write_text("a file, not a directory")
    hook = CheckpointHook(str(tmp_path / "file" / "checkpoint.pt"), interval=2, defer_final=True)
    hook.after_iteration(_FakeTrainer(2), {})  # no exception: the failure is kept
    assert len(hook.failures) == 1 and str(hook.failures[0]).startswith(f"cannot write {hook.path}: [Errno")
    hook.on_train_end(_FakeTrainer(10))
    assert hook.final_pending
    with pytest.raises(WriteError, match="cannot write .*checkpoint.pt"):
        hook.write_final()


def test_the_last_iteration_is_written_once_at_the_end(tmp_path, monkeypatch):
    from torchrl_sail.trainer import CheckpointHook

    hook = CheckpointHook(str(tmp_path / "checkpoint.pt"), interval=2, defer_final=True)
    writes = []
    monkeypatch.setattr(hook, "save", lambda trainer: writes.append(trainer.state.iteration))
    for i in range(1, 11):
        hook.after_iteration(_FakeTrainer(i), {})
    assert writes == [2, 4, 6, 8]
    hook.on_train_end(_FakeTrainer(10))
    assert not (tmp_path / "checkpoint.pt").exists()  # deferred: the run writes its results first
    hook.write_final()
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=True)["iteration"] == 10 and not hook.final_pending


def _truncated_copy(src, dst, keep: float = 0.5):
    data = open(src, "rb").read()
    open(dst, "wb").write(data[: int(len(data) * keep)])


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("finished")
    cmd = [sys.executable, "-m", "torchrl_sail", *QUICK, "trainer.iterations=4", "trainer.checkpoint_interval=2",
           f"hydra.run.dir={run_dir}"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return run_dir


@pytest.mark.parametrize("keep", [0.5, 0.999])
def test_resume_from_a_truncated_checkpoint_is_one_line_before_any_work(finished_run, tmp_path, keep):
    """A checkpoint cut short (a full disk, a copy that stopped) is refused before anything is built, naming
    the file, and the run directory is left as it was."""
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    _truncated_copy(finished_run / "checkpoint.pt", run_dir / "checkpoint.pt", keep)
    before = sorted(os.listdir(run_dir))
    cmd = [sys.executable, "-m", "torchrl_sail", *QUICK, "trainer.iterations=6", "resume=true",
           f"hydra.run.dir={run_dir}"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 2 and proc.stderr.strip().splitlines() == [
        f"error: resume=true: {run_dir / 'checkpoint.pt'} is truncated or damaged (not the whole zip archive "
        f"torch.save writes); it was not loaded (hydra.run.dir={run_dir})"]
    assert sorted(os.listdir(run_dir)) == before


def test_a_truncated_checkpoint_is_named_by_the_loaders_too(finished_run, tmp_path):
    """Past the command line's checks (the library API): the same words from CheckpointHook.load and from the
    eval-mode check of a policy file."""
    from torchrl_sail.config import ConfigError, _check_tensor_file
    from torchrl_sail.trainer import CheckpointError, CheckpointHook

    bad = tmp_path / "checkpoint.pt"
    _truncated_copy(finished_run / "checkpoint.pt", bad)
    with pytest.raises(CheckpointError, match=r"checkpoint.pt is truncated or damaged .*it was not loaded"):
        CheckpointHook(str(bad), interval=1).load(_FakeTrainer(0))
    policy = tmp_path / "sail_policy.pt"
    _truncated_copy(finished_run / "sail_policy.pt", policy)
    with pytest.raises(ConfigError, match=r"^domain.checkpoints.sail=.*sail_policy.pt is truncated or damaged"):
        _check_tensor_file(f"domain.checkpoints.sail={policy}", str(policy))
