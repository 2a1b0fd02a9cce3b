# @package _global_
# Off-policy SAIL on recent data of the current policy (paper 4.1.2 a), with truncated importance
# weights and an emphatic trace. What is replayed depends on the domain:
#   racetrack (algo_domain/sail_reuse_racetrack.yaml): whole episodes; one new episode per iteration
#   walker, gym (algo_domain/sail_reuse_<domain>.yaml): rows of recent frames; one collector batch
#     per iteration, replay_ratio TD transitions per new frame (SegmentReplaySource)
algo:
  name: sail_reuse
  weights:
    mode: trace            # trace | rho | none
    truncation: 10.0       # c: rho truncated at c
    beta: 0.9              # trace decay
    trace_clip: 10.0       # upper clip of the trace F (null: none)
    hold: null             # held exploration: one ratio per block of this many frames in the trace (null: per frame)
  gamma: 1.0
  td_lr: 0.1
  td_lr_decay: 1.0
  policy_lr: 0.01
  policy_lr_decay: 1.0       # multiply policy_lr by this after every policy step (1: constant, the paper)
  policy_optimizer: rmsprop  # rmsprop (the paper) | sgd
  policy_start_episodes: 0
  demo_batch_size: null
  state_coef: 1.0
  prior_weight: 0.0
  behavior_epsilon: 0.0      # tabular: collect with (1 - eps) pi + eps uniform (0: pi itself, the paper)
  trust_radius: null         # the policy stays within this L2 distance of its start (null: unbounded, the paper)
  state_support: null        # neural: weight the state term per demonstrated state by how near the agent comes to it (kernel width in demo std units; null: the paper)
  state_support_decay: 0.99  # running average of those weights (read with state_support)
  mu_mode: batch
  mu_decay: 0.99
  device: cpu                # policy, f_w, mu, scores, TD and policy steps: cpu | cuda[:N]
  collector_device: null     # where collected batches are stored (null: device); envs step on the CPU
resume: false
trainer:
  eval_interval: 100
  log_interval: 10
  checkpoint_interval: 1000
  select_by: null           # state_distance: also keep the policy of the training evaluation whose states are nearest the demonstrations (gym, mujoco)
  eval_episodes: null       # episodes of each training evaluation (gym, mujoco; null: min(eval.episodes, 5))
