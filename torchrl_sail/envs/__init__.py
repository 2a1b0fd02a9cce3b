"""The paper's domains: the racetrack (an exact tabular MDP)."""
from .racetrack import (
    ACTION_DELTAS,
    ACTION_NAMES,
    Racetrack,
    RacetrackConfig,
    make_racetrack,
    optimal_policy,
)

__all__ = [
    "ACTION_DELTAS",
    "ACTION_NAMES",
    "Racetrack",
    "RacetrackConfig",
    "make_racetrack",
    "optimal_policy",
]
