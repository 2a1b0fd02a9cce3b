# @package _global_
# SAIL with episode reuse on the racetrack: the supervised start; one env collects one new episode
# per iteration; the TD update samples `replay_episodes` of the last `replay_capacity` episodes. The
# run lasts `sample_episodes` iterations (= episodes). The paper's setting is replay_capacity=20 (the
# new episode and the last 19, all of them each time); 100 reached 4.39-4.43 at 1000 episodes on
# seeds 0 and 1, against 4.02 with 20 (docs/studies/fig2_racetrack.md).
algo:
  sample_episodes: 1000    # unsupervised sample episodes (= iterations)
  replay_capacity: 100     # the last 100 episodes (the paper: 20, the new one + the last 19)
  replay_episodes: 20      # episodes sampled per TD update
domain:
  init_logit_scale: 10.0
  steps_per_batch: 5
  collector: model         # model: TabularModelCollector (the MDP's arrays) | torchrl: Collector over TabularEnv
trainer:
  diagnose_interval: 0      # >0: every N iterations, the state term and f_w against the exact restart-chain
                            # gradient (StateTermDiagnostics; a dense [S, S] LU each, ~15 s here)
  diagnose_directions: 8    # random directions of the state-by-state f_w error
