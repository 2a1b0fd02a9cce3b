"""Peers on the same data: GAIL, SQIL + BC, tuned BC and DAgger beside SAIL, on the walker, racetrack and pendulum.

    python -m studies.peers walker run   [RUNS]   train each METHOD:SEED in turn (default gail:1 gail:0 gail:2),
                                                  resuming from studies/_inprogress/peers/ if it is there
    python -m studies.peers walker eval  [RUNS]   each finished run's BC and final policy on 1000 noisy traversals
                                                  at S + 10000 and 20000 (--sets, --bc reuse as in studies.walker_reuse)
    python -m studies.peers walker keep  [RUNS]   a finished run's final policies and results into the record and its
                                                  tests into tests.json (an unfinished one's checkpoint into
                                                  studies/_inprogress/peers/; SQIL's, with its replay buffer, is
                                                  about 65 MB and too big for the record)
    python -m studies.peers walker table          every method beside on-policy SAIL and SAIL with replay
                                                  (python -m torchrl_sail.reporting.aggregate --compare), each run's
                                                  final point its 1000-traversal test; --set common: the same over
                                                  the runs tested on the common set 20000, no figure
    python -m studies.peers racetrack [run|table] SAIL, GAIL (both rewards), GAIL from scratch and DAgger x 3 seeds
                                                  on the 100 oracle demonstrations, then the table and figure
    python -m studies.peers pendulum  [run|table] Pendulum-v1 from 2 scripted-expert episodes: SAIL and GAIL x 3
                                                  seeds, about 102k frames each, then the table and figure

Walker METHODs: gail (logit reward, from BC: lr 5e-5, 4 PPO epochs, 20 critic-only rounds, 1400 rounds of 4096
frames, 5.73M frames), gail_scratch (the same from the untrained actor at the walker's GAIL defaults), bc_tuned
(domain.bc_holdout=0.1, domain.bc_patience=300: no environment frames), sqil_bc (SQIL + BC: bc_weight 100,
actor lr 3e-4, 2560 critic-only steps, 16 SAC steps per 256 frames, 4000 rounds, 1.02M frames).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .._runs import (REPO, Record, Runner, StudyError, add_common_options, eval_seeds, keep_or_report,
                     load_json, main_guard, materialize, restore_run, tested, tested_bc, walker_eval, with_test)

STUDY = "peers"
WALKER_COMMON = ["domain=walker", "domain.collector=local", "domain.train_eval_episodes=32", "eval.episodes=64"]
METHODS = {
    "gail": ["algo=gail", "algo.critic_warmup_rounds=20", "algo.policy_lr=5e-5", "algo.ppo_epochs=4",
             "trainer.iterations=1400", "trainer.eval_interval=50"],
    "gail_scratch": ["algo=gail", "algo.start=scratch", "trainer.iterations=1400", "trainer.eval_interval=50"],
    "bc_tuned": ["algo=bc", "domain.bc_holdout=0.1", "domain.bc_patience=300", "eval.episodes=64"],
    "sqil_bc": ["algo=sqil", "algo.bc_weight=100", "algo.actor_lr=3e-4", "algo.critic_warmup_steps=2560",
                "algo.updates_per_round=16", "trainer.iterations=4000", "trainer.eval_interval=250",
                "trainer.checkpoint_interval=250"],
}
ALGO = {"gail": "gail", "gail_scratch": "gail", "bc_tuned": "bc", "sqil_bc": "sqil"}
IMG = "docs/studies/img"


def parse_run(text: str) -> tuple[str, int]:
    method, sep, seed = text.partition(":")
    if method not in METHODS or not sep:
        raise StudyError(f"run {text!r} is not METHOD:SEED with METHOD one of {', '.join(sorted(METHODS))}")
    try:
        return method, int(seed)
    except ValueError:
        raise StudyError(f"run {text!r}: SEED must be an integer") from None


def iterations(method: str) -> int:
    for o in METHODS[method]:
        if o.startswith("trainer.iterations="):
            return int(o.split("=", 1)[1])
    return 0  # bc_tuned: no iterations


def finished(results: dict | None, method: str) -> bool:
    """The run's results show its method's whole budget (a kept run may have stopped at a smaller one)."""
    return results is not None and int(results.get("timings", {}).get("iterations", 0)) >= iterations(method)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m studies.peers", description=__doc__.split("\n")[0],
                                epilog=__doc__.split("\n\n", 1)[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="domain", required=True, metavar="DOMAIN")
    w = sub.add_parser("walker", help="the walker comparison: three seeds per method, the same test traversals",
                       description="The walker comparison, resumable across machines (see python -m studies.peers -h).")
    w.add_argument("verb", choices=["run", "eval", "keep", "table"], help="what to do")
    w.add_argument("specs", nargs="*", metavar="RUN", default=["gail:1", "gail:0", "gail:2"],
                   help="METHOD:SEED, METHOD one of %s (default: gail:1 gail:0 gail:2); ignored by table"
                        % ", ".join(sorted(METHODS)))
    w.add_argument("--sets", nargs="+", default=["own", "common"], metavar="SET",
                   help="eval: evaluation sets, 'own' (seed + 10000) and/or 'common' (20000); default: own common")
    w.add_argument("--bc", choices=["test", "reuse"], default="test",
                   help="eval: 'reuse' tests only the method's policy where another run of the seed tested an "
                        "identical BC file on that set; default: test BC too")
    w.add_argument("--set", dest="table_set", choices=["own", "common"], default="own",
                   help="table: each run's final point from its test at its own set (and the figure) or at the "
                        "common set 20000 (no figure); default: own")
    w.add_argument("--figure", default=f"{IMG}/compare_walker.png", help="table: the figure (default: %(default)s)")
    add_common_options(w, STUDY, "runs/compare_walker")
    for name, runs, figure, what in (("racetrack", "runs/compare_racetrack", "compare_racetrack.png", "racetrack"),
                                     ("pendulum", "runs/compare_pendulum", "compare_pendulum.png", "Pendulum-v1")):
        q = sub.add_parser(name, help=f"the {what} comparison (Hydra multiruns, then the table)",
                           description=f"The {what} comparison: each method's sweep unless its folder exists, "
                                       "then the table and the figure.")
        q.add_argument("verb", nargs="?", choices=["run", "table"], default="run",
                       help="run: the sweeps that are missing, then the table (default); table: only the table")
        q.add_argument("--seeds", default="0,1,2", help="training seeds, comma-separated (default: %(default)s)")
        q.add_argument("--figure", default=f"{IMG}/{figure}", help="the figure (default: %(default)s)")
        add_common_options(q, STUDY, runs)
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    runner = Runner(dry_run=args.dry_run, frozen=args.frozen)
    if args.domain == "racetrack":
        return racetrack(args, runner)
    if args.domain == "pendulum":
        return pendulum(args, runner)
    record = Record(args.record)
    if args.verb == "table":
        return walker_table(args, record, runner)
    specs = [parse_run(x) for s in args.specs for x in s.split()]  # "gail:0 gail:1" as one argument too
    for _, seed in specs:
        eval_seeds(seed, args.sets)
    for method, seed in specs:
        name = f"walker_{method}_seed{seed}"
        run = args.runs / f"{method}_seed{seed}"
        label = f"{method} seed {seed}"
        algo = ALGO[method]
        if args.verb == "run":
            resume = restore_run(run, record, name, STUDY, args.inprogress)
            live = run / "results.json"
            if finished(load_json(live) if live.exists() else None, method):
                print(f"{label}: finished ({live})")
                continue
            print(f"{label}: {'resuming' if resume else 'starting'} in {run}")
            common = ["domain=walker"] if method == "bc_tuned" else WALKER_COMMON
            resume_arg = [] if method == "bc_tuned" else [f"resume={str(resume).lower()}"]
            runner.sail(*common, *METHODS[method], f"seed={seed}", f"hydra.run.dir={run}", *resume_arg)
        elif args.verb == "keep":
            keep_or_report(label, run, record, name, STUDY, args.inprogress)
            for d in sorted(args.runs.glob(f"eval_{method}_seed{seed}_eval*")):
                if (d / "results.json").exists():
                    record.add_test(d.name.replace("eval_", "eval_walker_", 1), load_json(d / "results.json"))
        elif args.verb == "eval":
            restore_run(run, record, name, STUDY, args.inprogress)
            live = run / "results.json"
            if not finished(load_json(live) if live.exists() else None, method):
                print(f"{label}: not finished ({run})")
                continue
            for e in eval_seeds(seed, args.sets):
                out = args.runs / f"eval_{method}_seed{seed}_eval{e}"
                if tested(out, record) or record.test(f"eval_walker_{method}_seed{seed}_eval{e}"):
                    print(f"{label}: evaluated at {e}")
                    continue
                policies, ckpts = ["bc", algo], {"bc": run / "bc_policy.pt", algo: run / f"{algo}_policy.pt"}
                if algo == "bc":
                    policies, ckpts = ["bc"], {"bc": run / "bc_policy.pt"}
                elif args.bc == "reuse":
                    from ..walker_reuse.__main__ import bc_candidates

                    if not args.dry_run and not tested_bc(run / "bc_policy.pt", bc_candidates(seed, e)):
                        raise StudyError(f"--bc reuse: no walker test at {e} has a BC row for a file equal to "
                                         f"{run}/bc_policy.pt; run without --bc reuse")
                    policies, ckpts = [algo], {algo: run / f"{algo}_policy.pt"}
                walker_eval(runner, out, seed, e, policies, ckpts)
    return 0


def _test(record: Record, live_root: Path, live_name: str, kept_name: str) -> tuple[dict | None, str]:
    live = Path(live_root) / live_name / "results.json"
    if live.exists():
        return load_json(live), str(live)
    return record.test(kept_name), f"{record.root.name}/tests.json#{kept_name}"


def walker_table(args, record: Record, runner: Runner) -> int:
    """One results.json per run: its training history, and as its final point its test at the run's own set
    (or, with --set common, at 20000: only runs tested there)."""
    walker, reuse = Record(REPO / "studies" / "walker"), Record(REPO / "studies" / "walker_reuse")
    sources = []  # (table name, record, live runs, run name live, run name kept, test live, test kept)
    for s in range(5):
        e = 20000 if args.table_set == "common" else s + 10000
        sources.append((f"sail_seed{s}", walker, Path("runs/walker5"), f"seed{s}", f"seed{s}",
                        f"eval_seed{s}_eval{e}", f"eval_seed{s}_eval{e}"))
        for tag, label in (("r4_t0.25", "sail_reuse"), ("r4_t0.25_h0.1", "sail_reuse_tuned")):
            sources.append((f"{label}_seed{s}", reuse, Path("runs/reuse_walker"), f"{tag}_seed{s}", f"{tag}_seed{s}",
                            f"eval_{tag}_seed{s}_eval{e}", f"eval_{tag}_seed{s}_eval{e}"))
        for m in ("gail", "gail_scratch", "sqil_bc", "bc_tuned"):
            sources.append((f"{m}_seed{s}", record, args.runs, f"{m}_seed{s}", f"walker_{m}_seed{s}",
                            f"eval_{m}_seed{s}_eval{e}", f"eval_walker_{m}_seed{s}_eval{e}"))
    entries = {}
    for name, rec, live_root, live_run, kept_run, live_test, kept_test in sources:
        test, test_name = _test(rec, live_root, live_test, kept_test)
        if args.table_set == "common" and test is None:
            continue  # not tested on the common set: its own short final evaluation is not that set
        live = live_root / live_run / "results.json"
        results = load_json(live) if live.exists() else rec.run_results(kept_run)
        if results is not None:
            entries[name] = with_test(results, test, test_name if test is not None else None)
    if not entries:
        raise StudyError("no walker comparison run here or in the record")
    dest = materialize(Path(f"{args.runs}_table" + ("_common" if args.table_set == "common" else "")), entries)
    plot = ["--figure", args.figure, "--also-plot", "success_rate", "--ylim", "0", "0.6"] if args.table_set == "own" else []
    runner.python("-m", "torchrl_sail.reporting.aggregate", str(dest), "--compare", "--metric", "failure_rate",
                  "--lower-better", *plot)
    return 0


def racetrack(args, runner: Runner) -> int:
    root, quiet = args.runs, "trainer.progress=false"
    if args.verb == "run":
        for sub, opts in (("gail", ["algo=gail", "algo.reward=logit,survival", f"seed={args.seeds}"]),
                          ("sail", ["algo=sail", f"seed={args.seeds}"]),
                          ("gail_scratch", ["algo=gail", "algo.start=scratch", "seed=0"]),
                          ("dagger", ["algo=dagger", f"seed={args.seeds}"])):  # DAgger: the upper reference
            if not (root / sub).is_dir():
                runner.sail("-m", "domain=racetrack", *opts, quiet, f"hydra.sweep.dir={root / sub}")
    runner.python("-m", "torchrl_sail.reporting.aggregate", str(root), "--compare", "--budget-method", "sail",
                  "--figure", args.figure, "--ylim", "2.5", "4.9")
    return 0


def pendulum(args, runner: Runner) -> int:
    root = args.runs
    demos = (REPO / "runs" / "demos" / "pendulum2").resolve()
    common = ["domain=gym", f"demos.path={demos}", "eval.episodes=50", "trainer.progress=false"]
    if args.verb == "run":
        if not demos.is_dir():
            runner.python("-m", "torchrl_sail.demos", "--env", "Pendulum-v1", "--expert",
                          "torchrl_sail.demos:pendulum_swingup", "--episodes", "2", "--out", str(demos))
        if not (root / "gail").is_dir():
            runner.sail("-m", *common, "algo=gail", f"seed={args.seeds}", f"hydra.sweep.dir={root / 'gail'}")
        # SAIL's gym defaults (policy_lr 1e-5, 200 iterations) barely move the policy here: lr 1e-3 and 512
        # iterations (102k frames, GAIL's budget) is the one other setting tried
        if not (root / "sail").is_dir():
            runner.sail("-m", *common, "algo=sail", f"seed={args.seeds}", "trainer.iterations=512",
                        "trainer.eval_interval=128", "algo.policy_lr=1e-3", f"hydra.sweep.dir={root / 'sail'}")
    runner.python("-m", "torchrl_sail.reporting.aggregate", str(root), "--compare", "--metric", "return_mean",
                  "--figure", args.figure)
    return 0


if __name__ == "__main__":
    sys.exit(main_guard(main))
