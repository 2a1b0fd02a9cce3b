# Off-policy SAIL, paper 4.1.2 (b): a fixed set of `sample_episodes` episodes of a
# uniformly random policy; each iteration samples `replay_episodes` of them for the
# weighted TD update, whose learning rate decays by 0.995 per iteration (paper).
name: sail_uniform
sample_episodes: 1000
replay_episodes: 4
iterations: 600          # overrides trainer.iterations (the decayed TD rate is ~0.05x by then)
weights:
  mode: trace
  truncation: 10.0
  beta: 0.9
  trace_clip: 10.0
gamma: 1.0
td_lr: 0.1
td_lr_decay: 0.995
policy_lr: 0.01
state_coef: 1.0
prior_weight: 0.0
mu_mode: batch
mu_decay: 0.99
first_state: wrap
init_logit_scale: 10.0
