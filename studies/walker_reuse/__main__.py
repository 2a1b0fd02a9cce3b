"""Off-policy SAIL on the noisy walker (``algo=sail_reuse``): the sample-efficiency study, resumable across machines.

    python -m studies.walker_reuse run  [RUNS]   train each RATIO:SEED[:FRAMES[:GAMMA[:RADIUS[:HOLDOUT]]]] in turn,
                                                 resuming from studies/_inprogress/walker_reuse/ if it is there
    python -m studies.walker_reuse keep [RUNS]   a finished run's final policies and results into the record, its
                                                 tests into tests.json; an unfinished run's checkpoint (16 MB with
                                                 its replay buffer) into studies/_inprogress/walker_reuse/
    python -m studies.walker_reuse eval [RUNS]   each finished run's BC and SAIL on 1000 noisy traversals at S + 10000
                                                 (--sets own common adds the common set 20000)
    python -m studies.walker_reuse best [RUNS]   each finished run's best snapshot by its training-time evaluations
                                                 on the same traversals (a final-iterate choice copies its test)
    python -m studies.walker_reuse table         failure and success rate against frames beside on-policy SAIL
                                                 (python -m torchrl_sail.reporting.aggregate --compare) and the figure

A RUN is RATIO:SEED[:FRAMES[:GAMMA[:RADIUS[:HOLDOUT]]]]: the replay ratio (2, 4 or 8), the training seed,
algo.replay_frames (default 100000), algo.gamma (default 1), algo.trust_radius (default none) and a tuned BC
start (domain.bc_holdout=HOLDOUT with domain.bc_patience=300). Its folder is
rRATIO[_fFRAMES][_gGAMMA][_tRADIUS][_hHOLDOUT]_seedS, e.g. 4:2:::0.25 -> r4_t0.25_seed2.
Every run does the same TD work: 14800 iterations of 1536 TD transitions; the ratio sets the new frames per
iteration (ratio 2: 16 walkers x 48 frames, 11.4M in all; 4: 8 x 48, 5.68M; 8: 4 x 48, 2.84M).
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

from .._runs import (REPO, Record, Runner, StudyError, add_common_options, eval_best, eval_seeds, keep_or_report,
                     keep_run_tests, load_json, main_guard, materialize, restore_run, tested, tested_bc, walker_eval)

STUDY = "walker_reuse"
COMMON = ["domain=walker", "algo=sail_reuse", "domain.train_eval_episodes=100", "eval.episodes=100"]
DEFAULT_RUNS = ["4:1", "8:1", "2:1", "4:0", "4:2", "8:0", "8:2", "2:0", "2:2"]
ENVS = {2: 16, 4: 8, 8: 4}
#: iterations between the 100-traversal training evaluations: every 192k frames at ratios 4 and 8, 384k at 2
EVAL_EVERY = {2: 500, 4: 500, 8: 1000}
FIGURE = "docs/studies/img/reuse_walker.png"
REFERENCE = "on-policy SAIL seed 1, 22.8M frames (1000 traversals, this machine)=0.103"


@dataclass
class Spec:
    ratio: int
    seed: int
    frames: str = ""
    gamma: str = ""
    radius: str = ""
    holdout: str = ""

    @classmethod
    def parse(cls, text: str) -> "Spec":
        parts = text.split(":")
        if len(parts) < 2 or len(parts) > 6:
            raise StudyError(f"run {text!r} is not RATIO:SEED[:FRAMES[:GAMMA[:RADIUS[:HOLDOUT]]]]")
        parts += [""] * (6 - len(parts))
        try:
            ratio, seed = int(parts[0]), int(parts[1])
        except ValueError:
            raise StudyError(f"run {text!r}: RATIO and SEED must be integers") from None
        if ratio not in ENVS:
            raise StudyError(f"run {text!r}: ratio {ratio} is not one of 2, 4, 8")
        return cls(ratio, seed, *parts[2:])

    @property
    def tag(self) -> str:
        return (f"r{self.ratio}" + (f"_f{self.frames}" if self.frames else "") + (f"_g{self.gamma}" if self.gamma else "")
                + (f"_t{self.radius}" if self.radius else "") + (f"_h{self.holdout}" if self.holdout else ""))

    @property
    def name(self) -> str:
        return f"{self.tag}_seed{self.seed}"

    def overrides(self) -> list[str]:
        out = [*COMMON, f"seed={self.seed}", f"algo.replay_ratio={self.ratio}", f"domain.num_envs={ENVS[self.ratio]}",
               f"trainer.eval_interval={EVAL_EVERY[self.ratio]}"]
        out += [f"algo.replay_frames={self.frames}"] if self.frames else []
        out += [f"algo.gamma={self.gamma}"] if self.gamma else []
        out += [f"algo.trust_radius={self.radius}"] if self.radius else []
        out += [f"domain.bc_holdout={self.holdout}", "domain.bc_patience=300"] if self.holdout else []
        return out


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m studies.walker_reuse", description=__doc__.split("\n")[0],
                                epilog=__doc__.split("\n\n", 1)[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("verb", choices=["run", "keep", "eval", "best", "table"], help="what to do (see below)")
    p.add_argument("specs", nargs="*", metavar="RUN", default=DEFAULT_RUNS,
                   help="RATIO:SEED[:FRAMES[:GAMMA[:RADIUS[:HOLDOUT]]]] (default: %s); ignored by table"
                        % " ".join(DEFAULT_RUNS))
    p.add_argument("--sets", nargs="+", default=["own"], metavar="SET",
                   help="eval: evaluation sets, 'own' (seed + 10000) and/or 'common' (20000); default: own")
    p.add_argument("--bc", choices=["test", "reuse"], default="test",
                   help="eval: 'reuse' tests only SAIL where another run of the seed tested a BC file equal to this "
                        "run's on the same set (its row stands for this BC); default: test BC too")
    p.add_argument("--onpolicy-runs", type=Path, default=Path("runs/walker5"),
                   help="table: the on-policy seeds' run folders (else their record in studies/walker)")
    p.add_argument("--figure", default=FIGURE, help="table: the figure's path (default: %(default)s)")
    add_common_options(p, STUDY, "runs/reuse_walker")
    return p


def bc_candidates(seed: int, eval_seed: int) -> list[tuple[Path, dict | None]]:
    """Other tests of a BC of training seed ``seed`` at ``eval_seed``: (that run's bc_policy.pt, its test)."""
    out = []
    for study, runs, pairs in (
            ("peers", "runs/compare_walker", [(f"walker_{m}_seed{seed}", f"eval_walker_{m}_seed{seed}_eval{eval_seed}",
                                               f"{m}_seed{seed}", f"eval_{m}_seed{seed}_eval{eval_seed}")
                                              for m in ("gail", "bc_tuned")]),
            ("walker", "runs/walker5", [(f"seed{seed}", f"eval_seed{seed}_eval{eval_seed}",
                                         f"seed{seed}", f"eval_seed{seed}_eval{eval_seed}")]),
            (STUDY, "runs/reuse_walker", [(n[5:].rsplit("_eval", 1)[0], n, n[5:].rsplit("_eval", 1)[0], n)
                                          for n in Record(REPO / "studies" / STUDY).tests()
                                          if n.startswith("eval_") and n.endswith(f"_seed{seed}_eval{eval_seed}")])):
        rec = Record(REPO / "studies" / study)
        for kept_run, kept_test, live_run, live_test in pairs:
            live = REPO / runs / live_run / "bc_policy.pt"
            live_t = REPO / runs / live_test
            out.append((live, tested(live_t, rec) if live.exists() else None))
            out.append((rec.run_dir(kept_run) / "bc_policy.pt", rec.test(kept_test)))
    return out


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    specs = [Spec.parse(x) for s in args.specs for x in s.split()]  # "4:0 4:1" as one argument, as the shell took it
    for s in specs:
        eval_seeds(s.seed, args.sets)
    runner = Runner(dry_run=args.dry_run, frozen=args.frozen)
    record = Record(args.record)
    if args.verb == "table":
        return table(args, record, runner)
    for spec in specs:
        run = args.runs / spec.name
        label = f"{spec.tag} seed {spec.seed}"
        if args.verb == "run":
            resume = restore_run(run, record, spec.name, STUDY, args.inprogress)
            if (run / "results.json").exists():
                print(f"{label}: finished ({run}/results.json)")
                continue
            print(f"{label}: {'resuming' if resume else 'starting'} in {run}")
            runner.sail(*spec.overrides(), f"hydra.run.dir={run}", f"resume={str(resume).lower()}")
        elif args.verb == "keep":
            keep_or_report(label, run, record, spec.name, STUDY, args.inprogress)
            keep_run_tests(record, args.runs, spec.name)
        elif args.verb == "eval":
            restore_run(run, record, spec.name, STUDY, args.inprogress)
            if not (run / "results.json").exists():
                print(f"{label}: not finished ({run})")
                continue
            for e in eval_seeds(spec.seed, args.sets):
                out = args.runs / f"eval_{spec.name}_eval{e}"
                if tested(out, record):
                    print(f"{label}: evaluated at {e}")
                    continue
                if args.bc == "reuse":
                    if not args.dry_run and not tested_bc(run / "bc_policy.pt", bc_candidates(spec.seed, e)):
                        raise StudyError(f"--bc reuse: no walker test at {e} has a BC row for a file equal to "
                                         f"{run}/bc_policy.pt; run without --bc reuse")
                    walker_eval(runner, out, spec.seed, e, ["sail"], {"sail": run / "sail_policy.pt"})
                else:
                    walker_eval(runner, out, spec.seed, e, ["bc", "sail"],
                                {"bc": run / "bc_policy.pt", "sail": run / "sail_policy.pt"})
        elif args.verb == "best":
            restore_run(run, record, spec.name, STUDY, args.inprogress)
            if not (run / "results.json").exists():
                print(f"{label}: not finished ({run})")
                continue
            e = spec.seed + 10000
            out = args.runs / f"best_{spec.name}_eval{e}"
            if tested(out, record):
                print(f"{label}: best snapshot evaluated at {e}")
                continue
            final = args.runs / f"eval_{spec.name}_eval{e}"
            eval_best(runner, run, out, spec.seed, e, tested(final, record), final.name)
    return 0


def table_entries(runs: Path, record: Record, onpolicy_runs: Path, onpolicy_record: Record) -> dict[str, dict]:
    """Each finished run's results (here, else in the record; not the tuned-BC starts, which belong to the
    peer comparison) and every on-policy seed with a kept curve, for the aggregator."""
    entries = {}
    names = {p.name for p in Path(runs).glob("r*_seed*")} | {p.name for p in (record.root / "runs").glob("r*_seed*")}
    for name in sorted(names):
        if "_h" in name:
            continue
        live = Path(runs) / name / "results.json"
        res = load_json(live) if live.exists() else record.run_results(name)
        if res is not None:
            entries[name] = res
    for s in range(5):
        live = Path(onpolicy_runs) / f"seed{s}" / "results.json"
        res = load_json(live) if live.exists() else onpolicy_record.run_results(f"seed{s}")
        if res is not None:
            entries[f"onpolicy_seed{s}"] = res
    return entries


def table(args, record: Record, runner: Runner) -> int:
    entries = table_entries(args.runs, record, args.onpolicy_runs, Record(REPO / "studies" / "walker"))
    if not entries:
        raise StudyError(f"no finished run in {args.runs} or {record.root}")
    dest = materialize(Path(f"{args.runs}_table"), entries)
    runner.python("-m", "torchrl_sail.reporting.aggregate", str(dest), "--compare", "--metric", "failure_rate",
                  "--lower-better", "--figure", args.figure, "--also-plot", "success_rate", "--ylim", "0", "0.5",
                  "--logx", "--reference", REFERENCE)
    return 0


if __name__ == "__main__":
    sys.exit(main_guard(main))
