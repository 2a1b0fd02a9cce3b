# @package _global_
# Off-policy SAIL on a gymnasium env: one collector batch per iteration into a replay buffer of
# recent frames, replay_ratio TD transitions per new frame (SegmentReplaySource).
algo:
  td_lr: 1.0e-4
  td_impl: auto
  td_compile: false
  td_cuda_graph: false
  td_minibatch: 16
  policy_lr: 1.0e-5
  policy_start_episodes: 0
  demo_batch_size: 128
  replay_ratio: 4.0
  replay_frames: 20000
  new_batches: 1
domain:
  f_hidden: [64, 64]
  num_envs: 8
  steps_per_batch: 25
trainer:
  iterations: 200
  eval_interval: 50
