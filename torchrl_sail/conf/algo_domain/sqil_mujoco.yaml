# @package _global_
# SQIL on a MuJoCo env: a starting point, not tuned. 64 frames and 64 SAC steps per round
# (one SAC step per frame).
domain:
  num_envs: 4
  steps_per_batch: 16         # 64 frames per round
  qvalue_hidden: [256, 256]
algo:
  updates_per_round: 64
  alpha_init: 0.1
  buffer_capacity: 1000000
trainer:
  iterations: 15625           # 1M frames
  eval_interval: 500
  checkpoint_interval: 500
