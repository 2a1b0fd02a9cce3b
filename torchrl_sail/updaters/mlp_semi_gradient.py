"""The semi-gradient TD error of a plain MLP ``f_w``, its forward and backward written out.

For ``f`` = Linear / activation / ... / Linear (what :func:`~torchrl_sail.modules.make_mlp_grad_net`
builds), the TD error of :class:`~torchrl_sail.objectives.StateDistGradLoss`,
``|| f(s') - sg(gamma f(s) + g) ||^2`` per transition, is one autograd node here
(:class:`FusedTDLoss` runs the loss with it; :class:`~torchrl_sail.updaters.MinibatchTD` uses it
where it applies, the loss's own ``forward`` is plain autograd):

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
from tensordict.utils import unravel_key
from torch import nn
from torch.autograd.function import once_differentiable

from ..modules.mlp_layout import MLPLayout, mlp_layout

__all__ = ["FusedTDLoss", "MLPSemiGradient", "activate_", "activation_backward", "mlp_forward",
           "semi_gradient_backward"]


def activate_(h: torch.Tensor, act: type | None) -> torch.Tensor:
    """``act`` (``nn.ReLU``, ``nn.Tanh`` or None) applied to ``h`` in place."""
    if act is nn.ReLU:
        h.relu_()
    elif act is nn.Tanh:
        h.tanh_()
    return h


def activation_backward(d: torch.Tensor, out: torch.Tensor, act: type | None) -> torch.Tensor:
    """The gradient ``d`` through ``act``, from the activation's output ``out``."""
    if act is nn.ReLU:
        return torch.ops.aten.threshold_backward(d, out, 0.0)
    if act is nn.Tanh:
        return torch.ops.aten.tanh_backward(d, out)
    return d


def mlp_forward(h: torch.Tensor, weights, activations) -> list[torch.Tensor]:
    """Every layer's output for the input rows ``h`` (``weights``: W0, b0, W1, b1, ...)."""
    outs = []
    for i, act in enumerate(activations):
        h = activate_(torch.addmm(weights[2 * i + 1], h, weights[2 * i].t()), act)
        outs.append(h)
    return outs


def semi_gradient_backward(d: torch.Tensor, inputs, mats, activations, needs=None) -> list[torch.Tensor | None]:
    """``[dW0, db0, dW1, db1, ...]`` from ``d`` = d loss / d f(s') through the ``s'`` rows only.

    ``inputs``: each Linear's input on the ``s'`` rows; ``mats``: the weight matrices; ``needs``:
    which of the gradients to compute (default all; the others are None).
    """
    n = len(activations)
    grads: list[torch.Tensor | None] = [None] * (2 * n)
    for i in range(n - 1, -1, -1):
        if needs is None or needs[2 * i]:
            grads[2 * i] = d.t() @ inputs[i]
        if needs is None or needs[2 * i + 1]:
            grads[2 * i + 1] = d.sum(0)
        if i:
            d = activation_backward(d @ mats[i], inputs[i], activations[i - 1])
    return grads


class _SemiGradientSquaredError(torch.autograd.Function):
    """``||f(s') - (gamma f(s) + g)||^2`` per row; gradients reach ``f``'s weights through ``f(s')`` only."""

    @staticmethod
    def forward(ctx, x, x_next, g, gamma, activations, *weights):  # weights: W0, b0, W1, b1, ...
        b = x.shape[0]
        stacked = torch.cat([x, x_next])
        outs = mlp_forward(stacked, weights, activations)
        diff = torch.sub(outs[-1][b:], outs[-1][:b], alpha=gamma).sub_(g)  # f(s') - gamma f(s) - g
        ctx.activations = activations
        ctx.save_for_backward(diff, *(t[b:] for t in [stacked, *outs[:-1]]), *weights[0::2])
        return diff.square().sum(-1)

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_sq):
        diff, *saved = ctx.saved_tensors
        n = len(ctx.activations)
        d = diff * (2 * grad_sq).unsqueeze(1)  # d loss / d f(s')
        grads = semi_gradient_backward(d, saved[:n], saved[n:], ctx.activations, ctx.needs_input_grad[5:])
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
        >>> from torchrl_sail.updaters.mlp_semi_gradient import MLPSemiGradient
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


class FusedTDLoss:
    """:class:`~torchrl_sail.objectives.StateDistGradLoss`'s forward with ``f(s)``, ``f(s')`` and the
    semi-gradient as one :class:`MLPSemiGradient` node: the same output (values and gradients to
    float rounding), fewer operations, for a plain MLP ``f``.

    The node is differentiable once (no double backward through it). Where it does not apply (an input
    state requires grad, or ``grad_net`` no longer writes the loss's ``state_dist_grad`` key) the call
    is the loss's own forward.

    Args:
        td_loss: the :class:`~torchrl_sail.objectives.StateDistGradLoss`.

    Raises:
        TypeError: ``td_loss``'s ``grad_net`` is not a plain MLP (the message says why).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.modules import make_gaussian_actor, make_mlp_grad_net
        >>> from torchrl_sail.objectives import StateDistGradLoss
        >>> from torchrl_sail.updaters.mlp_semi_gradient import FusedTDLoss
        >>> actor = make_gaussian_actor(3, 2, hidden=(8,))
        >>> loss = StateDistGradLoss(make_mlp_grad_net(3, 50, (16,), zero_last=False), actor)
        >>> batch = TensorDict({"observation": torch.randn(5, 3), "action": torch.randn(5, 2),
        ...                     "next": {"observation": torch.randn(5, 3)}}, [5])
        >>> fused, plain = FusedTDLoss(loss)(batch), loss(batch)
        >>> torch.allclose(fused["loss_state_dist_grad"], plain["loss_state_dist_grad"], rtol=1e-5)
        True
    """

    def __init__(self, td_loss) -> None:
        layout, why = mlp_layout(td_loss.grad_net)
        if layout is None:
            raise TypeError(f"FusedTDLoss needs a plain MLP grad_net: {why}")
        out = td_loss.grad_net_params.get(layout.layers[-1][0]).shape[0]
        if out != td_loss.num_params:
            raise ValueError(f"grad_net outputs {out} entries per state but the policy has "
                             f"|theta| = {td_loss.num_params} parameters: they must be equal")
        self.td_loss = td_loss
        self.semi_gradient = MLPSemiGradient(layout, list(td_loss.grad_net_params.keys(True, True)))

    @staticmethod
    def why_not(td_loss) -> str | None:
        """None when :class:`FusedTDLoss` applies to ``td_loss``, else the reason."""
        return mlp_layout(td_loss.grad_net)[1]

    def __call__(self, tensordict: TensorDictBase) -> TensorDictBase:
        loss = self.td_loss
        if list(loss.grad_net.out_keys) != [unravel_key(loss.tensor_keys.state_dist_grad)]:
            return loss(tensordict)
        nxt, g, w, mask = loss.inputs(tensordict)
        key = loss.grad_net.in_keys[0]
        x, x_next = tensordict.get(key), nxt.get(key)
        if x.requires_grad or x_next.requires_grad:  # the fused node has no gradient for the states
            return loss(tensordict)
        sq = self.semi_gradient(loss.grad_net_params, x, x_next, g, gamma=loss.gamma)
        return loss.output(sq, w, mask)
