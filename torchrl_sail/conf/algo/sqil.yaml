# @package _global_
# SQIL (Reddy, Dragan & Levine 2020): TorchRL's SACLoss, reward 1 on demonstration transitions
# and 0 on the agent's own, half of each batch from each. The actor is the domain's Gaussian
# actor with a learned scale. Per-domain defaults: algo_domain/sqil_<domain>.yaml.
algo:
  name: sqil
  start: bc                # bc: from the BC policy (its scale then learned) | scratch: the untrained actor
  batch_size: 256          # per SAC step: 128 demonstrated (reward 1) + 128 collected (reward 0)
  updates_per_round: 64    # SAC steps per collector batch
  buffer_capacity: 1000000 # the agent's replay buffer (TorchRL LazyTensorStorage)
  lr: 3.0e-4               # Adam: Q networks, temperature (and the actor without actor_lr)
  actor_lr: null           # Adam for the actor (null: lr)
  bc_weight: 0.0           # SQIL + BC: bc_weight * ||mu(s) - a||^2 on the demonstrated half in the actor's loss (0: SQIL)
  gamma: 0.99
  tau: 0.005               # target networks' soft-update rate
  alpha_init: 1.0          # SAC's initial temperature
  critic_warmup_steps: 0   # the first SAC steps train only the Q networks (protects a BC start)
  device: cpu           # the actor, critics and updates: cpu | cuda[:N]
  collector_device: null  # where collected batches are stored (null: device); envs step on the CPU
resume: false
trainer:
  iterations: 100          # rounds: one collector batch and updates_per_round SAC steps each
  eval_interval: 10
  log_interval: 10
  checkpoint_interval: 100
  select_by: null           # state_distance: also keep the policy of the training evaluation whose states are nearest the demonstrations (gym, mujoco)
  eval_episodes: null       # episodes of each training evaluation (gym, mujoco; null: min(eval.episodes, 5))
