# @package _global_
# GAIL (Ho & Ermon 2016): TorchRL's GAILLoss for the discriminator D(s, a), ClipPPOLoss with GAE
# for the policy, SAIL's actor architecture. Per-domain defaults (budget, networks, collector):
# algo_domain/gail_<domain>.yaml.
algo:
  name: gail
  start: bc             # bc: from the supervised policy SAIL starts from | scratch: the untrained actor
  reward: logit         # logit: log D - log(1 - D) | survival: -log(1 - D), never negative (a survival bonus)
  disc_steps: 1         # discriminator steps per round
  disc_batch: 256       # demonstrated pairs (and as many collected ones) per discriminator step
  disc_lr: 3.0e-4       # Adam
  grad_penalty: 0.0     # gradient-penalty weight (0: none; neural domains only)
  ppo_epochs: 4
  ppo_minibatch: 256
  policy_lr: 3.0e-4     # Adam, actor and critic
  clip_epsilon: 0.2
  entropy_coef: 0.0
  critic_coef: 0.5
  max_grad_norm: 0.5
  gamma: 0.99           # GAE
  lmbda: 0.95
  critic_warmup_rounds: 0  # the first rounds' PPO epochs train only the critic (protects a BC start)
  device: cpu           # the actor, critics and updates: cpu | cuda[:N]
  collector_device: null  # where collected batches are stored (null: device); envs step on the CPU
resume: false           # continue from <run dir>/checkpoint.pt (same hydra.run.dir)
trainer:
  iterations: 100       # rounds: one collector batch each
  eval_interval: 10     # rounds between evaluations (0: none)
  log_interval: 10
  checkpoint_interval: 100
  select_by: null           # state_distance: also keep the policy of the training evaluation whose states are nearest the demonstrations (gym, mujoco)
  eval_episodes: null       # episodes of each training evaluation (gym, mujoco; null: min(eval.episodes, 5))
