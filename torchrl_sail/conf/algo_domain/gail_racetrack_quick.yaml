# @package _global_
# GAIL on the quick racetrack: a short budget.
defaults:
  - gail_racetrack
trainer:
  iterations: 100
  eval_interval: 25
