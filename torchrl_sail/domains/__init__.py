"""The paper's domains behind one protocol (:class:`~torchrl_sail.domains.base.Domain`).

* :mod:`~torchrl_sail.domains.racetrack`: the tabular racetrack (paper 4.1, Figs. 1 and 2);
* :mod:`~torchrl_sail.domains.walker`: the noisy BipedalWalker (paper 4.2, Fig. 3);
* :mod:`~torchrl_sail.domains.gym`: any gymnasium env with a demonstration file;
* :mod:`~torchrl_sail.domains.mujoco`: MuJoCo locomotion (the gym domain with shipped data and the
  normalised return).

The modules are imported when first used (``make_domain``), so the walker's Box2D is not
loaded for a racetrack run.
"""
from __future__ import annotations

import importlib

from .base import Domain, preserve_num_threads

__all__ = ["Domain", "DOMAINS", "make_domain", "domain_class", "preserve_num_threads"]

#: ``domain=`` name -> "module:class".
DOMAINS = {
    "racetrack": "torchrl_sail.domains.racetrack:RacetrackDomain",
    "walker": "torchrl_sail.domains.walker:WalkerDomain",
    "gym": "torchrl_sail.domains.gym:GymDomain",
    "mujoco": "torchrl_sail.domains.mujoco:MujocoDomain",
}


def domain_class(name: str) -> type[Domain]:
    """The :class:`Domain` subclass of ``domain=name``."""
    module, cls = DOMAINS[name].split(":")
    return getattr(importlib.import_module(module), cls)


def make_domain(cfg, run_dir: str) -> Domain:
    """The domain ``cfg.domain.name`` names, built from the typed config (no work done yet)."""
    return domain_class(cfg.domain.name)(cfg, run_dir)
