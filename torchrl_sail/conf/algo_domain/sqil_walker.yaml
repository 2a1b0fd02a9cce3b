# @package _global_
# SQIL on the noisy walker: 256 frames and 64 SAC steps per round (a replay ratio of 1/4).
domain:
  exploration_hold: 1         # the actor's own i.i.d. Gaussian sampling
  num_envs: 16
  steps_per_batch: 16         # 256 frames per round
  collector: sync
  collector_workers: 2
  ray_address: null
  train_eval_episodes: 50
  qvalue_hidden: [256, 256]
algo:
  alpha_init: 0.1
  buffer_capacity: 300000     # the last 300k agent transitions (a checkpoint holds them: about 70 MB)
trainer:
  iterations: 20000           # 5.1M frames and 1.28M SAC steps; untuned (the peers study,
                              # docs/studies/peers.md, has its runs)
  eval_interval: 500
  log_interval: 10
  checkpoint_interval: 500
