# @package _global_
# GAIL on the racetrack: a tabular discriminator and value, the tabular softmax
# policy from SAIL's supervised start, on the same 100 demonstrations, and SAIL's frame budget:
# 1150 rounds x 20 envs x 50 steps = 1.15M frames (SAIL's 5000 iterations x 20 episodes used 1.149M).
domain:
  init_logit_scale: 10.0   # the supervised start, as SAIL's
  num_envs: 20
  steps_per_batch: 50      # 1000 frames per round
  collector: model
algo:
  disc_steps: 4
  disc_batch: 500
  disc_lr: 0.01
  ppo_epochs: 4
  ppo_minibatch: 250
  policy_lr: 0.01
  entropy_coef: 0.0
trainer:
  iterations: 1150
  eval_interval: 50
  log_interval: 10
  checkpoint_interval: 250
