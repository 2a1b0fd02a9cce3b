seed: 1
mode: train
demos:
  path: null
eval:
  episodes: 64
  seed: null
trainer:
  progress: true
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
  bc_holdout: 0.1
  bc_patience: 300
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
algo:
  name: bc
