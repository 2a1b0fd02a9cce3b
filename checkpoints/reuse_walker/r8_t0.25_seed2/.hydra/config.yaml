seed: 2
mode: train
demos:
  path: null
eval:
  episodes: 100
  seed: null
trainer:
  progress: true
  eval_interval: 1000
  log_interval: 10
  checkpoint_interval: 500
  iterations: 14800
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
  exploration_hold: 8
  f_hidden:
  - 80
  - 80
  num_envs: 4
  steps_per_batch: 48
  collector: async
  collector_workers: 1
  ray_address: null
  train_eval_episodes: 100
algo:
  name: sail_reuse
  weights:
    mode: trace
    truncation: 10.0
    beta: 0.9
    trace_clip: 10.0
    hold: ${domain.exploration_hold}
  gamma: 1.0
  td_lr: 0.0001
  td_lr_decay: 1.0
  policy_lr: 1.0e-06
  policy_start_episodes: 250
  demo_batch_size: null
  state_coef: 1.0
  prior_weight: 0.0
  behavior_epsilon: 0.0
  trust_radius: 0.25
  mu_mode: batch
  mu_decay: 0.99
  device: cpu
  collector_device: null
  td_impl: auto
  td_compile: false
  td_cuda_graph: false
  td_minibatch: 16
  replay_ratio: 8
  replay_frames: 100000
  new_batches: 1
resume: false
