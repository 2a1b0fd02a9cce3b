"""Make demonstrations for `domain=gym` from a scripted expert.

    python scripts/make_gym_demos.py --env Pendulum-v1 --episodes 10 --out demos/pendulum
    python scripts/make_gym_demos.py --env LunarLander-v3 --episodes 10 --out demos/lunar

Pendulum-v1: energy-shaping swing-up with a PD controller near the top.
LunarLander-v3: gymnasium's own heuristic lander. Episodes run through the
package's TorchRL env (`make_gym_env`), and are saved with
`save_demonstrations` (a TensorDict memmap directory: observation, action,
next, episode), ready for `demos.path=`.
"""
import argparse
import math

import numpy as np
import torch
from tensordict import TensorDict

from torchrl_sail.data import save_demonstrations
from torchrl_sail.envs import make_gym_env


def pendulum_expert(obs: np.ndarray) -> np.ndarray:
    cos, sin, omega = obs[..., 0], obs[..., 1], obs[..., 2]
    theta = np.arctan2(sin, cos)
    # theta'' = 15 sin(theta) + 3 u, so E = omega^2 / 2 + 15 (cos(theta) - 1) is 0 upright and dE/dt = 3 u omega
    energy = 0.5 * omega**2 + 15.0 * (cos - 1.0)
    swing = np.clip(-1.0 * energy * omega, -2, 2)
    swing = np.where(np.abs(omega) < 0.05, 2.0, swing)  # kick off from rest
    pd = np.clip(-12.0 * theta - 3.0 * omega, -2, 2)
    return np.where(cos > 0.85, pd, swing)[..., None].astype(np.float32)


def lunar_expert(obs: np.ndarray) -> np.ndarray:
    from types import SimpleNamespace

    from gymnasium.envs.box2d.lunar_lander import heuristic

    discrete = SimpleNamespace(unwrapped=SimpleNamespace(continuous=False))
    return np.array([heuristic(discrete, o) for o in obs], dtype=np.int64)


EXPERTS = {"Pendulum-v1": pendulum_expert, "LunarLander-v3": lunar_expert}


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--env", required=True, choices=sorted(EXPERTS))
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    torch.set_num_threads(1)
    expert = EXPERTS[args.env]
    env = make_gym_env(args.env, 1)

    def policy(td):
        td.set("action", torch.as_tensor(expert(td.get("observation").numpy())))
        return td

    episodes, returns = [], []
    for k in range(args.episodes):  # one env, one episode at a time: each run stops at its first done
        env.set_seed(args.seed + k)
        roll = env.rollout(100_000, policy)[0]
        roll.set("episode", torch.full(roll.batch_size, k))
        episodes.append(roll.select("observation", "action", "episode", "next"))
        returns.append(float(roll.get(("next", "reward")).sum()))
    demos = torch.cat(episodes).clone()
    returns = torch.tensor(returns)
    save_demonstrations(demos, args.out)
    print(f"{args.episodes} episodes, {demos.batch_size.numel()} steps, mean return {returns.mean():.1f} "
          f"(min {returns.min():.1f}) -> {args.out}")


if __name__ == "__main__":
    main()
