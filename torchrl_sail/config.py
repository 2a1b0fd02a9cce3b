"""The typed schema of the ``sail`` app's configuration, and its validation.

Hydra composes ``conf/`` (YAML, no types); :func:`load_config` then checks the
result against the dataclasses below and returns them filled in. A wrong type,
an out-of-range value, an unknown choice or an unknown key is a
:class:`ConfigError` whose one-line message names the key and what it accepts,
raised before any work starts.

Which schema applies is chosen by ``domain.name`` and ``algo.name``
(:data:`DOMAIN_OPTIONS`, :data:`ALGO_OPTIONS`). Fields typed ``Optional`` with a
``None`` default are the ones only some domain x algorithm pairs compose (for
example ``algo.td_minibatch``, for a neural ``f_w`` only): a pair's
``conf/algo_domain/<algo>_<domain>.yaml`` adds them.

Every option is read: each option group is an :class:`Options` dataclass that
records which of its fields code has read. :func:`unread_keys` lists the keys of
the composed configuration that nothing read; the app refuses a run with any
(``tests/test_config.py`` checks every domain x algorithm pair).

Examples:
    >>> from torchrl_sail.config import ConfigError, load_config
    >>> cfg = load_config({"domain": {"name": "racetrack"}, "algo": {"name": "sail", "mu_mode": "ema"}})
    >>> cfg.algo.mu_mode, cfg.trainer.progress
    ('ema', True)
    >>> try:
    ...     load_config({"domain": {"name": "racetrack"}, "algo": {"name": "sail", "mu_mode": "median"}})
    ... except ConfigError as err:
    ...     print(err)
    algo.mu_mode='median' is not one of: batch, ema
"""
from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, field
from typing import Any, ClassVar, List, Optional

__all__ = [
    "ConfigError",
    "Options",
    "AppConfig",
    "DOMAIN_OPTIONS",
    "ALGO_OPTIONS",
    "load_config",
    "check_files",
    "unread_keys",
    "reset_reads",
]


class ConfigError(ValueError):
    """A configuration value the app cannot run with; the message is one line naming the key."""


# ------------------------------------------------------------------ recording
class Options:
    """Base of the option dataclasses: remembers which fields have been read.

    Reading a field (``opts.lr``) adds its name to the instance's read set;
    :func:`unread_keys` compares that set with the composed configuration.
    """

    def __post_init__(self) -> None:
        object.__setattr__(self, "_read", set())

    def __getattribute__(self, name: str):
        if name[:1] != "_":
            d = object.__getattribute__(self, "__dict__")
            if name in d and "_read" in d:
                d["_read"].add(name)
        return object.__getattribute__(self, name)


def _peek(obj, name: str):
    """A field's value without recording the read."""
    return object.__getattribute__(obj, name)


def reset_reads(obj) -> None:
    """Forget every recorded read below ``obj``."""
    if isinstance(obj, Options):
        _peek(obj, "_read").clear()
        for f in dataclasses.fields(obj):
            reset_reads(_peek(obj, f.name))


def unread_keys(cfg: AppConfig, composed: dict | None = None) -> list[str]:
    """Dotted keys of ``composed`` (default: what :func:`load_config` read) that no code has read."""
    composed = _peek(cfg, "_composed") if composed is None else composed
    out: list[str] = []

    def walk(obj, tree: dict, prefix: str) -> None:
        for key, value in tree.items():
            path = f"{prefix}{key}"
            if not isinstance(obj, Options) or not hasattr(obj, "__dataclass_fields__") or key not in obj.__dataclass_fields__:
                out.append(path)
                continue
            child = _peek(obj, key)
            if isinstance(child, Options) and isinstance(value, dict):
                walk(child, value, path + ".")
            elif key not in _peek(obj, "_read"):
                out.append(path)

    walk(cfg, composed, "")
    return out


# ------------------------------------------------------------ field helpers
def _opt(default, *, doc: str = "", **checks):
    """A field with checks: ``ge``, ``gt``, ``le``, ``lt``, ``choices``, ``each_choice``, ``each_ge``."""
    meta = dict(checks, doc=doc)
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda: type(default)(default), metadata=meta)
    return field(default=default, metadata=meta)


def _sub(cls):
    return field(default_factory=cls)


# ------------------------------------------------------------------- groups
@dataclass
class DemosOptions(Options):
    path: Optional[str] = _opt(None, doc="a demonstration dataset (racetrack: instead of generating; walker: "
                                         "instead of the shipped one; gym: required to train)")
    episodes: int = _opt(100, ge=1, doc="racetrack: oracle episodes to generate when path is null")
    seed: int = _opt(0, ge=0, doc="racetrack: seed of the generated oracle episodes")


@dataclass
class EvalOptions(Options):
    episodes: int = _opt(1000, ge=1, doc="evaluation episodes per policy")
    seed: Optional[int] = _opt(None, ge=0, doc="seed of the final evaluation (null: the training seed + 10000; "
                                                "the walker's common unseen set: 20000)")


@dataclass
class TrainerOptions(Options):
    """The training loop (SAIL's variants, GAIL, SQIL); ``progress`` for every algorithm."""

    iterations: Optional[int] = _opt(None, ge=0, doc="on-policy SAIL iterations, GAIL / SQIL rounds or neural "
                                                     "sail_reuse iterations (one collector batch each; SAIL's "
                                                     "tabular replay variants: algo.*)")
    eval_interval: Optional[int] = _opt(None, ge=0, doc="iterations between evaluations (0: none)")
    log_interval: Optional[int] = _opt(None, ge=1, doc="iterations between logged training metrics")
    checkpoint_interval: Optional[int] = _opt(None, ge=0, doc="iterations between checkpoints (0: none)")
    select_by: Optional[str] = _opt(None, choices=("state_distance", "demo_coverage", "demo_fidelity"),
                                    doc="also keep the policy of the training evaluation with the lowest of this "
                                        "reward-free number (gym and mujoco domains), saved and evaluated as "
                                        "<algo>_selected (null: none)")
    eval_episodes: Optional[int] = _opt(None, ge=1, doc="episodes of each training evaluation (gym and mujoco; null: "
                                                         "min(eval.episodes, 5)); what trainer.select_by chooses on")
    progress: bool = _opt(True, doc="progress bars")
    diagnose_interval: int = _opt(0, ge=0, doc="SAIL on a tabular domain: iterations between exact measurements of "
                                               "the state term and f_w against the restart chain's gradient "
                                               "(StateTermDiagnostics; 0: none; each costs a dense [S, S] LU)")
    diagnose_directions: int = _opt(8, ge=1, doc="random directions of the state-by-state f_w error (diagnose_interval > 0)")


@dataclass
class LoggerOptions(Options):
    backend: str = _opt("csv", choices=("csv", "tensorboard", "wandb", "none"))
    project: str = _opt("torchrl-sail", doc="wandb only")
    exp_name: str = _opt("sail", doc="wandb only")


# ------------------------------------------------------------------ domains
@dataclass
class TrackOptions(Options):
    """:class:`~torchrl_sail.envs.RacetrackConfig`'s fields (the paper's track by default)."""

    width: int = _opt(33, ge=1)
    height: int = _opt(9, ge=1)
    max_speed: int = _opt(2, ge=1)
    fail_prob_fast: float = _opt(0.8, ge=0.0, le=1.0)
    fail_prob_slow: float = _opt(0.1, ge=0.0, le=1.0)
    start: List[int] = _opt([1, 6], length=2)
    off_x_min: int = 0
    off_y_min: int = 0
    off_x_max: int = 31
    off_y_max: int = 6
    inner_x: List[int] = _opt([2, 31], length=2)
    inner_y: List[int] = _opt([2, 6], length=2)
    off_track_penalty: float = -0.1
    finish_reward: float = 5.0
    wrong_way_penalty: float = -5.0
    finish_x_max: int = 3
    finish_y: int = 5
    off_track_finish_ends: bool = False
    max_steps: int = _opt(500, ge=1, doc="step limit (truncation); the paper sets none")


@dataclass
class RacetrackCheckpoints(Options):
    sail: str = _opt("", doc="a sail_policy.pt (default: the shipped best of the comparison's SAIL seeds)")
    gail: str = _opt("", doc="a gail_policy.pt (default: the shipped best GAIL seed, logit reward, BC start)")
    dagger: str = _opt("", doc="a dagger_policy.pt (default: the shipped best DAgger seed)")


@dataclass
class RacetrackOptions(Options):
    algorithms: ClassVar[tuple] = ("bc", "sail", "sail_reuse", "sail_uniform", "relent_irl", "gail", "dagger")
    modes: ClassVar[tuple] = ("train", "eval")

    name: str = "racetrack"
    oracle_gamma: float = _opt(0.99, gt=0.0, le=1.0, doc="discount of the oracle's value iteration")
    track: TrackOptions = _sub(TrackOptions)
    init_logit_scale: Optional[float] = _opt(None, ge=0.0, doc="SAIL's supervised start: this logit on the "
                                                              "demonstrated action")
    num_envs: Optional[int] = _opt(None, ge=1, doc="parallel envs of the on-policy collector")
    steps_per_batch: Optional[int] = _opt(None, ge=1, doc="env steps per env per collector batch")
    collector: Optional[str] = _opt(None, choices=("model", "torchrl"),
                                    doc="model: TabularModelCollector, the same batches stepped on the MDP's arrays | "
                                        "torchrl: torchrl's Collector over TabularEnv + StepCounter")
    eval_policies: List[str] = _opt(["supervised", "sail", "gail", "dagger", "optimal"],
                                    each_choice=("supervised", "sail", "gail", "dagger", "optimal"),
                                    doc="mode=eval: the policies evaluated (supervised and optimal are rebuilt)")
    checkpoints: RacetrackCheckpoints = _sub(RacetrackCheckpoints)


@dataclass
class WalkerCheckpoints(Options):
    bc: str = ""
    sail: str = ""
    oracle: str = ""
    gail: str = _opt("", doc="a gail_policy.pt of a GAIL run (none is shipped yet)")
    sqil: str = _opt("", doc="a sqil_policy.pt of a SQIL run (none is shipped yet)")
    sail_best: str = _opt("", doc="a sail_best_policy.pt: a SAIL run's best snapshot by its training-time "
                                  "evaluations (python -m studies.best_snapshot RUN)")


@dataclass
class WalkerOptions(Options):
    algorithms: ClassVar[tuple] = ("bc", "sail", "sail_reuse", "gail", "sqil")
    modes: ClassVar[tuple] = ("train", "eval")

    name: str = "walker"
    noise_std: float = _opt(0.1, ge=0.0, doc="torque noise N(0, std^2) ...")
    noise_hold: int = _opt(5, ge=1, doc="... held for this many frames")
    hidden: List[int] = _opt([100], each_ge=1, doc="policy MLP hidden sizes")
    activation: str = _opt("tanh", choices=("tanh", "relu"))
    exploration_std: float = _opt(0.1, gt=0.0, doc="the Gaussian policy's std (SAIL's exploration noise)")
    bc_epochs: int = _opt(3000, ge=1)
    bc_batch_size: int = _opt(128, ge=1)
    bc_lr: float = _opt(1e-3, gt=0.0)
    bc_weight_decay: float = _opt(0.0, ge=0.0, doc="BC: RMSprop's L2 weight decay (the tuned-BC baseline)")
    bc_holdout: float = _opt(0.0, ge=0.0, lt=1.0, doc="BC: fraction of the demonstration (its last steps) held out; "
                                                   "the best held-out epoch's weights are kept")
    bc_patience: Optional[int] = _opt(None, ge=1, doc="BC: stop after this many epochs without a better held-out "
                                                      "loss (needs bc_holdout > 0)")
    eval_num_envs: int = _opt(16, ge=1)
    eval_workers: int = _opt(2, ge=1)
    eval_policies: List[str] = _opt(["bc", "sail", "oracle"],
                                    each_choice=("bc", "sail", "oracle", "gail", "sqil", "sail_best"))
    checkpoints: WalkerCheckpoints = _sub(WalkerCheckpoints)
    # SAIL on the walker (conf/algo_domain/sail_walker.yaml)
    exploration_hold: Optional[int] = _opt(None, ge=1, doc="SAIL's exploration noise is held this many frames")
    f_hidden: Optional[List[int]] = _opt(None, each_ge=1, doc="f_w's hidden sizes")
    num_envs: Optional[int] = _opt(None, ge=1, doc="walkers of the SAIL collector")
    steps_per_batch: Optional[int] = _opt(None, ge=1)
    collector: Optional[str] = _opt(None, choices=("async", "local", "sync", "ray"),
                                    doc="async: one collector process beside the learner | local: in the learner | "
                                        "sync: collector_workers processes, stacked in order | ray: the same on Ray actors")
    collector_workers: Optional[int] = _opt(None, ge=1, doc="collector processes / Ray actors (sync, ray); "
                                                            "they split num_envs")
    ray_address: Optional[str] = _opt(None, doc="collector=ray: null starts a local Ray with collector_workers CPUs; "
                                                "'auto' or 'ray://host:10001' joins a cluster")
    train_eval_episodes: Optional[int] = _opt(None, ge=1, doc="traversals per evaluation during training")
    # GAIL on the walker (conf/algo_domain/gail_walker.yaml)
    disc_hidden: Optional[List[int]] = _opt(None, each_ge=1, doc="GAIL: the discriminator's hidden sizes")
    value_hidden: Optional[List[int]] = _opt(None, each_ge=1, doc="GAIL: the critic's hidden sizes")
    qvalue_hidden: Optional[List[int]] = _opt(None, each_ge=1, doc="SQIL: the Q networks' hidden sizes")


@dataclass
class GymCheckpoints(Options):
    """``mode=eval`` on ``domain=gym``: the policy files a run wrote; the ones given are evaluated."""

    bc: str = _opt("", doc="a bc_policy.pt of a domain=gym run")
    sail: str = _opt("", doc="a sail_policy.pt of a domain=gym run")
    sail_reuse: str = _opt("", doc="a sail_reuse_policy.pt of a domain=gym run")
    gail: str = _opt("", doc="a gail_policy.pt of a domain=gym run")
    sqil: str = _opt("", doc="a sqil_policy.pt of a domain=gym run")


@dataclass
class GymOptions(Options):
    algorithms: ClassVar[tuple] = ("bc", "sail", "sail_reuse", "gail", "sqil")
    modes: ClassVar[tuple] = ("train", "eval")

    name: str = "gym"
    env_id: str = "Pendulum-v1"
    hidden: List[int] = _opt([64], each_ge=1)
    policy_std: float = _opt(0.3, gt=0.0, doc="continuous actions: the Gaussian policy's fixed std")
    bc_epochs: int = _opt(300, ge=1)
    bc_lr: float = _opt(1e-3, gt=0.0)
    bc_weight_decay: float = _opt(0.0, ge=0.0, doc="BC: RMSprop's L2 weight decay (the tuned-BC baseline)")
    bc_holdout: float = _opt(0.0, ge=0.0, lt=1.0, doc="BC: fraction of the demonstration (its last steps) held out; "
                                                   "the best held-out epoch's weights are kept")
    bc_patience: Optional[int] = _opt(None, ge=1, doc="BC: stop after this many epochs without a better held-out "
                                                      "loss (needs bc_holdout > 0)")
    checkpoints: GymCheckpoints = _sub(GymCheckpoints)
    # SAIL on gym (conf/algo_domain/sail_gym.yaml)
    f_hidden: Optional[List[int]] = _opt(None, each_ge=1)
    num_envs: Optional[int] = _opt(None, ge=1)
    steps_per_batch: Optional[int] = _opt(None, ge=1)
    # GAIL on gym (conf/algo_domain/gail_gym.yaml)
    disc_hidden: Optional[List[int]] = _opt(None, each_ge=1, doc="GAIL: the discriminator's hidden sizes")
    value_hidden: Optional[List[int]] = _opt(None, each_ge=1, doc="GAIL: the critic's hidden sizes")
    qvalue_hidden: Optional[List[int]] = _opt(None, each_ge=1, doc="SQIL: the Q networks' hidden sizes")


@dataclass
class MujocoOptions(GymOptions):
    """``domain=mujoco``: the gym domain on a MuJoCo locomotion env, with observation standardisation and
    the normalised return."""

    name: str = "mujoco"
    env_id: str = "Hopper-v5"
    obs_norm: bool = _opt(True, doc="standardise the policy's (and f_w's) input by the demonstrated states' "
                                    "mean and std")
    expert_return: Optional[float] = _opt(None, doc="the expert's return of the normalised return (null: the "
                                                    "shipped expert's evaluation of env_id, where there is one)")
    random_return: Optional[float] = _opt(None, doc="the uniform-random return of the normalised return (null: "
                                                    "the shipped evaluation of env_id, where there is one)")


# --------------------------------------------------------------- algorithms
@dataclass
class BCOptions(Options):
    name: str = "bc"


@dataclass
class SailCommon(Options):
    """Knobs every SAIL variant reads."""

    name: str = "sail"
    gamma: float = _opt(1.0, ge=0.0, le=1.0, doc="1: eq. 5; < 1: eq. 6")
    td_lr: float = _opt(0.1, gt=0.0, doc="f_w's learning rate (tabular: SGD per transition; neural: RMSprop)")
    td_lr_decay: float = _opt(1.0, gt=0.0, doc="multiply td_lr by this every iteration")
    td_minibatch: Optional[int] = _opt(None, ge=1, doc="neural f_w: transitions per optimiser step")
    td_impl: Optional[str] = _opt(None, choices=("auto", "flat", "autograd"),
                                  doc="neural f_w: auto (FlatMLPTD where f is an MLP) | flat | autograd (MinibatchTD)")
    td_compile: Optional[bool] = _opt(None, doc="neural f_w: torch.compile FlatMLPTD's step (needs a C++ compiler)")
    td_cuda_graph: Optional[bool] = _opt(None, doc="neural f_w on algo.device=cuda: replay FlatMLPTD's step as a "
                                                   "CUDA graph (CapturedStep)")
    policy_lr: float = _opt(0.01, gt=0.0, doc="the policy's learning rate (algo.policy_optimizer's)")
    policy_lr_decay: float = _opt(1.0, gt=0.0, le=1.0, doc="multiply policy_lr by this after every policy step "
                                                             "(1: a constant rate, the paper)")
    policy_optimizer: str = _opt("rmsprop", choices=("rmsprop", "sgd"),
                                 doc="the policy's optimiser: rmsprop (the paper's; its step has about the size "
                                     "policy_lr whatever the gradient's) | sgd (the step scales with the gradient)")
    demo_batch_size: Optional[int] = _opt(None, ge=1, doc="demonstrated pairs per policy step (null: all)")
    state_coef: float = 1.0
    prior_weight: float = _opt(0.0, ge=0.0)
    state_support: Optional[float] = _opt(None, gt=0.0, doc="neural domains: weight each demonstrated state's part of "
                                                            "the state term by how near the agent's sampled states "
                                                            "come to it, a kernel of this width in demonstration std "
                                                            "units (DemoStateSupport; null: every state weighs 1, "
                                                            "the paper)")
    state_support_decay: float = _opt(0.99, ge=0.0, lt=1.0, doc="the running average of those weights (read with "
                                                                 "state_support)")
    trust_radius: Optional[float] = _opt(None, gt=0.0, doc="the policy is projected back within this L2 distance "
                                                           "of its start after each step (null: unbounded, the paper)")
    mu_mode: str = _opt("batch", choices=("batch", "ema"))
    mu_decay: float = _opt(0.99, ge=0.0, lt=1.0)
    device: str = _opt("cpu", doc="where the policy, f_w, mu, the scores and the TD/policy steps run: cpu | cuda[:N]")
    collector_device: Optional[str] = _opt(None, doc="where collected batches are stored (null: device); "
                                                     "the environments step on the CPU")


@dataclass
class SailOptions(SailCommon):
    policy_start_episodes: int = _opt(0, ge=0, doc="the policy moves after this many episodes")
    episodes_per_iteration: Optional[int] = _opt(20, ge=1, doc="finished episodes that end an iteration "
                                                               "(null: one collector batch)")
    first_state: str = _opt("restart", choices=("restart", "none"))


@dataclass
class OffPolicyWeightsOptions(Options):
    mode: str = _opt("trace", choices=("trace", "rho", "none"))
    truncation: float = _opt(10.0, gt=0.0)
    beta: float = _opt(0.9, ge=0.0, lt=1.0)
    trace_clip: Optional[float] = _opt(10.0, ge=1.0)
    hold: Optional[int] = _opt(None, ge=1, doc="the behaviour's noise is held this many frames (step_count % hold == "
                                               "0 redraws it): the trace takes one ratio per held block")


@dataclass
class SailReuseOptions(SailCommon):
    """Off-policy SAIL on recent data of the current policy. Tabular domains replay whole episodes
    (``conf/algo_domain/sail_reuse_racetrack.yaml``: ``sample_episodes``, ``replay_capacity``,
    ``replay_episodes``); neural ones replay rows of recent frames (``sail_reuse_<domain>.yaml``:
    ``replay_ratio``, ``replay_frames``; the run lasts ``trainer.iterations`` collector batches)."""

    name: str = "sail_reuse"
    policy_start_episodes: int = _opt(0, ge=0)
    weights: OffPolicyWeightsOptions = _sub(OffPolicyWeightsOptions)
    # tabular: whole episodes
    sample_episodes: Optional[int] = _opt(None, ge=1, doc="tabular: episodes of the current policy (= iterations)")
    replay_capacity: Optional[int] = _opt(None, ge=1, doc="tabular: episodes kept (the paper: 20, the new one + "
                                                          "the last 19)")
    replay_episodes: Optional[int] = _opt(None, ge=1, doc="tabular: episodes sampled per TD update")
    behavior_epsilon: float = _opt(0.0, ge=0.0, le=1.0, doc="tabular: the episodes are collected with (1 - eps) pi "
                                                             "+ eps uniform (make_epsilon_uniform_actor), their "
                                                             "log-probs stored for the weights; 0: pi itself (the "
                                                             "paper); the neural domains explore by their own noise")
    # neural: rows of frames (SegmentReplaySource)
    replay_ratio: Optional[float] = _opt(None, gt=0.0, doc="neural: TD transitions per new frame")
    replay_frames: Optional[int] = _opt(None, ge=1, doc="neural: frames kept in the replay buffer")
    new_batches: Optional[int] = _opt(None, ge=1, doc="neural: collector batches added per iteration")


@dataclass
class SailUniformOptions(SailCommon):
    name: str = "sail_uniform"
    sample_episodes: int = _opt(1000, ge=1, doc="the fixed set of uniform-policy episodes")
    replay_episodes: int = _opt(4, ge=1)
    iterations: int = _opt(600, ge=0)
    weights: OffPolicyWeightsOptions = _sub(OffPolicyWeightsOptions)
    split_half: str = _opt("shrink", choices=("off", "average", "shrink"),
                           doc="off: one f_w on all episodes (the paper); average: two f_w on the two halves "
                               "(even / odd episodes), their average as the state term; shrink: that, with the "
                               "policy step scaled by the halves' agreement (SplitHalfSAILStep)")


@dataclass
class RelEntIRLOptions(Options):
    name: str = "relent_irl"
    sample_episodes: int = _opt(1000, ge=1)
    trials: int = _opt(20, ge=1)
    epsilon: float = _opt(0.1, ge=0.0, doc="L1 bound of the dual")
    lr: float = _opt(1.0, gt=0.0, doc="subgradient step, decayed as lr / sqrt(k + 1)")
    iterations: int = _opt(1000, ge=1)
    discount: float = _opt(0.9, gt=0.0, le=1.0, doc="per-step discount of the feature counts")
    paired_samples: bool = _opt(True, doc="trial j learns from the uniform episodes of uniform_sample_seed(seed, j): "
                                          "trial 0 = sail_uniform's set for the same seed (false: the model sampler, "
                                          "seed + j, as before)")


@dataclass
class GAILOptions(Options):
    """GAIL (conf/algo/gail.yaml; per domain: conf/algo_domain/gail_<domain>.yaml)."""

    name: str = "gail"
    start: str = _opt("bc", choices=("bc", "scratch"), doc="the policy's start: the supervised (BC) policy SAIL "
                                                           "starts from | the domain's untrained actor")
    reward: str = _opt("logit", choices=("logit", "survival"),
                       doc="logit: log D - log(1 - D) | survival: -log(1 - D) (>= 0: a survival bonus)")
    disc_steps: int = _opt(1, ge=1, doc="discriminator steps per round")
    disc_batch: int = _opt(256, ge=1, doc="demonstrated (and as many collected) pairs per discriminator step")
    disc_lr: float = _opt(3e-4, gt=0.0, doc="Adam for the discriminator")
    grad_penalty: float = _opt(0.0, ge=0.0, doc="gradient-penalty weight (0: none; neural domains only)")
    ppo_epochs: int = _opt(4, ge=1)
    ppo_minibatch: int = _opt(256, ge=1)
    policy_lr: float = _opt(3e-4, gt=0.0, doc="Adam for the actor and the critic")
    clip_epsilon: float = _opt(0.2, gt=0.0)
    entropy_coef: float = _opt(0.0, ge=0.0)
    critic_coef: float = _opt(0.5, ge=0.0)
    max_grad_norm: float = _opt(0.5, gt=0.0)
    gamma: float = _opt(0.99, ge=0.0, le=1.0, doc="GAE's discount")
    lmbda: float = _opt(0.95, ge=0.0, le=1.0, doc="GAE's lambda")
    critic_warmup_rounds: int = _opt(0, ge=0, doc="the first rounds' PPO epochs train only the critic")
    device: str = _opt("cpu", doc="where the actor, the critics and the updates run: cpu | cuda[:N]")
    collector_device: Optional[str] = _opt(None, doc="where collected batches are stored (null: device); "
                                                     "the environments step on the CPU")


@dataclass
class SQILOptions(Options):
    """SQIL (conf/algo/sqil.yaml; per domain: conf/algo_domain/sqil_<domain>.yaml)."""

    name: str = "sqil"
    start: str = _opt("bc", choices=("bc", "scratch"), doc="the actor's start (its scale is learned): the BC "
                                                           "policy | the domain's untrained actor")
    batch_size: int = _opt(256, ge=2, doc="transitions per SAC step: half demonstrated (reward 1), half the agent's (0)")
    updates_per_round: int = _opt(64, ge=1, doc="SAC steps per collector batch")
    buffer_capacity: int = _opt(1_000_000, ge=1, doc="the agent's replay buffer")
    lr: float = _opt(3e-4, gt=0.0, doc="Adam: Q networks, temperature (and the actor without actor_lr)")
    actor_lr: Optional[float] = _opt(None, gt=0.0, doc="Adam for the actor (null: lr)")
    bc_weight: float = _opt(0.0, ge=0.0, doc="SQIL + BC: weight of the demonstrated actions' squared error in "
                                              "the actor's loss (0: SQIL as published)")
    gamma: float = _opt(0.99, ge=0.0, le=1.0)
    tau: float = _opt(0.005, gt=0.0, le=1.0, doc="target networks' soft-update rate")
    alpha_init: float = _opt(1.0, gt=0.0, doc="SAC's initial temperature")
    critic_warmup_steps: int = _opt(0, ge=0, doc="the first SAC steps update only the Q networks")
    device: str = _opt("cpu", doc="where the actor, the critics and the updates run: cpu | cuda[:N]")
    collector_device: Optional[str] = _opt(None, doc="where collected batches are stored (null: device); "
                                                     "the environments step on the CPU")


@dataclass
class DAggerOptions(Options):
    """DAgger with the oracle as the interactive expert (tabular domains): an upper reference."""

    name: str = "dagger"
    rounds: int = _opt(5000, ge=0, doc="rounds: run the policy, label its states with the oracle, refit")
    episodes_per_round: int = _opt(20, ge=1)


DOMAIN_OPTIONS: dict[str, type] = {"racetrack": RacetrackOptions, "walker": WalkerOptions, "gym": GymOptions}
DOMAIN_OPTIONS["mujoco"] = MujocoOptions
ALGO_OPTIONS: dict[str, type] = {"bc": BCOptions, "sail": SailOptions, "sail_reuse": SailReuseOptions,
                                 "sail_uniform": SailUniformOptions, "relent_irl": RelEntIRLOptions,
                                 "gail": GAILOptions, "sqil": SQILOptions, "dagger": DAggerOptions}


@dataclass
class AppConfig(Options):
    """The whole configuration; ``domain`` and ``algo`` hold the chosen schemas."""

    domain: Any = None
    algo: Any = None
    seed: int = _opt(0, ge=0)
    mode: str = _opt("train", choices=("train", "eval"))
    resume: bool = _opt(False, doc="continue from <run dir>/checkpoint.pt")
    demos: DemosOptions = _sub(DemosOptions)
    eval: EvalOptions = _sub(EvalOptions)
    trainer: TrainerOptions = _sub(TrainerOptions)
    logger: LoggerOptions = _sub(LoggerOptions)


# --------------------------------------------------------------- validation
def _fmt(value) -> str:
    return repr(value) if not isinstance(value, float) else f"{value:g}"


def _check_value(path: str, value, meta: dict):
    if value is None:
        return value
    # inf and nan are floats every range check below would pass (inf) or mis-report (nan: "must be > 0")
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{path}={value} must be a finite number")
    if isinstance(value, (list, tuple)):
        for v in value:
            if isinstance(v, float) and not math.isfinite(v):
                raise ConfigError(f"{path}={list(value)}: every entry must be a finite number, got {v}")
    choices = meta.get("choices")
    if choices is not None and value not in choices:
        raise ConfigError(f"{path}={value!r} is not one of: {', '.join(choices)}")
    for op, test, word in (("ge", lambda v, b: v >= b, ">="), ("gt", lambda v, b: v > b, ">"),
                           ("le", lambda v, b: v <= b, "<="), ("lt", lambda v, b: v < b, "<")):
        if op in meta and not test(value, meta[op]):
            raise ConfigError(f"{path}={_fmt(value)} must be {word} {meta[op]}")
    if "length" in meta and len(value) != meta["length"]:
        raise ConfigError(f"{path}={list(value)} must have {meta['length']} entries")
    if "each_ge" in meta:
        for v in value:
            if v < meta["each_ge"]:
                raise ConfigError(f"{path}={list(value)}: every entry must be >= {meta['each_ge']}")
    if "each_choice" in meta:
        for v in value:
            if v not in meta["each_choice"]:
                raise ConfigError(f"{path}: {v!r} is not one of: {', '.join(meta['each_choice'])}")
    return value


def _check(obj: Options, prefix: str) -> None:
    for f in dataclasses.fields(obj):
        path = f"{prefix}{f.name}"
        value = _peek(obj, f.name)
        if isinstance(value, Options):
            _check(value, path + ".")
            continue
        new = _check_value(path, value, dict(f.metadata))
        if new is not value:
            object.__setattr__(obj, f.name, new)


def _one_line_omegaconf(err) -> str:
    key = getattr(err, "full_key", None) or ""
    first = next((ln.strip() for ln in str(err).splitlines() if ln.strip()), type(err).__name__)
    return f"{key}: {first}" if key else first


def _check_device(path: str, value) -> None:
    """A torch device string this machine has (checked before any work starts)."""
    if value is None:
        return
    import torch

    try:
        dev = torch.device(str(value))
    except (RuntimeError, ValueError):
        raise ConfigError(f"{path}={value!r} is not a device: use cpu, cuda or cuda:N") from None
    if dev.type not in ("cpu", "cuda"):
        raise ConfigError(f"{path}={value!r}: only cpu and cuda devices are supported")
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise ConfigError(f"{path}={value}: no CUDA device is available on this machine")
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise ConfigError(f"{path}={value}: this machine has {torch.cuda.device_count()} CUDA device(s)")


def load_config(cfg) -> AppConfig:
    """Validate a composed configuration (a ``DictConfig`` or plain dict); return it typed.

    Raises :class:`ConfigError` with a one-line message naming the key.
    """
    from omegaconf import DictConfig, OmegaConf
    from omegaconf.errors import ConfigKeyError, OmegaConfBaseException

    if isinstance(cfg, DictConfig):
        try:
            container = OmegaConf.to_container(cfg, resolve=True)
        except OmegaConfBaseException as err:
            raise ConfigError(_one_line_omegaconf(err)) from None
    else:
        container = OmegaConf.to_container(OmegaConf.create(cfg), resolve=True)
    container = {k: v for k, v in container.items() if k != "hydra"}
    for group, table in (("domain", DOMAIN_OPTIONS), ("algo", ALGO_OPTIONS)):
        node = container.get(group)
        if not isinstance(node, dict) or "name" not in node:
            raise ConfigError(f"{group}.name is missing (choose {group}=" + "|".join(table) + ")")
        if node["name"] not in table:
            raise ConfigError(f"{group}={node['name']!r} is not one of: {', '.join(table)}")
    dcls, acls = DOMAIN_OPTIONS[container["domain"]["name"]], ALGO_OPTIONS[container["algo"]["name"]]
    schema = OmegaConf.structured(AppConfig)
    schema.domain = OmegaConf.structured(dcls)
    schema.algo = OmegaConf.structured(acls)
    try:
        merged = OmegaConf.merge(schema, container)
        typed = OmegaConf.to_object(merged)
    except ConfigKeyError as err:
        key = getattr(err, "full_key", "") or ""
        parent = key.rsplit(".", 1)[0] if "." in key else ""
        label = {"": "the config", "domain": f"domain={dcls().name}", "algo": f"algo={acls().name}"}.get(parent, parent)
        node = OmegaConf.select(schema, parent) if parent else schema
        if node is None or not hasattr(node, "keys"):
            raise ConfigError(f"unknown key {key!r}") from None
        raise ConfigError(f"unknown key {key!r}: {label} takes {', '.join(map(str, node.keys()))}") from None
    except OmegaConfBaseException as err:
        raise ConfigError(_one_line_omegaconf(err)) from None
    _check(typed, "")
    domain, algo = typed.domain, typed.algo
    for key in ("device", "collector_device"):
        if key in getattr(algo, "__dataclass_fields__", {}):
            _check_device(f"algo.{key}", _peek(algo, key))
    if "td_cuda_graph" in getattr(algo, "__dataclass_fields__", {}) and _peek(algo, "td_cuda_graph"):
        import torch

        if torch.device(str(_peek(algo, "device"))).type != "cuda":
            raise ConfigError(f"algo.td_cuda_graph=true records the TD step as a CUDA graph: it needs algo.device=cuda, "
                              f"got algo.device={_peek(algo, 'device')}")
    if algo.name not in domain.algorithms:
        raise ConfigError(f"algo={algo.name} is not available on domain={domain.name} "
                          f"(choose one of: {', '.join(domain.algorithms)})")
    if typed.mode not in domain.modes:
        raise ConfigError(f"mode={typed.mode} is not available on domain={domain.name} "
                          f"(it has: {', '.join(domain.modes)})")
    object.__setattr__(typed, "_composed", container)
    reset_reads(typed)
    return typed


# ------------------------------------------------------------ files the config names
def _nearest_existing(path: str) -> str:
    while path and not os.path.lexists(path):
        parent = os.path.dirname(path)
        if parent == path:
            break
        path = parent
    return path or "."


def _check_writable_dir(key: str, value: str) -> None:
    """``value`` (a run directory, maybe not there yet) can be created and written: its nearest existing
    ancestor is a writable directory. An unresolved interpolation is checked up to its first ``${``."""
    literal = value.split("${", 1)[0]
    path = os.path.abspath(literal if "${" not in value else (os.path.dirname(literal) or "."))
    there = _nearest_existing(path)
    if not os.path.isdir(there):
        raise ConfigError(f"{key}={value}: {there} is not a directory")
    what = "the directory" if there == path else f"{there}, where it would be created,"
    if not os.access(there, os.W_OK | os.X_OK):
        raise ConfigError(f"{key}={value}: {what} cannot be written (permission denied)")
    import tempfile

    try:  # what the permission bits do not tell: a read-only mount, a pseudo file system
        os.rmdir(tempfile.mkdtemp(prefix=".write-test-", dir=there))
    except OSError as err:
        raise ConfigError(f"{key}={value}: {what} cannot be written ({err.strerror or err})") from None


def _check_tensor_file(key: str, path: str) -> None:
    """``path`` loads with ``torch.load(weights_only=True)``, which runs no pickled code (its format is the
    loader's to check)."""
    import pickle

    import torch

    from .utils.io import whole_archive_problem

    problem = whole_archive_problem(path)
    if problem is not None:
        raise ConfigError(f"{key}: {path} {problem}")
    try:
        torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError:  # pickled code or not a torch file: never unpickled
        raise ConfigError(f"{key}: {path} is not a tensor file this package wrote (or it holds objects other "
                          f"than tensors); it was not loaded") from None
    except Exception as err:  # noqa: BLE001 - a truncated or corrupt file of any kind
        first = next((line.strip() for line in str(err).splitlines() if line.strip()), type(err).__name__)
        raise ConfigError(f"{key}: cannot read {path}: {first}") from None


def _eval_checkpoints(domain) -> list[tuple[str, str]]:
    """``(name, path)`` of the policy files ``mode=eval`` reads on ``domain``."""
    ck = _peek(domain, "checkpoints") if "checkpoints" in getattr(domain, "__dataclass_fields__", {}) else None
    if ck is None:
        return []
    fields = [f.name for f in dataclasses.fields(ck)]
    if "eval_policies" in domain.__dataclass_fields__:  # the listed policies that are files
        names = [str(n) for n in _peek(domain, "eval_policies") if str(n) in fields]
        out = [(n, str(_peek(ck, n) or "")) for n in names]
        for n, path in out:
            if not path:
                raise ConfigError(f"domain.eval_policies has {n} but domain.checkpoints.{n} is empty: "
                                  f"give the path of a {n}_policy.pt")
        return out
    out = [(n, str(_peek(ck, n) or "")) for n in fields if _peek(ck, n)]
    if not out and _peek(domain, "name") == "mujoco":  # none named: the policies shipped for the env
        from .domains.mujoco import shipped_policies

        out = list(shipped_policies(str(_peek(domain, "env_id"))).items())
    if not out:
        raise ConfigError(f"mode=eval on domain={domain.name} needs a policy file: domain.checkpoints.sail=RUN_DIR/"
                          f"sail_policy.pt (any of: {', '.join(fields)})")
    return out


def check_files(cfg: AppConfig, run_dir: str | None = None, *, run_dir_key: str = "hydra.run.dir",
                resume_in_run_dir: bool = True) -> None:
    """The files and directories ``cfg`` names, checked before anything is built: ``mode=eval``'s
    checkpoints, ``demos.path``, the run directory (``run_dir``, the value of ``run_dir_key``; ``None``:
    not checked) and, with ``resume=true`` and ``resume_in_run_dir``, its ``checkpoint.pt``. Reads nothing
    but the file system.

    Raises :class:`ConfigError`, one line naming the key and the file.

    Examples:
        >>> cfg = load_config({"domain": {"name": "racetrack"}, "algo": {"name": "sail"},
        ...                    "demos": {"path": "/no/such/demos.pt"}})
        >>> try:
        ...     check_files(cfg)
        ... except ConfigError as err:
        ...     print(err)
        demos.path=/no/such/demos.pt: no such file or directory
    """
    if _peek(cfg, "mode") == "eval":
        for name, path in _eval_checkpoints(_peek(cfg, "domain")):
            key = f"domain.checkpoints.{name}={path}"
            if not os.path.exists(path):
                raise ConfigError(f"{key}: no such file")
            if not os.path.isfile(path):
                raise ConfigError(f"{key}: not a file")
            _check_tensor_file(key, path)
    demos = _peek(_peek(cfg, "demos"), "path")
    if demos and not os.path.exists(str(demos)):
        raise ConfigError(f"demos.path={demos}: no such file or directory")
    if run_dir is None:
        return
    _check_writable_dir(run_dir_key, run_dir)
    if (resume_in_run_dir and _peek(cfg, "resume") and _peek(cfg, "mode") == "train"
            and _peek(_peek(cfg, "algo"), "name") != "bc"):
        if "${now:" in run_dir:
            raise ConfigError(f"resume=true continues from <run dir>/checkpoint.pt, and {run_dir_key}={run_dir} is a "
                              f"new directory: give {run_dir_key}=RUN_DIR of the run to resume")
        if "${" not in run_dir:
            ckpt = os.path.join(run_dir, "checkpoint.pt")
            if not os.path.isfile(ckpt):
                raise ConfigError(f"resume=true: no checkpoint to resume from at {ckpt} ({run_dir_key}={run_dir})")
            from .utils.io import whole_archive_problem

            problem = whole_archive_problem(ckpt)
            if problem is not None:
                raise ConfigError(f"resume=true: {ckpt} {problem} ({run_dir_key}={run_dir})")
