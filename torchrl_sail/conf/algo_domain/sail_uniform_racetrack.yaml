# @package _global_
# SAIL from fixed uniform-policy episodes on the racetrack: the supervised start.
domain:
  init_logit_scale: 10.0
