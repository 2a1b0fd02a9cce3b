"""SAIL on the noisy BipedalWalker in one visible loop: the losses, a TorchRL collector, timeit, a logger.

    python examples/sail_loop.py                       # a short run (200 iterations)
    python examples/sail_loop.py --iterations 15000    # the paper's length
    python examples/sail_loop.py --compile             # the TD update under torch.compile (same update)

Algorithm 1 of the paper, written out with the package's pieces and nothing hidden:
behaviour cloning (line 2), then per iteration: collect until an episode ends (line 4),
TD updates of f_w on minibatches of 16 in collection order (line 5), mu (line 6), one
policy step on the demonstration (line 7). Copy it and change what you need.
"""
import argparse

import torch
from torchrl._utils import timeit
from torchrl.collectors import Collector
from torchrl.record.loggers.csv import CSVLogger

from torchrl_sail.baselines import behaviour_cloning
from torchrl_sail.data import RestartLinker
from torchrl_sail.domains.walker import (evaluate_failure_rate, gaussian_mlp, load_walker_demonstration,
                                         make_exploration_policy, make_walker_policy)
from torchrl_sail.envs.bipedal import make_walker_env
from torchrl_sail.modules import make_mlp_grad_net
from torchrl_sail.objectives import SAILLoss, StateDistGradLoss
from torchrl_sail.optim import FlatRMSprop
from torchrl_sail.scores import num_parameters
from torchrl_sail.updaters import StateDistMean


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=200)
    parser.add_argument("--bc-epochs", type=int, default=3000)
    parser.add_argument("--policy-start-episodes", type=int, default=1000)
    parser.add_argument("--eval-episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--log-dir", default="runs/sail_loop")
    parser.add_argument("--compile", action="store_true", help="torch.compile the TD update (loss, backward, step)")
    args = parser.parse_args()
    torch.set_num_threads(1)  # process-wide settings belong to the entry point
    torch.manual_seed(args.seed)
    device = torch.device(args.device)
    logger = CSVLogger(exp_name="sail_loop", log_dir=args.log_dir)

    # ---- line 2: the policy starts from behaviour cloning on the one demonstration
    demos = load_walker_demonstration()
    actor = make_walker_policy(demonstrations=demos)
    behaviour_cloning(actor, demos, epochs=args.bc_epochs, batch_size=128, lr=1e-3, seed=args.seed)
    actor, demos = actor.to(device), demos.to(device)

    # ---- f_w ~ grad_theta log d^pi(s): observation -> |theta|, and the two losses
    f = make_mlp_grad_net(24, num_parameters(actor), hidden=(80, 80), input_norm=True).to(device)
    norm = gaussian_mlp(actor).input_norm                       # f sees the inputs standardised like the policy
    f.module[0].set_(norm.loc, norm.scale)
    td_loss = StateDistGradLoss(f, actor, gamma=1.0)            # eq. 5, a pure TorchRL loss
    objective = SAILLoss(actor, f, state_dist_mean=StateDistMean(f))  # likelihood + state term + prior
    f_opt = FlatRMSprop(td_loss.parameters(), lr=1e-4)         # torch.optim.RMSprop's update on one flat buffer
    pi_opt = torch.optim.RMSprop(objective.parameters(), lr=1e-6)

    # ---- line 4: the agent's own episodes (held exploration noise), 16 walkers per batch
    env = make_walker_env(16, seed=args.seed)
    policy = make_exploration_policy(actor, hold=8, seed=args.seed + 7)
    collector = Collector(env, policy, frames_per_batch=16 * 50, total_frames=-1, device=device)
    linker = RestartLinker()                                    # terminal -> the reset state that follows

    def td_update(mb):                                          # line 5 on one minibatch
        out = td_loss(mb)
        out["loss_state_dist_grad"].backward()
        f_opt.step()
        f_opt.zero_grad()
        return out["td_error"].detach()

    if args.compile:
        td_update = torch.compile(td_update)
    stream, episodes = iter(collector), 0

    for iteration in range(1, args.iterations + 1):
        states, td_errors, ended = [], [], 0
        while ended < 1:                                        # an iteration ends when an episode does
            with timeit("collect"):
                batch = next(stream)
            ended += int(batch["next", "done"].sum())
            with timeit("td"):                                  # line 5, sequential minibatches of 16
                for mb in linker(batch).split(16):
                    td_errors.append(td_update(mb))
            states.append(batch.select("observation").reshape(-1))
        episodes += ended
        with timeit("mu"):                                      # line 6
            objective.state_dist_mean.update(torch.cat(states))
        if episodes >= args.policy_start_episodes:              # line 7, after the first episodes
            with timeit("policy"):
                losses = objective(demos)
                total = sum(v for k, v in losses.items() if k.startswith("loss_"))
                pi_opt.zero_grad(set_to_none=True)
                total.backward()
                pi_opt.step()
                collector.update_policy_weights_()
        if iteration % 50 == 0:                                 # one host sync per 50 iterations
            logger.log_scalar("td_error", float(torch.stack(td_errors).mean()), step=iteration)
            logger.log_scalar("episodes", episodes, step=iteration)
            for name, seconds in timeit.todict(percall=False).items():
                logger.log_scalar(f"time/{name}", seconds, step=iteration)
    collector.shutdown()

    result = evaluate_failure_rate(actor.cpu(), args.eval_episodes, seed=args.seed + 10_000,
                                   num_envs=16, workers=1)
    print({k: round(float(result[k]), 3) for k in ("failure_rate", "success_rate", "timeouts", "return_mean")})
    timeit.print()


if __name__ == "__main__":
    main()
