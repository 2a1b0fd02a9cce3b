# `sail --help` (and `python -m torchrl_sail --help`); `--hydra-help` keeps Hydra's own.
# A fixed text: Hydra's $APP_CONFIG_GROUPS would list the internal algo_domain group, and
# $CONFIG the whole composed configuration (`sail ... --cfg job` prints that).
app_name: sail

header: |
  sail: State Aware Imitation Learning (SAIL; Schroecker & Isbell, NIPS 2017) and its peers,
  trained from demonstrations and evaluated on one domain with one algorithm per run.

  Usage: sail [domain=NAME] [algo=NAME] [key=value ...]    (python -m torchrl_sail works the same)

footer: |
  Documentation: the docs/ site (getting started, one page per algorithm and per study, the API;
  pip install -e '.[docs]' && sphinx-build docs docs/_build/html) and README.md (the quick start,
  SAIL on your own task). Hydra's own flags: sail --hydra-help.

template: |
  ${hydra.help.header}
  Domains (domain=...):
    racetrack_quick  the default: the paper's racetrack with a short budget (400 SAIL iterations)
    racetrack        the paper's racetrack (section 4.1): 7425 grid states, 5 actions, exact returns
    walker           the noisy BipedalWalker (section 4.2, Fig. 3); mode=eval runs the shipped policies
    gym              any gymnasium env with your demonstrations (domain.env_id=..., demos.path=DIR)
    mujoco           MuJoCo locomotion (Hopper-v5 with shipped demonstrations: demos=hopper_1|hopper_4|hopper_25);
                     reports the normalised return, (return - random) / (expert - random)

  Algorithms (algo=...):
    bc               the supervised baseline only: behaviour cloning (tabular: the demonstrated action)
    sail             on-policy SAIL (Algorithm 1): demonstration likelihood plus the learned state term
    sail_reuse       off-policy SAIL on recent data of the current policy, importance-weighted
    sail_uniform     off-policy SAIL on a fixed set of uniform-policy episodes (tabular domains)
    relent_irl       RelEntIRL from uniform-policy samples, then value iteration (tabular domains)
    gail             GAIL: TorchRL's GAILLoss discriminator, PPO for the policy
    sqil             SQIL: TorchRL's SACLoss, reward 1 on demonstrations (walker, gym)
    dagger           DAgger with the oracle as expert: an upper reference, not a peer (tabular domains)
  Each run first evaluates the supervised baseline (and, on the racetrack, the oracle), then trains.

  Key options (key=value):
    seed=0                 training seed; demonstrations and evaluation follow from it
    mode=train             train | eval (saved policies, no training; racetrack, walker: the shipped ones)
    demos.path=DIR         a demonstration dataset (gym training: required; else generated or shipped)
    eval.episodes=1000     evaluation episodes per policy (racetrack_quick: 500)
    trainer.iterations=N   the training budget of the SAIL variants, GAIL and SQIL
    algo.td_lr, algo.policy_lr   the state term's and the policy's learning rates (SAIL)
    logger.backend=csv     csv | tensorboard | wandb (offline) | none
    resume=true            continue from <run dir>/checkpoint.pt
    hydra.run.dir=DIR      where results.json, the figure, logs and checkpoints go
    -m key=a,b             a sweep: one run per value

  Every option and its value for a choice: sail domain=walker algo=sail --cfg job
  A wrong or unknown option is a one-line error naming the key and what it accepts.

  Examples:
    sail                                         SAIL on racetrack_quick (the default)
    sail domain=racetrack algo=sail seed=1       the paper's setting
    sail domain=racetrack algo=sail mode=eval    the shipped racetrack policies' exact returns
    sail domain=walker algo=sail mode=eval seed=1 eval.episodes=100   the shipped walker policies

  ${hydra.help.footer}
