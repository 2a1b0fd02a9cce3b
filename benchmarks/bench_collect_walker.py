"""Walker collection speed: the SAIL trainer's collectors against raw gymnasium stepping.

All variants run the same policy, the paper's 24-100(tanh)-4 network with Gaussian
exploration held for 8 frames, on the noisy walker (torque noise N(0, 0.1^2) held 5 frames),
resetting fallen walkers, and count environment frames per second:

* ``raw_gymnasium_1env`` (the reference): one ``gymnasium.make("BipedalWalker-v3")``, the
  policy called on each observation (torch, one thread), the torque noise added in numpy.
* ``raw_gymnasium_vec16``: a gymnasium ``SyncVectorEnv`` of 16 walkers, the policy batched.
* ``trainer_local``: what ``domain.collector=local`` gives the trainer, a TorchRL
  ``Collector`` over ``GymWrapper(SyncVectorEnv x16)`` with ``HeldTorqueNoise`` and a
  ``StepCounter``, batches of 16 x 50 frames.
* ``trainer_async``: ``domain.collector=async`` (the default), the same collector in a
  second process (``MultiAsyncCollector``, one worker); the trainer's process only waits
  for batches, so this is the rate collection can feed the learner at.
* ``trainer_sync2``: ``domain.collector=sync``, two worker processes of 8 walkers each
  (``MultiSyncCollector``), both cores stepping walkers while the learner waits.
* ``trainer_ray1`` / ``trainer_ray2`` (``--ray``): ``domain.collector=ray``, TorchRL's
  ``RayCollector`` in sync mode over 1 or 2 local Ray actors (``ray.init(num_cpus=3)``: both
  collectors exist at once).

Then the trainer itself (``trainer_e2e_*``): ``SAILTrainer`` iterations with the neural
``f`` (TD minibatches of 16, RMSprop, the default ``FlatMLPTD``) on top of each collector, frames per second of wall
time, to show how much of the run collection costs.

Run: ``python benchmarks/bench_collect_walker.py [--frames 16000] [--repeats 3] [--no-trainer] [--ray]``.
Figures compare only within one run (shared, noisy machine).
"""
from __future__ import annotations

import argparse
import functools
import time

import _common  # noqa: F401  (puts the checkout on sys.path)
import numpy as np
import torch
from _common import interleaved, machine_line, print_table

from torchrl_sail.domains.walker import make_exploration_policy, make_walker_collector, make_walker_policy

STD, HOLD, NOISE, NOISE_HOLD = 0.1, 8, 0.1, 5


def raw_gymnasium(num_envs: int, frames: int, actor, seed: int = 0) -> int:
    """Step gymnasium directly with the same policy and noise; returns the frames done."""
    import gymnasium

    net = actor.module[0].module  # GaussianMLP
    rng = np.random.default_rng(seed)
    if num_envs == 1:
        env = gymnasium.make("BipedalWalker-v3")
        obs, _ = env.reset(seed=seed)
        obs = obs[None]
    else:
        env = gymnasium.vector.SyncVectorEnv([lambda: gymnasium.make("BipedalWalker-v3") for _ in range(num_envs)])
        obs, _ = env.reset(seed=seed)
    count = np.zeros(num_envs, dtype=np.int64)
    z = np.zeros((num_envs, 4), dtype=np.float32)
    eps = np.zeros((num_envs, 4), dtype=np.float32)
    done_frames = 0
    with torch.no_grad():
        while done_frames < frames:
            loc = net(torch.from_numpy(np.asarray(obs, dtype=np.float32)))[0].numpy()
            draw = count % HOLD == 0
            z[draw] = rng.standard_normal((int(draw.sum()), 4), dtype=np.float32)
            draw_noise = count % NOISE_HOLD == 0
            eps[draw_noise] = NOISE * rng.standard_normal((int(draw_noise.sum()), 4), dtype=np.float32)
            action = np.clip(loc + STD * z + eps, -1.0, 1.0)
            if num_envs == 1:
                o, r, term, trunc, _ = env.step(action[0])
                count += 1
                if term or trunc:
                    o, _ = env.reset()
                    count[:] = 0
                obs = o[None]
            else:
                obs, r, term, trunc, _ = env.step(action)
                count += 1
                count[np.logical_or(term, trunc)] = 0  # the vector env autoresets them on the next step
            done_frames += num_envs
    env.close()
    return done_frames


_STREAMS: dict = {}


def collector_frames(collector, batches: int) -> int:
    """Frames of the next ``batches`` batches of the collector's one stream (as the trainer reads it)."""
    it = _STREAMS.setdefault(id(collector), iter(collector))
    frames = 0
    for _ in range(batches):
        frames += next(it).batch_size.numel()
    return frames


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=16000, help="frames per measurement")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--no-trainer", action="store_true", help="skip the end-to-end trainer rows")
    p.add_argument("--ray", action="store_true", help="add domain.collector=ray with 1 and 2 local Ray actors")
    args = p.parse_args()
    torch.set_num_threads(1)
    torch.multiprocessing.set_sharing_strategy("file_system")  # as the sail app does (see make_walker_collector)
    actor = make_walker_policy(std=STD)
    batches = max(1, args.frames // 800)
    local = make_walker_collector(make_exploration_policy(actor, HOLD, seed=0), 16, seed=0, steps_per_batch=50)
    asyn = make_walker_collector(make_exploration_policy(actor, HOLD, seed=0), 16, asynchronous=True, seed=0,
                                 steps_per_batch=50)
    sync2 = make_walker_collector(make_exploration_policy(actor, HOLD, seed=0), 16, workers=2, seed=0,
                                  steps_per_batch=50)
    rays = []
    if args.ray:
        for w in (1, 2):
            rays.append((f"trainer_ray{w}", make_walker_collector(
                make_exploration_policy(actor, HOLD, seed=0), 16, workers=w, backend="ray", seed=0,
                # both Ray collectors live at once (1 + 2 actors of 1 CPU each): Ray's CPU count is a
                # scheduling resource, so 3 logical CPUs on this 2-core machine
                steps_per_batch=50, ray_init_config={"num_cpus": 3, "include_dashboard": False})))
    torch.set_num_threads(1)
    variants = {
        "raw_gymnasium_1env": functools.partial(raw_gymnasium, 1, args.frames, actor),
        "raw_gymnasium_vec16": functools.partial(raw_gymnasium, 16, args.frames, actor),
        "trainer_local": functools.partial(collector_frames, local, batches),
        "trainer_async": functools.partial(collector_frames, asyn, batches),
        "trainer_sync2": functools.partial(collector_frames, sync2, batches),
        **{name: functools.partial(collector_frames, c, batches) for name, c in rays},
    }
    rates = interleaved(variants, args.repeats)
    print(machine_line())
    print_table(f"Noisy walker collection, 24-100-4 policy with held exploration ({args.frames} frames a run)",
                rates, "raw_gymnasium_1env", "frames/s")
    local.shutdown()
    asyn.shutdown()
    sync2.shutdown()
    for _, c in rays:
        c.shutdown()
    torch.set_num_threads(1)
    if args.no_trainer:
        return
    from tensordict import TensorDict

    from torchrl_sail.modules import make_mlp_grad_net
    from torchrl_sail.objectives import SAILLoss, StateDistGradLoss
    from torchrl_sail.scores import num_parameters
    from torchrl_sail.trainer import OnPolicySource, SAILStep, SAILTrainer
    from torchrl_sail.updaters import StateDistMean, make_minibatch_td

    e2e = {}
    for name, asynchronous, workers in (("trainer_e2e_local", False, 1), ("trainer_e2e_async", True, 1),
                                        ("trainer_e2e_sync2", False, 2)):
        actor = make_walker_policy(std=STD)
        f = make_mlp_grad_net(24, num_parameters(actor), (80, 80), input_norm=True)
        td_loss, objective = StateDistGradLoss(f, actor), SAILLoss(actor, f, state_dist_mean=StateDistMean(f))
        demos = TensorDict({"observation": torch.randn(1000, 24), "action": torch.rand(1000, 4) * 2 - 1}, [1000])
        coll = make_walker_collector(make_exploration_policy(actor, HOLD, seed=0), 16, asynchronous=asynchronous,
                                     workers=workers, seed=0, steps_per_batch=50)
        torch.set_num_threads(1)
        step = SAILStep(make_minibatch_td(td_loss, lr=1e-4, minibatch=16), objective, torch.optim.RMSprop(objective.parameters(), lr=1e-6), demos, grad_net=f)
        trainer = SAILTrainer(OnPolicySource(coll), step, iterations=batches)
        trainer.run_iteration()  # warm-up
        t0 = time.perf_counter()
        frames0 = trainer.state.frames
        trainer.train()
        e2e[name] = [(trainer.state.frames - frames0) / (time.perf_counter() - t0)]
        coll.shutdown()
        torch.set_num_threads(1)
        share = trainer.timings["collect"] / max(1e-9, sum(trainer.timings.values()))
        print(f"{name}: {e2e[name][0]:,.0f} frames/s; time waiting for batches {100 * share:.0f}% of the trainer's")
    e2e["raw_gymnasium_1env"] = rates["raw_gymnasium_1env"]
    print_table("SAILTrainer end to end (collection + TD on f + policy step), frames/s", e2e, "raw_gymnasium_1env",
                "frames/s")


if __name__ == "__main__":
    main()
