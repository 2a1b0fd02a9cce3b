seed: 2
mode: train
demos:
  path: null
eval:
  episodes: 64
  seed: null
trainer:
  progress: true
  iterations: 4000
  eval_interval: 250
  log_interval: 10
  checkpoint_interval: 250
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
  steps_per_batch: 16
  collector: local
  collector_workers: 2
  ray_address: null
  train_eval_episodes: 32
  qvalue_hidden:
  - 256
  - 256
algo:
  name: sqil
  start: bc
  batch_size: 256
  updates_per_round: 16
  buffer_capacity: 300000
  lr: 0.0003
  actor_lr: 0.0003
  bc_weight: 100
  gamma: 0.99
  tau: 0.005
  alpha_init: 0.1
  critic_warmup_steps: 2560
  device: cpu
  collector_device: null
resume: false
