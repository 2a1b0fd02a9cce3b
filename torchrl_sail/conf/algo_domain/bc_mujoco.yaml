# @package _global_
# Behaviour cloning on a MuJoCo env: a starting point, not tuned. The default BC (full fit, no
# hold-out); the tuned-BC knobs (weight decay, a held-out tail with early stopping) are off here.
domain:
  bc_epochs: 300
  bc_lr: 1.0e-3
  bc_weight_decay: 0.0
  bc_holdout: 0.0
  bc_patience: null
