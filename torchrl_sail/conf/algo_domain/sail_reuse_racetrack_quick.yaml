# @package _global_
defaults:
  - sail_reuse_racetrack
trainer:
  eval_interval: 50
