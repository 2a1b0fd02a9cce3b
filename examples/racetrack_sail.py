"""SAIL on the racetrack from Python, without Hydra: the pieces, wired by hand.

    python examples/racetrack_sail.py [--iterations 300]

Builds the racetrack, the oracle and 100 demonstrations, starts from the
supervised softmax table and runs Algorithm 1 with the trainer's pieces: a
collector source, a SAILStep (per-transition tabular TD on StateDistGradLoss,
mu, RMSprop on SAILLoss) and an evaluation hook printing the exact
expected return as it goes.
"""
import argparse

import torch
from torchrl_sail.objectives import SAILLoss, StateDistGradLoss
from torchrl_sail.trainer import EvaluationHook, OnPolicySource, ResumableCollector, SAILStep, SAILTrainer
from torchrl_sail.updaters import SequentialTabularTD, StateDistMean
from torchrl_sail.baselines import tabular_supervised_logits, tabular_supervised_policy
from torchrl_sail.envs import make_racetrack, optimal_policy
from torchrl_sail.domains.racetrack import oracle_demonstrations
from torchrl_sail.modules import make_tabular_actor, make_tabular_grad_net
from torchrl_sail.tabular import finite_horizon_return


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--iterations", type=int, default=300)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(args.seed)

    track = make_racetrack()
    S, A = track.mdp.num_states, track.num_actions
    oracle, _ = optimal_policy(track, gamma=0.99)
    demos = oracle_demonstrations(track, oracle, episodes=100, seed=0)
    limit = track.config.max_steps
    sup, _ = tabular_supervised_policy(demos, S, A)
    print(f"optimal {finite_horizon_return(track.mdp, torch.nn.functional.one_hot(oracle, A).float(), limit):.3f}, "
          f"supervised {finite_horizon_return(track.mdp, sup, limit):.3f} (exact expected returns)")

    actor = make_tabular_actor(S, A, tabular_supervised_logits(demos, S, A, logit_scale=10.0))
    f = make_tabular_grad_net(S, S * A)  # a dense 7426 x 37130 table (1.1 GB)
    objective = SAILLoss(actor, f, state_dist_mean=StateDistMean(f))
    step = SAILStep(SequentialTabularTD(StateDistGradLoss(f, actor, gamma=1.0), lr=0.1), objective,
                    torch.optim.RMSprop(objective.parameters(), lr=0.01), demos, grad_net=f)
    env = track.make_env(num_envs=20, seed=args.seed)
    collector = ResumableCollector(env, actor, frames_per_batch=20 * 5, total_frames=-1)
    policy = actor.module[0].module

    def evaluate(iteration):
        return {"return_exact": finite_horizon_return(track.mdp, policy.probs(), limit)}

    evaluation = EvaluationHook(evaluate, interval=50)
    trainer = SAILTrainer(OnPolicySource(collector, episodes_per_iteration=20), step, iterations=args.iterations,
                          hooks=[evaluation])
    try:
        trainer.train()
    finally:
        collector.shutdown()
    for h in evaluation.history:
        print(f"iteration {h['iteration']:5d}  episodes {h['episodes']:6d}  return {h['return_exact']:.3f}")


if __name__ == "__main__":
    main()
