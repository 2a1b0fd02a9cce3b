"""``mu = E_{d^pi}[f_w]``: the one estimator of the centring of ``f_w`` (Algorithm 1, line 6)."""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn

from .._validation import require_finite, require_key
from ..modules.grad_nets import find_tabular_grad_net

__all__ = ["StateDistMean"]

MU_MODES = ("batch", "ema")


class StateDistMean(nn.Module):
    """The running estimate ``mu`` of ``E_{d^pi}[f_w(s)]`` (buffer ``mu``, ``[|theta|]``).

    ``f_w`` converges to ``grad log d^pi`` plus an unknown constant; since
    ``E_{d^pi}[grad log d^pi] = 0``, ``f_w - mu`` is the gradient. :meth:`update`
    sets ``mu`` to the mean of ``f_w`` over sampled states (``mode="batch"``) or
    moves an exponential average toward it (``mode="ema"``, ``decay``). With
    ``weights`` (off-policy importance weights) the mean is weighted, an
    estimate of ``E_{d^pi}`` from behaviour data. The on-policy trainer, the
    replay trainer and :mod:`torchrl_sail.verify` all use this class.

    ``f_w`` is read, never trained, here, and is held outside the module tree:
    ``state_dict()`` holds ``mu`` and whether it is set.

    Args:
        grad_net (TensorDictModule): ``f_w``.

    Keyword Args:
        mode (str): ``"batch"`` or ``"ema"``. decay (float): the EMA decay.
        num_params (int, optional): ``|theta|``; read from ``grad_net`` when it says.
        out_key (NestedKey, optional): where ``grad_net`` writes ``f_w``; default its only out key.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.modules import make_tabular_grad_net
        >>> from torchrl_sail.updaters import StateDistMean
        >>> f = make_tabular_grad_net(3, 2)
        >>> f.module.table.data[:] = torch.tensor([[1.0, 0.0], [3.0, 2.0], [0.0, 0.0]])
        >>> mu = StateDistMean(f)
        >>> mu.update(TensorDict({"observation": torch.tensor([0, 1, 1])}, [3]))
        tensor([2.3333, 1.3333])
    """

    def __init__(self, grad_net: TensorDictModule, *, mode: str = "batch", decay: float = 0.99,
                 num_params: int | None = None, out_key=None) -> None:
        super().__init__()
        if mode not in MU_MODES:
            raise ValueError(f"mode must be one of {MU_MODES}, got {mode!r}")
        if not 0.0 <= decay < 1.0:
            raise ValueError(f"decay must lie in [0, 1), got {decay}")
        if num_params is None:
            num_params = getattr(getattr(grad_net, "module", None), "out_features", None)
            if num_params is None:
                raise ValueError("StateDistMean: pass num_params (the grad_net does not say its output size)")
        self.__dict__["grad_net"] = grad_net  # read-only here, not a submodule
        self.__dict__["_tabular"] = find_tabular_grad_net(grad_net)
        if out_key is None:  # f's own output key (a SAILLoss given this estimator sets it to its key)
            outs = list(getattr(grad_net, "out_keys", ["state_dist_grad"]))
            out_key = outs[0] if len(outs) == 1 else "state_dist_grad"
        self.mode, self.decay, self.out_key = mode, float(decay), out_key
        self.num_params = int(num_params)
        device = next((p.device for p in grad_net.parameters()), None)
        self.register_buffer("mu", torch.zeros(self.num_params, device=device))
        self.register_buffer("initialized", torch.zeros((), dtype=torch.bool, device=device))
        self._is_set = False  # host-side copy of ``initialized``: no sync to read it

    @torch.no_grad()
    def mean(self, states: TensorDictBase, weights: torch.Tensor | None = None) -> torch.Tensor:
        """(Weighted) mean of ``f_w`` over the states of ``states`` (``[|theta|]``); changes nothing."""
        owner = type(self).__name__
        n = states.batch_size.numel()
        if n == 0:
            raise ValueError(f"{owner}: cannot average f_w over zero states")
        if weights is not None:
            weights = require_finite(weights.reshape(-1), "weights", owner)
            if not weights.is_floating_point():
                weights = weights.to(torch.get_default_dtype())
            if weights.numel() != n:
                raise ValueError(f"{owner}: {weights.numel()} weights for {n} states")
            if bool((weights < 0).any()) or not bool(weights.sum() > 0):
                raise ValueError(f"{owner}: weights must be non-negative with a positive sum")
        if self._tabular is not None:
            key = self.grad_net.in_keys[0]
            return self._tabular.weighted_mean(require_key(states, key, owner), weights)
        flat = states.reshape(-1).select(*self.grad_net.in_keys)
        for k in self.grad_net.in_keys:
            require_key(flat, k, owner)
        f = self.grad_net(flat.copy()).get(self.out_key)
        if f.shape[-1] != self.num_params:
            raise ValueError(f"{owner}: grad_net output has {f.shape[-1]} entries, expected |theta| = {self.num_params}")
        if weights is None:
            return f.mean(0)
        weights = weights.to(device=f.device, dtype=f.dtype)
        return (weights[:, None] * f).sum(0) / weights.sum()

    @torch.no_grad()
    def update(self, states: TensorDictBase, weights: torch.Tensor | None = None) -> torch.Tensor:
        """Refresh ``mu`` from sampled states (batch mean or EMA); returns it."""
        m = self.mean(states, weights)
        if self.mode == "batch" or not self._is_set:
            self.mu.copy_(m)
        else:
            self.mu.mul_(self.decay).add_(m, alpha=1 - self.decay)
        self.initialized.fill_(True)
        self._is_set = True
        return self.mu

    @property
    def is_set(self) -> bool:
        """Whether :meth:`update` has run (or a state with ``mu`` set was loaded)."""
        return self._is_set

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)
        self._is_set = bool(self.initialized)
