# @package _global_
# GAIL on a gymnasium env (continuous actions).
domain:
  num_envs: 8
  steps_per_batch: 128        # 1024 frames per round
  disc_hidden: [64, 64]
  value_hidden: [64, 64]
algo:
  disc_steps: 4
  disc_batch: 256
trainer:
  iterations: 100
  eval_interval: 25
