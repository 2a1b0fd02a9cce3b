"""A fixed affine input standardisation, kept in a network's buffers."""
from __future__ import annotations

import torch
from torch import nn

__all__ = ["Standardize", "pair_inputs"]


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

    @torch.no_grad()
    def fit_(self, x: torch.Tensor, min_scale: float = 1e-3) -> None:
        """Set the statistics to the mean and std of the rows of ``x`` (std 1 for a single row)."""
        x = x.reshape(-1, self.loc.shape[0]).float()
        self.set_(x.mean(0), x.std(0) if x.shape[0] > 1 else torch.ones(x.shape[-1]), min_scale)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.loc) / self.scale


def pair_inputs(td, observation_dim: int, action_dim: int, observation_key="observation",
                action_key="action") -> torch.Tensor:
    """``[s, a]`` rows of a TensorDict as floats: what the networks of ``(s, a)`` pairs standardise."""
    return torch.cat([td.get(observation_key).reshape(-1, observation_dim).float(),
                      td.get(action_key).reshape(-1, action_dim).float()], -1)
