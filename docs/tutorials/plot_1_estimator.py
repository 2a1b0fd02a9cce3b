"""
The estimator on a small MDP
============================

SAIL's central object is ``f_w(s) ~ grad_theta log d^pi(s) + c``, learned by a
temporal-difference rule from the agent's own transitions. On a small tabular MDP the exact
gradient is linear algebra, so the estimate can be checked against it. This is what
``python -m torchrl_sail.verify`` does on a file of yours.
"""

# %%
# A random 6-state, 3-action MDP and a random softmax policy.
import torch

from torchrl_sail.tabular import grad_log_stationary, random_mdp
from torchrl_sail.verify import estimate_state_dist_grad

torch.set_num_threads(1)
mdp, logits = random_mdp(6, 3, seed=0)
exact = grad_log_stationary(mdp, logits)  # [S, S*A]: one row per state, one column per logit
print(tuple(exact.shape))

# %%
# The trainer's pieces learn a table ``f`` from on-policy transitions (the restart link,
# per-transition TD, Polyak averaging, centring by ``mu``). The relative error falls with the
# number of transitions.
for transitions in (10_000, 100_000):
    estimate = estimate_state_dist_grad(mdp, logits, transitions=transitions, seed=0)
    error = (estimate.centred - exact).norm() / exact.norm()
    print(f"{transitions:>7} transitions: relative error {error:.3f}")

# %%
# The estimate is the gradient of the log state distribution: moving the logits along it
# raises ``log d^pi`` of the chosen state. Here the exact row of state 0 against a finite
# difference of the exact stationary distribution:
from torchrl_sail.tabular import stationary_distribution

direction = exact[0].view_as(logits)
eps = 1e-4
d0 = stationary_distribution(mdp, logits)[0].log()
d1 = stationary_distribution(mdp, logits + eps * direction / direction.norm())[0].log()
print(f"directional derivative {float((d1 - d0) / eps):.4f} = |row| {float(direction.norm()):.4f}")
