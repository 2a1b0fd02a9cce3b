"""Paper Fig. 2 over five seeds: every off-policy method at every sample size on the racetrack, resumable.

    python -m studies.fig2_racetrack run [--methods ...] [--seeds ...] [--sizes ...]   one run per point and seed
                                                                                      into runs/fig2/METHOD/nN_sS/
    python -m studies.fig2_racetrack table     the table (runs/fig2/fig2.md) and the figure, y axis clipped to
                                               [-1, 5] (a collapsed seed's band spans tens)

Methods: shrink (sail_uniform, split_half=shrink: the default), paper (sail_uniform, split_half=off: the
paper's setting), average (split_half=average: the two halves without the shrinkage, an ablation), reuse
(sail_reuse), reuse_eps (sail_reuse collecting with algo.behavior_epsilon=0.1), relent (relent_irl: 4 trials
per seed, trial 0 on the seed's sail_uniform episodes). A finished run (its results.json) is skipped; a run in
progress is marked by <run>.running, so several instances may share the work.
"""
from __future__ import annotations

import argparse
import os
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from .._runs import Runner, StudyError, add_common_options, main_guard

STUDY = "fig2_racetrack"
METHODS = {
    "shrink": ["algo=sail_uniform", "algo.split_half=shrink"],
    "paper": ["algo=sail_uniform", "algo.split_half=off"],
    "average": ["algo=sail_uniform", "algo.split_half=average"],
    "reuse": ["algo=sail_reuse"],
    "reuse_eps": ["algo=sail_reuse", "algo.behavior_epsilon=0.1"],
    "relent": ["algo=relent_irl", "algo.trials=4"],
}
FIGURE = "docs/studies/img/fig2_racetrack.png"


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m studies.fig2_racetrack", description=__doc__.split("\n")[0],
                                epilog=__doc__.split("\n\n", 1)[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("verb", choices=["run", "table"], help="run the missing points, or make the table and figure")
    p.add_argument("--methods", nargs="+", default=["shrink", "paper", "relent", "reuse"], choices=sorted(METHODS),
                   help="methods to run (default: shrink paper relent reuse)")
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4], help="seeds (default: 0 1 2 3 4)")
    p.add_argument("--sizes", nargs="+", type=int, default=[10, 30, 100, 300, 1000, 3000],
                   help="unsupervised sample episodes (algo.sample_episodes; default: 10 30 100 300 1000 3000)")
    p.add_argument("--jobs", type=int, default=2, help="runs at a time (default: %(default)s)")
    p.add_argument("--figure", default=FIGURE, help="table: the figure (default: %(default)s)")
    add_common_options(p, STUDY, "runs/fig2")
    return p


def point_overrides(method: str, size: int, seed: int, run: Path) -> list[str]:
    return ["domain=racetrack", *METHODS[method], f"algo.sample_episodes={size}", f"seed={seed}",
            "eval.episodes=200", "trainer.progress=false", f"hydra.run.dir={run}"]


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    if args.jobs < 1:
        raise StudyError("--jobs must be at least 1")
    runner = Runner(dry_run=args.dry_run, frozen=args.frozen)
    if args.verb == "table":
        runner.python("-m", "torchrl_sail.reporting.aggregate", str(args.runs), "--fig2", args.figure,
                      "--ylim", "-1", "5")
        return 0
    points = [(m, n, s) for m in args.methods for n in args.sizes for s in args.seeds]

    def one(point) -> None:
        m, n, s = point
        run = args.runs / m / f"n{n}_s{s}"
        marker = Path(f"{run}.running")
        if (run / "results.json").exists():
            return
        if marker.exists() and _alive(marker):
            return  # another instance is running it
        if not args.dry_run:
            run.mkdir(parents=True, exist_ok=True)
            marker.write_text(str(os.getpid()))
        try:
            runner.sail(*point_overrides(m, n, s, run))
        except Exception as err:  # one failed point does not stop the others
            print(f"failed: {run} ({err})", file=sys.stderr)
        finally:
            marker.unlink(missing_ok=True)

    with ThreadPoolExecutor(max_workers=1 if args.dry_run else args.jobs) as pool:
        list(pool.map(one, points))
    return 0


def _alive(marker: Path) -> bool:
    try:
        os.kill(int(marker.read_text().strip()), 0)
        return True
    except (ValueError, OSError):
        return False


if __name__ == "__main__":
    sys.exit(main_guard(main))
