"""A bound on how far the policy may move from its start: projection onto an L2 ball."""
from __future__ import annotations

from typing import Iterable

import torch

__all__ = ["ParameterTrustRegion"]


class ParameterTrustRegion:
    """Keeps parameters within L2 distance ``radius`` of where they were at construction.

    On the walker the SAIL state term is 70-210x the likelihood gradient and keeps one
    direction for thousands of iterations, so RMSprop moves the policy at its largest
    speed (``lr`` per coordinate per step) away from the supervised start for the whole
    run (README, "What drifts"). :meth:`project_` (called after each policy step) pulls
    the parameters back onto the ball ``||theta - theta_0|| <= radius``; inside the
    ball it changes nothing. Unlike a Gaussian prior centred at ``theta_0`` the bound
    does not depend on the scale of ``f_w``, which differs several-fold between seeds.

    Args:
        params: the tensors the policy optimiser steps (``objective.parameters()``);
            those with ``requires_grad`` are bounded, all together as one vector.
        radius (float): the largest distance from the start (> 0).

    Examples:
        >>> import torch
        >>> w = torch.nn.Parameter(torch.zeros(3))
        >>> region = ParameterTrustRegion([w], radius=1.0)
        >>> with torch.no_grad():
        ...     _ = w.add_(torch.tensor([3.0, 4.0, 0.0]))
        >>> float(region.project_())  # the distance before projection
        5.0
        >>> w.data
        tensor([0.6000, 0.8000, 0.0000])
    """

    def __init__(self, params: Iterable[torch.Tensor], radius: float) -> None:
        radius = float(radius)
        if not radius > 0.0:
            raise ValueError(f"ParameterTrustRegion: radius must be > 0, got {radius}")
        self.params = [p for p in params if p.requires_grad]
        if not self.params:
            raise ValueError("ParameterTrustRegion: no parameter with requires_grad to bound")
        self.radius = radius
        self.center = [p.detach().clone() for p in self.params]

    @torch.no_grad()
    def distance(self) -> torch.Tensor:
        """``||theta - theta_0||`` (a 0-d tensor; no host synchronisation)."""
        return torch.stack([(p - c).pow(2).sum() for p, c in zip(self.params, self.center)]).sum().sqrt()

    @torch.no_grad()
    def project_(self) -> torch.Tensor:
        """Project the parameters onto the ball in place; returns the distance before projection."""
        dist = self.distance()
        outside = dist > self.radius
        scale = self.radius / dist.clamp_min(self.radius)
        for p, c in zip(self.params, self.center):  # bit-for-bit unchanged inside the ball
            p.copy_(torch.where(outside, c + (p - c) * scale.to(p.dtype), p))
        return dist

    def state_dict(self) -> dict:
        return {"radius": self.radius, "center": [c.clone() for c in self.center]}

    def load_state_dict(self, state: dict) -> None:
        center = state["center"]
        if len(center) != len(self.center) or any(a.shape != b.shape for a, b in zip(center, self.center)):
            raise ValueError("ParameterTrustRegion: the saved centre does not match these parameters")
        self.radius = float(state["radius"])
        self.center = [c.to(p.device, p.dtype).clone() for c, p in zip(center, self.params)]
