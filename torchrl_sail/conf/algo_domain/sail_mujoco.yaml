# @package _global_
# On-policy SAIL on a MuJoCo env. One iteration is one collector batch of num_envs x steps_per_batch
# = 8 x 64 = 512 frames. policy_lr as sail_reuse's (measured there, docs/studies/mujoco.md: at 1e-5 the
# policy's RMSprop steps undo a BC start from one demonstration); on-policy SAIL itself is not measured here.
algo:
  td_lr: 1.0e-4               # RMSprop for f_w
  td_impl: auto               # auto: FlatMLPTD for an MLP f | flat | autograd
  td_compile: false
  td_cuda_graph: false
  td_minibatch: 16            # transitions per f_w step
  policy_lr: 1.0e-6           # RMSprop for the policy
  policy_start_episodes: 0
  demo_batch_size: 256
  episodes_per_iteration: null  # an iteration is one collector batch
  trust_radius: null          # L2 bound on the policy's distance from its BC start (null: unbounded, the paper)
domain:
  f_hidden: [64, 64]          # f_w: 11 -> 64 -> 64 -> |theta| (ReLU)
  num_envs: 8
  steps_per_batch: 64
trainer:
  iterations: 2000            # 1.02M frames
  eval_interval: 50
  checkpoint_interval: 100
