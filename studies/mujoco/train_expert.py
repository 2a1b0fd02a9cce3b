"""Train a PPO expert on a MuJoCo locomotion task through TorchRL.

TorchRL pieces: a ``Collector`` over one ``GymEnv``, a Gaussian MLP ``ProbabilisticActor``,
``ClipPPOLoss`` with ``GAE``. Observations are normalised by running statistics (an env
transform; they are folded into the saved expert), rewards are divided by the running standard
deviation of the discounted return and clipped to [-10, 10] (Stable-Baselines3's
``VecNormalize``). Defaults per environment are in ``common.PRESETS``.

Outputs in ``--out`` (default ``runs/mujoco/<env>``):

* ``checkpoint.pt``: everything needed to continue (``--resume``), written atomically every
  ``--checkpoint-every`` seconds and at the end;
* ``expert.pt``: the latest policy (raw observation -> mean action, see ``common.load_expert``);
* ``snapshots/expert_<frames>.pt``: the policy at every checkpoint, to pick the best later;
* ``curve.csv``: frames, wall seconds, frames/s, mean training-episode return, episodes.

Example::

    python studies/mujoco/train_expert.py --env Hopper-v5 --frames 2000000 --seed 0
    python studies/mujoco/train_expert.py --env Hopper-v5 --frames 2000000 --seed 0 --resume
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
import warnings

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import PRESETS, ActorNet, quiet_mujoco_log, RunningMeanStd, RunningObsNorm, atomic_save, expert_payload, mlp  # noqa: E402


#: settings a resumed run takes from its checkpoint unless given again on the command line
RESUMED = (*PRESETS["Hopper-v5"], "seed", "n_envs", "anneal_lr")
DEFAULTS = {"seed": 0, "n_envs": 8, "anneal_lr": False}


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--env", default="Hopper-v5", choices=sorted(PRESETS), help="gymnasium environment id")
    p.add_argument("--frames", type=int, default=2_000_000, help="total environment steps to train for")
    p.add_argument("--seed", type=int, default=None, help="seed of torch and of the environment (default: 0)")
    p.add_argument("--out", default=None, help="output directory (default: runs/mujoco/<env>)")
    p.add_argument("--resume", action="store_true",
                   help="continue from <out>/checkpoint.pt, with its settings unless given again")
    p.add_argument("--checkpoint-every", type=float, default=300.0, help="seconds between checkpoints")
    p.add_argument("--log-every", type=int, default=4096, help="frames between log lines")
    p.add_argument("--n-envs", type=int, default=None,
                   help="copies of the env stepped in this process; --n-steps is the batch over all of them "
                        "(default: 8)")
    p.add_argument("--threads", type=int, default=1, help="torch.set_num_threads")
    for name, value in PRESETS["Hopper-v5"].items():
        if name == "anneal_lr":
            continue
        p.add_argument("--" + name.replace("_", "-"), type=type(value), default=None,
                       help=f"PPO setting (default: the env's preset, {value!r} for Hopper-v5)")
    p.add_argument("--anneal-lr", dest="anneal_lr", action="store_const", const=True, default=None,
                   help="decay the learning rate linearly to 0 over --frames (default: the env's preset)")
    p.add_argument("--no-anneal-lr", dest="anneal_lr", action="store_const", const=False,
                   help="keep the learning rate constant")
    args = p.parse_args(argv)
    if args.out is None:
        args.out = os.path.join("runs", "mujoco", args.env)
    return args


def resolve(args, saved: dict | None):
    """Fill the unset settings: from the checkpoint's when resuming, else from the env's preset."""
    for name in RESUMED:
        if getattr(args, name) is None:
            if saved is not None:
                value = saved.get(name, DEFAULTS.get(name))
            else:
                value = PRESETS[args.env].get(name, DEFAULTS.get(name))
            setattr(args, name, value)
    return args


def make_env(env_id: str, n_envs: int, seed: int, obs_norm: RunningObsNorm):
    """``n_envs`` copies of the task stepped in this process (gymnasium's ``SyncVectorEnv``)."""
    import gymnasium as gym
    from torchrl.envs import Compose, DoubleToFloat, GymWrapper, RewardSum, TransformedEnv
    from torchrl.envs.transforms import ClipTransform

    vec = gym.vector.SyncVectorEnv([lambda: gym.make(env_id) for _ in range(n_envs)],
                                   autoreset_mode=gym.vector.AutoresetMode.DISABLED)  # TorchRL resets done envs
    base = GymWrapper(vec)
    low, high = base.action_spec.space.low, base.action_spec.space.high
    low, high = low.reshape(-1, low.shape[-1])[0], high.reshape(-1, high.shape[-1])[0]
    if not (bool((low == low[0]).all()) and bool((high == high[0]).all())):
        raise ValueError(f"{env_id}: per-dimension action bounds are not supported")
    env = TransformedEnv(base, Compose(
        DoubleToFloat(),
        ClipTransform(in_keys_inv=["action"], low=float(low[0]), high=float(high[0])),  # an unbounded Gaussian policy
        obs_norm,
        RewardSum(in_keys=["reward"], out_keys=["episode_reward"]),
    ))
    env.set_seed(seed)
    return env, low, high


def main(argv=None):
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    quiet_mujoco_log()
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    warnings.filterwarnings("ignore", category=FutureWarning)
    from tensordict.nn import TensorDictModule
    from torchrl.collectors import Collector
    from torchrl.modules import IndependentNormal, ProbabilisticActor, ValueOperator
    from torchrl.objectives import ClipPPOLoss, ValueEstimators

    os.makedirs(os.path.join(args.out, "snapshots"), exist_ok=True)
    ckpt_path = os.path.join(args.out, "checkpoint.pt")
    state = None
    if args.resume:
        if not os.path.exists(ckpt_path):
            sys.exit(f"--resume: no checkpoint at {ckpt_path}")
        state = torch.load(ckpt_path, map_location="cpu", weights_only=False)
        resolve(args, state["args"])
        for key in ("env", "hidden", "activation", "n_envs"):  # the network's shape cannot change
            if state["args"][key] != getattr(args, key):
                sys.exit(f"--resume: the checkpoint has {key}={state['args'][key]!r}, not {getattr(args, key)!r}")
    else:
        resolve(args, None)
    torch.manual_seed(args.seed)

    import gymnasium as gym
    probe = gym.make(args.env)
    obs_dim, act_dim = probe.observation_space.shape[0], probe.action_space.shape[0]
    probe.close()
    obs_norm = RunningObsNorm((obs_dim,))
    frames = 0 if state is None else int(state["frames"])
    env, low, high = make_env(args.env, args.n_envs, args.seed * 10_000_019 + frames, obs_norm)

    actor_net = ActorNet(obs_dim, act_dim, args.hidden, args.activation, args.log_std_init)
    actor = ProbabilisticActor(TensorDictModule(actor_net, in_keys=["observation_norm"], out_keys=["loc", "scale"]),
                               in_keys=["loc", "scale"], distribution_class=IndependentNormal, return_log_prob=True)
    critic = ValueOperator(mlp(obs_dim, 1, args.hidden, args.activation), in_keys=["observation_norm"])
    loss = ClipPPOLoss(actor, critic, clip_epsilon=args.clip, entropy_bonus=args.ent_coef > 0,
                       entropy_coeff=args.ent_coef if args.ent_coef > 0 else None, critic_coeff=args.vf_coef,
                       normalize_advantage=True, loss_critic_type="l2")
    loss.make_value_estimator(ValueEstimators.GAE, gamma=args.gamma, lmbda=args.gae_lambda)
    optim = torch.optim.Adam(loss.parameters(), lr=args.lr, eps=1e-5)
    ret_rms = RunningMeanStd(())
    ret_acc = torch.zeros(args.n_envs, dtype=torch.float64)  # running discounted returns, for the reward scale
    curve, elapsed = [], 0.0
    if state is not None:
        actor_net.load_state_dict(state["actor"])
        critic.load_state_dict(state["critic"])
        optim.load_state_dict(state["optim"])
        obs_norm.rms.load_state_dict(state["obs_rms"])
        ret_rms.load_state_dict(state["ret_rms"])
        curve, elapsed = list(state["curve"]), float(state["elapsed"])  # ret_acc stays 0: the envs restart
        torch.set_rng_state(state["torch_rng"])
        print(f"resumed at {frames} frames ({elapsed:.0f} s trained)", flush=True)
    if frames >= args.frames:
        print(f"already at {frames} >= --frames {args.frames}", flush=True)
        return

    if args.n_steps % args.n_envs:
        sys.exit(f"--n-steps {args.n_steps} must be a multiple of --n-envs {args.n_envs}")
    collector = Collector(env, actor, frames_per_batch=args.n_steps, total_frames=-1)

    def checkpoint():
        atomic_save({"args": vars(args), "frames": frames, "actor": actor_net.state_dict(),
                     "critic": critic.state_dict(), "optim": optim.state_dict(),
                     "obs_rms": obs_norm.rms.state_dict(), "ret_rms": ret_rms.state_dict(), "ret_acc": ret_acc,
                     "curve": curve, "elapsed": elapsed, "torch_rng": torch.get_rng_state()}, ckpt_path)
        payload = expert_payload(args.env, actor_net, obs_norm, low, high, args.hidden, args.activation, frames)
        atomic_save(payload, os.path.join(args.out, "expert.pt"))
        atomic_save(payload, os.path.join(args.out, "snapshots", f"expert_{frames:08d}.pt"))
        with open(os.path.join(args.out, "curve.csv.tmp"), "w") as fh:
            fh.write("frames,seconds,frames_per_s,mean_return,episodes\n")
            for row in curve:
                fh.write(",".join(str(v) for v in row) + "\n")
        os.replace(os.path.join(args.out, "curve.csv.tmp"), os.path.join(args.out, "curve.csv"))

    print(f"{args.env}: obs {obs_dim}, act {act_dim}, {vars(args)}", flush=True)
    t_start, t_ckpt, t_log = time.time(), time.time(), time.time()
    frames_log, returns_log = frames, []
    elapsed0 = elapsed
    t_collect = t_update = 0.0
    t_mark = time.time()
    for batch in collector:
        t_got = time.time()
        t_collect += t_got - t_mark
        # --- reward scale: running std of the discounted return (VecNormalize's norm_reward)
        reward = batch.get(("next", "reward"))  # [n_envs, T, 1]
        raw = reward.reshape(args.n_envs, -1).to(torch.float64)
        done = batch.get(("next", "done")).reshape(args.n_envs, -1)
        rets = torch.empty_like(raw)
        for t in range(raw.shape[1]):
            ret_acc = ret_acc * args.gamma + raw[:, t]
            rets[:, t] = ret_acc
            ret_acc = torch.where(done[:, t], torch.zeros_like(ret_acc), ret_acc)
        ret_rms.update(rets.reshape(-1))
        scaled = (raw / math.sqrt(float(ret_rms.var) + 1e-8)).clamp(-10.0, 10.0)
        batch.set(("next", "reward"), scaled.to(reward.dtype).reshape(reward.shape))
        returns_log += batch.get(("next", "episode_reward"))[batch.get(("next", "done"))].tolist()

        # --- PPO epochs
        if args.anneal_lr:
            for group in optim.param_groups:
                group["lr"] = args.lr * max(0.0, 1.0 - frames / args.frames)
        with torch.no_grad():
            loss.value_estimator(batch)
        flat = batch.reshape(-1)
        n = flat.shape[0]
        for _ in range(args.n_epochs):
            perm = torch.randperm(n)
            for start in range(0, n, args.batch_size):
                part = flat[perm[start:start + args.batch_size]]
                out = loss(part)
                total = out["loss_objective"] + out["loss_critic"] + out.get("loss_entropy", 0.0)
                optim.zero_grad(set_to_none=True)
                total.backward()
                torch.nn.utils.clip_grad_norm_(loss.parameters(), args.max_grad_norm)
                optim.step()
        collector.update_policy_weights_()
        frames += n

        now = time.time()
        t_update += now - t_got
        elapsed = elapsed0 + (now - t_start)
        if frames - frames_log >= args.log_every or frames >= args.frames:
            fps = (frames - frames_log) / max(now - t_log, 1e-9)
            mean_ret = sum(returns_log) / len(returns_log) if returns_log else float("nan")
            curve.append((frames, round(elapsed, 1), round(fps, 1), round(mean_ret, 2), len(returns_log)))
            print(f"frames {frames:>9d}  return {mean_ret:9.2f}  episodes {len(returns_log):3d}  "
                  f"{fps:6.1f} frames/s (collect {t_collect:5.1f} s, update {t_update:5.1f} s)  "
                  f"std {actor_net.log_std.exp().mean().item():.3f}  elapsed {elapsed:7.0f} s", flush=True)
            frames_log, returns_log, t_log = frames, [], now
            t_collect = t_update = 0.0
        if now - t_ckpt >= args.checkpoint_every or frames >= args.frames:
            checkpoint()
            t_ckpt = now
        if frames >= args.frames:
            break
        t_mark = time.time()
    collector.shutdown()
    print(f"done: {frames} frames, {elapsed:.0f} s; expert at {os.path.join(args.out, 'expert.pt')}", flush=True)


if __name__ == "__main__":
    main()
