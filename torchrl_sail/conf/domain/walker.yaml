# @package _global_
# The noisy BipedalWalker of the paper's section 4.2 (Fig. 3):
#   sail domain=walker algo=bc               behaviour cloning only
#   sail domain=walker algo=sail             BC, then SAIL (its settings: algo_domain/sail_walker.yaml)
#   sail domain=walker algo=sail mode=eval seed=1 eval.episodes=1000   the shipped checkpoints, no training
#     (they come from training seed 1; seed=1 evaluates on that run's traversals, evaluation seed 10001)
domain:
  name: walker
  noise_std: 0.1            # torque noise N(0, 0.1^2) ...
  noise_hold: 5             # ... held for 5 frames (HeldTorqueNoise)
  hidden: [100]             # policy 24-100-4
  activation: tanh
  exploration_std: 0.1      # the Gaussian policy's std: SAIL's exploration noise on the torques
  bc_epochs: 3000           # behaviour cloning: RMSprop, batch 128 (paper) ...
  bc_batch_size: 128
  bc_lr: 1.0e-3             # ... lr 1e-3 on standardised inputs (the paper's 1e-5 underfit in a trial: 99-100% falls)
  bc_weight_decay: 0.0      # tuned BC: RMSprop's L2 weight decay
  bc_holdout: 0.0           # tuned BC: fraction of the demonstration (its last steps) held out; best held-out epoch kept
  bc_patience: null         # tuned BC: stop after this many epochs without a better held-out loss (needs bc_holdout > 0)
  eval_num_envs: 16
  eval_workers: 2           # processes stepping the evaluation walkers
  eval_policies: [bc, sail, oracle]   # mode=eval: which checkpoints, e.g. domain.eval_policies=[bc]
  checkpoints:              # mode=eval reads these (defaults: the shipped seed-1 files, 15000 SAIL iterations;
                            # the seed-0 pair, 4000 iterations: ${sail_asset:walker/seed0/bc_policy.pt} etc.)
    bc: ${sail_asset:walker/bc_policy.pt}
    sail: ${sail_asset:walker/sail_policy.pt}
    oracle: ${sail_asset:walker/oracle_actor.pt}
    gail: ""                # a run's gail_policy.pt (with domain.eval_policies=[gail])
    sqil: ""                # a run's sqil_policy.pt (with domain.eval_policies=[sqil])
    sail_best: ""           # a run's sail_best_policy.pt (python -m studies.best_snapshot RUN)
demos:
  path: null                # null: the shipped demonstration (scripts/make_walker_demo.py)
eval:
  episodes: 1000
