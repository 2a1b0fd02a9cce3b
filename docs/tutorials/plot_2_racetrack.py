"""
SAIL on the racetrack through the Python API
============================================

The paper's racetrack (7426 states, 5 actions), 100 oracle demonstrations, and Algorithm 1
wired from the package's pieces: a collector source, a :class:`~torchrl_sail.trainer.SAILStep`
(per-transition tabular TD on :class:`~torchrl_sail.objectives.StateDistGradLoss`, ``mu``,
RMSprop on :class:`~torchrl_sail.objectives.SAILLoss`) and an evaluation hook that
computes the policy's exact expected return. A few iterations only (the full run,
``sail domain=racetrack algo=sail``, takes 5000; see the Fig. 1 study page).
"""

# %%
import warnings

# Library notices that say nothing about this script: torch's beta note on the sparse CSR
# matrices the exact return is computed with, and TorchRL's note on transforms it will add to
# collectors in a later version.
warnings.filterwarnings("ignore", message=".*missing transforms required by the policy")

import matplotlib.pyplot as plt
import torch

from torchrl_sail.baselines import tabular_supervised_logits, tabular_supervised_policy
from torchrl_sail.domains.racetrack import oracle_demonstrations
from torchrl_sail.envs import make_racetrack, optimal_policy
from torchrl_sail.modules import make_tabular_actor, make_tabular_grad_net
from torchrl_sail.objectives import SAILLoss, StateDistGradLoss
from torchrl_sail.tabular import finite_horizon_return
from torchrl_sail.trainer import EvaluationHook, OnPolicySource, ResumableCollector, SAILStep, SAILTrainer
from torchrl_sail.updaters import SequentialTabularTD, StateDistMean

torch.set_num_threads(1)
torch.manual_seed(0)

# %%
# The track, its optimal policy (value iteration) and the demonstrations.
track = make_racetrack()
S, A, limit = track.mdp.num_states, track.num_actions, track.config.max_steps
oracle, _ = optimal_policy(track, gamma=0.99)
demos = oracle_demonstrations(track, oracle, episodes=100, seed=0)
supervised, _ = tabular_supervised_policy(demos, S, A)
optimal = finite_horizon_return(track.mdp, torch.nn.functional.one_hot(oracle, A).double(), limit)
print(f"{demos.shape[0]} demonstrated steps; exact return: optimal {optimal:.3f}, "
      f"supervised {finite_horizon_return(track.mdp, supervised, limit):.3f}")

# %%
# SAIL's pieces. The policy starts from the supervised softmax table; ``f`` is a table with
# one row per state and one column per policy logit.
actor = make_tabular_actor(S, A, tabular_supervised_logits(demos, S, A, logit_scale=10.0))
f = make_tabular_grad_net(S, S * A)
objective = SAILLoss(actor, f, state_dist_mean=StateDistMean(f))
td = SequentialTabularTD(StateDistGradLoss(f, actor, gamma=1.0), lr=0.1)
step = SAILStep(td, objective, torch.optim.RMSprop(objective.parameters(), lr=0.01), demos, grad_net=f)
collector = ResumableCollector(track.make_env(num_envs=20, seed=0), actor, frames_per_batch=100, total_frames=-1)
policy = actor.module[0].module  # the softmax table


def evaluate(iteration):
    return {"return_exact": finite_horizon_return(track.mdp, policy.probs(), limit)}


evaluation = EvaluationHook(evaluate, interval=10)
trainer = SAILTrainer(OnPolicySource(collector, episodes_per_iteration=20), step, iterations=40, hooks=[evaluation])
try:
    trainer.train()
finally:
    collector.shutdown()

# %%
# The exact expected return climbs from the start's towards the optimal policy's.
its = [h["iteration"] for h in evaluation.history]
ret = [h["return_exact"] for h in evaluation.history]
for i, r in zip(its, ret):
    print(f"iteration {i:3d}: exact return {r:.3f}")
fig, ax = plt.subplots(figsize=(5, 3))
ax.plot(its, ret, marker="o", label="SAIL")
ax.axhline(optimal, color="k", linestyle="--", label="optimal")
ax.set_xlabel("iteration (20 episodes each)")
ax.set_ylabel("exact expected return")
ax.legend()
fig.tight_layout()
