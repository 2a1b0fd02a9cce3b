"""The semi-gradient TD error of a plain MLP ``f_w``, its forward and backward written out.

For ``f`` = Linear / activation / ... / Linear (what :func:`~torchrl_sail.modules.make_mlp_grad_net`
builds), the TD error of :class:`~torchrl_sail.objectives.StateDistGradLoss`,
``|| f(s') - sg(gamma f(s) + g) ||^2`` per transition, is one autograd node here:

* the forwards of ``s`` and ``s'`` are one stacked pass (one GEMM per layer, not two);
* the backward is written out and runs on the ``s'`` half only (the semi-gradient rule):
  one GEMM per weight matrix and one per hidden layer's input gradient, nothing for the
  ``s`` half, which autograd would otherwise record as a graph that is never used.

Autograd's version of the same step records some twenty nodes on ``[B, |theta|]``
tensors (for the walker's 2904-entry output) and runs two separate forwards; this one
computes the same values and gradients (``tests/test_state_dist_grad.py`` checks them at
float64 precision against autograd) in fewer, larger operations.
"""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torch import nn
from torch.autograd.function import once_differentiable

from ..modules.mlp_layout import MLPLayout

__all__ = ["MLPSemiGradient"]


class _SemiGradientSquaredError(torch.autograd.Function):
    """``||f(s') - (gamma f(s) + g)||^2`` per row; gradients reach ``f``'s weights through ``f(s')`` only."""

    @staticmethod
    def forward(ctx, x, x_next, g, gamma, activations, *weights):  # weights: W0, b0, W1, b1, ...
        b = x.shape[0]
        h = torch.cat([x, x_next])
        inputs = [h]  # each Linear's (stacked) input
        for i, act in enumerate(activations):
            h = torch.addmm(weights[2 * i + 1], h, weights[2 * i].t())
            if act is nn.ReLU:
                h.relu_()
            elif act is nn.Tanh:
                h.tanh_()
            inputs.append(h)
        diff = torch.sub(h[b:], h[:b], alpha=gamma).sub_(g)  # f(s') - gamma f(s) - g
        ctx.activations = activations
        ctx.save_for_backward(diff, *(t[b:] for t in inputs[:-1]), *weights[0::2])
        return diff.square().sum(-1)

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_sq):
        diff, *saved = ctx.saved_tensors
        n = len(ctx.activations)
        inputs, mats = saved[:n], saved[n:]
        needs = ctx.needs_input_grad[5:]
        d = diff * (2 * grad_sq).unsqueeze(1)  # d loss / d f(s')
        grads = [None] * (2 * n)
        for i in range(n - 1, -1, -1):
            if needs[2 * i]:
                grads[2 * i] = d.t() @ inputs[i]
            if needs[2 * i + 1]:
                grads[2 * i + 1] = d.sum(0)
            if i:
                d = d @ mats[i]
                act = ctx.activations[i - 1]
                if act is nn.ReLU:
                    d = torch.ops.aten.threshold_backward(d, inputs[i], 0.0)
                elif act is nn.Tanh:
                    d = torch.ops.aten.tanh_backward(d, inputs[i])
        return (None, None, None, None, None, *grads)


class MLPSemiGradient:
    """The per-transition squared TD error of a plain MLP ``f``, as one autograd node.

    Built from the network's :class:`~torchrl_sail.modules.mlp_layout.MLPLayout` and the
    key order of its parameter TensorDict; called with that TensorDict, so the
    parameters are always the current ones (a LossModule's ``grad_net_params``, moved
    or reloaded, still works).

    Args:
        layout: the network's layout (:func:`~torchrl_sail.modules.mlp_layout.mlp_layout`).
        keys: the leaf keys of the parameter TensorDict, in ``keys(True, True)`` order.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.modules import make_mlp_grad_net
        >>> from torchrl_sail.modules.mlp_layout import mlp_layout
        >>> from torchrl_sail.objectives.mlp_semi_gradient import MLPSemiGradient
        >>> f = make_mlp_grad_net(3, 5, (8,), zero_last=False)
        >>> params = TensorDict.from_module(f)
        >>> sq = MLPSemiGradient(mlp_layout(f)[0], list(params.keys(True, True)))
        >>> x, x_next, g = torch.randn(4, 3), torch.randn(4, 3), torch.randn(4, 5)
        >>> with torch.no_grad():
        ...     ref = (f.module(x_next) - f.module(x) - g).pow(2).sum(-1)
        >>> torch.allclose(sq(params, x, x_next, g, gamma=1.0), ref, atol=1e-5)
        True
    """

    def __init__(self, layout: MLPLayout, keys: list) -> None:
        position = {k: i for i, k in enumerate(keys)}
        self.num_leaves = len(keys)
        self.standardize = None if layout.standardize is None else tuple(position[k] for k in layout.standardize)
        self.weights = tuple(position[k] for w, b, _ in layout.layers for k in (w, b))
        self.activations = tuple(act for _, _, act in layout.layers)

    def tensors(self, params: TensorDictBase) -> list[torch.Tensor]:
        leaves = list(params.values(True, True))
        if len(leaves) != self.num_leaves:
            raise RuntimeError(f"MLPSemiGradient: the parameters have {len(leaves)} leaves, the layout "
                               f"{self.num_leaves}: build it again for this network")
        return leaves

    def __call__(self, params: TensorDictBase, x: torch.Tensor, x_next: torch.Tensor, g: torch.Tensor, *,
                 gamma: float) -> torch.Tensor:
        """``||f(s') - sg(gamma f(s) + g)||^2`` per transition, ``[*B]`` (``x``: ``[*B, in]``)."""
        leaves = self.tensors(params)
        if self.standardize is not None:
            loc, scale = (leaves[i] for i in self.standardize)
            x, x_next = (x - loc) / scale, (x_next - loc) / scale
        batch = x.shape[:-1]
        sq = _SemiGradientSquaredError.apply(
            x.reshape(-1, x.shape[-1]), x_next.reshape(-1, x_next.shape[-1]), g.reshape(-1, g.shape[-1]),
            float(gamma), self.activations, *(leaves[i] for i in self.weights))
        return sq.reshape(batch)
