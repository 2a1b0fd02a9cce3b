seed: 0
mode: train
demos:
  path: null
eval:
  episodes: 64
  seed: null
trainer:
  progress: true
  iterations: 1400
  eval_interval: 50
  log_interval: 10
  checkpoint_interval: 50
logger:
  backend: csv
  project: torchrl-sail
  exp_name: sail
domain:
  name: walker
  noise_std: 0.1
  noise_hold: 5
  hidden:
  - 100
  activation: tanh
  exploration_std: 0.1
  bc_epochs: 3000
  bc_batch_size: 128
  bc_lr: 0.001
  bc_weight_decay: 0.0
  bc_holdout: 0.0
  bc_patience: null
  eval_num_envs: 16
  eval_workers: 2
  eval_policies:
  - bc
  - sail
  - oracle
  checkpoints:
    bc: ${sail_asset:walker/bc_policy.pt}
    sail: ${sail_asset:walker/sail_policy.pt}
    oracle: ${sail_asset:walker/oracle_actor.pt}
    gail: ''
    sqil: ''
    sail_best: ''
  exploration_hold: 1
  num_envs: 16
  steps_per_batch: 256
  collector: local
  collector_workers: 2
  ray_address: null
  train_eval_episodes: 32
  disc_hidden:
  - 100
  - 100
  value_hidden:
  - 64
  - 64
algo:
  name: gail
  start: scratch
  reward: logit
  disc_steps: 16
  disc_batch: 512
  disc_lr: 0.0003
  grad_penalty: 0.0
  ppo_epochs: 10
  ppo_minibatch: 512
  policy_lr: 0.0003
  clip_epsilon: 0.2
  entropy_coef: 0.0
  critic_coef: 0.5
  max_grad_norm: 0.5
  gamma: 0.99
  lmbda: 0.95
  critic_warmup_rounds: 0
  device: cpu
  collector_device: null
resume: true
