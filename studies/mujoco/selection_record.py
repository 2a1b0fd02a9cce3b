"""Record of runs with ``trainer.select_by``: their final and their kept policies, evaluated on unseen episodes.

A run with ``trainer.select_by=state_distance`` keeps the policy whose training evaluation (``trainer.eval_episodes``
episodes, 5 by default, at the training seed + 10000) came nearest the demonstrated states, and writes it as
``<algo>_selected_policy.pt``. Its ``results.json`` evaluates it on the final evaluation's episodes, which
by default start with those. This script evaluates the final and the kept policy of each run on
other episodes (``--episodes`` at ``--eval-seed`` + k, the mean action, the package's own evaluation) and
writes one JSON record with, per run: the command, both evaluations, which evaluation was kept, and the
training evaluations' normalised return and state distance.

Run (with the ``mujoco`` extra)::

    python studies/mujoco/selection_record.py --out studies/mujoco/selection_runs.json \\
        --run "SAIL with replay, 1 demo, seed 0" RUN_DIR --run ...
    python studies/mujoco/selection_record.py --plot studies/mujoco/selection_runs.json --figure FIG.png

The figure: each run's training evaluations, normalised return above and state distance below,
against frames, the kept evaluation marked.

It is a study script, not part of the package.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
for path in (ROOT, HERE):
    if path not in sys.path:
        sys.path.insert(0, path)

def scalars(run: str, name: str) -> list[list[float]]:
    path = os.path.join(run, "logs", "scalars", "eval", f"{name}.csv")
    if not os.path.exists(path):
        return []
    with open(path) as fh:
        return [[int(float(a)), round(float(b), 4)] for a, b in csv.reader(fh)]


def evaluate(path: str, episodes: int, seed: int) -> dict:
    from torchrl_sail.domains.gym import evaluate_return, load_gym_policy
    from torchrl_sail.domains.mujoco import normalised_return, reference_returns
    from torchrl_sail.envs import make_gym_env

    actor, meta = load_gym_policy(path)
    ref = reference_returns(meta["env_id"])
    env = make_gym_env(meta["env_id"], 1)
    res = evaluate_return(env, actor, episodes, seed)
    env.close()
    e, r = ref["expert_return"], ref["random_return"]
    return {"normalised_return": normalised_return(res["return_mean"], e, r),
            "normalised_return_ci95": [normalised_return(v, e, r) for v in res["return_ci95"]],
            "return_mean": res["return_mean"], "return_ci95": res["return_ci95"], "episodes": episodes,
            "eval_seed": seed, "iteration": meta.get("iteration"), "frames": meta.get("frames")}


def plot(record: str, path: str, title: str) -> None:
    """Normalised return (top) and state distance (bottom) of each run's training evaluations against
    frames, one line per run, the kept evaluation circled."""
    import re

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(record) as fh:
        runs = json.load(fh)["runs"]
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    colours = {}
    for run in runs:
        method = re.sub(r", seed \d+$", "", run["method"])
        colour = colours.setdefault(method, f"C{len(colours)}")
        per = run["frames"] / max(it for it, _ in run["training_evaluations"]["iteration_normalised_return"])
        seed = re.search(r"seed (\d+)$", run["method"]).group(1)
        for ax, key in ((top, "iteration_normalised_return"), (bottom, "iteration_state_distance")):
            pts = run["training_evaluations"][key]
            ax.plot([it * per / 1e3 for it, _ in pts], [v for _, v in pts], color=colour,
                    ls=("-", "--", ":")[int(seed) % 3], lw=1.2, label=f"{method}, seed {seed}" if ax is top else None)
            kept = next((v for it, v in pts if it == run["selection"]["iteration"]), None)
            if kept is not None:
                ax.plot([run["selection"]["frames"] / 1e3], [kept], "o", mfc="none", color=colour, ms=8)
    top.set_ylabel("normalised return (training evaluations)")
    bottom.set_ylabel("state distance (reward-free)")
    bottom.set_xlabel("environment frames (thousands)")
    top.legend(fontsize=7, loc="lower right")
    top.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--plot", default=None, metavar="RECORD", help="draw --figure from this record, no evaluation")
    p.add_argument("--figure", default=None, help="the figure's file (with --plot)")
    p.add_argument("--title", default="Hopper-v5, one demonstration: training evaluations, the kept one circled",
                   help="the figure's title (with --plot)")
    p.add_argument("--run", nargs=2, action="append", metavar=("LABEL", "RUN_DIR"),
                   help="a label ending in ', seed N' and the run directory")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--eval-seed", type=int, default=20_000, help="episode k is seeded eval_seed + k")
    p.add_argument("--commit", default=None, help="the commit the runs came from (kept in the record)")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    if args.plot:
        if not args.figure:
            p.error("--plot needs --figure")
        plot(args.plot, args.figure, args.title)
        return 0
    if not args.run or not args.out:
        p.error("--run and --out are needed to build a record")

    import torch

    torch.set_num_threads(1)
    from diagnose_state_term import run_command
    from torchrl_sail.utils.io import atomic_json_dump

    rows = []
    for label, run in args.run:
        with open(os.path.join(run, "results.json")) as fh:
            res = json.load(fh)
        sel = res.get("selection")
        if sel is None:
            raise SystemExit(f"{run}: no 'selection' in results.json (a run without trainer.select_by)")
        algo = "sail" if res["algo"].startswith("sail") else res["algo"]
        row = {"method": label, "implementation": "torchrl-sail", "command": run_command(run),
               "frames": res["timings"]["frames"], "selection": sel,
               "final_unseen": evaluate(os.path.join(run, f"{algo}_policy.pt"), args.episodes, args.eval_seed),
               "selected_unseen": evaluate(os.path.join(run, f"{algo}_selected_policy.pt"), args.episodes,
                                           args.eval_seed),
               "final": res["policies"][algo], "selected": res["policies"][f"{algo}_selected"],
               "training_evaluations": {"every": f"trainer.eval_interval iterations, "
                                                 f"{res['history'][0]['episodes_evaluated']} episodes",
                                        "iteration_normalised_return": scalars(run, "normalised_return"),
                                        "iteration_state_distance": scalars(run, "state_distance")}}
        if args.commit:
            row["commit"] = args.commit
        rows.append(row)
        print(f"{label}: final {row['final_unseen']['normalised_return']:.3f}, kept (iteration "
              f"{sel['iteration']}, {sel['frames']} frames) {row['selected_unseen']['normalised_return']:.3f}")
    atomic_json_dump({"what": f"runs with trainer.select_by: the final and the kept policy evaluated on "
                              f"{args.episodes} episodes at seed {args.eval_seed} + k (the mean action), unseen "
                              f"by the training evaluations that chose the kept one", "runs": rows}, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
