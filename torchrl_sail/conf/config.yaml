# torchrl-sail: the command line picks domain and algorithm, e.g.
#   sail                                   short racetrack SAIL run (default)
#   sail domain=racetrack algo=sail        the paper's setting (5000 iterations)
#   sail domain=racetrack algo=bc          the supervised baseline only
#   sail domain=walker algo=sail           the noisy BipedalWalker: BC, then SAIL
#
# Where options live (the typed schema with every option: torchrl_sail/config.py):
#   domain/       the env, networks, evaluation, supervised (BC) start; eval.episodes, demos.*
#   algo/         every SAIL knob (algo.*), and for the SAIL variants the loop (trainer.*) and resume
#   algo_domain/  <algo>_<domain>.yaml: a pair's own defaults (the walker's td_lr 1e-4, ...) and the
#                 domain options only that algorithm uses (f_w's network, the collector)
# An option nothing reads on the chosen domain x algo does not exist there: Hydra refuses it.
defaults:
  - _self_
  - domain: racetrack_quick
  - algo: sail
  - optional algo_domain: ${algo}_${domain}
  - demos: null                 # demos=NAME: a shipped demonstration set (conf/demos/, e.g. hopper_1)
  - override hydra/help: sail   # sail --help (conf/hydra/help/sail.yaml)

seed: 0
mode: train            # train | eval (eval: domains with shipped checkpoints, the walker)

demos:
  path: null           # a demonstration dataset (see the domain's file)

eval:
  episodes: 1000       # evaluation episodes per policy
  seed: null           # evaluation seed (null: seed + 10000, the training run's own episodes; e.g. 20000: a common unseen set)

trainer:
  progress: true       # progress bars

logger:
  backend: csv         # csv | tensorboard | wandb (offline) | none
  project: torchrl-sail  # wandb only
  exp_name: sail         # wandb only

hydra:
  run:
    dir: outputs/${domain.name}/${algo.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.override_dirname}
  job:
    chdir: false
