"""Checkpoint and resume: exact continuation after a kill, clear errors, safe stop on divergence."""
import json
import os
import signal
import subprocess
import sys
import time

import pytest
import torch

from torchrl_sail import SAILObjective, SAILTrainer, StateDistGradLoss, TDDivergenceError, TrainerConfig
from torchrl_sail.trainer import CheckpointError, Checkpointer

QUICK = ["trainer.episodes_per_iteration=4", "trainer.eval_interval=0", "eval.episodes=30",
         "trainer.progress=false", "demos.episodes=10", "seed=4", "trainer.checkpoint_interval=2"]


def sail(*args, wait=True):
    cmd = [sys.executable, "-m", "torchrl_sail", *QUICK, *args]
    if not wait:
        return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600)


def test_killed_run_resumes_to_the_same_result(tmp_path):
    full = sail("trainer.iterations=40", f"hydra.run.dir={tmp_path / 'full'}")
    assert full.returncode == 0, full.stderr[-2000:]
    run_dir = tmp_path / "killed"
    proc = sail("trainer.iterations=40", f"hydra.run.dir={run_dir}", wait=False)
    ckpt = run_dir / "checkpoint.pt"
    deadline = time.time() + 300
    while not ckpt.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert ckpt.exists(), "no checkpoint was written before the kill"
    assert not (run_dir / "results.json").exists()
    resumed = sail("trainer.iterations=40", f"hydra.run.dir={run_dir}", "resume=true")
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    a = json.loads((tmp_path / "full" / "results.json").read_text())
    b = json.loads((run_dir / "results.json").read_text())
    assert a["policies"]["sail"] == b["policies"]["sail"]
    assert a["timings"]["frames"] == b["timings"]["frames"]
    assert not [p for p in os.listdir(run_dir) if p.startswith(".tmp")]


def test_resume_errors_are_clear(tmp_path):
    proc = sail("trainer.iterations=2", f"hydra.run.dir={tmp_path}", "resume=true")
    assert proc.returncode != 0 and "no checkpoint at" in proc.stderr
    (tmp_path / "checkpoint.pt").write_bytes(b"\x00garbage")
    proc = sail("trainer.iterations=2", f"hydra.run.dir={tmp_path}", "resume=true")
    assert proc.returncode != 0 and "cannot read checkpoint" in proc.stderr
    ok = sail("trainer.iterations=2", f"hydra.run.dir={tmp_path / 'a'}")
    assert ok.returncode == 0, ok.stderr[-2000:]
    os.makedirs(tmp_path / "b")
    os.replace(tmp_path / "a" / "checkpoint.pt", tmp_path / "b" / "checkpoint.pt")
    proc = sail("trainer.iterations=4", "trainer.episodes_per_iteration=3", f"hydra.run.dir={tmp_path / 'b'}",
                "resume=true")
    assert proc.returncode != 0 and "does not match this run" in proc.stderr


def test_divergence_stops_safely_and_keeps_the_last_good_checkpoint(tmp_path):
    import sys as _sys

    _sys.path.insert(0, os.path.dirname(__file__))
    from test_trainer import demos_for, episodic_mdp  # noqa: E402
    from torchrl.collectors import Collector
    from torchrl.envs import StepCounter, TransformedEnv

    from torchrl_sail.modules import make_tabular_actor, make_tabular_grad_net
    from torchrl_sail.tabular import TabularEnv

    mdp = episodic_mdp()
    S, A = mdp.num_states, mdp.num_actions
    actor = make_tabular_actor(S, A)
    f = make_tabular_grad_net(S, S * A)
    td_loss = StateDistGradLoss(f, actor, reduction="sum")
    objective = SAILObjective(actor, f)
    td_opt = torch.optim.SGD(td_loss.parameters(), lr=0.01)
    collector = Collector(TransformedEnv(TabularEnv(mdp, 4, seed=0), StepCounter(30)), actor,
                          frames_per_batch=20, total_frames=-1)
    trainer = SAILTrainer(collector, td_loss, objective, torch.optim.SGD(objective.parameters(), lr=0.01),
                          demos_for(S), TrainerConfig(iterations=50, episodes_per_iteration=None, progress=False),
                          td_optimizer=td_opt)
    path = str(tmp_path / "ck.pt")
    ck = Checkpointer(path, interval=1)

    def blow_up(tr):
        if tr.state.iteration == 3:
            for group in td_opt.param_groups:
                group["lr"] = 1e30  # the next TD step overflows
    trainer.hooks += [ck, blow_up]
    with pytest.raises(TDDivergenceError, match="not finite"):
        trainer.train()
    collector.shutdown()
    sd = torch.load(path, weights_only=False)
    assert sd["state"]["iteration"] >= 3
    assert torch.isfinite(sd["tabular_f"]["values"]).all()
    with pytest.raises(CheckpointError, match="format"):
        trainer.load_state_dict({"format": "something else"})
