"""The Hydra app: results.json, figures, logs, reproducibility, and one-line user errors.

Runs use a small racetrack (tests/test_config.py's TINY); the paper's track is tested in
tests/test_racetrack.py. One subprocess per kind of command-line error; the rest runs in-process.
"""
import json
import os
import subprocess
import sys

import pytest
import torch

from torchrl_sail.app import _preflight, compose_config, run_app
from torchrl_sail.config import ConfigError
from torchrl_sail.modules import TabularGradNet

TINY = ["domain=racetrack", "domain.track.width=7", "domain.track.height=8", "domain.track.off_x_max=5",
        "domain.track.inner_x=[2,5]", "domain.track.max_steps=60"]
QUICK = TINY + ["trainer.iterations=4", "domain.num_envs=4", "algo.episodes_per_iteration=4",
                "trainer.eval_interval=2", "eval.episodes=50", "trainer.progress=false", "demos.episodes=10"]


def run_sail(*overrides, env=None, check=True):
    cmd = [sys.executable, "-m", "torchrl_sail", *overrides]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)
    if check and proc.returncode != 0:
        raise AssertionError(f"{cmd} failed ({proc.returncode}):\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}")
    return proc


def app(tmp_path, *overrides):
    return run_app(compose_config(list(overrides)), str(tmp_path))


@pytest.fixture(scope="module")
def sail_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("sail")
    proc = run_sail(*QUICK, "seed=3", f"hydra.run.dir={out}")
    return out, proc


@pytest.mark.slow
def test_sail_run_writes_results_figure_logs_and_demos(sail_run):
    out, proc = sail_run
    res = json.loads((out / "results.json").read_text())
    assert set(res["policies"]) == {"optimal", "supervised", "sail"}
    states = res["policies"]["optimal"]["states_all"]
    for name, pol in res["policies"].items():
        for key in ("return_mean", "return_std", "return_exact", "episodes", "optimal_action_mass_all",
                    "optimal_action_mass_visited"):
            assert key in pol, (name, key)
        assert pol["episodes"] == 50 and pol["states_all"] == states == 7 * 8 * 25
        assert pol["optimal_action_mass_visited"] <= pol["optimal_action_mass_all"] + 1e-9
    # the oracle agrees with itself everywhere and returns the most
    opt = res["policies"]["optimal"]
    assert opt["optimal_action_mass_all"] == pytest.approx(states)
    assert opt["return_exact"] == pytest.approx(4.8018, abs=1e-3)
    assert all(p["return_exact"] <= opt["return_exact"] + 1e-9 for p in res["policies"].values())
    assert res["config"]["seed"] == 3 and res["config"]["trainer"]["iterations"] == 4
    assert res["timings"]["iterations"] == 4 and res["timings"]["episodes"] >= 4 * 4
    assert [h["iteration"] for h in res["history"]] == [0, 2, 4]
    assert (out / "fig1.png").stat().st_size > 1000
    assert str(out / "results.json") in proc.stdout
    assert (out / "demos").is_dir()  # the generated demonstrations are a reusable dataset
    # the CSV logger has the learning curve, from its start
    rows = [line.split(",") for line in (out / "logs" / "scalars" / "eval" / "return_exact.csv").read_text().split()]
    assert [int(r[0]) for r in rows] == [0, 2, 4]
    assert all(-60 <= float(r[1]) <= 5 for r in rows)


def test_same_seed_same_results_and_given_demos(sail_run, tmp_path):
    out, _ = sail_run
    first = json.loads((out / "results.json").read_text())
    second = app(tmp_path, *QUICK, "seed=3", "logger.backend=none", f"demos.path={out / 'demos'}")
    assert second["demonstrations"] == str(out / "demos")
    for name in ("supervised", "sail"):
        assert second["policies"][name] == first["policies"][name]
    assert second["history"] == first["history"]


def test_bc_only_evaluates_the_baselines(tmp_path):
    res = app(tmp_path, *TINY, "algo=bc", "eval.episodes=30", "demos.episodes=10")
    assert set(res["policies"]) == {"optimal", "supervised"} and res["algo"] == "bc"
    assert res["timings"]["frames"] == 0  # no environment frames: its budget in a comparison
    assert (tmp_path / "fig1.png").exists() and (tmp_path / "results.json").exists()


def test_off_policy_algos_and_relent_irl(tmp_path):
    common = [*TINY, "eval.episodes=20", "demos.episodes=10", "trainer.progress=false"]
    res = app(tmp_path / "irl", *common, "algo=relent_irl", "algo.sample_episodes=5", "algo.trials=2",
              "algo.iterations=50")
    irl = res["policies"]["relent_irl"]
    assert irl["trials"] == 2 and res["sample_episodes"] == 5
    assert irl["return_exact"] >= res["policies"]["supervised"]["return_exact"] - 1e-9  # bounded below, as the paper
    for algo, extra in (("sail_reuse", ["algo.sample_episodes=3"]),
                        ("sail_uniform", ["algo.sample_episodes=3", "algo.iterations=3", "algo.replay_episodes=2"])):
        res = app(tmp_path / algo, *common, f"algo={algo}", *extra, "trainer.eval_interval=0")
        assert res["timings"]["iterations"] == 3 and "sail" in res["policies"] and res["history"] == []


def test_resume_from_a_missing_checkpoint_is_a_named_error(tmp_path):
    from torchrl_sail.trainer import CheckpointError

    with pytest.raises(CheckpointError, match="no checkpoint at"):
        app(tmp_path, *QUICK, "resume=true")


# ------------------------------------------------------------ one-line errors
@pytest.mark.slow
def test_a_bad_option_is_one_line_before_any_work(tmp_path):
    proc = run_sail(*TINY, "trainer.iterations=-1", f"hydra.run.dir={tmp_path}", check=False)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1] == "error: trainer.iterations=-1 must be >= 0"
    assert "Traceback" not in proc.stderr and "racetrack:" not in proc.stderr  # nothing was built
    assert not (tmp_path / "results.json").exists()


@pytest.mark.slow
def test_full_error_shows_the_traceback(tmp_path):
    proc = run_sail("seed=abc", f"hydra.run.dir={tmp_path}", check=False,
                    env={**os.environ, "HYDRA_FULL_ERROR": "1"})
    assert proc.returncode != 0 and "Traceback" in proc.stderr and "seed" in proc.stderr


@pytest.mark.slow
def test_bad_demonstrations_are_one_line(tmp_path):
    bad = tmp_path / "demos.pt"
    torch.save({"observation": torch.tensor([1, 2]), "action": torch.tensor([7, 0])}, bad)
    proc = run_sail(*QUICK, f"demos.path={bad}", f"hydra.run.dir={tmp_path / 'r'}", check=False)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("error: ") and "outside the action spec" in last


@pytest.mark.parametrize("overrides, message", [
    (["trainer.iteratons=3"], "error: unknown key 'trainer.iteratons' (trainer has: progress, iterations,"),
    (["algo=sial"], "error: algo=sial is not one of: bc, dagger, gail, relent_irl, sail, sail_reuse, sail_uniform, sqil"),
    # names 0.1.0 still accepted: refused, naming the live ones
    (["algo.first_state=wrap"], "error: algo.first_state='wrap' is not one of: restart, none"),
    (["domain.f_lr=0.1"], "error: unknown key 'domain.f_lr' (domain has: name, oracle_gamma, track,"),
    (["trainer.episodes_per_iteration=4"], "error: unknown key 'trainer.episodes_per_iteration' (trainer has:"),
    (["domain=gym"], "error: domain=gym needs demos.path=DIR"),
    (["algo.mu_mode=median"], "error: algo.mu_mode='median' is not one of: batch, ema"),
    (["-m", "algo=sail,relent_irl", "domain=walker"], "error: algo=relent_irl is not available on domain=walker"),
    (["logger.backend=mlflow"], "error: logger.backend='mlflow' is not one of"),
    # a value the tabular update would cap without a word
    (["algo=sail_reuse", "algo.td_lr=1e30"], "error: algo.td_lr=1e+30: the tabular TD step moves f(s') by "
                                             "min(td_lr * w, 1) of the way to its target"),
    (["domain=walker", "algo=sail_reuse", "algo.behavior_epsilon=0.1"],
     "error: algo.behavior_epsilon=0.1 is for the tabular domains"),
])
def test_preflight_errors_name_the_key(overrides, message, capsys):
    with pytest.raises(SystemExit) as err:
        _preflight(overrides)
    assert err.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(message)


LIVE_ALGOS = "bc, dagger, gail, relent_irl, sail, sail_reuse, sail_uniform, sqil"
LIVE_DOMAINS = "gym, mujoco, racetrack, racetrack_quick, walker"


@pytest.mark.parametrize("override, live", [("algo=nosuch", LIVE_ALGOS), ("algo=supervised", LIVE_ALGOS),
                                            ("domain=nosuch", LIVE_DOMAINS), ("domain=bipedal", LIVE_DOMAINS)])
@pytest.mark.slow
def test_an_unknown_group_option_lists_exactly_the_live_ones(override, live, tmp_path):
    """``sail algo=nosuch``: one line, the live options and nothing else (no removed name, no internal group)."""
    proc = run_sail(override, f"hydra.run.dir={tmp_path}", check=False)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [f"error: {override} is not one of: {live}"]


def test_preflight_accepts_a_good_sweep_and_help():
    _preflight(["-m", "seed=0,1", "algo=bc,sail", *TINY])
    _preflight(["--help"])


def test_tensorboard_logger_writes_events(tmp_path):
    pytest.importorskip("tensorboard")
    app(tmp_path, *QUICK, "logger.backend=tensorboard")
    events = list((tmp_path / "tensorboard").rglob("events.out.tfevents.*"))
    assert events and events[0].stat().st_size > 0


def test_wandb_logger_offline(tmp_path):
    pytest.importorskip("wandb")  # an optional extra: pip install 'torchrl-sail[wandb]'
    app(tmp_path, *QUICK, "logger.backend=wandb")
    assert list((tmp_path / "wandb").rglob("*.wandb"))


def test_config_error_is_a_value_error():
    assert issubclass(ConfigError, ValueError)


@pytest.mark.slow
def test_resumed_run_reaches_the_same_result(tmp_path):
    """A run stopped at iteration 4 (its checkpoint) and resumed to 6 equals an uninterrupted run of 6."""
    common = [*TINY, "trainer.eval_interval=2", "trainer.checkpoint_interval=2", "domain.num_envs=3",
              "algo.episodes_per_iteration=3", "eval.episodes=20", "demos.episodes=5", "trainer.progress=false",
              "logger.backend=none", "seed=4"]
    full = app(tmp_path / "full", *common, "trainer.iterations=6")
    part = app(tmp_path / "part", *common, "trainer.iterations=4")
    resumed = app(tmp_path / "part", *common, "trainer.iterations=6", "resume=true")
    assert resumed["policies"]["sail"] == full["policies"]["sail"]
    assert resumed["history"] == full["history"] and [h["iteration"] for h in full["history"]] == [0, 2, 4, 6]
    for k in ("iterations", "episodes", "frames"):
        assert resumed["timings"][k] == full["timings"][k]
    # the resumed run's times count the first part's training up to its checkpoint (iteration 4)
    assert 0 < resumed["resumed_seconds"] <= part["timings"]["wall"] <= part["wall_seconds"]
    assert resumed["resumed_seconds"] < resumed["timings"]["wall"] <= resumed["wall_seconds"]
    assert "resumed_seconds" not in full and full["timings"]["wall"] <= full["wall_seconds"]
    # the final checkpoints hold the same f, bit for bit, saved once and sparse (no dense table anywhere)
    tables = []
    for run in ("full", "part"):
        ck = torch.load(tmp_path / run / "checkpoint.pt", weights_only=True)
        saved = _tensors(ck)
        assert [k for k in saved if k.endswith("table_values")] == ["step/grad_net/module.table_values"]
        assert not [k for k in saved if k.endswith(".table") or "grad_net_params" in k]
        grad_net = {k.removeprefix("module."): v for k, v in ck["step"]["grad_net"].items()}
        logits = next(v for k, v in ck["step"]["objective"].items() if k.endswith("logits"))  # [S, A]
        f = TabularGradNet(logits.shape[0], logits.numel())
        f.load_state_dict(grad_net)
        tables.append(f.table.detach())
    assert torch.equal(tables[0].view(torch.int32), tables[1].view(torch.int32)) and tables[0].abs().sum() > 0


def _tensors(obj, prefix=""):
    if isinstance(obj, dict):
        return {k: v for key, item in obj.items() for k, v in _tensors(item, f"{prefix}{key}/").items()}
    if isinstance(obj, (list, tuple)):
        return {k: v for i, item in enumerate(obj) for k, v in _tensors(item, f"{prefix}{i}/").items()}
    return {prefix.rstrip("/"): obj} if torch.is_tensor(obj) else {}


def test_the_deprecated_modules_are_gone():
    import torchrl_sail

    assert not os.path.exists(os.path.join(os.path.dirname(torchrl_sail.__file__), "experiments"))


@pytest.mark.slow
def test_sail_reuse_behavior_epsilon_is_read_and_checked(tmp_path):
    """algo.behavior_epsilon changes what is collected (so the result), a seed still fixes it, and the
    neural domains refuse it before any training."""
    common = [*TINY, "eval.episodes=20", "demos.episodes=10", "trainer.progress=false", "algo=sail_reuse",
              "algo.sample_episodes=6", "trainer.eval_interval=3", "logger.backend=none"]
    plain = app(tmp_path / "plain", *common)
    mixed = app(tmp_path / "mixed", *common, "algo.behavior_epsilon=0.5")
    again = app(tmp_path / "again", *common, "algo.behavior_epsilon=0.5")
    assert mixed["config"]["algo"]["behavior_epsilon"] == 0.5
    assert mixed["history"] == again["history"] and mixed["policies"]["sail"] == again["policies"]["sail"]
    assert mixed["history"][-1]["frames"] != plain["history"][-1]["frames"]
    assert mixed["policies"]["sail"]["return_exact"] != plain["policies"]["sail"]["return_exact"]
    with pytest.raises(ConfigError, match="algo.behavior_epsilon=0.1 is for the tabular domains"):
        app(tmp_path / "walker", "domain=walker", "algo=sail_reuse", "algo.behavior_epsilon=0.1")
    with pytest.raises(ConfigError, match=r"algo.behavior_epsilon=1.5 must be <= 1.0"):
        app(tmp_path / "big", *common, "algo.behavior_epsilon=1.5")


@pytest.mark.slow
def test_help_explains_the_app_without_internal_groups_or_the_config_dump():
    proc = run_sail("--help")
    text = proc.stdout
    assert text.startswith("sail: State Aware Imitation Learning")
    assert "powered by Hydra" not in text and "== Config ==" not in text
    for name in ("racetrack_quick", "racetrack", "walker", "gym", "bc", "sail", "sail_reuse", "sail_uniform",
                 "relent_irl", "gail", "sqil", "dagger"):
        assert f"\n  {name} " in text, name  # one line each
    assert "--cfg job" in text and "docs/" in text and "README.md" in text
    for absent in ("algo_domain", "supervised,", "bipedal", "racetrack_quick,", "oracle_gamma", "off_x_min"):
        assert absent not in text, absent
    assert len(text.splitlines()) < 60
    # the full configuration stays one flag away
    full = run_sail("--cfg", "job").stdout
    assert "oracle_gamma: 0.99" in full and "off_x_min: 0" in full


def test_a_run_ends_with_a_table_of_the_headline_metric(sail_run):
    out, proc = sail_run
    lines = proc.stdout.strip().splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith("policy "))
    head, rows = lines[start], lines[start + 1:start + 4]
    assert "exact return" in head and "Monte-Carlo return (95%)" in head
    res = json.loads((out / "results.json").read_text())
    assert sorted(row.split()[0] for row in rows) == sorted(res["policies"])
    for row in rows:
        name = row.split()[0]
        assert row.split()[1] == f"{res['policies'][name]['return_exact']:.3f}"
        assert "+-" in row and "(50 episodes)" in row
    assert lines[start + 4].startswith("exact return: the expected return computed exactly")
    assert lines[start + 5] == f"results: {out / 'results.json'}"
    # what every number means is in results.json
    assert set(res["metrics"]) >= {"return_exact", "optimal_action_mass_all", "optimal_action_mass_visited"}
    assert "Warning" not in proc.stderr  # no library warnings (sparse CSR, InitTracker)


def test_summary_table_of_the_neural_domains():
    from torchrl_sail.app import summary_table

    walker = summary_table({"domain": "walker", "policies": {
        "bc": {"failure_rate": 0.2, "falls": 200, "episodes": 1000, "success_rate": 0.8},
        "sail": {"failure_rate": 0.0, "falls": 0, "episodes": 1000, "success_rate": 1.0}}}).splitlines()
    assert walker[0].split()[:3] == ["policy", "failure", "rate"]
    assert walker[1].split()[:4] == ["bc", "0.200", "[0.176,", "0.226]"]  # 95% Wilson interval
    assert walker[2].split()[:4] == ["sail", "0.000", "[0.000,", "0.004]"]
    assert walker[3].startswith("failure rate: the fraction of noisy traversals")
    gym = summary_table({"domain": "gym", "env_id": "Pendulum-v1", "policies": {
        "supervised": {"return_mean": -150.0, "return_std": 10.0, "episodes": 100}}}).splitlines()
    assert gym[1].split() == ["supervised", "-150.000", "+-", "1.960", "100"]
    assert "Pendulum-v1" in gym[2]


# ------------------------------------------------ files the config names: checked before any work
def refusal(proc) -> str:
    """The one stderr line of a refusal (exit code 2)."""
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-2000:])
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr[-2000:]
    return lines[0]


def preflight_refusal(args, capsys) -> str:
    with pytest.raises(SystemExit) as err:
        _preflight(list(args))
    assert err.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


def no_work(run_dir) -> bool:
    return not (run_dir / "demos").exists() and not (run_dir / "results.json").exists()


def test_eval_with_a_missing_checkpoint_is_refused_before_any_work(tmp_path):
    run_dir = tmp_path / "run"
    proc = run_sail("mode=eval", "domain=racetrack", "domain.checkpoints.sail=/missing.pt",
                    f"hydra.run.dir={run_dir}", check=False)
    assert refusal(proc) == "error: domain.checkpoints.sail=/missing.pt: no such file"
    assert no_work(run_dir)


@pytest.mark.parametrize("domain", ["racetrack", "walker", "gym", "mujoco"])
def test_every_domain_checks_its_eval_checkpoints_first(domain, tmp_path, capsys):
    args = [f"domain={domain}", "mode=eval", "domain.checkpoints.sail=/missing.pt", f"hydra.run.dir={tmp_path}"]
    assert preflight_refusal(args, capsys) == "error: domain.checkpoints.sail=/missing.pt: no such file"
    ckpt_dir = tmp_path / "a_directory.pt"
    ckpt_dir.mkdir()
    args[2] = f"domain.checkpoints.sail={ckpt_dir}"
    assert preflight_refusal(args, capsys) == f"error: domain.checkpoints.sail={ckpt_dir}: not a file"


def test_a_missing_demos_path_names_the_key(tmp_path):
    run_dir = tmp_path / "run"
    proc = run_sail(*TINY, "demos.path=/missing", f"hydra.run.dir={run_dir}", check=False)
    assert refusal(proc) == "error: demos.path=/missing: no such file or directory"
    assert no_work(run_dir)


def test_resume_without_a_checkpoint_is_refused_before_the_demonstrations(tmp_path):
    run_dir = tmp_path / "empty"
    run_dir.mkdir()
    proc = run_sail(*QUICK, "resume=true", f"hydra.run.dir={run_dir}", check=False)
    assert refusal(proc) == (f"error: resume=true: no checkpoint to resume from at {run_dir / 'checkpoint.pt'} "
                             f"(hydra.run.dir={run_dir})")
    assert no_work(run_dir) and os.listdir(run_dir) == []


def test_resume_into_a_new_timestamped_run_dir_is_refused(capsys):
    line = preflight_refusal([*QUICK, "resume=true"], capsys)
    assert line.startswith("error: resume=true continues from <run dir>/checkpoint.pt, and hydra.run.dir=outputs/")
    assert line.endswith("give hydra.run.dir=RUN_DIR of the run to resume")


def test_an_unwritable_run_dir_is_one_line_before_any_work(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    proc = run_sail(*QUICK, f"hydra.run.dir={blocker / 'run'}", check=False)
    assert refusal(proc) == f"error: hydra.run.dir={blocker / 'run'}: {blocker} is not a directory"
    assert blocker.read_text() == ""


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root writes a read-only directory")
def test_a_read_only_run_dir_is_refused(tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        line = preflight_refusal([*QUICK, f"hydra.run.dir={ro / 'run'}"], capsys)
    finally:
        ro.chmod(0o700)
    assert line.startswith(f"error: hydra.run.dir={ro / 'run'}: {ro}, where it would be created, cannot be written")


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs Linux's /proc")
def test_a_run_dir_on_a_file_system_that_takes_no_directories_is_refused(capsys):
    line = preflight_refusal([*QUICK, "hydra.run.dir=/proc/sail-run"], capsys)
    assert line.startswith("error: hydra.run.dir=/proc/sail-run: /proc, where it would be created, cannot be written")


NOT_A_TENSOR_FILE = "is not a tensor file this package wrote (or it holds objects other than tensors); it was not loaded"


def test_eval_refuses_a_pickled_callable_without_unpickling_it(tmp_path):
    bad = tmp_path / "sail_policy.pt"
    torch.save({"format": "x", "run": os.system}, bad)
    run_dir = tmp_path / "run"
    proc = run_sail("mode=eval", "domain=racetrack", f"domain.checkpoints.sail={bad}", f"hydra.run.dir={run_dir}",
                    check=False)
    assert refusal(proc) == f"error: domain.checkpoints.sail={bad}: {bad} {NOT_A_TENSOR_FILE}"
    assert "weights_only" not in proc.stderr and no_work(run_dir)


@pytest.mark.parametrize("domain, name", [("racetrack", "gail"), ("walker", "oracle"), ("gym", "sail")])
def test_eval_refuses_random_bytes_as_not_a_tensor_file(domain, name, tmp_path, capsys):
    import random

    bad = tmp_path / "policy.pt"
    bad.write_bytes(random.Random(0).randbytes(1000))
    args = [f"domain={domain}", "mode=eval", f"domain.checkpoints.{name}={bad}", f"hydra.run.dir={tmp_path}"]
    assert preflight_refusal(args, capsys) == f"error: domain.checkpoints.{name}={bad}: {bad} {NOT_A_TENSOR_FILE}"


def test_the_loaders_name_a_file_that_is_not_a_tensor_file(tmp_path):
    """Past the preflight too (a file replaced in between, the library API), no loader repeats torch's advice."""
    from torchrl_sail.domains.racetrack import RacetrackPolicyError, load_racetrack_policy
    from torchrl_sail.trainer import CheckpointError, CheckpointHook

    bad = tmp_path / "checkpoint.pt"
    torch.save({"run": os.system}, bad)
    with pytest.raises(RacetrackPolicyError) as err:
        load_racetrack_policy(str(bad), None)
    assert str(err.value) == f"{bad} {NOT_A_TENSOR_FILE}"
    with pytest.raises(CheckpointError) as err:
        CheckpointHook(str(bad), 1).load(None)
    assert str(err.value) == f"{bad} {NOT_A_TENSOR_FILE}"


def test_policy_lr_decay_runs_through_the_app_and_is_refused_with_split_half(tmp_path):
    """algo.policy_lr_decay decays the policy's rate once per policy step (the checkpoint's optimiser
    holds policy_lr * decay**iterations); the split-half step has no such schedule and refuses it."""
    overrides = ["domain=racetrack_quick", "algo=sail", "trainer.progress=false", "logger.backend=none",
                 "trainer.iterations=3", "trainer.eval_interval=0", "trainer.checkpoint_interval=3",
                 "algo.policy_lr_decay=0.5"]
    cfg = compose_config(overrides)
    run_app(cfg, str(tmp_path / "run"))
    step = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=False)["step"]
    lr = step["policy_optimizer"]["param_groups"][0]["lr"]
    assert lr == pytest.approx(float(cfg.algo.policy_lr) * 0.5 ** 3)
    assert step["policy_scheduler"]["last_epoch"] == 3
    with pytest.raises(ConfigError, match="algo.policy_lr_decay is not available with algo.split_half"):
        run_app(compose_config(["domain=racetrack_quick", "algo=sail_uniform", "trainer.progress=false",
                                "logger.backend=none", "algo.policy_lr_decay=0.5"]), str(tmp_path / "other"))
