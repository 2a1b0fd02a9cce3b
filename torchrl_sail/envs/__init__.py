"""The paper's domains: the racetrack (an exact tabular MDP) and the noisy BipedalWalker."""
from .bipedal import (
    HeldTorqueNoise,
    make_walker_env,
    walker_failed,
    walker_fell,
    walker_outcome,
    walker_reached_end,
)
from .gym import make_gym_env
from .racetrack import (
    ACTION_DELTAS,
    ACTION_NAMES,
    Racetrack,
    RacetrackConfig,
    make_racetrack,
    optimal_policy,
)

__all__ = [
    "make_gym_env",
    "HeldTorqueNoise",
    "make_walker_env",
    "walker_failed",
    "walker_fell",
    "walker_outcome",
    "walker_reached_end",
    "ACTION_DELTAS",
    "ACTION_NAMES",
    "Racetrack",
    "RacetrackConfig",
    "make_racetrack",
    "optimal_policy",
]
