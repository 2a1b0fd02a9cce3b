# @package _global_
# The noisy BipedalWalker of the paper's section 4.2 (Fig. 3):
#   sail domain=bipedal algo=supervised              behaviour cloning only
#   sail domain=bipedal algo=sail                    BC, then SAIL
#   sail domain=bipedal algo=sail mode=eval seed=1 eval.episodes=1000   the shipped checkpoints, no training
#     (they come from training seed 1; seed=1 evaluates on that run's traversals, evaluation seed 10001)
domain:
  name: bipedal
  noise_std: 0.1            # torque noise N(0, 0.1^2) ...
  noise_hold: 5             # ... held for 5 frames (HeldTorqueNoise)
  hidden: [100]             # policy 24-100-4
  activation: tanh
  exploration_std: 0.1      # SAIL's Gaussian exploration on the torques ...
  exploration_hold: 8       # ... held for 8 frames (HeldGaussianExploration)
  f_hidden: [80, 80]        # f_w: 24-80-80-|theta| (ReLU)
  f_lr: 1.0e-4              # RMSprop for f_w (paper)
  sail_policy_lr: 1.0e-6    # RMSprop for the policy during SAIL (paper)
  td_minibatch: 16          # frames per f_w step (paper)
  policy_start_episodes: 1000  # the policy moves after this many episodes (paper)
  demo_batch_size: null     # demonstrated pairs per policy step (null: the whole demonstration)
  bc_epochs: 3000           # behaviour cloning: RMSprop, batch 128 (paper) ...
  bc_batch_size: 128
  bc_lr: 1.0e-3             # ... lr 1e-3 on standardised inputs (the paper's 1e-5 underfit in a trial: 99-100% falls)
  num_envs: 16              # walkers per collector batch
  collector: async          # async: collect in a second process while learning (both cores) | local
  eval_num_envs: 16
  eval_workers: 2           # processes stepping the evaluation walkers
  train_eval_episodes: 100  # traversals per evaluation during training (fig3.png)
  eval_policies: [bc, sail, oracle]   # mode=eval: which checkpoints, e.g. domain.eval_policies=[bc]
  checkpoints:              # mode=eval reads these (defaults: the shipped seed-1 files, 15000 SAIL iterations;
                            # the seed-0 pair, 4000 iterations: ${sail_asset:walker/seed0/bc_policy.pt} etc.)
    bc: ${sail_asset:walker/bc_policy.pt}
    sail: ${sail_asset:walker/sail_policy.pt}
    oracle: ${sail_asset:walker/oracle_actor.pt}
trainer:
  iterations: 15000
  episodes_per_iteration: 1   # an iteration collects until one more episode has finished
  steps_per_batch: 50
  eval_interval: 250
  log_interval: 10
  checkpoint_interval: 500
eval:
  episodes: 1000
