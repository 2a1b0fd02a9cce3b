"""Paper Fig. 1: on-policy SAIL on the racetrack over three seeds, then the table over seeds.

    python -m studies.fig1_racetrack run [--seeds 0 1 2]   sail domain=racetrack algo=sail seed=S into runs/fig1/seedS/
    python -m studies.fig1_racetrack table                  mean +- 95% CI over the seeds of each policy's exact return
                                                            (python -m torchrl_sail.reporting.aggregate)

Each run writes its own figure (fig1.png: soft counts, returns, the learning curve) beside its results.json.
"""
from __future__ import annotations

import argparse
import sys

from .._runs import Runner, add_common_options, main_guard

STUDY = "fig1_racetrack"


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m studies.fig1_racetrack", description=__doc__.split("\n")[0],
                                epilog=__doc__.split("\n\n", 1)[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("verb", choices=["run", "table"], help="train the seeds that have no results.json, or tabulate")
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2], help="training seeds (default: 0 1 2)")
    add_common_options(p, STUDY, "runs/fig1")
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    runner = Runner(dry_run=args.dry_run, frozen=args.frozen)
    if args.verb == "run":
        for s in args.seeds:
            run = args.runs / f"seed{s}"
            if (run / "results.json").exists():
                print(f"seed {s}: finished ({run}/results.json)")
                continue
            runner.sail("domain=racetrack", "algo=sail", f"seed={s}", "trainer.progress=false", f"hydra.run.dir={run}")
        return 0
    runner.python("-m", "torchrl_sail.reporting.aggregate", str(args.runs), "--metric", "return_exact")
    return 0


if __name__ == "__main__":
    sys.exit(main_guard(main))
