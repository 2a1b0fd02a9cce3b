# @package _global_
# SAIL on the noisy walker: the paper's section 4.2 settings.
algo:
  td_lr: 1.0e-4               # RMSprop for f_w (paper)
  td_impl: auto              # auto: FlatMLPTD (hand-written step on flat buffers) for an MLP f | flat | autograd
  td_compile: false           # torch.compile FlatMLPTD's step (needs a C++ compiler; ~15% faster here)
  td_cuda_graph: false        # algo.device=cuda: replay FlatMLPTD's step as a CUDA graph (an error on the CPU)
  td_minibatch: 16            # frames per f_w step (paper)
  policy_lr: 1.0e-6           # RMSprop for the policy during SAIL (paper)
  policy_start_episodes: 1000 # the policy moves after this many episodes (paper)
  demo_batch_size: null
  episodes_per_iteration: 1   # an iteration collects until one more episode has finished
domain:
  exploration_hold: 8         # SAIL's Gaussian exploration held for 8 frames (HeldGaussianExploration)
  f_hidden: [80, 80]          # f_w: 24-80-80-|theta| (ReLU)
  num_envs: 16                # walkers per collector batch
  steps_per_batch: 50
  collector: sync             # sync: collector_workers processes (both cores) | async: one process beside the learner | local | ray
  collector_workers: 2        # sync / ray: processes or Ray actors, each stepping num_envs / collector_workers walkers
  ray_address: null           # ray: null = a local Ray with collector_workers CPUs; 'auto' or 'ray://host:10001' = a cluster
  train_eval_episodes: 100    # traversals per evaluation during training (fig3.png)
trainer:
  iterations: 15000
  eval_interval: 250
  log_interval: 10
  checkpoint_interval: 500
