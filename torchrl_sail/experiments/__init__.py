"""Deprecated: the experiments moved to :mod:`torchrl_sail.domains` (and :mod:`torchrl_sail.algorithms`).

``torchrl_sail.experiments.racetrack`` -> :mod:`torchrl_sail.domains.racetrack`,
``torchrl_sail.experiments.bipedal`` -> :mod:`torchrl_sail.domains.walker`,
``torchrl_sail.experiments.gym`` -> :mod:`torchrl_sail.domains.gym`. The old modules
re-export the helpers and warn on import.
"""
import warnings

warnings.warn("torchrl_sail.experiments is deprecated; use torchrl_sail.domains", DeprecationWarning, stacklevel=2)
