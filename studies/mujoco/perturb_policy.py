"""How fragile a MuJoCo policy is: its normalised return after random parameter steps of a given L2 size.

A policy optimiser that normalises each coordinate (RMSprop, Adam) moves every parameter by about its
learning rate per step even when the gradient is only minibatch noise, so a converged BC policy takes
a random walk. This script measures what a random move of L2 norm ``r`` over the trained parameters
does to a policy file's return (each draw seeded; the same evaluation as ``mode=eval``: mean action,
episode ``k`` seeded ``eval-seed + k``, normalised with the shipped expert's and random returns)::

    python studies/mujoco/perturb_policy.py --policy runs/x/bc_policy.pt --radii 0 0.02 0.05 0.1 \
        --draws 5 --episodes 5 --out perturb.json

It is a study script, not part of the package.
"""
from __future__ import annotations

import argparse
import os
import sys

import torch

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--policy", required=True, help="a mujoco domain policy file (bc_policy.pt, sail_policy.pt, ...)")
    p.add_argument("--radii", type=float, nargs="+", default=[0.0, 0.02, 0.05, 0.1])
    p.add_argument("--draws", type=int, default=5, help="random directions per radius")
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--eval-seed", type=int, default=10_000)
    p.add_argument("--seed", type=int, default=0, help="seed of the random directions")
    p.add_argument("--out", default=None, help="write the numbers here as JSON")
    args = p.parse_args(argv)
    torch.set_num_threads(1)

    from torchrl_sail.domains.gym import evaluate_return, load_gym_policy
    from torchrl_sail.domains.mujoco import normalised_return, reference_returns
    from torchrl_sail.envs import make_gym_env
    from torchrl_sail.utils.io import atomic_json_dump

    actor, meta = load_gym_policy(args.policy)
    ref = reference_returns(meta["env_id"])
    params = [q for q in actor.parameters() if q.requires_grad]
    start = [q.detach().clone() for q in params]
    env = make_gym_env(meta["env_id"], 1, seed=args.eval_seed)
    gen = torch.Generator().manual_seed(args.seed)
    rows = []
    for r in args.radii:
        scores = []
        for d in range(args.draws if r > 0 else 1):
            noise = [torch.randn(q.shape, generator=gen) for q in params]
            scale = r / float(torch.sqrt(sum((n ** 2).sum() for n in noise)))
            with torch.no_grad():
                for q, q0, n in zip(params, start, noise):
                    q.copy_(q0 + scale * n)
            ret = evaluate_return(env, actor, args.episodes, args.eval_seed)["return_mean"]
            scores.append(normalised_return(ret, ref["expert_return"], ref["random_return"]))
        rows.append({"radius": r, "normalised_returns": scores, "mean": sum(scores) / len(scores),
                     "min": min(scores), "max": max(scores)})
        print(f"radius {r:6.3f}: normalised return mean {rows[-1]['mean']:.3f} (min {rows[-1]['min']:.3f}, "
              f"max {rows[-1]['max']:.3f}) over {len(scores)} draw(s) of {args.episodes} episodes")
    env.close()
    if args.out:
        atomic_json_dump({"policy": os.path.basename(args.policy), "env_id": meta["env_id"],
                          "parameters": sum(q.numel() for q in params), "episodes": args.episodes,
                          "eval_seed": args.eval_seed, "rows": rows}, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
