# torchrl-sail: the command line picks domain and algorithm, e.g.
#   sail                                   short racetrack SAIL run (default)
#   sail domain=racetrack algo=sail        the paper's setting (5000 iterations)
#   sail domain=racetrack algo=supervised  the supervised baseline only
defaults:
  - _self_
  - domain: racetrack_quick
  - algo: sail

seed: 0
mode: train            # train | eval
resume: false          # continue from <run dir>/checkpoint.pt (same hydra.run.dir)

demos:
  path: null           # a demonstration dataset to use instead of the generated one
  episodes: 100        # oracle episodes to generate when path is null
  seed: 0

eval:
  episodes: 1000       # Monte-Carlo evaluation episodes per policy

trainer:
  iterations: 5000
  episodes_per_iteration: 20   # finished episodes per iteration (= parallel envs)
  steps_per_batch: 5           # env steps per collector batch (amortises TorchRL's per-call cost)
  eval_interval: 100
  log_interval: 10
  progress: true
  checkpoint_interval: 1000    # iterations between atomic checkpoints (0: none)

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
