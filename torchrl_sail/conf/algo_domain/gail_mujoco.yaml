# @package _global_
# GAIL on a MuJoCo env: a starting point, not tuned. PPO in the style of the common MuJoCo
# defaults (2048-frame rounds, 10 epochs, minibatches of 64), several discriminator steps a round.
domain:
  num_envs: 8
  steps_per_batch: 256        # 2048 frames per round
  disc_hidden: [64, 64]
  value_hidden: [64, 64]
algo:
  reward: survival            # -log(1 - D) >= 0, as imitation's GAIL; with logit (log D - log(1 - D)) Hopper learnt to fall at once
  disc_steps: 4
  disc_batch: 256
  disc_lr: 3.0e-4
  ppo_epochs: 10
  ppo_minibatch: 64
  policy_lr: 3.0e-4
trainer:
  iterations: 500             # 1.02M frames
  eval_interval: 25
  checkpoint_interval: 50
