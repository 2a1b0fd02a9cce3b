"""How far a policy's states are from the demonstrated ones, without the reward.

:class:`DemoStateDistance` compares a set of states (a policy's evaluation episodes) with the
demonstrated states by nearest neighbours, each coordinate in units of its standard deviation over
the demonstrations:

* ``demo_coverage``: the mean, over the demonstrated states, of the distance to the nearest of the
  policy's states. Large when the policy never reaches part of what was demonstrated (an episode
  that ends early, a policy that stands still);
* ``demo_fidelity``: the mean, over the policy's states, of the distance to the nearest demonstrated
  state. Large when the policy goes where the demonstrations never went;
* ``state_distance``: their sum (a symmetric Chamfer distance): 0 when both sets coincide.

:meth:`DemoStateDistance.over_episodes` averages them over episodes, each measured on its own: an
episode that ends early then counts in full, where in the union of all the episodes' states the
others would cover what it missed.

It reads states only, never a reward, so it can choose among a run's policies in an imitation
setting where the reward is unknown (``trainer.select_by=state_distance``).
"""
from __future__ import annotations

import torch

__all__ = ["DemoStateDistance"]


class DemoStateDistance:
    """The nearest-neighbour distance between a set of states and the demonstrated states.

    Args:
        demo_states: ``[N, D]`` float demonstrated states (observations), ``N >= 1``.
        chunk: rows of the distance matrix computed at once (bounds the memory to ``chunk x M`` floats).
        dtype: the precision the distances are computed in (float64 by default: a number to compare runs
            by; float32 is about four times faster, for a per-iteration use).
        device: where they are computed (the CPU by default); states given on another device are moved.

    Calling it with ``[M, D]`` states returns ``{"state_distance", "demo_coverage", "demo_fidelity"}``
    as floats (see the module docstring). A coordinate the demonstrations never vary is measured in
    its own units.

    Examples:
        >>> import torch
        >>> from torchrl_sail.data import DemoStateDistance
        >>> demos = torch.tensor([[0.0, 0.0], [1.0, 0.0], [2.0, 2.0]])
        >>> measure = DemoStateDistance(demos)
        >>> measure(demos)["state_distance"]
        0.0
        >>> far = measure(demos[:1])           # only the first demonstrated state reached
        >>> far["demo_fidelity"], far["demo_coverage"] > 0
        (0.0, True)
        >>> measure.over_episodes([demos, demos[:1]])["demo_coverage"] == far["demo_coverage"] / 2
        True
    """

    def __init__(self, demo_states: torch.Tensor, *, chunk: int = 4096, dtype: torch.dtype = torch.float64,
                 device: torch.device | str | None = "cpu") -> None:
        self.dtype, self.device = dtype, torch.device("cpu" if device is None else device)
        demo_states = self._check(demo_states, "demo_states")
        if chunk < 1:
            raise ValueError(f"chunk must be >= 1, got {chunk}")
        std = (demo_states.std(0, unbiased=False) if demo_states.shape[0] > 1
               else torch.zeros_like(demo_states[0]))
        self.scale = torch.where(std > 1e-8, std, torch.ones_like(std))
        self.demo_states = demo_states / self.scale
        self.chunk = int(chunk)

    def _check(self, states, name: str, dim: int | None = None) -> torch.Tensor:
        if not isinstance(states, torch.Tensor) or not states.is_floating_point():
            raise TypeError(f"{name} must be a float tensor, got {type(states).__name__}"
                            + (f" of {states.dtype}" if isinstance(states, torch.Tensor) else ""))
        if states.ndim != 2:
            raise ValueError(f"{name} must be [num_states, state_dim], got shape {tuple(states.shape)}")
        if states.shape[0] == 0:
            raise ValueError(f"{name} is empty: no states to measure")
        if dim is not None and states.shape[1] != dim:
            raise ValueError(f"{name} has {states.shape[1]} coordinates, the demonstrated states {dim}")
        if not torch.isfinite(states).all():
            raise ValueError(f"{name} holds NaN or infinite values")
        return states.detach().to(self.device, self.dtype)

    def nearest(self, states: torch.Tensor, *, both: bool = True) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Each demonstrated state's distance to the nearest of ``states`` (``[N]``), and each of ``states``'s
        to the nearest demonstrated state (``[M]``; None with ``both=False``, which saves its reduction), in
        the demonstrations' std units (``dtype``, on ``device``)."""
        states = self._check(states, "states", self.demo_states.shape[1]) / self.scale
        to_policy = torch.empty(self.demo_states.shape[0], dtype=self.dtype, device=self.device)
        to_demos = torch.full((states.shape[0],), float("inf"), dtype=self.dtype, device=self.device) if both else None
        for lo in range(0, self.demo_states.shape[0], self.chunk):
            d = torch.cdist(self.demo_states[lo:lo + self.chunk], states)
            to_policy[lo:lo + self.chunk] = d.min(1).values
            if both:
                to_demos = torch.minimum(to_demos, d.min(0).values)
        return to_policy, to_demos

    def __call__(self, states: torch.Tensor) -> dict[str, float]:
        to_policy, to_demos = self.nearest(states)
        coverage, fidelity = float(to_policy.mean()), float(to_demos.mean())
        return {"state_distance": coverage + fidelity, "demo_coverage": coverage, "demo_fidelity": fidelity}

    def over_episodes(self, episodes) -> dict[str, float]:
        """The mean over ``episodes`` (a non-empty sequence of ``[M_k, D]`` state tensors, one per episode) of
        each one's distances (:meth:`__call__`)."""
        episodes = list(episodes)
        if not episodes:
            raise ValueError("no episodes to measure")
        each = [self(states) for states in episodes]
        return {k: sum(e[k] for e in each) / len(each) for k in each[0]}
