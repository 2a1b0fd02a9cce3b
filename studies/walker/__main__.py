"""The walker's training seeds at the paper's settings (paper Fig. 3), resumable across machines.

    python -m studies.walker run  [SEEDS]   train each seed in turn (default 0 2 3 4; seed 1 is the shipped run),
                                            resuming from studies/_inprogress/walker/seedS/ if it is there
    python -m studies.walker keep [SEEDS]   a finished seed's final policies, best snapshot and results into
                                            studies/walker/runs/seedS/ and its tests into tests.json; an unfinished
                                            one's checkpoint into studies/_inprogress/walker/seedS/
    python -m studies.walker eval [SEEDS]   1000 noisy traversals of each finished seed's BC and SAIL (seed 1: the
                                            shipped pair) at evaluation seeds S + 10000 and 20000
    python -m studies.walker best [SEEDS]   the same for each finished seed's best snapshot by its training-time
                                            evaluations (python -m studies.best_snapshot)
    python -m studies.walker table          the per-seed table and the mean +- 95% CI over training seeds
                                            (python -m torchrl_sail.reporting.aggregate --walker), from the runs
                                            here and the record

One seed is about 22.8M frames: 3-5 h on a 2-core machine (Box2D bounds it). A finished run is marked by its
results.json; a test that exists (here or in the record) is not run again.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .._runs import (REPO, Record, Runner, StudyError, add_common_options, eval_best, eval_seeds, keep_or_report,
                     keep_run_tests, load_json, main_guard, materialize, restore_run, tested, walker_eval)

STUDY = "walker"
TRAIN = ["domain=walker", "algo=sail", "eval.episodes=50", "domain.train_eval_episodes=50",
         "trainer.eval_interval=500", "trainer.checkpoint_interval=250"]
SHIPPED = REPO / "torchrl_sail" / "assets" / "walker"  # seed 1: the shipped run's BC and SAIL


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m studies.walker", description=__doc__.split("\n")[0],
                                epilog=__doc__.split("\n\n", 1)[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("verb", choices=["run", "keep", "eval", "best", "table"], help="what to do (see below)")
    p.add_argument("seeds", nargs="*", default=["0", "2", "3", "4"],
                   help="training seeds (default: 0 2 3 4; \"0 2\" as one argument works too); ignored by table")
    p.add_argument("--sets", nargs="+", default=["own", "common"], metavar="SET",
                   help="eval/best: evaluation sets, 'own' (seed + 10000) and/or 'common' (20000); "
                        "default: own common")
    add_common_options(p, STUDY, "runs/walker5")
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    runner = Runner(dry_run=args.dry_run, frozen=args.frozen)
    record = Record(args.record)
    if args.verb == "table":
        return table(args.runs, record, runner)
    try:
        args.seeds = [int(x) for s in args.seeds for x in str(s).split()]
    except ValueError:
        raise StudyError(f"seeds must be integers, got {args.seeds}") from None
    for s in args.seeds:
        eval_seeds(s, args.sets)  # a bad set name fails before anything runs
    for s in args.seeds:
        name = f"seed{s}"
        run = args.runs / name
        if args.verb == "run":
            resume = restore_run(run, record, name, STUDY, args.inprogress)
            if (run / "results.json").exists():
                print(f"seed {s}: finished ({run}/results.json)")
                continue
            print(f"seed {s}: {'resuming' if resume else 'starting'} in {run}")
            runner.sail(*TRAIN, f"seed={s}", f"hydra.run.dir={run}", f"resume={str(resume).lower()}")
        elif args.verb == "keep":
            keep_or_report(f"seed {s}", run, record, name, STUDY, args.inprogress)
            keep_run_tests(record, args.runs, name)
        elif args.verb == "eval":
            restore_run(run, record, name, STUDY, args.inprogress)
            src = run
            if s == 1 and not (run / "results.json").exists():
                src = SHIPPED
            elif not (run / "results.json").exists():
                print(f"seed {s}: not finished")
                continue
            for e in eval_seeds(s, args.sets):
                out = args.runs / f"eval_seed{s}_eval{e}"
                if tested(out, record):
                    print(f"seed {s}: evaluated at {e}")
                    continue
                walker_eval(runner, out, s, e, ["bc", "sail"], {"bc": src / "bc_policy.pt", "sail": src / "sail_policy.pt"})
        elif args.verb == "best":
            restore_run(run, record, name, STUDY, args.inprogress)
            if not (run / "results.json").exists():
                print(f"seed {s}: not finished")
                continue
            for e in eval_seeds(s, args.sets):
                out = args.runs / f"best_seed{s}_eval{e}"
                if tested(out, record):
                    print(f"seed {s}: best snapshot evaluated at {e}")
                    continue
                final = args.runs / f"eval_seed{s}_eval{e}"
                eval_best(runner, run, out, s, e, tested(final, record), final.name)
    return 0


def table(runs: Path, record: Record, runner: Runner) -> int:
    """Every test (here, else in the record) into ``runs_table/`` and the aggregator's --walker table."""
    entries = dict(record.tests())
    for d in sorted(Path(runs).glob("*_seed*_eval*")):
        if (d / "results.json").exists():
            entries[d.name] = load_json(d / "results.json")
    if not entries:
        raise StudyError(f"no walker test in {runs} or {record.root}")
    dest = materialize(Path(f"{runs}_table"), entries)
    runner.python("-m", "torchrl_sail.reporting.aggregate", str(dest), "--walker")
    return 0


if __name__ == "__main__":
    sys.exit(main_guard(main))
