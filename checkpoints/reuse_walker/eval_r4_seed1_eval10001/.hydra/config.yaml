seed: 1
mode: eval
demos:
  path: null
eval:
  episodes: 1000
  seed: null
trainer:
  progress: true
  iterations: 15000
  eval_interval: 250
  log_interval: 10
  checkpoint_interval: 500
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
  checkpoints:
    bc: /work/main/runs/reuse_walker/r4_seed1/bc_policy.pt
    sail: /work/main/runs/reuse_walker/r4_seed1/sail_policy.pt
    oracle: ${sail_asset:walker/oracle_actor.pt}
    gail: ''
    sqil: ''
  exploration_hold: 8
  f_hidden:
  - 80
  - 80
  num_envs: 16
  steps_per_batch: 50
  collector: sync
  collector_workers: 2
  ray_address: null
  train_eval_episodes: 100
algo:
  name: sail
  gamma: 1.0
  td_lr: 0.0001
  td_lr_decay: 1.0
  policy_lr: 1.0e-06
  policy_start_episodes: 1000
  demo_batch_size: null
  episodes_per_iteration: 1
  state_coef: 1.0
  prior_weight: 0.0
  mu_mode: batch
  mu_decay: 0.99
  device: cpu
  collector_device: null
  first_state: restart
  td_impl: auto
  td_compile: false
  td_minibatch: 16
resume: false
