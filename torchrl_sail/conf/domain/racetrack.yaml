# @package _global_
# The paper's racetrack (section 4.1): 7425 grid states + 1 terminal, 5 actions.
#   sail domain=racetrack algo=sail mode=eval   the shipped policies' exact returns, no training (seconds)
# SAIL's pieces on it (supervised start, collector) are in algo_domain/*_racetrack.yaml.
domain:
  name: racetrack
  oracle_gamma: 0.99   # discount of the oracle's value iteration
  track:               # RacetrackConfig fields: the paper's track (see torchrl_sail/envs/racetrack.py)
    width: 33          # grid: x in 0..width-1, y in 0..height-1
    height: 9
    max_speed: 2       # velocities in [-max_speed, max_speed]
    fail_prob_fast: 0.8   # a non-keep action fails with this probability at max speed ...
    fail_prob_slow: 0.1   # ... and with this one otherwise
    start: [1, 6]
    off_x_min: 0       # off-track: x <= off_x_min, y <= off_y_min, x > off_x_max, y > off_y_max,
    off_y_min: 0       # and the inner rectangle inner_x[0] < x < inner_x[1], inner_y[0] < y < inner_y[1]
    off_x_max: 31
    off_y_max: 6
    inner_x: [2, 31]
    inner_y: [2, 6]
    off_track_penalty: -0.1
    finish_reward: 5.0
    wrong_way_penalty: -5.0
    finish_x_max: 3    # the finish columns: x < finish_x_max (landing x) ...
    finish_y: 5        # ... between rows finish_y and finish_y + 1
    off_track_finish_ends: false
    max_steps: 500     # step limit (truncation); the paper sets none
  eval_policies: [supervised, sail, gail, dagger, optimal]   # mode=eval: which policies (supervised, optimal: rebuilt)
  checkpoints:         # mode=eval reads these: the best seed of each method in the peers study (docs/studies/peers.md)
    sail: ${sail_asset:racetrack/sail_policy.pt}
    gail: ${sail_asset:racetrack/gail_policy.pt}
    dagger: ${sail_asset:racetrack/dagger_policy.pt}
demos:
  episodes: 100        # oracle episodes to generate when demos.path is null
  seed: 0
