"""Ctrl-C, SIGTERM and preemption: a run stops at the end of an iteration, writes a partial results.json and
a checkpoint, prints one line and exits 128 + signal; resumed, it reaches what an uninterrupted run reaches."""
import json
import os
import signal
import subprocess
import sys
import time

import pytest
import torch

from torchrl_sail.app import compose_config, run_app
from torchrl_sail.trainer import CheckpointHook
from torchrl_sail.trainer.interrupt import StopRequest, TrainingInterrupted, stop_on_signals

TINY = ["domain=racetrack", "domain.track.width=7", "domain.track.height=8", "domain.track.off_x_max=5",
        "domain.track.inner_x=[2,5]", "domain.track.max_steps=60"]
COMMON = [*TINY, "domain.num_envs=3", "algo.episodes_per_iteration=3", "eval.episodes=20", "demos.episodes=5",
          "trainer.progress=false", "logger.backend=none", "seed=4", "trainer.eval_interval=2"]


class _StopAfter(StopRequest):
    """A stop that a signal would set during iteration ``k`` (the loop reads ``requested`` once per iteration)."""

    def __init__(self, k: int, signum=signal.SIGINT):
        super().__init__()
        self.k, self.reads, self.sig = k, 0, signum

    @property
    def requested(self):
        self.reads += 1
        if self.reads == self.k and self.signum is None:
            self.request(self.sig)  # inside the loop's deferring(): only the flag
        return self.signum is not None


def _run(tmp_path, *overrides, stop=None):
    return run_app(compose_config([*COMMON, *overrides]), str(tmp_path), stop)


def test_a_stop_during_an_iteration_ends_it_then_checkpoints_and_resumes_exactly(tmp_path, capsys):
    full = _run(tmp_path / "full", "trainer.iterations=7", "trainer.checkpoint_interval=100")
    with pytest.raises(SystemExit) as exit_:
        _run(tmp_path / "part", "trainer.iterations=7", "trainer.checkpoint_interval=100", stop=_StopAfter(3))
    assert exit_.value.code == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == f"interrupted at iteration 3; resume with resume=true hydra.run.dir={tmp_path / 'part'}"
    partial = json.loads((tmp_path / "part" / "results.json").read_text())
    assert partial["status"] == "interrupted" and partial["partial"] is True and partial["signal"] == "SIGINT"
    assert partial["iteration"] == 3 and partial["timings"]["iterations"] == 3
    assert "sail" not in partial["policies"] and "supervised" in partial["policies"]
    assert [h["iteration"] for h in partial["history"]] == [0, 2]
    ck = torch.load(tmp_path / "part" / "checkpoint.pt", weights_only=True)
    assert ck["state"]["iteration"] == 3
    resumed = _run(tmp_path / "part", "trainer.iterations=7", "trainer.checkpoint_interval=100", "resume=true")
    assert resumed["policies"]["sail"] == full["policies"]["sail"]
    assert resumed["history"] == full["history"]
    assert "partial" not in json.loads((tmp_path / "part" / "results.json").read_text())


def test_a_stop_at_a_periodic_checkpoint_writes_it_once(tmp_path, capsys, monkeypatch):
    writes = []
    save = CheckpointHook.save
    monkeypatch.setattr(CheckpointHook, "save", lambda self, tr: (writes.append(tr.state.iteration), save(self, tr)))
    with pytest.raises(SystemExit) as exit_:
        _run(tmp_path, "trainer.iterations=7", "trainer.checkpoint_interval=2", stop=_StopAfter(4, signal.SIGTERM))
    assert exit_.value.code == 143 and writes == [2, 4]
    assert capsys.readouterr().err.strip().splitlines()[-1].startswith("interrupted at iteration 4; resume with")


def test_a_stop_without_checkpoints_says_there_is_nothing_to_resume(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        _run(tmp_path, "trainer.iterations=7", "trainer.checkpoint_interval=0", stop=_StopAfter(2))
    assert exit_.value.code == 130 and not (tmp_path / "checkpoint.pt").exists()
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert line.startswith("interrupted at iteration 2; no checkpoint (trainer.checkpoint_interval=0)")
    assert json.loads((tmp_path / "results.json").read_text())["iteration"] == 2


def test_a_stop_in_the_last_iteration_keeps_the_finished_state(tmp_path, capsys):
    with pytest.raises(SystemExit):
        _run(tmp_path, "trainer.iterations=3", "trainer.checkpoint_interval=100", stop=_StopAfter(3))
    assert capsys.readouterr().err.strip().splitlines()[-1].startswith("interrupted at iteration 3; resume with")
    resumed = _run(tmp_path, "trainer.iterations=3", "trainer.checkpoint_interval=100", "resume=true")
    assert resumed["policies"]["sail"]["return_exact"] > 0 and resumed["timings"]["iterations"] == 3


def test_stop_request_defers_the_first_signal_and_not_the_second():
    stop = StopRequest()
    with stop.deferring():
        stop.request(signal.SIGINT)
        assert stop.requested and stop.exit_code == 130
        with pytest.raises(TrainingInterrupted) as err:
            stop.request(signal.SIGINT)  # a second Ctrl-C: now
    assert err.value.iteration is None and err.value.exit_code == 130
    with pytest.raises(TrainingInterrupted) as err:
        StopRequest().request(signal.SIGTERM)  # outside a loop: now
    assert err.value.signal_name == "SIGTERM" and err.value.exit_code == 143


def test_stop_on_signals_restores_the_handlers_and_chains_the_preemption_signal():
    calls = []
    before_int = signal.getsignal(signal.SIGINT)
    previous_usr2 = signal.signal(signal.SIGUSR2, lambda s, f: calls.append(("requeue", s)))
    try:
        stop = StopRequest()
        with stop_on_signals(stop, (signal.SIGINT,), chain=(signal.SIGUSR2,)), stop.deferring():
            signal.raise_signal(signal.SIGUSR2)
            assert stop.signum == signal.SIGUSR2 and calls == []
            stop.after_stop()
        assert calls == [("requeue", signal.SIGUSR2)]
        stop.after_stop()
        assert len(calls) == 1  # once
        assert signal.getsignal(signal.SIGINT) is before_int
    finally:
        signal.signal(signal.SIGUSR2, previous_usr2)


def _start(run_dir, *overrides):
    cmd = [sys.executable, "-m", "torchrl_sail", *COMMON, "trainer.checkpoint_interval=2", *overrides,
           f"hydra.run.dir={run_dir}"]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _finish(cmd_overrides, run_dir):
    proc = subprocess.run([sys.executable, "-m", "torchrl_sail", *COMMON, "trainer.checkpoint_interval=2",
                           *cmd_overrides, f"hydra.run.dir={run_dir}"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads((run_dir / "results.json").read_text())


@pytest.mark.slow
@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_mid_run_then_resume_equals_an_uninterrupted_run(sig, code, tmp_path):
    """A real signal to a `sail` process once training has written its first checkpoint: one line, exit code
    128 + signal, no traceback, a partial results.json and a checkpoint of the iteration it names; resumed
    to a few iterations more, the same policy and history as one uninterrupted run."""
    run_dir = tmp_path / "run"
    proc = _start(run_dir, "trainer.iterations=100000")
    deadline = time.monotonic() + 300
    while not (run_dir / "checkpoint.pt").exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert proc.poll() is None, proc.stderr.read()[-3000:]
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == code, err[-3000:]
    assert "Traceback" not in err
    line = err.strip().splitlines()[-1]
    prefix = "interrupted at iteration "
    assert line.startswith(prefix) and line.endswith(f"; resume with resume=true hydra.run.dir={run_dir}"), line
    stopped_at = int(line[len(prefix):].split(";")[0])
    partial = json.loads((run_dir / "results.json").read_text())
    assert partial["partial"] is True and partial["iteration"] == stopped_at
    assert partial["signal"] == signal.Signals(sig).name
    assert torch.load(run_dir / "checkpoint.pt", weights_only=True)["state"]["iteration"] == stopped_at
    assert not [p for p in os.listdir(run_dir) if p.startswith(".tmp")]
    target = f"trainer.iterations={stopped_at + 3}"
    resumed = _finish([target, "resume=true"], run_dir)
    full = _finish([target], tmp_path / "full")
    assert resumed["policies"]["sail"] == full["policies"]["sail"]
    assert resumed["history"] == full["history"]


def _pids_running(fragment: str) -> list[int]:
    """The processes whose command line holds ``fragment`` (read from /proc)."""
    pids = []
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                with open(f"/proc/{name}/cmdline", "rb") as fh:
                    cmd = fh.read().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
            if fragment in cmd:
                pids.append(int(name))
    return pids


@pytest.mark.slow
@pytest.mark.skipif(not os.path.isdir("/proc"), reason="finds the submitit job's process in /proc")
def test_a_preempted_submitit_job_requeues_and_resumes_to_the_uninterrupted_result(tmp_path):
    """submitit's preemption signal (SIGUSR2) to a job of a `slurm_local` sweep: the run stops at the end of its
    iteration, writes its checkpoint, submitit requeues it, and the requeued job continues from the checkpoint
    to the same result as a run that was never interrupted."""
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    sweep_dir = tmp_path / "sweep"
    run_dir = sweep_dir / "job0"
    overrides = [*COMMON, "trainer.checkpoint_interval=2", "trainer.iterations=150"]
    sweep = subprocess.Popen([sys.executable, "-m", "torchrl_sail", "-m", "hydra/launcher=slurm_local", *overrides,
                              f"hydra.sweep.dir={sweep_dir}", "hydra.sweep.subdir=job0"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300
    while not (run_dir / "checkpoint.pt").exists() and time.monotonic() < deadline and sweep.poll() is None:
        time.sleep(0.05)
    jobs = _pids_running(f"submitit.core._submit {sweep_dir}")
    assert len(jobs) == 1, sweep.stderr.read()[-3000:] if sweep.poll() is not None else jobs
    os.kill(jobs[0], signal.SIGUSR2)
    _, err = sweep.communicate(timeout=600)
    assert sweep.returncode == 0, err[-3000:]
    log = "".join(p.read_text() for p in [run_dir / "app.log", *sorted(sweep_dir.glob(".submitit/*/*_log.*"))])
    assert "Requeued job" in log and "continuing the interrupted run" in log
    stopped_at = int(log.split("interrupted at iteration ")[1].split(";")[0])
    assert 2 <= stopped_at < 150
    resumed = json.loads((run_dir / "results.json").read_text())
    assert "partial" not in resumed and resumed["timings"]["iterations"] == 150
    full = _finish(["trainer.iterations=150"], tmp_path / "full")
    assert resumed["policies"]["sail"] == full["policies"]["sail"]
    assert resumed["history"] == full["history"]


@pytest.mark.slow
def test_ctrl_c_to_the_process_group_stops_a_multi_process_collector_run_cleanly(tmp_path):
    """A terminal's Ctrl-C reaches every process of the group. The walker's collector workers ignore it (they
    start shielded), so the run stops at its safe point, checkpoints, shuts its workers down and exits 130."""
    run_dir = tmp_path / "run"
    cmd = [sys.executable, "-m", "torchrl_sail", "domain=walker", "algo=sail", "trainer.iterations=100000",
           "trainer.checkpoint_interval=3", "trainer.eval_interval=0", "eval.episodes=2", "trainer.progress=false",
           "logger.backend=none", f"hydra.run.dir={run_dir}"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 400
    while not (run_dir / "checkpoint.pt").exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.1)
    assert proc.poll() is None, proc.stderr.read()[-3000:]
    workers = [p for p in _pids_running("multiprocessing.spawn") if os.getpgid(p) == proc.pid]
    assert workers  # the collector runs in worker processes of the group
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=180)
    assert proc.returncode == 130, err[-3000:]
    assert "Traceback" not in err and "process failed" not in err
    line = err.strip().splitlines()[-1]
    assert line.startswith("interrupted at iteration ") and line.endswith(f"resume with resume=true hydra.run.dir={run_dir}")
    assert json.loads((run_dir / "results.json").read_text())["partial"] is True
    assert not [p for p in workers if os.path.exists(f"/proc/{p}") and "spawn" in open(f"/proc/{p}/cmdline").read()]
