"""RMSprop over one flat buffer: ``torch.optim.RMSprop``'s update in a handful of in-place ops."""
from __future__ import annotations

from collections.abc import Iterable

import torch

__all__ = ["FlatRMSprop", "rmsprop_update_"]


def rmsprop_update_(flat: torch.Tensor, grad: torch.Tensor, square_avg: torch.Tensor, denom: torch.Tensor, *,
                    lr: float | torch.Tensor, alpha: float, eps: float) -> None:
    """``torch.optim.RMSprop``'s update (no momentum, not centred) in place on flat buffers, in its order.

    ``denom`` is scratch space of ``flat``'s shape (preallocated: no allocation per step). ``lr`` may be
    a 0-d tensor (read at run time, as a recorded CUDA graph needs). Shared by :class:`FlatRMSprop` and
    :class:`~torchrl_sail.updaters.FlatMLPTD`.
    """
    square_avg.mul_(alpha).addcmul_(grad, grad, value=1.0 - alpha)
    torch.sqrt(square_avg, out=denom)
    denom.add_(eps)
    if isinstance(lr, torch.Tensor):  # the same update with the rate from a tensor: lr * (grad / denom)
        torch.div(grad, denom, out=denom)
        flat.addcmul_(denom, lr, value=-1.0)
    else:
        flat.addcdiv_(grad, denom, value=-lr)


_FIXED = {"weight_decay": 0, "momentum": 0, "centered": False, "foreach": None, "maximize": False,
          "differentiable": False, "capturable": False}


class FlatRMSprop(torch.optim.Optimizer):
    """``torch.optim.RMSprop`` (no momentum, not centred, no weight decay) on flat buffers.

    At construction the parameters are moved into one contiguous buffer: each
    parameter's ``.data`` becomes a view of it, and each ``.grad`` a view of one
    flat gradient buffer, so ``backward()`` accumulates every gradient straight
    into that buffer. A step is then four in-place ops over all the weights,
    whatever their number of tensors, instead of ``torch.optim.RMSprop``'s
    per-tensor (or ``foreach``) kernels; that matters for many tiny updates,
    such as the TD step of ``f_w`` at minibatch 16. The update is the same::

        v <- alpha * v + (1 - alpha) * g^2
        w <- w - lr * g / (sqrt(v) + eps)

    and ``state_dict`` has ``torch.optim.RMSprop``'s layout (``square_avg`` and
    ``step`` per parameter), so checkpoints move between the two.

    Differences from ``torch.optim.RMSprop``, each an error rather than a
    silent change: one parameter group, all parameters of one dtype and device;
    every parameter steps together, so a parameter left without a gradient
    makes :meth:`step` raise (``torch.optim`` would skip it). :meth:`zero_grad`
    zeroes the flat buffer whatever ``set_to_none`` says. Anything that
    replaces ``.grad`` (``module.zero_grad()`` with its default
    ``set_to_none=True``, for example) is tolerated: :meth:`step` copies the
    new gradient into the buffer and points ``.grad`` back at it. Create the
    optimiser after moving the module to its device; ``module.to(...)``
    afterwards would detach the parameters from the buffer (``step`` then
    raises).

    Args:
        params: the parameters (an iterable of tensors, or of one group dict).
        lr (float): learning rate. Default 1e-2 (``torch.optim.RMSprop``'s).
        alpha (float): smoothing constant. Default 0.99.
        eps (float): added to the denominator. Default 1e-8.

    Examples:
        >>> import torch
        >>> from torchrl_sail.optim import FlatRMSprop
        >>> torch.manual_seed(0)  # doctest: +ELLIPSIS
        <torch._C.Generator object at ...>
        >>> a, b = torch.nn.Linear(3, 4), torch.nn.Linear(3, 4)
        >>> b.load_state_dict(a.state_dict())
        <All keys matched successfully>
        >>> ref, flat = torch.optim.RMSprop(a.parameters(), lr=0.1), FlatRMSprop(b.parameters(), lr=0.1)
        >>> x = torch.randn(8, 3)
        >>> for net, opt in ((a, ref), (b, flat)):
        ...     for _ in range(3):
        ...         opt.zero_grad()
        ...         net(x).pow(2).sum().backward()
        ...         opt.step()
        >>> torch.allclose(a.weight, b.weight, atol=1e-6)
        True
    """

    def __init__(self, params: Iterable, lr: float = 1e-2, alpha: float = 0.99, eps: float = 1e-8):
        if not lr >= 0.0:
            raise ValueError(f"FlatRMSprop: lr must be >= 0, got {lr}")
        if not 0.0 <= alpha <= 1.0:
            raise ValueError(f"FlatRMSprop: alpha must be in [0, 1], got {alpha}")
        if not eps >= 0.0:
            raise ValueError(f"FlatRMSprop: eps must be >= 0, got {eps}")
        # the fixed options are torch.optim.RMSprop's group keys, so a state_dict loads into either optimiser
        super().__init__(params, {"lr": lr, "alpha": alpha, "eps": eps, **_FIXED})
        if len(self.param_groups) != 1:
            raise ValueError(f"FlatRMSprop takes one parameter group, got {len(self.param_groups)}")
        ps = self.param_groups[0]["params"]
        if not ps:
            raise ValueError("FlatRMSprop got no parameters")
        kinds = {(p.dtype, p.device) for p in ps}
        if len(kinds) != 1:
            raise ValueError(f"FlatRMSprop needs one dtype and device for all parameters, got {sorted(map(str, kinds))}")
        if any(p.is_sparse for p in ps):
            raise ValueError("FlatRMSprop does not take sparse parameters")
        with torch.no_grad():
            self._flat = torch.cat([p.detach().reshape(-1) for p in ps])
        self._grad = torch.zeros_like(self._flat)
        self._square_avg = torch.zeros_like(self._flat)
        self._denom = torch.empty_like(self._flat)
        self._step = torch.zeros((), dtype=torch.float32)
        self._views: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = []
        off = 0
        for p in ps:
            n = p.numel()
            data, grad = self._flat[off:off + n].view_as(p), self._grad[off:off + n].view_as(p)
            if p.grad is not None:
                grad.copy_(p.grad)
            p.data = data
            p.grad = grad
            self.state[p] = {"step": self._step, "square_avg": self._square_avg[off:off + n].view_as(p)}
            self._views.append((p, data, grad))
            off += n

    def add_param_group(self, param_group: dict) -> None:
        if getattr(self, "_views", None) is not None:
            raise ValueError("FlatRMSprop holds one fixed parameter group: build a new optimiser instead")
        super().add_param_group(param_group)

    def zero_grad(self, set_to_none: bool = True) -> None:
        """Zero the flat gradient buffer (``set_to_none`` is accepted and ignored: ``.grad`` stays a view)."""
        self._grad.zero_()
        for p, _, grad in self._views:
            if p.grad is not grad:
                p.grad = grad

    def _relink(self) -> None:
        eager = not torch.compiler.is_compiling()  # storage pointers are not traceable; eager steps check them
        for i, (p, data, grad) in enumerate(self._views):
            if eager and p.data.data_ptr() != data.data_ptr():
                raise RuntimeError(
                    f"FlatRMSprop: parameter {i} {tuple(p.shape)} no longer lives in the optimiser's buffer "
                    "(moved or replaced after construction?): build the optimiser after module.to(...)")
            if p.grad is None:
                raise RuntimeError(
                    f"FlatRMSprop: parameter {i} {tuple(p.shape)} has no gradient; this optimiser steps all "
                    "parameters together (torch.optim.RMSprop would skip it)")
            if p.grad is not grad:
                with torch.no_grad():
                    grad.copy_(p.grad)
                p.grad = grad

    @torch.no_grad()
    def step(self, closure=None):
        """One RMSprop step over every parameter (returns the closure's loss, if one is given)."""
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        self._relink()
        group = self.param_groups[0]
        alpha, lr, eps = group["alpha"], group["lr"], group["eps"]
        self._step.add_(1)
        rmsprop_update_(self._flat, self._grad, self._square_avg, self._denom, lr=lr, alpha=alpha, eps=eps)
        return loss

    def state_dict(self) -> dict:
        """``torch.optim.RMSprop``'s layout; each parameter gets its own copy of the shared step count."""
        sd = super().state_dict()
        for s in sd["state"].values():
            s["step"] = s["step"].clone()
        return sd

    def load_state_dict(self, state_dict: dict) -> None:
        """Load a ``FlatRMSprop`` or ``torch.optim.RMSprop`` state (the values are copied into the flat buffers)."""
        super().load_state_dict(state_dict)
        group = self.param_groups[0]
        unsupported = {k: group[k] for k in ("momentum", "weight_decay", "centered", "maximize")
                       if group.get(k, _FIXED[k]) != _FIXED[k]}
        if unsupported:
            raise ValueError(f"FlatRMSprop: the state's parameter group asks for {unsupported}, which it does not implement")
        loaded = [self.state[p] for p, _, _ in self._views]
        steps = {float(s["step"]) for s in loaded if "step" in s}
        if len(steps) > 1:
            raise ValueError(f"FlatRMSprop: the parameters' step counts differ ({sorted(steps)}); they must step together")
        if any("square_avg" not in s for s in loaded) and any("square_avg" in s for s in loaded):
            raise ValueError("FlatRMSprop: the state has square_avg for some parameters only")
        for key in ("momentum_buffer", "grad_avg"):
            if any(key in s for s in loaded):
                raise ValueError(f"FlatRMSprop: the state has {key!r} (momentum or centred RMSprop), which it does not implement")
        off = 0
        with torch.no_grad():
            self._step.fill_(steps.pop() if steps else 0.0)
            for (p, _, _), s in zip(self._views, loaded):
                n = p.numel()
                view = self._square_avg[off:off + n].view_as(p)
                view.copy_(s["square_avg"]) if "square_avg" in s else view.zero_()
                self.state[p] = {"step": self._step, "square_avg": view}
                off += n
