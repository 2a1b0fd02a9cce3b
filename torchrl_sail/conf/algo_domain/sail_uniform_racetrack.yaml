# @package _global_
# SAIL from fixed uniform-policy episodes on the racetrack: the supervised start.
domain:
  init_logit_scale: 10.0
trainer:
  diagnose_interval: 0      # >0: every N iterations, the state term and f_w against the exact restart-chain
                            # gradient (StateTermDiagnostics; a dense [S, S] LU each, ~15 s here)
  diagnose_directions: 8    # random directions of the state-by-state f_w error
