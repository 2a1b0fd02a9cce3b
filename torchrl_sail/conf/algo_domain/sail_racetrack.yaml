# @package _global_
# On-policy SAIL on the racetrack: its supervised start and collector.
domain:
  init_logit_scale: 10.0   # the start: softmax table with this logit on the demonstrated action
  num_envs: 20             # parallel envs of the collector
  steps_per_batch: 5       # env steps per env per collector batch (amortises TorchRL's per-call cost)
  collector: model         # model: TabularModelCollector (the MDP's arrays) | torchrl: Collector over TabularEnv
trainer:
  diagnose_interval: 0      # >0: every N iterations, the state term and f_w against the exact restart-chain
                            # gradient (StateTermDiagnostics; a dense [S, S] LU each, ~15 s here)
  diagnose_directions: 8    # random directions of the state-by-state f_w error
