# @package _global_
# GAIL on the noisy walker, near the settings the `imitation` project publishes for its Walker
# benchmark (several discriminator steps per round, large demonstration batches, standardised
# inputs, large PPO batches), within SAIL's frame budget (22.8M frames).
domain:
  exploration_hold: 1         # i.i.d. Gaussian exploration (PPO's sampling), std domain.exploration_std
  num_envs: 16
  steps_per_batch: 256        # 4096 frames per round
  collector: sync
  collector_workers: 2
  ray_address: null
  train_eval_episodes: 50
  disc_hidden: [100, 100]
  value_hidden: [64, 64]
algo:
  disc_steps: 16
  disc_batch: 512
  disc_lr: 3.0e-4
  ppo_epochs: 10
  ppo_minibatch: 512
  policy_lr: 3.0e-4
trainer:
  iterations: 5500            # 22.5M frames (SAIL's budget): CPU-hours, like SAIL's run
  eval_interval: 100
  log_interval: 10
  checkpoint_interval: 50
