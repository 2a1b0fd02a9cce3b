# @package _global_
# SAIL on a gymnasium env.
algo:
  td_lr: 1.0e-4               # RMSprop for f_w
  td_impl: auto              # auto: FlatMLPTD (hand-written step on flat buffers) for an MLP f | flat | autograd
  td_compile: false           # torch.compile FlatMLPTD's step (needs a C++ compiler; ~15% faster here)
  td_cuda_graph: false        # algo.device=cuda: replay FlatMLPTD's step as a CUDA graph (an error on the CPU)
  td_minibatch: 16            # transitions per f_w step (the paper's walker)
  policy_lr: 1.0e-5           # RMSprop for the policy during SAIL
  policy_start_episodes: 0
  demo_batch_size: 128
  episodes_per_iteration: null  # an iteration is one collector batch
domain:
  f_hidden: [64, 64]          # gradient network (ReLU)
  num_envs: 8                 # parallel envs
  steps_per_batch: 25
trainer:
  iterations: 200
  eval_interval: 50
