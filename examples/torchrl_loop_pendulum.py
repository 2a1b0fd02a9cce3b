"""SAIL's two losses in a hand-written TorchRL loop on Pendulum-v1 (no SAILTrainer).

    python -m torchrl_sail.demos --env Pendulum-v1 --expert torchrl_sail.demos:pendulum_swingup --episodes 10 --out demos/pendulum
    python examples/torchrl_loop_pendulum.py --demos demos/pendulum [--batches 100]
"""
import argparse

import torch
from torchrl.collectors import Collector
from tqdm import tqdm

from torchrl_sail import SAILLoss, StateDistGradLoss, load_demonstrations, make_gaussian_actor, make_mlp_grad_net
from torchrl_sail.baselines import behaviour_cloning
from torchrl_sail.data import RestartLinker
from torchrl_sail.envs import make_gym_env
from torchrl_sail.domains.gym import evaluate_return
from torchrl_sail.scores import num_parameters
from torchrl_sail.updaters import StateDistMean


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--demos", required=True)
    parser.add_argument("--batches", type=int, default=100)
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    env = make_gym_env("Pendulum-v1", num_envs=8, seed=0)
    demos = load_demonstrations(args.demos, action_spec=env.action_spec).select("observation", "action")
    actor = make_gaussian_actor(3, 1, hidden=(64,), std=0.3)
    behaviour_cloning(actor, demos, epochs=300)
    f = make_mlp_grad_net(3, num_parameters(actor), hidden=(64, 64))
    td_loss = StateDistGradLoss(f, actor, gamma=1.0)
    objective = SAILLoss(actor, f, state_dist_mean=StateDistMean(f))
    f_opt = torch.optim.RMSprop(td_loss.parameters(), lr=1e-4)
    pi_opt = torch.optim.RMSprop(objective.parameters(), lr=1e-5)
    linker = RestartLinker()  # the restart chain at episode ends (Pendulum only truncates, so a no-op here)
    collector = Collector(env, actor, frames_per_batch=8 * 25, total_frames=8 * 25 * args.batches)
    bar = tqdm(collector, total=args.batches)
    for batch in bar:
        transitions = linker(batch)
        for mb in transitions.split(16):  # the paper's minibatches of 16 frames
            loss = td_loss(mb)["loss_state_dist_grad"]
            f_opt.zero_grad()
            loss.backward()
            f_opt.step()
        objective.state_dist_mean.update(batch.reshape(-1))
        losses = objective(demos)
        total = sum(v for k, v in losses.items() if k.startswith("loss_"))
        pi_opt.zero_grad()
        total.backward()
        pi_opt.step()
        bar.set_postfix(td=float(loss.detach()), nll=float(losses["loss_likelihood"].detach()))
    collector.shutdown()
    print("SAIL:", evaluate_return(make_gym_env("Pendulum-v1", 1), actor, 10, seed=100))


if __name__ == "__main__":
    main()
