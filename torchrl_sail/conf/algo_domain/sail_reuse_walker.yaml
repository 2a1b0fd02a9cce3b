# @package _global_
# Off-policy SAIL on the noisy walker: each iteration one collector batch of
# num_envs x steps_per_batch = 8 x 48 = 384 new frames goes into a replay buffer of the last
# replay_frames frames, and f_w takes replay_ratio = 4 TD transitions per new frame (1536 per
# iteration; on-policy SAIL takes its ~1520 new frames once). 14800 iterations are 5.68M frames,
# a quarter of on-policy SAIL's 22.8M, with as many TD transitions and about as many policy steps.
# Weights: the policy's Gaussian marginal over the behaviour's, truncated, with the emphatic trace
# (algo.weights); they restart at each replayed row (48 frames of one walker). The exploration noise
# is held for 8 frames, so the trace takes one ratio per held block (weights.hold; the per-frame
# trace over-corrects on an exact tabular analogue: benchmarks/held_exploration_weights.py).
algo:
  weights:
    hold: ${domain.exploration_hold}
  td_lr: 1.0e-4               # RMSprop for f_w (paper)
  td_impl: auto              # auto: FlatMLPTD for an MLP f | flat | autograd
  td_compile: false
  td_cuda_graph: false
  td_minibatch: 16            # frames per f_w step (paper)
  policy_lr: 1.0e-6           # RMSprop for the policy (paper)
  policy_start_episodes: 250  # f_w's warm-up: about the TD transitions of on-policy SAIL's 1000 episodes
  demo_batch_size: null
  replay_ratio: 4.0           # TD transitions per new frame
  replay_frames: 100000       # frames kept (about 260 iterations)
  new_batches: 1              # collector batches per iteration
domain:
  exploration_hold: 8         # SAIL's Gaussian exploration held for 8 frames (HeldGaussianExploration)
  f_hidden: [80, 80]          # f_w: 24-80-80-|theta| (ReLU)
  num_envs: 8                 # walkers per collector batch
  steps_per_batch: 48
  collector: async            # one collector process beside the learner (TD dominates here)
  collector_workers: 1
  ray_address: null
  train_eval_episodes: 100    # traversals per evaluation during training
trainer:
  iterations: 14800
  eval_interval: 250
  log_interval: 10
  checkpoint_interval: 500
