# @package _global_
# Off-policy SAIL, paper 4.1.2 (a): one new episode per iteration, the TD update
# samples `replay_episodes` of the last `replay_capacity` episodes, with truncated
# importance weights and an emphatic trace. The run lasts `sample_episodes`
# iterations (= episodes). The paper's setting is replay_capacity=20 (the new
# episode and the last 19, all of them each time); 100 reached 4.39-4.43 at 1000
# episodes on seeds 0 and 1, against 4.02 with 20 (README, Fig. 2).
algo:
  name: sail_reuse
  sample_episodes: 1000    # unsupervised sample episodes (= iterations)
  replay_capacity: 100     # the last 100 episodes (the paper: 20, the new one + the last 19)
  replay_episodes: 20      # episodes sampled per TD update
  weights:
    mode: trace            # trace | rho | none
    truncation: 10.0       # c: rho truncated at c
    beta: 0.9              # trace decay
    trace_clip: 10.0       # upper clip of the trace F (null: none)
  gamma: 1.0
  td_lr: 0.1
  td_lr_decay: 1.0
  policy_lr: 0.01
  policy_start_episodes: 0
  demo_batch_size: null
  state_coef: 1.0
  prior_weight: 0.0
  mu_mode: batch
  mu_decay: 0.99
  device: cpu                # policy, f_w, mu, scores, TD and policy steps: cpu | cuda[:N]
  collector_device: null     # where collected batches are stored (null: device); envs step on the CPU
resume: false
trainer:
  eval_interval: 100
  log_interval: 10
  checkpoint_interval: 1000
