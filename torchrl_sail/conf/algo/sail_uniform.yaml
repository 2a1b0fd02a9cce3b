# @package _global_
# Off-policy SAIL, paper 4.1.2 (b): a fixed set of `sample_episodes` episodes of a
# uniformly random policy; each iteration samples `replay_episodes` of them for the
# weighted TD update, whose learning rate decays by 0.995 per iteration (paper).
algo:
  name: sail_uniform
  sample_episodes: 1000
  replay_episodes: 4
  iterations: 600          # the run's length (the decayed TD rate is ~0.05x by then)
  weights:
    mode: trace
    truncation: 10.0
    beta: 0.9
    trace_clip: 10.0
    hold: null
  gamma: 1.0
  td_lr: 0.1
  td_lr_decay: 0.995
  policy_lr: 0.01
  policy_lr_decay: 1.0       # multiply policy_lr by this after every policy step (1: constant, the paper)
  policy_optimizer: rmsprop  # rmsprop (the paper) | sgd
  demo_batch_size: null
  state_coef: 1.0
  prior_weight: 0.0
  trust_radius: null         # the policy stays within this L2 distance of its start (null: unbounded, the paper)
  state_support: null        # neural: weight the state term per demonstrated state by how near the agent comes to it (kernel width in demo std units; null: the paper)
  state_support_decay: 0.99  # running average of those weights (read with state_support)
  mu_mode: batch
  mu_decay: 0.99
  split_half: shrink        # shrink (default) | average | off (the paper): two f_w on even / odd episodes; shrink scales
                             # the policy step by their agreement (SplitHalfSAILStep)
  device: cpu                # policy, f_w, mu, scores, TD and policy steps: cpu | cuda[:N]
  collector_device: null     # where collected batches are stored (null: device); envs step on the CPU
resume: false
trainer:
  eval_interval: 100
  log_interval: 10
  checkpoint_interval: 1000
  select_by: null           # state_distance: also keep the policy of the training evaluation whose states are nearest the demonstrations (gym, mujoco)
  eval_episodes: null       # episodes of each training evaluation (gym, mujoco; null: min(eval.episodes, 5))
