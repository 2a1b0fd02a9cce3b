# @package _global_
# MuJoCo locomotion: the gym domain (domain/gym.yaml, whose options it keeps) on a MuJoCo env with the
# shipped demonstrations, standardised inputs and the normalised return:
#   sail domain=mujoco domain.env_id=Hopper-v5 algo=sail_reuse demos=hopper_1   (hopper_4, hopper_25)
#   sail domain=mujoco domain.env_id=Hopper-v5 mode=eval domain.checkpoints.sail=RUN_DIR/sail_policy.pt
# Per-algorithm settings: algo_domain/<algo>_mujoco.yaml. These values are a starting point, not tuned.
defaults:
  - gym
  - _self_
domain:
  name: mujoco
  env_id: Hopper-v5
  hidden: [64, 64]          # policy MLP (tanh): Hopper's 11 -> 64 -> 64 -> 3, |theta| = 5123
  policy_std: 0.3           # the Gaussian policy's fixed std (actions in [-1, 1])
  obs_norm: true            # standardise the policy's and f_w's input by the demonstrated states' mean and std
  bc_epochs: 300            # behaviour cloning: the BC baseline and the start of SAIL, GAIL and SQIL
  bc_lr: 1.0e-3             # behaviour cloning's learning rate
  expert_return: null       # the normalised return's expert return (null: the shipped evaluation of env_id)
  random_return: null       # the normalised return's random return (null: the shipped evaluation of env_id)
eval:
  episodes: 20              # evaluation episodes per policy (at eval.seed; null: seed + 10000)
