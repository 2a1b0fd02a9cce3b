# @package _global_
# The paper's racetrack (section 4.1): 7425 grid states + 1 terminal, 5 actions.
domain:
  name: racetrack
  oracle_gamma: 0.99
  track:               # RacetrackConfig fields (paper bounds by default)
    max_steps: 500     # step limit (truncation); the paper sets none
trainer:
  iterations: 5000
  episodes_per_iteration: 20
