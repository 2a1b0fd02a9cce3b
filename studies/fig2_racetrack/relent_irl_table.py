"""RelEntIRL on the racetrack from uniform-policy samples: the table in torchrl_sail/baselines/relent_irl.py.

    python -m studies.fig2_racetrack.relent_irl_table --trials 20            # 10, 100, 1000, 5000 sample episodes
    python -m studies.fig2_racetrack.relent_irl_table --samples 100 --trials 4 --json out.json

(The same numbers per point as `sail algo=relent_irl algo.sample_episodes=N`.)
"""
import argparse
import json
import warnings

import torch

from torchrl_sail.baselines.relent_irl import relent_irl_score
from torchrl_sail.domains.racetrack import oracle_demonstrations
from torchrl_sail.envs import make_racetrack, optimal_policy


def main(argv=None) -> list[dict]:
    """RelEntIRL on the racetrack: the table of paper Fig. 2's RelEntIRL points."""
    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("--samples", type=int, nargs="+", default=[10, 100, 1000, 5000])
    parser.add_argument("--trials", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0, help="trial j samples with seed + j")
    parser.add_argument("--demos", type=int, default=100)
    parser.add_argument("--demo-seed", type=int, default=0)
    parser.add_argument("--epsilon", type=float, default=0.1)
    parser.add_argument("--lr", type=float, default=1.0)
    parser.add_argument("--iterations", type=int, default=1000)
    parser.add_argument("--discount", type=float, default=0.9, help="per-step discount of the feature counts")
    parser.add_argument("--no-pad", action="store_true", help="count the terminal state once, pay it once")
    parser.add_argument("--json", default=None, help="also write the results here")
    args = parser.parse_args(argv)
    warnings.filterwarnings("ignore", message="Sparse")
    rt = make_racetrack()
    actions, _ = optimal_policy(rt)
    demos = oracle_demonstrations(rt, actions, args.demos, seed=args.demo_seed)
    rows = []
    print("| samples | trials | raw mean +- std | min / max | finish rate | bounded mean | max(mean, sup) | s/trial |")
    print("|---|---|---|---|---|---|---|---|")
    for n in args.samples:
        r = relent_irl_score(rt, demos, n, trials=args.trials, seed=args.seed, pad_absorbing=not args.no_pad,
                             epsilon=args.epsilon, lr=args.lr, iterations=args.iterations, discount=args.discount)
        rows.append(r)
        fin = sum(r["finish_rates"]) / len(r["finish_rates"])
        print(f"| {n} | {r['trials']} | {r['mean']:.3f} +- {r['std']:.3f} | {r['min']:.2f} / {r['max']:.2f} | "
              f"{fin:.2f} | {r['bounded_mean']:.3f} | {r['bounded_of_mean']:.3f} | {r['seconds_per_trial']:.1f} |",
              flush=True)
    print(f"supervised (exact) {rows[0]['supervised_score']:.4f}; step limit {rows[0]['max_steps']}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"args": vars(args), "rows": rows}, fh, indent=1)
    return rows


if __name__ == "__main__":
    torch.set_num_threads(1)  # tiny tabular ops: one thread is fastest on shared cores
    main()
