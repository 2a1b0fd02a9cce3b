"""Normalised return against environment frames for the MuJoCo runs of a study record, with 95% bands.

Reads a record written for this study (``first_runs.json``: one entry per run, its ``method`` ending in
``, seed N``) and draws, per method, the mean over seeds of the training evaluations (or of the policy
snapshots of the outside implementation) with a Student-t 95% band, at the frames every seed reached
(several records: their runs drawn together)::

    python studies/mujoco/plot_curves.py studies/mujoco/first_runs.json docs/studies/img/mujoco_hopper_v4.png

It is a study script, not part of the package.
"""
from __future__ import annotations

import argparse
import json
import math
import re
import sys

#: Frames per training iteration of each algorithm on the ``mujoco`` preset (num_envs x steps_per_batch
#: for SAIL; PPO rounds of 2048 frames for GAIL; SQIL's rounds of 64 frames).
FRAMES_PER_ITERATION = {"sail_reuse": 512, "sail": 512, "gail": 2048, "sqil": 64}
#: Two-sided 97.5% Student-t quantiles by degrees of freedom.
T975 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262, 10: 2.228}


def curve_of(run: dict) -> list[tuple[int, float]]:
    """``[(frames, normalised return)]`` of one run of the record."""
    if "snapshots" in run:
        final = int(re.search(r"--frames (\d+)", run["command"]).group(1))  # the last snapshot: the run's end
        return [(int(s["frames"] if s["frames"] is not None else final), float(s["normalised_return"]))
                for s in run["snapshots"]]
    evals = (run.get("training_evaluations") or {}).get("iteration_normalised_return") or []
    if not evals:
        return []
    algo = re.search(r"algo=(\w+)", run["command"]).group(1)
    per = FRAMES_PER_ITERATION[algo]
    return [(int(it) * per, float(v)) for it, v in evals]


def grouped(runs: list[dict], per_seed: bool = False) -> dict[str, list[list[tuple[int, float]]]]:
    """Curves by method (``per_seed``: by method and seed, one curve each)."""
    groups: dict[str, list] = {}
    for run in runs:
        curve = curve_of(run)
        if len(curve) < 2:
            continue
        name = run["method"] if per_seed else re.sub(r", seed \d+$", "", run["method"])
        groups.setdefault(name, []).append(curve)
    return groups


def band(curves: list[list[tuple[int, float]]]):
    """Mean and 95% half-width over the curves at the frames every curve has (interpolated)."""
    import numpy as np

    end = min(c[-1][0] for c in curves)
    xs = sorted({x for c in curves for x, _ in c if x <= end})
    ys = np.array([np.interp(xs, [x for x, _ in c], [y for _, y in c]) for c in curves])
    mean = ys.mean(0)
    n = len(curves)
    half = T975.get(n - 1, 1.96) * ys.std(0, ddof=1) / math.sqrt(n) if n > 1 else np.zeros_like(mean)
    return np.array(xs), mean, half, n


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("record", nargs="+", help="one or more records; their runs are drawn together")
    p.add_argument("out")
    p.add_argument("--title", default="Hopper-v4, one demonstration")
    p.add_argument("--only", default=None, help="draw only the methods this regular expression finds")
    p.add_argument("--per-seed", action="store_true", help="one line per seed instead of the mean and its band")
    args = p.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = [run for record in args.record for run in json.load(open(record))["runs"]]
    fig, ax = plt.subplots(figsize=(8, 5.5))
    for name, curves in sorted(grouped(runs, args.per_seed).items()):
        if args.only and not re.search(args.only, name):
            continue
        xs, mean, half, n = band(curves)
        label = name if args.per_seed else f"{name} ({n} seed{'s' if n > 1 else ''})"
        line, = ax.plot(xs / 1e6, mean, label=label)
        if n > 1:
            ax.fill_between(xs / 1e6, mean - half, mean + half, color=line.get_color(), alpha=0.2)
    ax.axhline(1.0, color="k", lw=0.8, ls="--")
    ax.set_ylim(-0.1, 1.25)
    ax.set_xlabel("environment frames (millions)")
    ax.set_ylabel("normalised return")
    ax.set_title(args.title)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=1)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110, bbox_inches="tight")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
