#!/usr/bin/env python
"""Train the BipedalWalker oracle (SAC, TorchRL) on the NOISE-FREE walker.

The paper's demonstration comes from "an oracle that has been trained on the bipedal walker
domain without additional noise". This script trains one with TorchRL's ``SACLoss``, a
``Collector`` and a replay buffer, with the settings that reached a mean return of 290+ in
about 26-31 minutes with one torch thread (measured on a 2-core machine): 128-128 networks,
batch 128, one gradient update per environment step, gamma 0.98, lr 7.3e-4, tau 0.02,
automatic entropy tuning, 10k uniformly random steps first.

Every ``--eval-every`` environment steps it evaluates ``--eval-episodes`` deterministic
episodes (the actor's mode, ``tanh(loc)``) and atomically writes ``<out-dir>/checkpoint.pt``
(networks, optimizers, counters, RNG states), ``<out-dir>/buffer.pt`` (the replay buffer's
content), ``<out-dir>/actor_<steps>.pt`` (the actor's weights at that evaluation) and
``<out-dir>/history.json``; a resume reads them back with ``torch.load(weights_only=True)``
(the buffer, a TensorDict, with :func:`torchrl_sail.data.demonstrations.safe_torch_load`).
When the mean evaluation return reaches ``--target`` (290), it confirms on
``--confirm-episodes`` more episodes; if the mean over all of them still reaches the
target, it writes the actor's policy-network ``state_dict`` to ``--asset``
(``torchrl_sail/assets/walker/oracle_actor.pt``) and a json beside it, and stops.

Run again with the same ``--out-dir`` to resume from the last checkpoint (the replay buffer
is restored; the collector and the environments restart with fresh episodes, so a resumed run
is not bit-identical to an uninterrupted one).

Load the oracle with ``torchrl_sail.envs.bipedal.load_walker_oracle()`` (the network is
``make_oracle_policy_net()``; its deterministic action is ``tanh(loc)``).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import torch

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

torch.set_num_threads(1)

from torchrl.collectors import Collector  # noqa: E402
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer  # noqa: E402
from torchrl.envs.utils import ExplorationType, set_exploration_type  # noqa: E402
from torchrl.modules import MLP, ValueOperator  # noqa: E402
from torchrl.objectives import SACLoss, SoftUpdate  # noqa: E402

from torchrl_sail.envs.bipedal import (  # noqa: E402
    WALKER_ORACLE_PATH,
    load_walker_oracle,
    make_oracle_actor,
    make_oracle_policy_net,
    make_walker_env,
    walker_failed,
)
from torchrl_sail.data.demonstrations import safe_torch_load  # noqa: E402
from torchrl_sail.utils.io import atomic_json_dump, atomic_torch_save  # noqa: E402

OBS_DIM, ACT_DIM = 24, 4
DEFAULT_ASSET = WALKER_ORACLE_PATH
BUFFER_KEYS = [
    "observation",
    "action",
    ("next", "observation"),
    ("next", "reward"),
    ("next", "done"),
    ("next", "terminated"),
    ("next", "truncated"),
]


make_policy_net = make_oracle_policy_net
make_actor = make_oracle_actor
load_oracle = load_walker_oracle


def make_qvalue(hidden: int = 128) -> ValueOperator:
    net = MLP(in_features=OBS_DIM + ACT_DIM, out_features=1, num_cells=[hidden, hidden],
              activation_class=torch.nn.ReLU)
    return ValueOperator(net, in_keys=["observation", "action"])


@torch.no_grad()
def evaluate(env, actor, episodes: int) -> tuple[list[float], list[int], list[bool]]:
    """Deterministic episodes: returns, lengths and falls."""
    returns, lengths, falls = [], [], []
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(episodes):
            td = env.rollout(1600, actor, break_when_any_done=True)
            returns.append(float(td["next", "reward"].sum()))
            lengths.append(int(td.shape[-1]))
            falls.append(bool(walker_failed(td)))
    torch.set_num_threads(1)
    return returns, lengths, falls


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out-dir", default=os.path.join(ROOT, "runs", "walker_oracle"))
    p.add_argument("--max-steps", type=int, default=1_000_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--eval-every", type=int, default=10_000)
    p.add_argument("--eval-episodes", type=int, default=5)
    p.add_argument("--confirm-episodes", type=int, default=10)
    p.add_argument("--target", type=float, default=290.0)
    p.add_argument("--asset", default=DEFAULT_ASSET)
    p.add_argument("--hidden", type=int, default=128)
    p.add_argument("--batch-size", type=int, default=128)
    p.add_argument("--lr", type=float, default=7.3e-4)
    p.add_argument("--gamma", type=float, default=0.98)
    p.add_argument("--tau", type=float, default=0.02)
    p.add_argument("--buffer-size", type=int, default=300_000)
    p.add_argument("--random-steps", type=int, default=10_000)
    p.add_argument("--frames-per-batch", type=int, default=50)
    p.add_argument("--no-resume", action="store_true")
    args = p.parse_args(argv)

    os.makedirs(args.out_dir, exist_ok=True)
    ckpt_path = os.path.join(args.out_dir, "checkpoint.pt")
    buf_path = os.path.join(args.out_dir, "buffer.pt")
    hist_path = os.path.join(args.out_dir, "history.json")
    torch.manual_seed(args.seed)

    actor = make_actor(hidden=args.hidden)
    qvalue = make_qvalue(args.hidden)
    with torch.no_grad():  # initialise lazy shapes
        probe = make_walker_env(1, noise_std=0.0, seed=args.seed).reset()
        actor(probe)
        qvalue(probe)
    loss = SACLoss(actor, qvalue, num_qvalue_nets=2, loss_function="l2", alpha_init=1.0,
                   target_entropy="auto", delay_qvalue=True,
                   action_spec=make_walker_env(1, noise_std=0.0).action_spec)
    loss.make_value_estimator(gamma=args.gamma)
    updater = SoftUpdate(loss, tau=args.tau)
    opt_actor = torch.optim.Adam(loss.actor_network_params.flatten_keys().values(), lr=args.lr, fused=True)
    opt_q = torch.optim.Adam(loss.qvalue_network_params.flatten_keys().values(), lr=args.lr, fused=True)
    opt_alpha = torch.optim.Adam([loss.log_alpha], lr=args.lr, fused=True)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(args.buffer_size), batch_size=args.batch_size)

    steps, updates, wall_before = 0, 0, 0.0
    history: list[dict] = []
    if os.path.exists(ckpt_path) and not args.no_resume:
        # tensors, dicts, lists and numbers only: nothing in the file can run code
        ck = torch.load(ckpt_path, map_location="cpu", weights_only=True)
        loss.load_state_dict(ck["loss"])
        opt_actor.load_state_dict(ck["opt_actor"])
        opt_q.load_state_dict(ck["opt_q"])
        opt_alpha.load_state_dict(ck["opt_alpha"])
        steps, updates, wall_before = ck["steps"], ck["updates"], ck["wall_s"]
        history = ck["history"]
        torch.set_rng_state(ck["torch_rng"])
        if os.path.exists(buf_path):
            data = safe_torch_load(buf_path)  # weights_only=True, allowing the TensorDict it holds
            rb.extend(data)
        print(f"resumed from {ckpt_path}: steps={steps} updates={updates} buffer={len(rb)} "
              f"wall={wall_before:.0f}s", flush=True)
        if history and history[-1].get("done"):
            print("checkpoint says training already reached the target; nothing to do", flush=True)
            return 0

    # Env seeds change on resume so a resumed run does not replay the same terrains.
    env = make_walker_env(1, noise_std=0.0, seed=args.seed + steps)
    eval_env = make_walker_env(1, noise_std=0.0, seed=args.seed + 10_000_000 + steps)
    remaining = args.max_steps - steps
    if remaining <= 0:
        print("max steps reached", flush=True)
        return 1
    collector = Collector(
        env, actor,
        frames_per_batch=args.frames_per_batch,
        total_frames=remaining,
        init_random_frames=max(0, args.random_steps - steps),
        exploration_type=ExplorationType.RANDOM,
    )
    torch.set_num_threads(1)

    t0 = time.time()
    t_log, steps_log = t0, steps
    next_eval = (steps // args.eval_every + 1) * args.eval_every
    ep_returns: list[float] = []
    ep_ret = 0.0
    metrics = {}
    done_flag = False
    for batch in collector:
        torch.set_num_threads(1)
        n = batch.numel()
        steps += n
        # Episode returns of the training stream (for the log only).
        r = batch["next", "reward"].reshape(-1)
        d = batch["next", "done"].reshape(-1)
        for ri, di in zip(r.tolist(), d.tolist()):
            ep_ret += ri
            if di:
                ep_returns.append(ep_ret)
                ep_ret = 0.0
        rb.extend(batch.select(*BUFFER_KEYS).reshape(-1))
        if steps >= args.random_steps:
            for _ in range(n):
                sample = rb.sample()
                out = loss(sample)
                opt_q.zero_grad(set_to_none=True)
                opt_actor.zero_grad(set_to_none=True)
                opt_alpha.zero_grad(set_to_none=True)
                (out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]).backward()
                opt_q.step()
                opt_actor.step()
                opt_alpha.step()
                updater.step()
                updates += 1
            metrics = {k: float(out[k].detach()) for k in ("loss_actor", "loss_qvalue", "loss_alpha", "alpha")}
            collector.update_policy_weights_()
        now = time.time()
        if now - t_log >= 60:
            recent = ep_returns[-10:]
            print(f"steps={steps} updates={updates} steps/s={(steps - steps_log) / (now - t_log):.1f} "
                  f"wall={wall_before + now - t0:.0f}s train_return(last{len(recent)})="
                  f"{(sum(recent) / len(recent)) if recent else float('nan'):.1f} "
                  + " ".join(f"{k}={v:.4g}" for k, v in metrics.items()), flush=True)
            t_log, steps_log = now, steps
        if steps >= next_eval or steps >= args.max_steps:
            next_eval += args.eval_every
            actor.eval()
            rets, lens, falls = evaluate(eval_env, actor, args.eval_episodes)
            mean = sum(rets) / len(rets)
            rec = {"steps": steps, "updates": updates, "wall_s": round(wall_before + time.time() - t0, 1),
                   "eval_returns": [round(x, 2) for x in rets], "eval_mean": round(mean, 2),
                   "eval_lengths": lens, "eval_falls": sum(falls)}
            if mean >= args.target and args.confirm_episodes > 0:
                r2, l2, f2 = evaluate(eval_env, actor, args.confirm_episodes)
                rec["confirm_returns"] = [round(x, 2) for x in r2]
                rec["confirm_falls"] = sum(f2)
                mean_all = (sum(rets) + sum(r2)) / (len(rets) + len(r2))
                rec["confirm_mean_all"] = round(mean_all, 2)
                done_flag = mean_all >= args.target
            else:
                done_flag = mean >= args.target
            actor.train()
            rec["done"] = done_flag
            history.append(rec)
            print("EVAL " + json.dumps(rec), flush=True)
            save_t = time.time()
            policy_sd = {k: v.clone() for k, v in actor.module[0].module.state_dict().items()}
            atomic_torch_save(policy_sd, os.path.join(args.out_dir, f"actor_{steps}.pt"))
            atomic_torch_save(rb.storage[: len(rb)].clone(), buf_path)
            atomic_torch_save({
                "loss": loss.state_dict(), "opt_actor": opt_actor.state_dict(),
                "opt_q": opt_q.state_dict(), "opt_alpha": opt_alpha.state_dict(),
                "steps": steps, "updates": updates, "wall_s": wall_before + time.time() - t0,
                "history": history, "torch_rng": torch.get_rng_state(), "args": vars(args),
            }, ckpt_path)
            atomic_json_dump(history, hist_path)
            print(f"saved checkpoint at steps={steps} ({time.time() - save_t:.1f}s)", flush=True)
            if done_flag:
                break
    collector.shutdown()
    torch.set_num_threads(1)

    if not done_flag:
        print(f"target {args.target} not reached within {args.max_steps} steps", flush=True)
        return 1
    last = history[-1]
    policy_sd = {k: v.clone() for k, v in actor.module[0].module.state_dict().items()}
    atomic_torch_save(policy_sd, args.asset)
    info = {
        "env": "BipedalWalker-v3 (noise-free)",
        "algorithm": "SAC (torchrl.objectives.SACLoss), TanhNormal actor",
        "policy_net": f"MLP {OBS_DIM}-{args.hidden}-{args.hidden}-{2 * ACT_DIM} ReLU + NormalParamExtractor "
                      "(loc, scale); deterministic action = tanh(loc)",
        "load": "torchrl_sail.envs.bipedal.load_walker_oracle(path)",
        "seed": args.seed,
        "train_steps": last["steps"],
        "updates": last["updates"],
        "wall_s": last["wall_s"],
        "final_eval_returns": last["eval_returns"] + last.get("confirm_returns", []),
        "final_eval_falls": last["eval_falls"] + last.get("confirm_falls", 0),
        "final_eval_mean": last.get("confirm_mean_all", last["eval_mean"]),
        "eval_history": [{k: h[k] for k in ("steps", "wall_s", "eval_mean", "eval_returns")} for h in history],
        "hyperparameters": {k: getattr(args, k) for k in (
            "hidden", "batch_size", "lr", "gamma", "tau", "buffer_size", "random_steps",
            "frames_per_batch", "eval_every", "eval_episodes", "confirm_episodes", "target")},
        "torch_threads": 1,
    }
    atomic_json_dump(info, os.path.splitext(args.asset)[0] + ".json")
    print(f"oracle saved to {args.asset}: {json.dumps({k: info[k] for k in ('train_steps', 'wall_s', 'final_eval_mean')})}",
          flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
