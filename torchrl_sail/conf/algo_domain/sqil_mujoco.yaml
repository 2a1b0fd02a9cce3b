# @package _global_
# SQIL on a MuJoCo env, measured on Hopper-v5 to 307k frames (docs/studies/mujoco.md): 64 frames
# and 8 SAC steps per round (one SAC step per 8 frames). One step per frame costs eight times as
# much (about 12 hours per 1M frames on 2 cores); at one per 8, Hopper-v5 from one demonstration
# reached the expert within 100k frames on every seed of the study.
domain:
  num_envs: 4
  steps_per_batch: 16         # 64 frames per round
  qvalue_hidden: [256, 256]
algo:
  updates_per_round: 8
  alpha_init: 0.1
  buffer_capacity: 1000000
trainer:
  iterations: 15625           # 1M frames
  eval_interval: 500
  checkpoint_interval: 500
