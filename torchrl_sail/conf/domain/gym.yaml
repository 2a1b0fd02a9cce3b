# @package _global_
# Any gymnasium env with a demonstration file:
#   sail domain=gym domain.env_id=Pendulum-v1 demos.path=demos/pendulum
# (scripts/make_gym_demos.py makes demonstrations for Pendulum-v1 and LunarLander-v3)
domain:
  name: gym
  env_id: Pendulum-v1
  hidden: [64]            # policy MLP (tanh)
  policy_std: 0.3         # continuous: fixed exploration std of the Gaussian policy
  f_hidden: [64, 64]      # gradient network (ReLU)
  f_lr: 1.0e-4            # RMSprop for f_w
  sail_policy_lr: 1.0e-5  # RMSprop for the policy during SAIL
  td_minibatch: 16        # transitions per f_w step (the paper's walker)
  demo_batch_size: 128
  policy_start_episodes: 0
  bc_epochs: 300          # behaviour cloning (the supervised baseline and SAIL's start)
  bc_lr: 1.0e-3
trainer:
  iterations: 200
  episodes_per_iteration: 8   # parallel envs; an iteration is one collector batch
  steps_per_batch: 25
  eval_interval: 50
eval:
  episodes: 20
