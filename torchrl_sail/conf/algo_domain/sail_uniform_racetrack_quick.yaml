# @package _global_
defaults:
  - sail_uniform_racetrack
trainer:
  eval_interval: 50
