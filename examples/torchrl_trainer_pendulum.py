"""SAIL's losses inside `torchrl.trainers.Trainer` on Pendulum-v1, as a TorchRL user would wire them.

    python -m torchrl_sail.demos --env Pendulum-v1 --expert torchrl_sail.demos:pendulum_swingup --episodes 10 --out demos/pendulum
    python examples/torchrl_trainer_pendulum.py --demos demos/pendulum [--frames 20000]
"""
import argparse

import torch
from torchrl.collectors import Collector
from torchrl.trainers import Trainer

from torchrl_sail import SAILLoss, StateDistGradLoss, load_demonstrations, make_gaussian_actor, make_mlp_grad_net
from torchrl_sail.baselines import behaviour_cloning
from torchrl_sail.envs import make_gym_env
from torchrl_sail.domains.gym import evaluate_return
from torchrl_sail.integrations import SAILOptimizationStepper
from torchrl_sail.scores import num_parameters
from torchrl_sail.trainer import SAILStep
from torchrl_sail.updaters import MinibatchTD, StateDistMean


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--demos", required=True)
    parser.add_argument("--frames", type=int, default=20_000)
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    env = make_gym_env("Pendulum-v1", num_envs=8, seed=0)
    demos = load_demonstrations(args.demos, action_spec=env.action_spec).select("observation", "action")
    actor = make_gaussian_actor(3, 1, hidden=(64,), std=0.3)
    behaviour_cloning(actor, demos, epochs=300)  # Algorithm 1, line 2
    f = make_mlp_grad_net(3, num_parameters(actor), hidden=(64, 64))
    td_loss = StateDistGradLoss(f, actor, gamma=1.0)
    objective = SAILLoss(actor, f, state_dist_mean=StateDistMean(f))
    pi_opt = torch.optim.RMSprop(objective.parameters(), lr=1e-5)
    td = MinibatchTD(td_loss, torch.optim.RMSprop(td_loss.parameters(), lr=1e-4), minibatch=16)
    stepper = SAILOptimizationStepper(SAILStep(td, objective, pi_opt, demos, grad_net=f, demo_batch_size=128))
    eval_env = make_gym_env("Pendulum-v1", 1)
    print("behaviour cloning:", evaluate_return(eval_env, actor, 10, seed=100))
    collector = Collector(env, actor, frames_per_batch=200, total_frames=args.frames)
    trainer = Trainer(collector=collector, total_frames=args.frames, frame_skip=1, optim_steps_per_batch=1,
                      loss_module=objective, optimizer=pi_opt, optimization_stepper=stepper, batch_size=200)
    trainer.train()
    print("SAIL:", evaluate_return(eval_env, actor, 10, seed=100))


if __name__ == "__main__":
    main()
