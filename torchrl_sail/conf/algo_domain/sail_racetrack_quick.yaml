# @package _global_
# On-policy SAIL on the quick racetrack: a short budget.
defaults:
  - sail_racetrack
trainer:
  iterations: 400
  eval_interval: 50
