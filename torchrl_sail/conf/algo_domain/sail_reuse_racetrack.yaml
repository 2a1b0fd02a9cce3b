# @package _global_
# SAIL with episode reuse on the racetrack: the supervised start; one env collects.
domain:
  init_logit_scale: 10.0
  steps_per_batch: 5
  collector: model         # model: TabularModelCollector (the MDP's arrays) | torchrl: Collector over TabularEnv
