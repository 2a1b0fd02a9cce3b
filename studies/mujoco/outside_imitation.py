"""An outside baseline: HumanCompatibleAI's ``imitation`` 1.0.1 (BC and GAIL) on our MuJoCo demonstrations.

``imitation`` pins gymnasium 0.29 and Stable-Baselines3 2.2, so it lives in its own virtualenv and is not a
dependency of the package; this script is the bridge, in three steps, each run by the interpreter named:

1. ``export`` (the package's venv): our demonstrations (a TensorDict memmap directory) to a plain ``.npz``
   of per-episode arrays, which the other venv reads without tensordict::

       python studies/mujoco/outside_imitation.py export \\
           --demos torchrl_sail/assets/mujoco/hopper/demos_1 --out runs/imitation/hopper_1.npz

2. ``train`` (the ``imitation`` venv): BC or GAIL with imitation's own tuned settings for Hopper (its
   ``scripts/config/tuned_hps/{bc,gail}_seals_hopper_best_hp_eval.json``, written out in
   :data:`GAIL_HOPPER` and :data:`BC_HOPPER`) on ``Hopper-v4``, the version both gymnasium 0.29 and 1.x
   have. The policy (its running observation normaliser, the MLP, the log standard deviation) is written as
   ``.npz`` at the end and, for GAIL, every ``--snapshot-every`` frames::

       python3 -m venv venvs/imitation && venvs/imitation/bin/pip install torch==2.13.0 \\
           "imitation==1.0.1" "gymnasium[mujoco]~=0.29"
       venvs/imitation/bin/python studies/mujoco/outside_imitation.py train --algo gail \\
           --demos runs/imitation/hopper_1.npz --frames 1000000 --seed 0 --out runs/imitation/gail_h1_s0

3. ``to-policy`` (the package's venv): each ``.npz`` policy to a policy file of the ``gym`` / ``mujoco``
   domain, so that our evaluation code measures every method the same way::

       python studies/mujoco/outside_imitation.py to-policy --npz runs/imitation/gail_h1_s0/policy.npz \\
           --out runs/imitation/gail_h1_s0/gail_policy.pt
       sail domain=mujoco domain.env_id=Hopper-v4 mode=eval domain.checkpoints.gail=runs/imitation/gail_h1_s0/gail_policy.pt \\
           domain.expert_return=EXPERT domain.random_return=RANDOM eval.episodes=50

The conversion is exact: imitation's policy is ``RunningNorm`` (``(x - mean) / sqrt(var + eps)``), an MLP and
a linear action head, which is the package's ``GaussianMLP`` with ``Standardize(loc=mean,
scale=sqrt(var + eps))``; ``to-policy`` checks that both give the same mean action on the exported sample.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

#: imitation 1.0.1, scripts/config/tuned_hps/gail_seals_hopper_best_hp_eval.json (tuned on seals/Hopper-v1,
#: 10M frames there): PPO with a running observation normaliser, ReLU 64-64 policy and value nets, rounds of
#: 4096 frames; the reward net's input and output normalised.
GAIL_HOPPER = dict(
    demo_batch_size=128, gen_replay_buffer_capacity=4096, n_disc_updates_per_round=8,
    rollout_frames=4096,
    ppo=dict(batch_size=512, clip_range=0.1, ent_coef=0.001255299425412744, gae_lambda=0.98, gamma=0.995,
             learning_rate=4.3984856156897565e-5, max_grad_norm=0.9, n_epochs=20, vf_coef=0.20315938606555833),
    net_arch=[64, 64], activation="relu",
)
#: imitation 1.0.1, scripts/config/tuned_hps/bc_seals_hopper_best_hp_eval.json: FeedForward32Policy (tanh
#: 32-32) with a running observation normaliser, Adam, 20 epochs of batches of 64.
BC_HOPPER = dict(batch_size=64, l2_weight=1.3610189916104634e-6, lr=0.0007172435323620212, n_epochs=20,
                 net_arch=[32, 32], activation="tanh")


# ------------------------------------------------------------------ export (the package's venv)
def export(demos: str, out: str) -> None:
    from torchrl_sail.data import load_demonstrations

    td = load_demonstrations(demos)
    episode = td["episode"].numpy()
    arrays = {}
    for k, e in enumerate(np.unique(episode)):
        rows = episode == e
        obs = td["observation"][rows].numpy()
        nxt = td["next", "observation"][rows].numpy()
        arrays[f"obs_{k}"] = np.concatenate([obs, nxt[-1:]], 0).astype(np.float64)  # T + 1 observations
        arrays[f"acts_{k}"] = td["action"][rows].numpy().astype(np.float32)
        arrays[f"terminal_{k}"] = np.array(bool(td["next", "terminated"][rows][-1]))
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    np.savez(out, episodes=np.array(len(np.unique(episode))), **arrays)
    print(f"{out}: {len(np.unique(episode))} episodes, {int(sum(a.shape[0] for k, a in arrays.items() if k.startswith('acts')))} transitions")


# ------------------------------------------------------------------ train (the imitation venv)
def _trajectories(path: str):
    from imitation.data.types import Trajectory

    data = np.load(path)
    return [Trajectory(obs=data[f"obs_{k}"], acts=data[f"acts_{k}"], infos=None, terminal=bool(data[f"terminal_{k}"]))
            for k in range(int(data["episodes"]))]


def _export_policy(policy, path: str, meta: dict) -> None:
    """imitation's / SB3's ``ActorCriticPolicy`` (running normaliser, MLP, action head, log std) to ``.npz``."""
    import torch

    norm = policy.features_extractor.normalize
    linears = [m for m in policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)] + [policy.action_net]
    acts = {type(m).__name__ for m in policy.mlp_extractor.policy_net if not isinstance(m, torch.nn.Linear)}
    arrays = {"mean": norm.running_mean.detach().numpy(), "var": norm.running_var.detach().numpy(),
              "eps": np.array(float(norm.eps)), "log_std": policy.log_std.detach().numpy(),
              "layers": np.array(len(linears)), "activation": np.array(acts.pop().lower() if acts else "none")}
    for i, lin in enumerate(linears):
        arrays[f"w{i}"], arrays[f"b{i}"] = lin.weight.detach().numpy(), lin.bias.detach().numpy()
    x = np.random.default_rng(0).normal(size=(16, arrays["mean"].shape[0])) * np.sqrt(arrays["var"]) + arrays["mean"]
    with torch.no_grad():
        mean_action = policy.get_distribution(torch.as_tensor(x, dtype=torch.float32)).distribution.mean
    arrays["check_x"], arrays["check_mean_action"] = x.astype(np.float32), mean_action.numpy()
    tmp = path + ".tmp.npz"
    np.savez(tmp, meta=np.array(json.dumps(meta)), **arrays)
    os.replace(tmp, path)


def _venv(env_id: str, n_envs: int, seed: int):
    from imitation.data.wrappers import RolloutInfoWrapper
    from imitation.util.util import make_vec_env

    return make_vec_env(env_id, rng=np.random.default_rng(seed), n_envs=n_envs,
                        post_wrappers=[lambda env, _: RolloutInfoWrapper(env)])


def train_bc(args) -> None:
    import torch
    from imitation.algorithms import bc
    from imitation.data import rollout
    from imitation.policies.base import FeedForward32Policy, NormalizeFeaturesExtractor
    from imitation.util.networks import RunningNorm

    h = BC_HOPPER
    venv = _venv(args.env, 1, args.seed)
    transitions = rollout.flatten_trajectories(_trajectories(args.demos))
    policy = FeedForward32Policy(observation_space=venv.observation_space, action_space=venv.action_space,
                                 lr_schedule=lambda _: h["lr"], features_extractor_class=NormalizeFeaturesExtractor,
                                 features_extractor_kwargs=dict(normalize_class=RunningNorm))
    trainer = bc.BC(observation_space=venv.observation_space, action_space=venv.action_space, demonstrations=transitions,
                    rng=np.random.default_rng(args.seed), policy=policy, batch_size=h["batch_size"],
                    l2_weight=h["l2_weight"], optimizer_cls=torch.optim.Adam, optimizer_kwargs=dict(lr=h["lr"]))
    t0 = time.perf_counter()
    trainer.train(n_epochs=h["n_epochs"], progress_bar=False)
    meta = dict(algo="bc", library="imitation 1.0.1", env_id=args.env, seed=args.seed, demos=args.demos,
                settings=h, seconds=time.perf_counter() - t0)
    _export_policy(trainer.policy, os.path.join(args.out, "policy.npz"), meta)


def train_gail(args) -> None:
    import torch
    from imitation.algorithms.adversarial.gail import GAIL
    from imitation.policies.base import NormalizeFeaturesExtractor
    from imitation.rewards.reward_nets import BasicRewardNet, NormalizedRewardNet
    from imitation.util.networks import RunningNorm
    from stable_baselines3 import PPO
    from stable_baselines3.ppo import MlpPolicy

    h = GAIL_HOPPER
    venv = _venv(args.env, args.n_envs, args.seed)
    learner = PPO(env=venv, policy=MlpPolicy, n_steps=h["rollout_frames"] // args.n_envs, seed=args.seed, verbose=0,
                  policy_kwargs=dict(activation_fn=torch.nn.ReLU, net_arch=dict(pi=h["net_arch"], vf=h["net_arch"]),
                                     features_extractor_class=NormalizeFeaturesExtractor,
                                     features_extractor_kwargs=dict(normalize_class=RunningNorm)),
                  **h["ppo"])
    reward_net = NormalizedRewardNet(BasicRewardNet(venv.observation_space, venv.action_space,
                                                    normalize_input_layer=RunningNorm), normalize_output_layer=RunningNorm)
    gail = GAIL(demonstrations=_trajectories(args.demos), demo_batch_size=h["demo_batch_size"],
                gen_replay_buffer_capacity=h["gen_replay_buffer_capacity"],
                n_disc_updates_per_round=h["n_disc_updates_per_round"], venv=venv, gen_algo=learner,
                reward_net=reward_net, allow_variable_horizon=True)
    meta = dict(algo="gail", library="imitation 1.0.1", env_id=args.env, seed=args.seed, demos=args.demos,
                settings=h, n_envs=args.n_envs)
    t0 = time.perf_counter()
    state = {"next": args.snapshot_every}

    def snapshot(round_num: int) -> None:
        frames = (round_num + 1) * h["rollout_frames"]
        if args.snapshot_every and frames >= state["next"]:
            state["next"] += args.snapshot_every
            _export_policy(learner.policy, os.path.join(args.out, f"policy_{frames}.npz"),
                           dict(meta, frames=frames, seconds=time.perf_counter() - t0))
            print(f"{frames} frames, {time.perf_counter() - t0:.0f} s", flush=True)

    gail.train(args.frames, callback=snapshot)
    _export_policy(learner.policy, os.path.join(args.out, "policy.npz"),
                   dict(meta, frames=args.frames, seconds=time.perf_counter() - t0))


# ------------------------------------------------------------------ to-policy (the package's venv)
def to_policy(npz: str, out: str, env_id: str | None) -> None:
    import torch

    from torchrl_sail.domains.gym import load_gym_policy, save_gym_policy
    from torchrl_sail.modules import GaussianMLP, make_gaussian_actor

    z = np.load(npz)
    meta = json.loads(str(z["meta"]))
    layers = int(z["layers"])
    hidden = tuple(int(z[f"b{i}"].shape[0]) for i in range(layers - 1))
    actor = make_gaussian_actor(int(z["w0"].shape[1]), int(z[f"b{layers - 1}"].shape[0]), hidden,
                                activation=str(z["activation"]), std=float(np.exp(z["log_std"]).mean()))
    net = next(m for m in actor.modules() if isinstance(m, GaussianMLP))
    net.input_norm.set_(torch.as_tensor(z["mean"]), torch.as_tensor(np.sqrt(z["var"] + z["eps"])), min_scale=0.0)
    linears = [m for m in net.net if isinstance(m, torch.nn.Linear)]
    with torch.no_grad():
        for i, lin in enumerate(linears):
            lin.weight.copy_(torch.as_tensor(z[f"w{i}"]))
            lin.bias.copy_(torch.as_tensor(z[f"b{i}"]))
        ours = net(torch.as_tensor(z["check_x"]))[0].numpy()
    gap = float(np.abs(ours - z["check_mean_action"]).max())
    if gap > 1e-4:
        sys.exit(f"error: the converted policy's mean action differs from imitation's by {gap:.2e}")
    env = env_id or meta["env_id"]
    save_gym_policy(actor, out, env_id=env, source=meta["library"], algo=meta["algo"], seed=meta["seed"],
                    frames=meta.get("frames"))
    load_gym_policy(out, env_id=env)
    print(f"{out}: {meta['algo']} from {meta['library']}, {env}, hidden {hidden}, mean-action gap {gap:.1e}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    e = sub.add_parser("export", help="our demonstrations to .npz (the package's venv)")
    e.add_argument("--demos", required=True)
    e.add_argument("--out", required=True)
    t = sub.add_parser("train", help="imitation's BC or GAIL (the imitation venv)")
    t.add_argument("--algo", choices=["bc", "gail"], required=True)
    t.add_argument("--demos", required=True, help="the .npz of `export`")
    t.add_argument("--env", default="Hopper-v4")
    t.add_argument("--frames", type=int, default=1_000_000, help="GAIL's environment frames")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--n-envs", type=int, default=8)
    t.add_argument("--snapshot-every", type=int, default=100_000, help="GAIL: a policy snapshot every this many frames")
    t.add_argument("--out", required=True)
    c = sub.add_parser("to-policy", help="an exported .npz policy to a gym/mujoco policy file (the package's venv)")
    c.add_argument("--npz", required=True)
    c.add_argument("--out", required=True)
    c.add_argument("--env", default=None, help="the env id written in the file (default: the one trained on)")
    args = p.parse_args(argv)
    if args.cmd == "export":
        export(args.demos, args.out)
    elif args.cmd == "train":
        import torch

        torch.set_num_threads(1)
        os.makedirs(args.out, exist_ok=True)
        (train_bc if args.algo == "bc" else train_gail)(args)
    else:
        to_policy(args.npz, args.out, args.env)
    return 0


if __name__ == "__main__":
    sys.exit(main())
