"""Evaluate a trained expert and record its demonstrations.

The expert file is copied to ``<out>/expert.pt``.

1. Evaluation: ``--episodes`` episodes (seeds ``--eval-seed``, ``--eval-seed + 1``, ...) with
   the deterministic (mean) action; the mean and standard deviation of the return go to
   ``<out>/eval.json``, with those of uniformly random actions on the same seeds (the 0 of a
   normalised return).
2. Demonstrations: episodes from seeds ``--demo-seed``, ``--demo-seed + 1``, ... with the mean
   action; only episodes that run the full time limit (1000 steps; the expert did not fall)
   are kept, and the first 1, 4 and 25 (``--sizes``) are written as nested sets
   ``<out>/demos_<n>``: TensorDict memmap directories with ``observation``, ``action``,
   ``episode`` and ``next`` (``observation``, ``reward``, ``done``, ``terminated``,
   ``truncated``), the format ``sail domain=gym demos.path=...`` loads. Each set is loaded
   back through the package's loader with the checks the gym domain applies.
3. Optionally (``--minari-id``) the largest set is also written as a local Minari dataset
   (needs ``pip install 'torchrl-sail[minari]'``), loadable as ``demos.path=minari:<id>``.

Example::

    python studies/mujoco/record_demos.py --env Hopper-v5 \\
        --expert runs/mujoco/Hopper-v5/expert.pt --out torchrl_sail/assets/mujoco/hopper
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import load_expert, quiet_mujoco_log  # noqa: E402


def run_episodes(env_id: str, expert, seeds, max_steps: int | None = None, record: bool = False):
    """Run one episode per seed, all in lockstep (one batched forward pass per step).

    Returns the returns, the lengths, whether each episode ended by termination, and (with
    ``record``) per episode the arrays observation, action, next observation, reward,
    terminated, truncated.
    """
    import gymnasium as gym

    envs = [gym.make(env_id) for _ in seeds]
    obs = np.stack([e.reset(seed=int(s))[0] for e, s in zip(envs, seeds)])
    n = len(envs)
    alive = np.ones(n, dtype=bool)
    returns, lengths, terminated = np.zeros(n), np.zeros(n, dtype=int), np.zeros(n, dtype=bool)
    traces = [dict(observation=[], action=[], next_observation=[], reward=[], terminated=[], truncated=[])
              for _ in range(n)] if record else None
    while alive.any():
        idx = np.flatnonzero(alive)
        actions = expert(torch.as_tensor(obs[idx], dtype=torch.float32)).numpy()
        for j, i in enumerate(idx):
            o2, r, term, trunc, _ = envs[i].step(actions[j])
            returns[i] += r
            lengths[i] += 1
            if record:
                tr = traces[i]
                tr["observation"].append(obs[i].copy())
                tr["action"].append(actions[j].copy())
                tr["next_observation"].append(o2.copy())
                tr["reward"].append(r)
                tr["terminated"].append(term)
                tr["truncated"].append(trunc)
            obs[i] = o2
            if term or trunc or (max_steps is not None and lengths[i] >= max_steps):
                alive[i] = False
                terminated[i] = term
    for e in envs:
        e.close()
    return returns, lengths, terminated, traces


def to_tensordict(episodes: list) -> "TensorDict":
    from tensordict import TensorDict

    parts = []
    for k, tr in enumerate(episodes):
        T = len(tr["action"])
        term = torch.as_tensor(np.array(tr["terminated"])).bool().reshape(T, 1)
        trunc = torch.as_tensor(np.array(tr["truncated"])).bool().reshape(T, 1)
        parts.append(TensorDict({
            "observation": torch.as_tensor(np.array(tr["observation"]), dtype=torch.float32),
            "action": torch.as_tensor(np.array(tr["action"]), dtype=torch.float32),
            "episode": torch.full((T,), k, dtype=torch.int64),
            "next": {"observation": torch.as_tensor(np.array(tr["next_observation"]), dtype=torch.float32),
                     "reward": torch.as_tensor(np.array(tr["reward"]), dtype=torch.float32).reshape(T, 1),
                     "terminated": term, "truncated": trunc, "done": term | trunc},
        }, [T]))
    return torch.cat(parts)


def write_minari(dataset_id: str, env_id: str, episodes: list, expert_path: str) -> None:
    import minari
    from minari.data_collector import EpisodeBuffer

    buffers = []
    for k, tr in enumerate(episodes):
        obs = np.concatenate([np.array(tr["observation"]), np.array(tr["next_observation"][-1:])])
        buffers.append(EpisodeBuffer(id=k, observations=obs, actions=np.array(tr["action"]),
                                     rewards=np.array(tr["reward"]), terminations=np.array(tr["terminated"]),
                                     truncations=np.array(tr["truncated"]), infos={}))
    minari.create_dataset_from_buffers(dataset_id=dataset_id, buffer=buffers, env=env_id,
                                       algorithm_name="TorchRL PPO (studies/mujoco/train_expert.py)",
                                       description=f"deterministic expert {os.path.basename(expert_path)}")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--env", default="Hopper-v5", help="gymnasium environment id (the expert's)")
    p.add_argument("--expert", default=None, help="expert file (default: runs/mujoco/<env>/expert.pt)")
    p.add_argument("--out", required=True, help="directory for eval.json and demos_<n>/")
    p.add_argument("--episodes", type=int, default=100, help="evaluation episodes")
    p.add_argument("--eval-seed", type=int, default=10_000, help="seed of the first evaluation episode")
    p.add_argument("--demo-seed", type=int, default=0, help="seed of the first demonstration episode")
    p.add_argument("--sizes", type=int, nargs="+", default=[1, 4, 25], help="trajectories per demonstration set")
    p.add_argument("--max-tries", type=int, default=100, help="episodes to try for the full-length demonstrations")
    p.add_argument("--no-eval", action="store_true", help="skip the evaluation")
    p.add_argument("--minari-id", default=None, help="also write the largest set as this local Minari dataset")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    quiet_mujoco_log()
    expert_path = args.expert or os.path.join("runs", "mujoco", args.env, "expert.pt")
    expert, payload = load_expert(expert_path)
    if payload["env_id"] != args.env:
        sys.exit(f"{expert_path} is an expert for {payload['env_id']}, not {args.env}")
    os.makedirs(args.out, exist_ok=True)
    shipped = os.path.join(args.out, "expert.pt")
    if not os.path.exists(shipped) or not os.path.samefile(expert_path, shipped):
        shutil.copyfile(expert_path, shipped)  # the evaluated policy next to its results

    import gymnasium as gym

    limit = gym.spec(args.env).max_episode_steps
    if not args.no_eval:
        t0 = time.time()
        returns, lengths, term, _ = run_episodes(args.env, expert, range(args.eval_seed, args.eval_seed + args.episodes))
        result = {"env_id": args.env, "expert_frames": int(payload["frames"]), "episodes": args.episodes,
                  "eval_seed": args.eval_seed, "action": "deterministic (mean)",
                  "return_mean": float(returns.mean()), "return_std": float(returns.std()),
                  "return_min": float(returns.min()), "return_max": float(returns.max()),
                  "length_mean": float(lengths.mean()), "terminated": int(term.sum()),
                  "returns": [round(float(r), 2) for r in returns]}
        low, high = payload["action_low"], payload["action_high"]
        gen = torch.Generator().manual_seed(args.eval_seed)

        def uniform(obs):  # the random policy of the normalised return (return - random) / (expert - random)
            return low + (high - low) * torch.rand(obs.shape[0], low.shape[-1], generator=gen)

        rand, rand_len, _, _ = run_episodes(args.env, uniform, range(args.eval_seed, args.eval_seed + args.episodes))
        result.update(random_return_mean=float(rand.mean()), random_return_std=float(rand.std()),
                      random_length_mean=float(rand_len.mean()))
        with open(os.path.join(args.out, "eval.json"), "w") as fh:
            json.dump(result, fh, indent=1)
        print(f"{args.env} expert ({payload['frames']} frames): return {returns.mean():.1f} +- {returns.std():.1f} "
              f"over {args.episodes} episodes (min {returns.min():.1f}, {int(term.sum())} terminated, "
              f"mean length {lengths.mean():.0f}); uniform random actions: {rand.mean():.1f} +- {rand.std():.1f} "
              f"[{time.time() - t0:.0f} s]", flush=True)

    need = max(args.sizes)
    returns, lengths, term, traces = run_episodes(args.env, expert, range(args.demo_seed, args.demo_seed + args.max_tries),
                                                  record=True)
    full = [k for k in range(args.max_tries) if lengths[k] == limit and not term[k]]
    print(f"demonstrations: {len(full)} of {args.max_tries} episodes ran the full {limit} steps", flush=True)
    if len(full) < need:
        sys.exit(f"only {len(full)} full-length episodes in {args.max_tries} tries; {need} needed (raise --max-tries)")
    kept = full[:need]
    from torchrl_sail.data import load_demonstrations, save_demonstrations
    from torchrl_sail.envs import make_gym_env

    spec_env = make_gym_env(args.env, 1)
    summary = {}
    for n in sorted(args.sizes):
        demos = to_tensordict([traces[k] for k in kept[:n]])
        path = os.path.join(args.out, f"demos_{n}")
        save_demonstrations(demos, path)
        back = load_demonstrations(path, action_spec=spec_env.action_spec,
                                   observation_shapes={"observation": spec_env.observation_spec["observation"].shape[-1:]})
        assert back.batch_size.numel() == n * limit
        rets = [float(returns[k]) for k in kept[:n]]
        summary[f"demos_{n}"] = {"trajectories": n, "steps": int(back.batch_size.numel()),
                                 "seeds": [args.demo_seed + k for k in kept[:n]],
                                 "return_mean": float(np.mean(rets)), "returns": [round(r, 2) for r in rets]}
        print(f"{path}: {n} trajectories, {back.batch_size.numel()} steps, return {np.mean(rets):.1f}", flush=True)
    with open(os.path.join(args.out, "demos.json"), "w") as fh:
        json.dump({"env_id": args.env, "expert_frames": int(payload["frames"]), "action": "deterministic (mean)",
                   "full_length_episodes": len(full), "tries": args.max_tries, "sets": summary}, fh, indent=1)
    if args.minari_id:
        write_minari(args.minari_id, args.env, [traces[k] for k in kept], expert_path)
        back = load_demonstrations("minari:" + args.minari_id, action_spec=spec_env.action_spec)
        print(f"minari:{args.minari_id}: {back.batch_size.numel()} steps", flush=True)


if __name__ == "__main__":
    main()
