"""A fixed affine input standardisation, kept in a network's buffers."""
from __future__ import annotations

import torch
from torch import nn

__all__ = ["Standardize"]


class Standardize(nn.Module):
    """``(x - loc) / scale`` with ``loc`` and ``scale`` as buffers (no parameters).

    Networks that learn from a handful of demonstrated states (the walker's
    single traversal) need inputs on a common scale; keeping the statistics in
    the module's buffers makes a saved ``state_dict`` self-contained and leaves
    ``theta`` (the parameters SAIL differentiates) unchanged.

    Examples:
        >>> import torch
        >>> from torchrl_sail.modules import Standardize
        >>> norm = Standardize(2)
        >>> norm.set_(torch.tensor([1.0, -1.0]), torch.tensor([2.0, 0.5]))
        >>> norm(torch.tensor([[3.0, 0.0]]))
        tensor([[1., 2.]])
        >>> sum(p.numel() for p in norm.parameters())
        0
    """

    def __init__(self, features: int) -> None:
        super().__init__()
        self.register_buffer("loc", torch.zeros(features))
        self.register_buffer("scale", torch.ones(features))

    @torch.no_grad()
    def set_(self, loc: torch.Tensor, scale: torch.Tensor, min_scale: float = 1e-3) -> None:
        """Set the statistics in place; ``scale`` is clamped below at ``min_scale``."""
        loc = torch.as_tensor(loc, dtype=self.loc.dtype, device=self.loc.device)
        scale = torch.as_tensor(scale, dtype=self.scale.dtype, device=self.scale.device)
        if loc.shape != self.loc.shape or scale.shape != self.scale.shape:
            raise ValueError(f"Standardize.set_: expected loc and scale of shape {list(self.loc.shape)}, "
                             f"got {list(loc.shape)} and {list(scale.shape)}")
        if not (torch.isfinite(loc).all() and torch.isfinite(scale).all()):
            raise ValueError("Standardize.set_: loc and scale must be finite")
        self.loc.copy_(loc)
        self.scale.copy_(scale.clamp_min(min_scale))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.loc) / self.scale
