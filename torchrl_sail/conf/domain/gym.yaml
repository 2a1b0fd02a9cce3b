# @package _global_
# Any gymnasium env with a demonstration file:
#   python -m torchrl_sail.demos --env Pendulum-v1 --expert torchrl_sail.demos:pendulum_swingup --out demos/pendulum
#   sail domain=gym domain.env_id=Pendulum-v1 demos.path=demos/pendulum
#   sail domain=gym domain.env_id=Pendulum-v1 mode=eval domain.checkpoints.sail=RUN_DIR/sail_policy.pt
# A run writes bc_policy.pt, <algo>_policy.pt and curve.png into its run directory.
domain:
  name: gym
  env_id: Pendulum-v1
  hidden: [64]            # policy MLP (tanh)
  policy_std: 0.3         # continuous actions: the Gaussian policy's fixed std
  bc_epochs: 300          # behaviour cloning (the supervised baseline and SAIL's start)
  bc_lr: 1.0e-3
  bc_weight_decay: 0.0      # tuned BC: RMSprop's L2 weight decay
  bc_holdout: 0.0           # tuned BC: fraction of the demonstration (its last steps) held out; best held-out epoch kept
  bc_patience: null         # tuned BC: stop after this many epochs without a better held-out loss (needs bc_holdout > 0)
  checkpoints:              # mode=eval: the policy files evaluated (the ones given; a run writes <name>_policy.pt)
    bc: ""
    sail: ""
    sail_reuse: ""
    gail: ""
    sqil: ""
demos:
  path: null              # required: demos.path=DIR
eval:
  episodes: 20
