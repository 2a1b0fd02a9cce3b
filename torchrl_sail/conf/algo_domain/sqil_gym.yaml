# @package _global_
# SQIL on a gymnasium env (continuous actions).
domain:
  num_envs: 4
  steps_per_batch: 16         # 64 frames per round
  qvalue_hidden: [256, 256]
algo:
  updates_per_round: 64
trainer:
  iterations: 200
  eval_interval: 50
