"""The typed configuration: validation before any work, removed names refused, per-pair defaults, every key read."""
from __future__ import annotations

import os

import pytest
import torch

from torchrl_sail.app import compose_config, run_experiment
from torchrl_sail.config import ConfigError, load_config, unread_keys

#: A small racetrack (1401 states, the oracle returns 4.80 in 8 steps) for runs that are not about the paper's track.
TINY = ["domain=racetrack", "domain.track.width=7", "domain.track.height=8", "domain.track.off_x_max=5",
        "domain.track.inner_x=[2,5]", "domain.track.max_steps=60"]
QUIET = ["trainer.progress=false", "logger.backend=none"]


def typed(*overrides):
    return load_config(compose_config(list(overrides)))


# --------------------------------------------------------------- validation
@pytest.mark.parametrize("override, message", [
    ("seed=abc", "seed: Value 'abc' of type 'str' could not be converted to Integer"),
    ("seed=-1", "seed=-1 must be >= 0"),
    ("trainer.iterations=-1", "trainer.iterations=-1 must be >= 0"),
    ("eval.episodes=0", "eval.episodes=0 must be >= 1"),
    ("algo.mu_mode=median", "algo.mu_mode='median' is not one of: batch, ema"),
    ("algo.first_state=anchor", "algo.first_state='anchor' is not one of: restart, none"),
    ("algo.td_lr=0", "algo.td_lr=0 must be > 0"),
    ("logger.backend=mlflow", "logger.backend='mlflow' is not one of: csv, tensorboard, wandb, none"),
    ("+domain.colour=red", "unknown key 'domain.colour': domain=racetrack takes name, oracle_gamma, track"),
    ("+algo.td_lr_dacay=0.5", "unknown key 'algo.td_lr_dacay': algo=sail takes name, gamma, td_lr, td_lr_decay"),
    ("domain.track.start=[1]", "domain.track.start=[1] must have 2 entries"),
    ("domain.eval_policies=[sial]", "domain.eval_policies: 'sial' is not one of: supervised, sail, gail, dagger, optimal"),
])
def test_bad_values_are_one_line_errors_naming_the_key(override, message):
    with pytest.raises(ConfigError) as err:
        typed(override)
    assert message in str(err.value)
    assert "\n" not in str(err.value)


def test_unsupported_pair_names_the_allowed_algorithms():
    with pytest.raises(ConfigError, match=r"algo=relent_irl is not available on domain=walker \(choose one of: bc, sail, sail_reuse, gail, sqil\)"):
        typed("domain=walker", "algo=relent_irl")
    with pytest.raises(ConfigError, match="not available on domain=gym"):
        typed("domain=gym", "algo=sail_uniform")
    with pytest.raises(ConfigError, match=r"algo=sqil is not available on domain=racetrack"):
        typed("domain=racetrack", "algo=sqil")
    with pytest.raises(ConfigError, match=r"algo.reward='positive' is not one of: logit, survival"):
        typed("domain=racetrack", "algo=gail", "algo.reward=positive")
    with pytest.raises(ConfigError, match=r"unknown key 'algo.disc_step': algo=gail takes name, start, reward"):
        typed("domain=racetrack", "algo=gail", "+algo.disc_step=3")


def test_typed_values_and_defaults():
    cfg = typed()  # `sail` with no overrides: the quick racetrack
    assert cfg.trainer.iterations == 400 and cfg.eval.episodes == 500 and cfg.domain.num_envs == 20
    assert cfg.algo.episodes_per_iteration == 20 and cfg.domain.init_logit_scale == 10.0
    assert typed("domain=racetrack").trainer.iterations == 5000
    assert typed("algo.td_lr=1e-2").algo.td_lr == pytest.approx(0.01)


# ---------------------------------------------------- per-pair defaults
def test_walker_defaults_of_sail_and_overrides_take_effect():
    cfg = typed("domain=walker", "algo=sail")
    a = cfg.algo
    assert (a.td_lr, a.policy_lr, a.td_minibatch, a.policy_start_episodes) == (1e-4, 1e-6, 16, 1000)
    assert a.episodes_per_iteration == 1 and cfg.domain.num_envs == 16 and cfg.trainer.iterations == 15000
    assert typed("domain=walker", "algo=sail", "algo.policy_lr=1e-5").algo.policy_lr == pytest.approx(1e-5)
    g = typed("domain=gym", "algo=sail").algo
    assert (g.td_lr, g.policy_lr, g.demo_batch_size, g.episodes_per_iteration) == (1e-4, 1e-5, 128, None)


def test_options_an_algorithm_does_not_use_do_not_exist_for_it():
    # the SAIL loop's knobs are not options of the supervised baseline, nor the collector of uniform replay
    assert compose_config(["algo=bc"]).trainer.keys() == {"progress"}
    assert "num_envs" not in compose_config(["algo=sail_uniform"]).domain
    assert "td_minibatch" not in compose_config(["algo=sail"]).algo  # tabular f: per-transition TD
    with pytest.raises(Exception, match="trainer.iterations"):
        compose_config(["algo=bc", "trainer.iterations=5"])


# ------------------------------------------------------- removed names
#: The names 0.1.0 accepted with a DeprecationWarning, and their 0.2.0 successors (CHANGELOG.md).
REMOVED = [
    ("domain=bipedal", "domain=walker"),
    ("algo=supervised", "algo=bc"),
    ("algo.first_state=wrap", "algo.first_state=restart"),
    ("domain.f_lr=0.1", "algo.td_lr=0.1"),
    ("domain.sail_policy_lr=0.1", "algo.policy_lr=0.1"),
    ("algo.init_logit_scale=5", "domain.init_logit_scale=5"),
    ("trainer.steps_per_batch=2", "domain.steps_per_batch=2"),
    ("trainer.episodes_per_iteration=4", "algo.episodes_per_iteration=4"),
]


@pytest.mark.parametrize("old, new", REMOVED)
def test_removed_names_are_refused_and_their_successors_work(old, new):
    with pytest.raises(Exception):
        typed(old)
    typed(new)


def test_removed_names_are_not_in_the_schema_tables():
    from torchrl_sail.config import ALGO_OPTIONS, DOMAIN_OPTIONS

    assert "bipedal" not in DOMAIN_OPTIONS and "supervised" not in ALGO_OPTIONS
    with pytest.raises(ConfigError, match=r"^domain='bipedal' is not one of: racetrack, walker, gym, mujoco$"):
        load_config({"domain": {"name": "bipedal"}, "algo": {"name": "sail"}})
    with pytest.raises(ConfigError, match=r"^algo='supervised' is not one of: bc, sail, sail_reuse, "):
        load_config({"domain": {"name": "racetrack"}, "algo": {"name": "supervised"}})


# ------------------------------------------------------ every key is read
@pytest.fixture(scope="module")
def pendulum_demos(tmp_path_factory):
    from torchrl_sail.data import save_demonstrations
    from torchrl_sail.envs import make_gym_env

    env = make_gym_env("Pendulum-v1", 1, seed=0)
    with torch.no_grad():
        roll = env.rollout(30)
    torch.set_num_threads(1)
    path = str(tmp_path_factory.mktemp("gym") / "pendulum")
    save_demonstrations(roll.reshape(-1).select("observation", "action", "next"), path)
    return path


# the eval run of a pair reuses its train run's options: the shipped policies fit only the paper's track,
# so every racetrack run names just the policies mode=eval rebuilds
RACETRACK_SMALL = TINY + ["demos.episodes=5", "eval.episodes=10", "domain.eval_policies=[supervised,optimal]"]
LOOP_SMALL = ["trainer.eval_interval=1", "trainer.checkpoint_interval=1"]
SAIL_SMALL = ["trainer.iterations=2"] + LOOP_SMALL
WALKER_SMALL = ["domain=walker", "domain.bc_epochs=1", "eval.episodes=1", "domain.eval_num_envs=1",
                "domain.eval_workers=1"]

RACETRACK_EVAL = RACETRACK_SMALL + ["mode=eval"]

PAIRS = {
    ("racetrack", "bc"): [RACETRACK_SMALL + ["algo=bc"],
        RACETRACK_EVAL + ["algo=bc"]],
    ("racetrack", "sail"): [RACETRACK_SMALL + SAIL_SMALL + ["algo=sail", "domain.num_envs=2"],
        RACETRACK_EVAL + ["algo=sail"]],
    ("racetrack", "sail_reuse"): [RACETRACK_SMALL + LOOP_SMALL + ["algo=sail_reuse", "algo.sample_episodes=2"],
        RACETRACK_EVAL + ["algo=sail_reuse"]],
    ("racetrack", "sail_uniform"): [RACETRACK_SMALL + LOOP_SMALL + [
        "algo=sail_uniform", "algo.sample_episodes=3", "algo.iterations=2", "algo.replay_episodes=2"],
        RACETRACK_EVAL + ["algo=sail_uniform"]],
    ("racetrack", "relent_irl"): [RACETRACK_SMALL + ["algo=relent_irl", "algo.sample_episodes=3", "algo.trials=1",
                                                     "algo.iterations=5"],
        RACETRACK_EVAL + ["algo=relent_irl"]],
    ("walker", "bc"): [WALKER_SMALL + ["algo=bc"], WALKER_SMALL + ["algo=bc", "mode=eval"]],
    ("walker", "sail"): [WALKER_SMALL + SAIL_SMALL + [
        "algo=sail", "algo.policy_start_episodes=0", "algo.episodes_per_iteration=null", "domain.num_envs=2",
        "domain.collector=local", "domain.steps_per_batch=10", "domain.train_eval_episodes=1"],
        WALKER_SMALL + ["algo=sail", "mode=eval"]],
    ("racetrack", "gail"): [RACETRACK_SMALL + LOOP_SMALL + [
        "algo=gail", "trainer.iterations=2", "domain.num_envs=2", "domain.steps_per_batch=10", "algo.disc_batch=8",
        "algo.ppo_minibatch=8"],
        RACETRACK_EVAL + ["algo=gail"]],
    ("racetrack", "dagger"): [RACETRACK_SMALL + ["algo=dagger", "algo.rounds=3", "algo.episodes_per_round=2",
                                                 "trainer.eval_interval=1"],
        RACETRACK_EVAL + ["algo=dagger"]],
    ("walker", "sail_reuse"): [WALKER_SMALL + SAIL_SMALL + [
        "algo=sail_reuse", "algo.policy_start_episodes=0", "domain.num_envs=2", "domain.collector=local",
        "domain.steps_per_batch=10", "domain.train_eval_episodes=1", "algo.replay_frames=100"],
        WALKER_SMALL + ["algo=sail_reuse", "mode=eval"]],
    ("gym", "sail_reuse"): [["domain=gym", "algo=sail_reuse", "domain.bc_epochs=1", "eval.episodes=1", "demos.path=DEMOS",
                             "domain.num_envs=2", "domain.steps_per_batch=5", "algo.replay_frames=50"] + SAIL_SMALL],
    ("walker", "gail"): [WALKER_SMALL + LOOP_SMALL + [
        "algo=gail", "trainer.iterations=2", "domain.num_envs=2", "domain.collector=local", "domain.steps_per_batch=10",
        "domain.train_eval_episodes=1", "algo.disc_batch=8", "algo.ppo_minibatch=8", "algo.disc_steps=2"],
        WALKER_SMALL + ["algo=gail", "mode=eval"]],
    ("gym", "gail"): [["domain=gym", "algo=gail", "domain.bc_epochs=1", "eval.episodes=1", "demos.path=DEMOS",
                       "domain.num_envs=2", "domain.steps_per_batch=5", "algo.disc_batch=8", "algo.ppo_minibatch=8",
                       "trainer.iterations=2"] + LOOP_SMALL],
    ("walker", "sqil"): [WALKER_SMALL + LOOP_SMALL + [
        "algo=sqil", "trainer.iterations=2", "domain.num_envs=2", "domain.collector=local", "domain.steps_per_batch=4",
        "domain.train_eval_episodes=1", "algo.batch_size=8", "algo.updates_per_round=2", "algo.buffer_capacity=100"],
        WALKER_SMALL + ["algo=sqil", "mode=eval"]],
    ("gym", "sqil"): [["domain=gym", "algo=sqil", "domain.bc_epochs=1", "eval.episodes=1", "demos.path=DEMOS",
                       "domain.num_envs=2", "domain.steps_per_batch=4", "algo.batch_size=8", "algo.updates_per_round=2",
                       "trainer.iterations=2"] + LOOP_SMALL],
    ("gym", "bc"): [["domain=gym", "algo=bc", "domain.bc_epochs=1", "eval.episodes=1", "demos.path=DEMOS"]],
    ("gym", "sail"): [["domain=gym", "algo=sail", "domain.bc_epochs=1", "eval.episodes=1", "demos.path=DEMOS",
                       "domain.num_envs=2", "domain.steps_per_batch=5"] + SAIL_SMALL],
}


# gym's saved-policy options are read in eval mode: each gym pair also runs there, on the policy
# file its own training run wrote
GYM_EVAL = ["domain.checkpoints.bc=RUN0/bc_policy.pt"]
for _pair, _runs in PAIRS.items():
    if _pair[0] == "gym":
        PAIRS[_pair] = [_runs[0] + GYM_EVAL, _runs[0] + GYM_EVAL + ["mode=eval"]]


def _run_pair(runs, tmp_path, demos_path, extra=()):
    """Run each override list of a pair; the reads of all of its runs; the unread composed keys."""
    first = None
    for i, overrides in enumerate(runs):
        overrides = [o.replace("DEMOS", demos_path).replace("RUN0", str(tmp_path / "run0")) for o in overrides] + QUIET + list(extra)
        cfg = typed(*overrides)
        if first is None:
            first = cfg
        else:  # the same options object: reads add up over the pair's runs (train, then eval)
            assert object.__getattribute__(cfg, "_composed").keys() == object.__getattribute__(first, "_composed").keys()
            object.__setattr__(first, "mode", cfg.mode)
        run_experiment(first, str(tmp_path / f"run{i}"))
    return unread_keys(first)


def _quick_failure_rate(policy, episodes, **kwargs):
    """A stand-in for the walker's traversals (tests/test_walker_experiment.py runs the real ones)."""
    return {"failure_rate": 0.0, "success_rate": 1.0, "episodes": episodes, "falls": 0, "reached_end": episodes,
            "timeouts": 0, "return_mean": 0.0, "length_mean": 1.0, **kwargs}


@pytest.mark.slow
@pytest.mark.parametrize("pair", sorted(PAIRS), ids=lambda p: f"{p[0]}-{p[1]}")
def test_every_composed_option_is_read(pair, tmp_path, pendulum_demos, monkeypatch):
    """Each domain x algorithm: a small run of it (and of mode=eval where the domain has it) reads every key.

    The walker's options are read as in a real run; only its Box2D traversals are replaced.
    """
    if pair[0] == "walker":
        monkeypatch.setattr("torchrl_sail.domains.walker.evaluate_failure_rate", _quick_failure_rate)
    assert _run_pair(PAIRS[pair], tmp_path, pendulum_demos) == []


def test_an_option_no_code_reads_is_reported(tmp_path, pendulum_demos):
    # init_logit_scale sets SAIL's start; the supervised baseline alone never reads it
    unread = _run_pair(PAIRS[("racetrack", "bc")], tmp_path, pendulum_demos, extra=["+domain.init_logit_scale=5"])
    assert unread == ["domain.init_logit_scale"]


def test_every_pair_is_covered():
    from torchrl_sail.config import DOMAIN_OPTIONS

    # the mujoco pairs need the mujoco extra: tests/test_mujoco_domain.py runs each of them (train, then mode=eval)
    assert set(PAIRS) == {(d, a) for d, cls in DOMAIN_OPTIONS.items() for a in cls.algorithms if d != "mujoco"}


def test_walker_policy_lr_override_reaches_the_optimiser(tmp_path, monkeypatch):
    """algo.policy_lr on the walker is the policy optimiser's rate."""
    from torchrl_sail import trainer as trainer_mod

    seen = {}
    real_init = trainer_mod.SAILTrainer.__init__

    def spy(self, source, step, **kw):
        seen["policy_lr"] = step.policy_optimizer.param_groups[0]["lr"]
        seen["td_lr"] = step.td_updater.lr
        seen["td_updater"] = type(step.td_updater).__name__
        seen["minibatch"] = step.td_updater.minibatch
        seen["policy_start"] = kw["policy_start_episodes"]
        real_init(self, source, step, **kw)
        self.iterations = 0  # no training needed to see the settings

    monkeypatch.setattr(trainer_mod.SAILTrainer, "__init__", spy)
    cfg = typed(*WALKER_SMALL, "algo=sail", "algo.policy_lr=1e-5", "trainer.eval_interval=0",
                "trainer.checkpoint_interval=0", "domain.collector=local", "domain.num_envs=1", *QUIET)
    run_experiment(cfg, str(tmp_path), logger=None)
    assert seen == {"policy_lr": pytest.approx(1e-5), "td_lr": pytest.approx(1e-4), "minibatch": 16,
                    "policy_start": 1000, "td_updater": "FlatMLPTD"}
    seen.clear()
    run_experiment(typed(*WALKER_SMALL, "algo=sail", "algo.td_impl=autograd", "trainer.eval_interval=0",
                         "trainer.checkpoint_interval=0", "domain.collector=local", "domain.num_envs=1", *QUIET),
                   str(tmp_path / "autograd"), logger=None)
    assert seen["td_updater"] == "MinibatchTD" and seen["td_lr"] == pytest.approx(1e-4)
    assert os.path.exists(tmp_path / "sail_policy.pt")


def test_device_options_are_checked_before_any_work_and_cuda_runs_when_present(tmp_path):
    """algo.device / algo.collector_device: a bad value or a missing GPU is one line before work starts;
    with a GPU, the tiny racetrack SAIL run trains there and gives the CPU run's result."""
    from torchrl_sail.app import run_app

    tiny = ["domain=racetrack", "domain.track.width=7", "domain.track.height=8", "domain.track.off_x_max=5",
            "domain.track.inner_x=[2,5]", "domain.track.max_steps=60", "trainer.iterations=3",
            "trainer.eval_interval=0", "eval.episodes=20", "trainer.progress=false", "demos.episodes=5",
            "logger.backend=none", "trainer.checkpoint_interval=0"]
    with pytest.raises(ConfigError, match=r"algo.device='tpu' is not a device"):
        load_config(compose_config([*tiny, "algo.device=tpu"]))
    with pytest.raises(ConfigError, match=r"algo.collector_device='gpu' is not a device"):
        load_config(compose_config([*tiny, "algo.collector_device=gpu"]))
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="no CUDA device is available"):
            load_config(compose_config([*tiny, "algo.device=cuda"]))
        pytest.skip("no CUDA device on this machine: the cuda run is not tried")
    cpu = run_app(compose_config([*tiny, "algo.device=cpu"]), str(tmp_path / "cpu"))
    gpu = run_app(compose_config([*tiny, "algo.device=cuda"]), str(tmp_path / "cuda"))
    assert gpu["policies"]["sail"]["return_exact"] == pytest.approx(cpu["policies"]["sail"]["return_exact"], abs=1e-3)
    # GAIL's actor, critic, discriminator and updates on the GPU too (the tabular collector steps on the CPU)
    gail = [*tiny, "algo=gail", "domain.num_envs=2", "domain.steps_per_batch=10", "algo.disc_batch=8",
            "algo.ppo_minibatch=8"]
    g_cpu = run_app(compose_config([*gail, "algo.device=cpu"]), str(tmp_path / "gail_cpu"))
    g_gpu = run_app(compose_config([*gail, "algo.device=cuda"]), str(tmp_path / "gail_cuda"))
    assert g_gpu["policies"]["gail"]["return_exact"] == pytest.approx(g_cpu["policies"]["gail"]["return_exact"],
                                                                       abs=0.05)


def test_cuda_graph_td_step_needs_a_cuda_device():
    """algo.td_cuda_graph on the CPU would be an ignored option: it is an error at load, naming the device;
    with a CUDA device it loads."""
    for algo in ("sail", "sail_reuse"):
        with pytest.raises(ConfigError, match=r"algo.td_cuda_graph=true .* needs algo.device=cuda, got algo.device=cpu"):
            typed(*WALKER_SMALL, f"algo={algo}", "algo.td_cuda_graph=true")
    assert typed("domain=gym", "algo=sail").algo.td_cuda_graph is False
    if torch.cuda.is_available():
        assert typed(*WALKER_SMALL, "algo=sail", "algo.td_cuda_graph=true", "algo.device=cuda").algo.td_cuda_graph


def test_track_options_mirror_the_racetrack_config():
    """domain.track's typed schema repeats RacetrackConfig's fields and defaults: they must not drift apart."""
    import dataclasses

    from torchrl_sail.config import TrackOptions
    from torchrl_sail.envs import RacetrackConfig

    ours = {f.name: getattr(TrackOptions(), f.name) for f in dataclasses.fields(TrackOptions)}
    theirs = {f.name: getattr(RacetrackConfig(), f.name) for f in dataclasses.fields(RacetrackConfig)}
    assert sorted(ours) == sorted(theirs)
    for name, value in theirs.items():
        assert (list(value) if isinstance(value, tuple) else value) == ours[name], name


def test_eval_seed_defaults_to_training_seed_plus_10000_and_can_be_fixed(tmp_path):
    """eval.seed: null replays the training run's own evaluation (seed + 10000); a number fixes it for every
    training seed (the walker's common unseen set is 20000), and the walker records it in its results."""
    from torchrl_sail.domains import make_domain

    assert make_domain(typed("domain=walker", "algo=bc", "seed=3"), str(tmp_path)).eval_seed() == 10003
    assert make_domain(typed("domain=walker", "algo=bc", "seed=3", "eval.seed=20000"), str(tmp_path)).eval_seed() == 20000
    with pytest.raises(ConfigError, match="eval.seed"):
        typed("domain=racetrack", "eval.seed=-1")
    results = run_experiment(typed(*WALKER_SMALL, "algo=bc", "seed=2", "eval.seed=20000", *QUIET), str(tmp_path))
    assert results["policies"]["bc"]["eval_seed"] == 20000


# ------------------------------------------------------------ finite floats
def _float_fields():
    import dataclasses
    import typing

    from torchrl_sail import config

    out = []
    for cls in sorted({c for c in vars(config).values() if isinstance(c, type) and issubclass(c, config.Options)
                       and c is not config.Options}, key=lambda c: c.__name__):
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            if hints[f.name] in (float, typing.Optional[float]):
                out.append((cls, f.name))
    return out


FLOAT_FIELDS = _float_fields()


def test_every_schema_has_float_options_to_check():
    names = {f"{cls.__name__}.{name}" for cls, name in FLOAT_FIELDS}
    assert {"SailOptions.td_lr", "SailOptions.policy_lr", "TrackOptions.finish_reward",
            "OffPolicyWeightsOptions.trace_clip"} <= names


@pytest.mark.parametrize("value", [float("inf"), float("-inf"), float("nan")])
@pytest.mark.parametrize("cls, name", FLOAT_FIELDS, ids=[f"{c.__name__}.{n}" for c, n in FLOAT_FIELDS])
def test_every_float_option_refuses_non_finite_values(cls, name, value):
    from torchrl_sail.config import _check

    opts = cls()
    object.__setattr__(opts, name, value)
    with pytest.raises(ConfigError, match=rf"^x\.{name}={value} must be a finite number$"):
        _check(opts, "x.")


@pytest.mark.parametrize("override, message", [
    ("algo.policy_lr=inf", "algo.policy_lr=inf must be a finite number"),
    ("algo.td_lr=nan", "algo.td_lr=nan must be a finite number"),
    ("algo.policy_lr=nan", "algo.policy_lr=nan must be a finite number"),  # not "must be > 0.0"
    ("algo.td_lr=-inf", "algo.td_lr=-inf must be a finite number"),
    ("domain.track.finish_reward=inf", "domain.track.finish_reward=inf must be a finite number"),
])
def test_non_finite_overrides_are_refused_by_name(override, message):
    with pytest.raises(ConfigError) as info:
        typed("domain=racetrack", "algo=sail", override)
    assert str(info.value) == message


def test_a_large_finite_value_is_a_finite_number():
    """1e30 is finite: the finiteness rule lets it through (what a too-large step size does is the algorithm's)."""
    assert typed("domain=racetrack", "algo=sail", "algo.td_lr=1e30").algo.td_lr == 1e30


def test_a_non_finite_option_stops_the_cli_before_any_work(tmp_path):
    import subprocess
    import sys

    run_dir = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "torchrl_sail", "domain=racetrack", "algo=sail", "algo.policy_lr=inf",
                           f"hydra.run.dir={run_dir}"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == ["error: algo.policy_lr=inf must be a finite number"]
    assert not run_dir.exists() or not (run_dir / "demos").exists()


@pytest.mark.parametrize("algo", ["sail", "sail_reuse", "sail_uniform"])
def test_policy_optimizer_is_the_configured_one_at_policy_lr(algo, tmp_path):
    from torchrl_sail.algorithms import make_algorithm
    from torchrl_sail.domains import make_domain

    def step_of(*overrides):
        cfg = typed("domain=racetrack", f"algo={algo}", "algo.policy_lr=0.5", *overrides)
        opt_algo = make_algorithm(cfg, make_domain(cfg, str(tmp_path)))
        p = torch.nn.Parameter(torch.tensor([1.0, 1.0]))
        opt = opt_algo.policy_optimizer([p])
        p.grad = torch.tensor([4.0, 0.01])
        opt.step()
        return opt, (1.0 - p.detach()).tolist()

    opt, moved = step_of()  # the default: RMSprop, about policy_lr per parameter whatever the gradient's size
    assert isinstance(opt, torch.optim.RMSprop) and opt.param_groups[0]["lr"] == 0.5
    assert moved[0] == pytest.approx(moved[1], rel=1e-3) and moved[0] > 0.5
    opt, moved = step_of("algo.policy_optimizer=sgd")  # SGD: lr times the gradient
    assert type(opt) is torch.optim.SGD
    assert moved == pytest.approx([2.0, 0.005])
    with pytest.raises(ConfigError, match="policy_optimizer"):
        typed("domain=racetrack", f"algo={algo}", "algo.policy_optimizer=adam")
