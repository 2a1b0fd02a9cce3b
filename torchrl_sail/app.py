"""The Hydra entry point: ``sail`` and ``python -m torchrl_sail``.

Examples::

    sail                                        # short racetrack SAIL run
    sail domain=racetrack algo=sail seed=1      # the paper's setting
    sail domain=racetrack algo=bc
    sail domain=walker algo=sail mode=eval eval.episodes=1000   # shipped walker checkpoints
    sail trainer.iterations=50 hydra.run.dir=runs/short

The app validates the composed configuration (:func:`torchrl_sail.config.load_config`),
builds the domain (:mod:`torchrl_sail.domains`) and the algorithm
(:mod:`torchrl_sail.algorithms`) once, runs it and writes ``results.json`` and the
domain's figure. A user error (a bad option, demonstration file or checkpoint) prints
one line and exits non-zero; ``HYDRA_FULL_ERROR=1`` shows the traceback instead.
"""
from __future__ import annotations

import logging
import math
import os
import sys
import time

import hydra
import torch
from omegaconf import DictConfig, OmegaConf

from .config import AppConfig, ConfigError, check_files, load_config, unread_keys
from .trainer.interrupt import StopRequest
from .utils.io import WriteError, atomic_json_dump

log = logging.getLogger("torchrl_sail")

_ASSETS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "assets")
if not OmegaConf.has_resolver("sail_asset"):
    # ${sail_asset:walker/bc_policy.pt}: a file shipped inside the package, wherever it is installed
    OmegaConf.register_new_resolver("sail_asset", lambda name: os.path.join(_ASSETS, name))

__all__ = ["main", "run_app", "run_experiment", "compose_config", "LOGGER_BACKENDS"]

LOGGER_BACKENDS = ("csv", "tensorboard", "wandb", "none")

#: What each per-policy number of ``results.json`` means, per domain; written there as ``"metrics"``.
METRICS = {
    "racetrack": {
        "return_exact": "expected undiscounted return, computed exactly from the track's model by dynamic "
                        "programming with the step limit max_steps (no sampling error): the headline metric",
        "return_mean": "mean undiscounted return of `episodes` Monte-Carlo episodes (a sampled estimate of "
                       "return_exact)",
        "return_std": "standard deviation of those episodes' returns",
        "episodes": "evaluation episodes (eval.episodes)",
        "finish_rate": "fraction of those episodes that crossed the finish line within the step limit",
        "mean_length": "mean length of those episodes, in steps",
        "optimal_action_mass_all": "sum over all states_all grid states of pi(a*(s) | s), the probability the "
                                   "policy gives the oracle's action (the paper's Fig. 1a soft count; the oracle "
                                   "scores states_all, the uniform policy chance_all)",
        "optimal_action_mass_visited": "the same sum over the states_visited grid states those episodes visited "
                                       "(the uniform policy scores chance_visited)",
        "states_all": "grid states of the track", "states_visited": "grid states the episodes visited",
        "chance_all": "optimal_action_mass_all of the uniform policy",
        "chance_visited": "optimal_action_mass_visited of the uniform policy", "max_steps": "the step limit",
        "return_exact_unbounded": "relent_irl: mean exact return over trials before the per-trial bound by the "
                                  "supervised return",
        "return_std_over_trials": "relent_irl: standard deviation of the bounded exact return over trials",
        "trials": "relent_irl: independent sample sets averaged",
    },
    "walker": {
        "failure_rate": "fraction of the `episodes` noisy traversals in which the walker falls (lower is better): "
                        "the headline metric",
        "success_rate": "fraction of traversals that reached the far end",
        "episodes": "evaluation traversals (eval.episodes)", "falls": "traversals that fell",
        "reached_end": "traversals that reached the far end",
        "timeouts": "traversals that neither fell nor finished within 1600 steps",
        "return_mean": "mean undiscounted return of the traversals", "length_mean": "mean traversal length, steps",
        "seconds": "wall time of the evaluation", "eval_seed": "seed of the first evaluation traversal",
    },
    "gym": {
        "return_mean": "mean undiscounted return of the deterministic policy over `episodes` evaluation episodes: "
                       "the headline metric",
        "return_std": "standard deviation of those returns", "episodes": "evaluation episodes (eval.episodes)",
    },
}

METRICS["mujoco"] = {
    **METRICS["gym"],
    "return_ci95": "95% interval of the mean return (Student's t over the episodes)",
    "normalised_return": "(return_mean - random) / (expert - random), with the expert's and the uniform-random "
                         "returns of results['normalisation'] (0: random, 1: the expert): the headline metric",
    "normalised_return_ci95": "return_ci95 normalised the same way",
    "eval_seed": "seed of the first evaluation episode (episode k: eval_seed + k)",
}


def _run_dir() -> str:
    try:
        from hydra.core.hydra_config import HydraConfig

        return HydraConfig.get().runtime.output_dir
    except Exception:  # noqa: BLE001 - outside Hydra: current directory
        return os.getcwd()


def _make_logger(opts, run_dir: str):
    """TorchRL's CSV logger by default; TensorBoard and W&B (offline) as optional extras."""
    backend, project, exp_name = opts.backend, opts.project, opts.exp_name
    if backend == "none":
        return None
    if backend == "csv":
        from torchrl.record.loggers.csv import CSVLogger

        return CSVLogger(exp_name="logs", log_dir=run_dir)
    if backend == "tensorboard":
        try:
            import tensorboard  # noqa: F401
        except ImportError:
            raise ConfigError("logger.backend=tensorboard needs: pip install 'torchrl-sail[tensorboard]'") from None
        from torchrl.record.loggers.tensorboard import TensorboardLogger

        return TensorboardLogger(exp_name="tensorboard", log_dir=run_dir)
    if backend == "wandb":
        try:
            import wandb  # noqa: F401
        except ImportError:
            raise ConfigError("logger.backend=wandb needs: pip install 'torchrl-sail[wandb]'") from None
        from torchrl.record.loggers.wandb import WandbLogger

        return WandbLogger(exp_name=str(exp_name), save_dir=run_dir, project=str(project), offline=True)
    raise ConfigError(f"logger.backend={backend!r} is not one of: {', '.join(LOGGER_BACKENDS)}")


def compose_config(overrides=(), config_name: str = "config") -> DictConfig:
    """The composed configuration for ``overrides``."""
    from hydra import compose, initialize_config_module

    with initialize_config_module("torchrl_sail.conf", version_base="1.3"):
        return compose(config_name, overrides=list(overrides))


def run_experiment(cfg, run_dir: str, *, logger="config", plot: bool = False, stop=None) -> dict:
    """Build the domain and the algorithm of ``cfg`` once and run them; returns the results dict.

    ``cfg``: a composed ``DictConfig`` or a validated :class:`~torchrl_sail.config.AppConfig`.
    ``logger``: a TorchRL logger, None, or ``"config"`` (the one ``logger.*`` asks for).
    With ``plot`` the domain's figure is drawn into ``run_dir``. Nothing else is written
    there but what the domain writes (demonstrations, policy files, checkpoints). ``stop``: a
    :class:`~torchrl_sail.trainer.interrupt.StopRequest` the training loop reads.
    """
    results, algorithm = _run_experiment(cfg, run_dir, logger=logger, plot=plot, stop=stop)
    _write_final_checkpoints(algorithm)
    return results


def _write_final_checkpoints(algorithm) -> None:
    """The final checkpoints training took, written last; the first failure's
    :class:`~torchrl_sail.utils.io.WriteError` is raised."""
    for hook in algorithm.final_checkpoints:
        hook.write_final()


def _run_experiment(cfg, run_dir: str, *, logger="config", plot: bool = False, stop=None) -> tuple[dict, object]:
    """:func:`run_experiment` without the final checkpoint writes: ``(results, algorithm)``."""
    from .algorithms import make_algorithm
    from .domains import make_domain

    typed = cfg if isinstance(cfg, AppConfig) else load_config(cfg)
    os.makedirs(run_dir, exist_ok=True)
    domain = make_domain(typed, run_dir)
    algorithm = make_algorithm(typed, domain)
    algorithm.stop = stop
    torch.manual_seed(int(typed.seed))
    if typed.mode == "eval":
        results = domain.evaluate_checkpoints()
        results["algo"] = typed.algo.name
    else:
        algorithm.logger = _make_logger(typed.logger, run_dir) if logger == "config" else logger
        results = algorithm.run()
        if plot and domain.figure and results.get("status") != "diverged":
            fig = os.path.join(run_dir, domain.figure)
            domain.plot(results, fig)
            results["figure"] = fig
    domain.finalize(results)
    return results, algorithm


def _warn_unread_overrides(unread: list[str]) -> None:
    """Name the command-line overrides this run never read (e.g. ``+domain.init_logit_scale=5`` with algo=bc)."""
    try:
        from hydra.core.hydra_config import HydraConfig

        given = {o.lstrip("+~").split("=", 1)[0] for o in HydraConfig.get().overrides.task}
    except Exception:  # noqa: BLE001 - outside a Hydra job: nothing to compare with
        return
    ignored = [k for k in unread if k in given]
    if ignored:
        print(f"warning: this run did not use: {', '.join(ignored)}", file=sys.stderr)


def run_app(cfg, run_dir: str, stop=None) -> dict:
    """Run the experiment ``cfg`` (a composed ``DictConfig``) describes; write ``results.json`` into ``run_dir``.

    Raises :class:`~torchrl_sail.config.ConfigError` (and the domains' file errors) before
    any work when an option is wrong; ``SystemExit(1)`` after writing results when the TD
    update diverged. The final checkpoint is written after ``results.json``, the policy files
    and the figure; a failed write raises :class:`~torchrl_sail.utils.io.WriteError` naming its file.

    ``stop``: a :class:`~torchrl_sail.trainer.interrupt.StopRequest` (set by a signal). A stopped run
    writes ``results.json`` marked ``"partial": true`` with what it has (the iteration, the training
    evaluations so far), then its checkpoint, prints one line saying how to resume and raises
    ``SystemExit(128 + signal)`` (130 for SIGINT, 143 for SIGTERM).
    """
    from .trainer.interrupt import TrainingInterrupted

    typed = cfg if isinstance(cfg, AppConfig) else load_config(cfg)
    try:
        results, algorithm = _run_experiment(typed, run_dir, plot=True, stop=stop)
    except TrainingInterrupted as err:
        _stop_interrupted(err, typed, run_dir, stop)
    _warn_unread_overrides(unread_keys(typed))
    _write_results(results, typed, run_dir)
    out = os.path.join(run_dir, "results.json")
    print(summary_table(results))
    print(f"results: {out}")
    if "figure" in results:
        print(f"figure:  {results['figure']}")
    if results.get("status") == "diverged":
        print(f"error: training stopped: {results['error']}; last good checkpoint: {results['checkpoint']}",
              file=sys.stderr)
        raise SystemExit(1)
    # the checkpoint last: results.json, the policy files and the figure are on disk whatever happens to it
    _write_final_checkpoints(algorithm)
    return results


def _write_results(results: dict, typed: AppConfig, run_dir: str) -> None:
    """``results.json`` with the run's config and the meaning of its metrics, atomically."""
    results["config"] = object.__getattribute__(typed, "_composed")
    if results.get("domain") in METRICS:
        results["metrics"] = METRICS[results["domain"]]
    atomic_json_dump(results, os.path.join(run_dir, "results.json"))


def _stop_interrupted(err, typed: AppConfig, run_dir: str, stop) -> None:
    """A run stopped by a signal: the partial ``results.json``, then the checkpoint, one line, exit 128 + signal."""
    import gc

    # the frames the stop went up through hold the collector: free them now, while its workers and queues can
    # still shut down (at interpreter exit a multi-process collector's finaliser waits for ever)
    err.with_traceback(None)
    gc.collect()
    results = dict(err.results or {})
    results.update(status="interrupted", partial=True, signal=err.signal_name, iteration=err.iteration)
    _write_results(results, typed, run_dir)
    for hook in err.checkpoints:
        hook.write_final()
    on_disk = [h.iteration_on_disk for h in err.checkpoints if h.iteration_on_disk is not None]
    partial = os.path.join(run_dir, "results.json")
    resume = f"resume with resume=true hydra.run.dir={run_dir}"
    if err.iteration is None:
        line = (f"interrupted by {err.signal_name} before a resumable state was taken; nothing to resume; "
                f"partial results: {partial}")
    elif on_disk and max(on_disk) == err.iteration:
        line = f"interrupted at iteration {err.iteration}; {resume}"
    elif on_disk or os.path.exists(os.path.join(run_dir, "checkpoint.pt")):
        held = f"iteration {max(on_disk)}" if on_disk else "an earlier iteration"
        line = f"interrupted at iteration {err.iteration}; the checkpoint holds {held}; {resume}"
    else:
        line = (f"interrupted at iteration {err.iteration}; no checkpoint (trainer.checkpoint_interval=0), "
                f"nothing to resume; partial results: {partial}")
    print(line, file=sys.stderr)
    if stop is not None:
        stop.after_stop()  # a chained handler (submitit's requeue) now that the state is on disk
    raise SystemExit(err.exit_code)


# ------------------------------------------------------- the end-of-run table
def _wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The 95% Wilson score interval of a proportion ``k / n``."""
    p = k / n
    centre, half = (p + z * z / (2 * n)) / (1 + z * z / n), z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def _mean_interval(pol: dict) -> str:
    """``mean +- half-width`` of the 95% interval of a Monte-Carlo mean return: the domain's own
    ``return_ci95`` where it has one (gym: Student's t), else the normal interval."""
    if "return_ci95" in pol:
        lo, hi = pol["return_ci95"]
        half = (hi - lo) / 2
    else:
        n = int(pol.get("episodes", 0))
        half = 1.96 * pol.get("return_std", 0.0) / math.sqrt(n) if n > 1 else float("nan")
    return f"{pol['return_mean']:.3f} +- {half:.3f}"


def summary_table(results: dict) -> str:
    """The human-readable end of a run: one row per policy with the domain's headline metric and its
    uncertainty, and one line saying what it means (the numbers are those of ``results.json``)."""
    domain, policies = results.get("domain"), results.get("policies", {})
    rows: list[tuple[str, ...]] = []
    if domain == "racetrack":
        head = ("policy", "exact return", "Monte-Carlo return (95%)", "optimal-action mass all / visited")
        for name, pol in policies.items():
            if "return_mean" in pol:
                mc = f"{_mean_interval(pol)} ({pol['episodes']} episodes)"
                mass = f"{pol['optimal_action_mass_all']:.0f} / {pol['optimal_action_mass_visited']:.0f}"
            else:  # relent_irl: the exact return of each trial's policy, averaged
                mc, mass = f"(mean of {pol.get('trials', '?')} trials, sd {pol.get('return_std_over_trials', 0):.3f})", ""
            rows.append((name, f"{pol['return_exact']:.3f}", mc, mass))
        states = next((p["states_all"] for p in policies.values() if "states_all" in p), "all")
        legend = ("exact return: the expected return computed exactly from the track's model (no sampling error); "
                  f"optimal-action mass: pi(oracle's action | s) summed over the {states} grid states / the visited ones.")
    elif domain == "walker":
        head = ("policy", "failure rate", "95% interval", "falls / traversals", "reached the end")
        for name, pol in policies.items():
            lo, hi = _wilson(int(pol["falls"]), int(pol["episodes"]))
            rows.append((name, f"{pol['failure_rate']:.3f}", f"[{lo:.3f}, {hi:.3f}]",
                         f"{pol['falls']} / {pol['episodes']}", f"{pol['success_rate']:.3f}"))
        legend = ("failure rate: the fraction of noisy traversals in which the walker falls (lower is better; "
                  "95% Wilson interval); a policy that stands still neither falls nor reaches the end.")
    elif domain == "mujoco":
        head = ("policy", "normalised return (95%)", "mean return (95%)", "episodes")
        for name, pol in policies.items():
            if "return_mean" in pol:
                if "normalised_return" in pol:
                    lo, hi = pol.get("normalised_return_ci95", [float("nan")] * 2)
                    norm = f"{pol['normalised_return']:.3f} +- {(hi - lo) / 2:.3f}"
                else:
                    norm = "(no reference)"
                rows.append((name, norm, _mean_interval(pol), str(pol.get("episodes", ""))))
        ref = results.get("normalisation")
        env = f" of {results['env_id']}" if "env_id" in results else ""
        scale = (f"expert {ref['expert_return']:.1f}, random {ref['random_return']:.1f} ({ref['source']})" if ref else
                 "no expert and random returns for this env: set domain.expert_return and domain.random_return")
        legend = (f"normalised return: (return - random) / (expert - random), 0 random, 1 the expert; {scale}. "
                  f"mean return: the undiscounted return of the deterministic policy over the evaluation episodes{env}; "
                  "+- the half-width of the 95% interval (Student's t over the episodes).")
    else:
        head = ("policy", "mean return (95%)", "episodes")
        for name, pol in policies.items():
            if "return_mean" in pol:
                rows.append((name, _mean_interval(pol), str(pol.get("episodes", ""))))
        env = f" of {results['env_id']}" if "env_id" in results else ""
        legend = (f"mean return: the undiscounted return of the deterministic policy over the evaluation episodes{env} "
                  "(higher is better), +- the half-width of its 95% interval (Student's t over the episodes).")
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in [head, *rows]]
    return "\n".join([*lines, legend])


# ---------------------------------------------------------------- the CLI
def _full_error() -> bool:
    return os.environ.get("HYDRA_FULL_ERROR") == "1"


def _fail(message: str, code: int = 2):
    print(f"error: {message}", file=sys.stderr)
    raise SystemExit(code)


def _user_errors() -> tuple:
    from .data import DemonstrationError
    from .domains.racetrack import RacetrackPolicyError
    from .domains.walker import WalkerCheckpointError
    from .trainer import CheckpointError

    return (ConfigError, DemonstrationError, CheckpointError, WalkerCheckpointError, RacetrackPolicyError, ValueError,
            FileNotFoundError)


def _configure_process() -> None:
    """Process-wide settings of a ``sail`` job (only here, never in library code)."""
    torch.set_num_threads(1)  # tiny models: one thread is fastest
    # the walker's multi-process collectors: where the default file-descriptor sharing fails ("unable to resize file")
    torch.multiprocessing.set_sharing_strategy("file_system")


@hydra.main(config_path="conf", config_name="config", version_base="1.3")
def _hydra_main(cfg: DictConfig) -> None:
    _configure_process()
    started = time.time()
    run_dir = _run_dir()
    stop = StopRequest()
    if _requeued(cfg, run_dir):
        cfg.resume = True
        log.info("continuing the interrupted run in %s from its checkpoint (a requeued submitit job)", run_dir)
    try:
        with _stop_signals(stop):
            run_app(cfg, run_dir, stop)
    except WriteError as err:  # one line: the file, the OS error, the products this run wrote that are intact
        if _full_error():
            raise
        intact = _products_written(run_dir, since=started, failed=err.filename)
        _fail(f"{err}; intact: {', '.join(intact) if intact else 'none'}", 1)
    except _user_errors() as err:
        if _full_error():
            raise
        if isinstance(err, ConfigError):
            _fail(_one_line(err), 2)
        _fail(f"{_one_line(err)} ({type(err).__name__}; HYDRA_FULL_ERROR=1 shows the traceback)", 1)


def _requeued(cfg: DictConfig, run_dir: str) -> bool:
    """Whether this is a submitit job started again (requeued after preemption or a time-out) in a run
    directory whose run was interrupted and left a checkpoint: then it resumes instead of starting over."""
    import json

    if not os.environ.get("SUBMITIT_EXECUTOR") or cfg.get("resume") or cfg.get("mode") != "train":
        return False
    try:
        with open(os.path.join(run_dir, "results.json")) as fh:
            status = json.load(fh).get("status")
    except (OSError, ValueError, AttributeError):
        return False
    return status == "interrupted" and os.path.exists(os.path.join(run_dir, "checkpoint.pt"))


def _stop_signals(stop):
    """SIGINT and SIGTERM stop the run at the next safe point (:mod:`torchrl_sail.trainer.interrupt`). In a
    submitit job (a Slurm or local submitit launcher) SIGTERM stays submitit's, and its preemption
    signal first stops the run, then goes on to submitit's handler, which requeues the job."""
    import contextlib
    import signal
    import threading

    from .trainer.interrupt import stop_on_signals

    if threading.current_thread() is not threading.main_thread():
        return contextlib.nullcontext()
    if os.environ.get("SUBMITIT_EXECUTOR"):
        preempt = getattr(signal, "SIG" + os.environ.get("SUBMITIT_PREEMPT_SIGNAL", "USR2"), None)
        return stop_on_signals(stop, (signal.SIGINT,), chain=(preempt,) if preempt else ())
    return stop_on_signals(stop)


def _products_written(run_dir: str, *, since: float, failed: str | None = None) -> list[str]:
    """The run's products in ``run_dir`` (``results.json``, the policy files, the figures) written since
    ``since`` (each atomically: a name here is a whole file), the failed one left out."""
    names = []
    for name in sorted(os.listdir(run_dir)) if os.path.isdir(run_dir) else []:
        path = os.path.join(run_dir, name)
        if (name == "results.json" or name.endswith("_policy.pt") or name.endswith(".png")) and (
                os.path.isfile(path) and os.path.getmtime(path) >= since - 1.0
                and not (failed and os.path.abspath(failed) == os.path.abspath(path))):
            names.append(name)
    return names


def _one_line(err: BaseException) -> str:
    return next((ln.strip() for ln in str(err).splitlines() if ln.strip()), type(err).__name__)


_SKIP_PREFLIGHT = ("-h", "--help", "--hydra-help", "--version", "-c", "--cfg", "-p", "--package", "-i", "--info",
                   "-sc", "--shell-completion", "-cp", "--config-path", "-cn", "--config-name", "-cd",
                   "--config-dir", "--experimental-rerun", "--resolve")


def _group_options(group: str) -> list[str]:
    here = os.path.join(os.path.dirname(os.path.abspath(__file__)), "conf", group)
    return sorted(f[:-5] for f in os.listdir(here) if f.endswith(".yaml"))


def _compose_error(err: BaseException, overrides: list[str]) -> str:
    """One line for a Hydra composition error: the key or group value and what is allowed."""
    import re

    text = str(err)
    m = re.search(r"Could not find '([^/']+)/([^']+)'", text)
    if m:
        return f"{m.group(1)}={m.group(2)} is not one of: {', '.join(_group_options(m.group(1)))}"
    m = re.search(r"Could not (?:override|delete|append to) '([^']+)'", text)
    if m:
        key = m.group(1)
        parent, _, leaf = key.rpartition(".")
        others = [o for o in overrides if not o.lstrip("+~").startswith(key + "=") and o.lstrip("+~") != key]
        try:
            node = compose_config(others)
            for part in parent.split(".") if parent else []:
                node = node[part]
            have = ", ".join(str(k) for k in node.keys())
            return f"unknown key {key!r} ({parent or 'the config'} has: {have})"
        except Exception:  # noqa: BLE001 - the key's parent does not exist either
            return f"unknown key {key!r}"
    return _one_line(err)


def _sweeps(overrides: list[str]) -> list[list[str]]:
    """The single-value override lists a multirun expands to (at most 64; else one value per sweep at a time)."""
    import itertools

    from hydra.core.override_parser.overrides_parser import OverridesParser

    parsed = OverridesParser.create().parse_overrides(overrides)
    choices = []
    for arg, o in zip(overrides, parsed):
        if o.is_sweep_override():
            key = arg.split("=", 1)[0]
            choices.append([f"{key}={v}" for v in o.sweep_string_iterator()])
        else:
            choices.append([arg])
    total = 1
    for c in choices:
        total *= len(c)
    if total <= 64:
        return [list(p) for p in itertools.product(*choices)]
    first = [c[0] for c in choices]
    return [first] + [first[:i] + [v] + first[i + 1:] for i, c in enumerate(choices) for v in c[1:]]


def _hydra_dir(args: list[str], which: str) -> tuple[str, str]:
    """``(key, value)`` of the run (``which="run"``) or sweep directory: the command line's, else the
    default of conf/config.yaml, unresolved (``${...}`` left as written)."""
    from omegaconf import OmegaConf

    key = f"hydra.{which}.dir"
    for a in reversed(args):
        if a.lstrip("+").startswith(key + "="):
            return key, a.split("=", 1)[1]
    here = os.path.join(os.path.dirname(os.path.abspath(__file__)), "conf", "config.yaml")
    return key, str(OmegaConf.to_container(OmegaConf.load(here), resolve=False)["hydra"][which]["dir"])


def _preflight(args: list[str]) -> None:
    """Compose and validate before Hydra runs anything: a bad option is one line, exit 2."""
    from .algorithms import make_algorithm
    from .domains import domain_class

    if any(a.split("=", 1)[0] in _SKIP_PREFLIGHT for a in args if a.startswith("-")):
        return
    multirun = any(a in ("-m", "--multirun") for a in args)
    overrides = [a for a in args if not a.startswith("-") and not a.lstrip("+~").startswith("hydra")]
    try:
        runs = _sweeps(overrides) if multirun else [overrides]
    except Exception:  # noqa: BLE001 - a sweep syntax only Hydra knows: Hydra checks it
        return
    run_dir_key, run_dir = _hydra_dir(args, "sweep" if multirun else "run")
    for ovs in runs:
        try:
            cfg = compose_config(ovs)
        except Exception as err:  # noqa: BLE001 - any composition error, reported as one line
            if _full_error():
                raise
            _fail(_compose_error(err, ovs))
        try:
            typed = load_config(cfg)
            domain = domain_class(typed.domain.name)(typed, os.getcwd())  # the domains' own checks (no work)
            make_algorithm(typed, domain)  # and the algorithms' (no work either)
            check_files(typed, run_dir, run_dir_key=run_dir_key, resume_in_run_dir=not multirun)
        except ConfigError as err:
            if _full_error():
                raise
            _fail(str(err))


def main() -> None:
    """Console script ``sail``."""
    args = sys.argv[1:]
    _preflight(args)
    sys.argv = [sys.argv[0], *args]
    _hydra_main()


if __name__ == "__main__":
    main()
