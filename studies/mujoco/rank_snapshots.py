"""Rank a training run's policy snapshots by their deterministic return.

Evaluates every ``snapshots/expert_<frames>.pt`` of a run (or the last ``--last`` of them) over
``--episodes`` episodes with the mean action, on seeds disjoint from ``record_demos.py``'s
evaluation (which starts at 10000) and demonstration seeds (which start at 0), and prints one
line per snapshot, best last; ``--json`` writes the table.

Example::

    python studies/mujoco/rank_snapshots.py --run runs/mujoco/Hopper-v5 --episodes 10
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import sys

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import load_expert, quiet_mujoco_log  # noqa: E402
from record_demos import run_episodes  # noqa: E402


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--run", required=True, help="a train_expert.py output directory")
    p.add_argument("--episodes", type=int, default=10, help="episodes per snapshot")
    p.add_argument("--seed", type=int, default=50_000, help="seed of the first episode")
    p.add_argument("--last", type=int, default=0, help="only the last N snapshots (0: all)")
    p.add_argument("--json", default=None, help="write the table here")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    quiet_mujoco_log()
    paths = sorted(glob.glob(os.path.join(args.run, "snapshots", "expert_*.pt")))
    if args.last:
        paths = paths[-args.last:]
    if not paths:
        sys.exit(f"no snapshots in {os.path.join(args.run, 'snapshots')}")
    rows = []
    for path in paths:
        expert, payload = load_expert(path)
        returns, lengths, term, _ = run_episodes(payload["env_id"], expert, range(args.seed, args.seed + args.episodes))
        rows.append({"path": path, "frames": int(payload["frames"]), "return_mean": float(returns.mean()),
                     "return_std": float(returns.std()), "terminated": int(term.sum()),
                     "length_mean": float(lengths.mean())})
        print(f"{payload['frames']:>9d} frames  return {returns.mean():8.1f} +- {returns.std():6.1f}  "
              f"terminated {int(term.sum())}/{args.episodes}  {os.path.basename(path)}", flush=True)
    best = max(rows, key=lambda r: r["return_mean"])
    print(f"best: {best['path']} ({best['return_mean']:.1f})")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"episodes": args.episodes, "seed": args.seed, "snapshots": rows, "best": best}, fh, indent=1)


if __name__ == "__main__":
    main()
