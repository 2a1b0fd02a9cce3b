# @package _global_
# On-policy SAIL (Algorithm 1); the paper's racetrack values. Other domains' defaults:
# algo_domain/sail_<domain>.yaml (e.g. the walker's td_lr 1e-4, policy_lr 1e-6).
algo:
  name: sail
  gamma: 1.0                 # 1.0: eq. 5; < 1: eq. 6
  td_lr: 0.1                 # f_w's learning rate (tabular f: SGD per transition)
  td_lr_decay: 1.0           # multiply td_lr by this every iteration
  policy_lr: 0.01            # the policy's step size (RMSprop: about the step per parameter)
  policy_lr_decay: 1.0       # multiply policy_lr by this after every policy step (1: constant, the paper)
  policy_optimizer: rmsprop  # rmsprop (the paper) | sgd
  policy_start_episodes: 0   # the policy moves once this many episodes were collected
  demo_batch_size: null      # demonstrated pairs per policy step (null: all of them)
  episodes_per_iteration: 20 # finished episodes that end an iteration (null: one collector batch)
  state_coef: 1.0            # weight of the state term
  prior_weight: 0.0          # Gaussian prior precision (weight decay)
  trust_radius: null         # the policy stays within this L2 distance of its start (null: unbounded, the paper)
  state_support: null        # neural: weight the state term per demonstrated state by how near the agent comes to it (kernel width in demo std units; null: the paper)
  state_support_decay: 0.99  # running average of those weights (read with state_support)
  mu_mode: batch             # batch | ema
  mu_decay: 0.99
  device: cpu                # policy, f_w, mu, scores, TD and policy steps: cpu | cuda[:N]
  collector_device: null     # where collected batches are stored (null: device); envs step on the CPU
  first_state: restart       # restart (link each episode's end to the next start) | none
resume: false                # continue from <run dir>/checkpoint.pt (same hydra.run.dir)
trainer:
  iterations: 5000
  eval_interval: 100         # iterations between evaluations (0: none)
  log_interval: 10
  checkpoint_interval: 1000  # iterations between atomic checkpoints (0: none)
  select_by: null           # state_distance: also keep the policy of the training evaluation whose states are nearest the demonstrations (gym, mujoco)
  eval_episodes: null       # episodes of each training evaluation (gym, mujoco; null: min(eval.episodes, 5))
