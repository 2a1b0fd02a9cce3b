# @package _global_
# Off-policy SAIL on a MuJoCo env. Each iteration one collector batch of 8 x 64 = 512 new frames goes
# into a replay buffer of the last replay_frames frames, and f_w takes replay_ratio TD transitions per
# new frame. policy_lr 1e-6 is measured on Hopper-v5 (docs/studies/mujoco.md): at 1e-5 the policy's
# RMSprop steps undo a BC start from one demonstration within 50 iterations, even with the state term off.
algo:
  td_lr: 1.0e-4
  td_impl: auto
  td_compile: false
  td_cuda_graph: false
  td_minibatch: 16
  policy_lr: 1.0e-6           # RMSprop for the policy (the paper's walker rate)
  policy_start_episodes: 0
  demo_batch_size: 256
  replay_ratio: 4.0           # TD transitions per new frame
  replay_frames: 50000        # frames kept (about 100 iterations)
  new_batches: 1
  trust_radius: null          # L2 bound on the policy's distance from its BC start (null: unbounded, the paper)
domain:
  f_hidden: [64, 64]
  num_envs: 8
  steps_per_batch: 64
trainer:
  iterations: 2000            # 1.02M frames
  eval_interval: 50
  checkpoint_interval: 100
