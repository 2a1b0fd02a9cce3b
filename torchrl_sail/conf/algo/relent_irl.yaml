# @package _global_
# RelEntIRL (Boularias, Kober & Peters 2011) from uniform-policy samples, one-hot
# state features, L1-bounded dual by subgradient ascent, then value iteration on the
# model for the learned reward (as the SAIL paper does). Returns are averaged over
# `trials` independent sample sets and bounded below by the supervised return, per trial.
# The values below were tuned on sample seeds 1000-1003 (see baselines/relent_irl.py).
# Tabular domains only.
algo:
  name: relent_irl
  sample_episodes: 1000
  trials: 20
  epsilon: 0.1        # L1 bound of the dual
  lr: 1.0             # subgradient step, decayed as lr / sqrt(k + 1)
  iterations: 1000
  discount: 0.9       # per-step discount of the feature counts
  paired_samples: true   # trial j: the uniform episodes of seed + 777 + 1000003 j (trial 0 = sail_uniform's set)
