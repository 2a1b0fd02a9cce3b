# @package _global_
# The racetrack with a short budget: what `sail` with no overrides runs.
domain:
  name: racetrack
  oracle_gamma: 0.99
  track:
    max_steps: 500
trainer:
  iterations: 400
  episodes_per_iteration: 20
  eval_interval: 50
eval:
  episodes: 500
