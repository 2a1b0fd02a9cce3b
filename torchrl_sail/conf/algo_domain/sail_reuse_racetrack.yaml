# @package _global_
# SAIL with episode reuse on the racetrack: the supervised start; one env collects.
domain:
  init_logit_scale: 10.0
  steps_per_batch: 5
  collector: model         # model: TabularModelCollector (the MDP's arrays) | torchrl: Collector over TabularEnv
trainer:
  diagnose_interval: 0      # >0: every N iterations, the state term and f_w against the exact restart-chain
                            # gradient (StateTermDiagnostics; a dense [S, S] LU each, ~15 s here)
  diagnose_directions: 8    # random directions of the state-by-state f_w error
