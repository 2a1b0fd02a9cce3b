"""Optimiser steps of the TD loss on sequential minibatches (a neural ``f_w``)."""
from __future__ import annotations

import torch
from tensordict import TensorDictBase

from .divergence import check_iteration
from .mlp_semi_gradient import FusedTDLoss

__all__ = ["MinibatchTD"]


class MinibatchTD:
    """Step an optimiser on :class:`~torchrl_sail.objectives.StateDistGradLoss` over minibatches.

    The transitions of each call are split, in the order given (collection
    order), into minibatches of ``minibatch`` transitions (None: one step on the
    whole call), and the optimiser steps once per minibatch. Nothing in the
    loop synchronises with the host: the TD errors are kept as tensors and
    :meth:`end_iteration` checks them once, raising
    :class:`~torchrl_sail.updaters.TDDivergenceError` (or a ``ValueError``
    naming a non-finite input) when the loss stopped being finite, and returns
    the iteration's mean TD-error norm. ``lr_decay`` multiplies the
    optimiser's learning rates after every iteration.

    ``implementation``: ``"auto"`` (default) runs a plain MLP ``f`` through
    :class:`~torchrl_sail.updaters.mlp_semi_gradient.FusedTDLoss` (one stacked forward and a
    written-out semi-gradient backward: the same values and gradients, fewer operations) and
    any other ``f`` through the loss itself; ``"fused"`` asks for the fused node (an error naming
    the reason where it does not apply); ``"autograd"`` always calls the loss.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.modules import make_gaussian_actor, make_mlp_grad_net
        >>> from torchrl_sail.objectives import StateDistGradLoss
        >>> from torchrl_sail.updaters import MinibatchTD
        >>> actor = make_gaussian_actor(3, 2, hidden=(8,))
        >>> loss = StateDistGradLoss(make_mlp_grad_net(3, 50, (16,)), actor)
        >>> td = MinibatchTD(loss, torch.optim.RMSprop(loss.parameters(), lr=1e-3), minibatch=4)
        >>> batch = TensorDict({"observation": torch.randn(10, 3), "action": torch.randn(10, 2),
        ...                     "next": {"observation": torch.randn(10, 3)}}, [10])
        >>> td(batch)["td_steps"]  # 4 + 4 + 2
        3
        >>> sorted(td.end_iteration())
        ['td_error']
    """

    def __init__(self, td_loss, optimizer: torch.optim.Optimizer, *, minibatch: int | None = None,
                 lr_decay: float = 1.0, implementation: str = "auto") -> None:
        if implementation not in ("auto", "fused", "autograd"):
            raise ValueError(f"implementation must be 'auto', 'fused' or 'autograd', got {implementation!r}")
        self.fused = None
        if implementation == "fused" or (implementation == "auto" and FusedTDLoss.why_not(td_loss) is None):
            try:
                self.fused = FusedTDLoss(td_loss)
            except TypeError as err:
                raise TypeError(f"MinibatchTD(implementation='fused'): {err}") from None
        if minibatch is not None and minibatch < 1:
            raise ValueError(f"minibatch must be >= 1 or None, got {minibatch}")
        if lr_decay <= 0:
            raise ValueError(f"lr_decay must be positive, got {lr_decay}")
        self.td_loss, self.optimizer = td_loss, optimizer
        self.minibatch, self.lr_decay = minibatch, float(lr_decay)
        self._errors: list[torch.Tensor] = []
        self._inputs: list[TensorDictBase] = []  # this iteration's transitions, to name a bad input

    def __call__(self, transitions: TensorDictBase) -> dict:
        flat = transitions.reshape(-1)
        n = flat.batch_size.numel()
        if n == 0:
            return {"td_steps": 0}
        steps = 0
        for mb in flat.split(self.minibatch or n):
            out = self.td_loss(mb) if self.fused is None else self.fused(mb)
            self.optimizer.zero_grad(set_to_none=True)
            out["loss_state_dist_grad"].backward()
            self.optimizer.step()
            self._errors.append(out["td_error"])
            steps += 1
        self._inputs.append(flat)
        return {"td_steps": steps}

    @property
    def lr(self) -> float:
        """The optimiser's current learning rate (its first parameter group's)."""
        return float(self.optimizer.param_groups[0]["lr"])

    def end_iteration(self) -> dict:
        """One host sync: check the iteration's TD errors, decay the learning rate."""
        metrics = {}
        if self._errors:
            errors, inputs, self._errors, self._inputs = self._errors, self._inputs, [], []
            metrics["td_error"] = check_iteration(type(self).__name__, self.td_loss, errors, inputs)
        if self.lr_decay != 1.0:
            for group in self.optimizer.param_groups:
                group["lr"] *= self.lr_decay
        return metrics

    def state_dict(self) -> dict:
        return {"optimizer": self.optimizer.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.optimizer.load_state_dict(state["optimizer"])
