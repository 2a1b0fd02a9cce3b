# RelEntIRL (Boularias, Kober & Peters 2011) from uniform-policy samples, one-hot
# state features, L1-bounded dual by subgradient ascent, then value iteration on the
# model for the learned reward (as the SAIL paper does). Scores are averaged over
# `trials` independent sample sets and bounded below by the supervised score.
name: relent_irl
sample_episodes: 1000
trials: 20
epsilon: 0.01
lr: 1.0
iterations: 500
