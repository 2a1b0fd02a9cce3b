# @package _global_
# The racetrack with a short budget: what `sail` with no overrides runs
# (its SAIL budget: algo_domain/*_racetrack_quick.yaml).
defaults:
  - racetrack
eval:
  episodes: 500
