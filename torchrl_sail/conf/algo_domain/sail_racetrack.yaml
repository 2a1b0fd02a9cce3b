# @package _global_
# On-policy SAIL on the racetrack: its supervised start and collector.
domain:
  init_logit_scale: 10.0   # the start: softmax table with this logit on the demonstrated action
  num_envs: 20             # parallel envs of the collector
  steps_per_batch: 5       # env steps per env per collector batch (amortises TorchRL's per-call cost)
  collector: model         # model: TabularModelCollector (the MDP's arrays) | torchrl: Collector over TabularEnv
