"""What steps on the demonstration likelihood alone do to a BC policy's return on a MuJoCo env.

SAIL's policy step is the likelihood term plus the state term. This script takes a policy file (a run's
``bc_policy.pt``), runs optimiser steps on ``-mean log pi(a|s)`` over minibatches of the shipped
demonstrations (the likelihood term of SAIL's step, no state term, no environment), and evaluates the
policy at the given steps (mean action, episode ``k`` seeded ``eval-seed + k``, normalised with the
shipped expert's and random returns), with its L2 distance from the start::

    python studies/mujoco/likelihood_steps.py --policy runs/x/bc_policy.pt --demos hopper_1 \
        --runs rmsprop:1e-5 rmsprop:1e-6 adam:1e-5 sgd:1e-3 --checks 0 10 25 50 100 --out steps.json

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

OPTIMIZERS = {"rmsprop": torch.optim.RMSprop, "adam": torch.optim.Adam, "sgd": torch.optim.SGD}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--policy", required=True)
    p.add_argument("--demos", default="hopper_1", help="a shipped set: <env>_<n> (torchrl_sail/assets/mujoco/<env>/demos_<n>)")
    p.add_argument("--runs", nargs="+", default=["rmsprop:1e-5"], help="optimizer:learning_rate, each from the start")
    p.add_argument("--checks", type=int, nargs="+", default=[0, 10, 25, 50, 100], help="steps to evaluate at")
    p.add_argument("--batch", type=int, default=256, help="demonstrated pairs per step (the preset's demo_batch_size)")
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--eval-seed", type=int, default=10_000)
    p.add_argument("--seed", type=int, default=0, help="seed of the minibatches")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    torch.set_num_threads(1)

    from studies.policy_drift import parameter_vector
    from torchrl_sail.data import load_demonstrations
    from torchrl_sail.domains.gym import evaluate_return, load_gym_policy
    from torchrl_sail.domains.mujoco import ASSETS, normalised_return, reference_returns
    from torchrl_sail.envs import make_gym_env
    from torchrl_sail.utils.io import atomic_json_dump

    env_name, n = args.demos.rsplit("_", 1)
    demos = load_demonstrations(os.path.join(ASSETS, env_name, f"demos_{n}")).reshape(-1)
    results = []
    for spec in args.runs:
        name, lr = spec.split(":")
        actor, meta = load_gym_policy(args.policy)
        ref = reference_returns(meta["env_id"])
        params = [q for q in actor.parameters() if q.requires_grad]
        opt = OPTIMIZERS[name](params, lr=float(lr))
        env = make_gym_env(meta["env_id"], 1, seed=args.eval_seed)
        gen = torch.Generator().manual_seed(args.seed)
        start = parameter_vector(actor)
        curve = []
        for step in range(max(args.checks) + 1):
            if step in args.checks:
                ret = evaluate_return(env, actor, args.episodes, args.eval_seed)["return_mean"]
                curve.append({"step": step, "normalised_return": normalised_return(ret, ref["expert_return"],
                                                                                  ref["random_return"]),
                              "distance": float((parameter_vector(actor) - start).norm())})
                print(f"{name} lr {lr}: step {step:4d}  normalised return {curve[-1]['normalised_return']:.3f}  "
                      f"distance from the start {curve[-1]['distance']:.4f}", flush=True)
            batch = demos[torch.randint(0, demos.batch_size[0], (args.batch,), generator=gen)]
            opt.zero_grad()
            (-actor.get_dist(batch.select("observation").clone()).log_prob(batch["action"]).mean()).backward()
            opt.step()
        env.close()
        results.append({"optimizer": name, "lr": float(lr), "curve": curve})
    if args.out:
        atomic_json_dump({"policy": os.path.basename(args.policy), "demos": args.demos, "batch": args.batch,
                          "episodes": args.episodes, "eval_seed": args.eval_seed, "runs": results}, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
