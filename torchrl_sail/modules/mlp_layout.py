"""Where a plain MLP ``f_w`` keeps its tensors: what the hand-written TD paths need to read them.

:func:`make_mlp_grad_net` builds an optional :class:`~torchrl_sail.modules.Standardize`
followed by ``Linear`` layers with ``ReLU``/``Tanh`` between them. Both hand-written
paths of the semi-gradient TD step (the loss's fused forward/backward and
:class:`~torchrl_sail.updaters.FlatMLPTD`) need the same facts about such a network:
its layers in call order, each layer's tensors, and why another network is not one.
"""
from __future__ import annotations

from dataclasses import dataclass

from tensordict.nn import TensorDictModule
from torch import nn

from .standardize import Standardize

__all__ = ["MLPLayout", "mlp_layout"]

ACTIVATIONS = (nn.ReLU, nn.Tanh)


@dataclass(frozen=True)
class MLPLayout:
    """The tensors of a plain MLP, as keys of its parameter TensorDict.

    Attributes:
        standardize: ``(loc key, scale key)`` of the leading ``Standardize``, or None.
        layers: ``(weight key, bias key, activation)`` per ``Linear`` in call order;
            ``activation`` is ``nn.ReLU``, ``nn.Tanh`` or None (the output layer).
    """

    standardize: tuple[tuple[str, ...], tuple[str, ...]] | None
    layers: tuple[tuple[tuple[str, ...], tuple[str, ...], type | None], ...]


def _leaf_layers(net: nn.Module) -> tuple[list[tuple[str, nn.Module]], str | None]:
    """``[(name, leaf module), ...]`` of ``net`` in call order, or ``([], why not)``."""
    if type(net) is not TensorDictModule:
        return [], f"grad_net is a {type(net).__name__}, not a plain TensorDictModule"
    if len(net.in_keys) != 1 or len(net.out_keys) != 1:
        return [], "grad_net must read one observation key and write one output"
    leaves = []
    for name, m in net.named_modules():
        if next(m.children(), None) is not None:
            if not isinstance(m, (nn.Sequential, TensorDictModule)):
                return [], f"{type(m).__name__} is not a Sequential"
            continue
        leaves.append((name, m))
    return leaves, None


def mlp_layout(net: nn.Module) -> tuple[MLPLayout | None, str | None]:
    """``(layout, None)`` when ``net`` is a plain MLP ``TensorDictModule``, else ``(None, the reason)``.

    The keys are those of ``TensorDict.from_module(net)`` (and of a LossModule's
    ``convert_to_functional`` parameters for ``net``).

    Examples:
        >>> from torchrl_sail.modules import make_mlp_grad_net
        >>> from torchrl_sail.modules.mlp_layout import mlp_layout
        >>> layout, why = mlp_layout(make_mlp_grad_net(3, 10, (8,), input_norm=True))
        >>> why is None, layout.standardize[0], [act.__name__ if act else None for _, _, act in layout.layers]
        (True, ('module', '0', 'loc'), ['ReLU', None])
        >>> mlp_layout(make_mlp_grad_net(3, 10, (8,)).module)[1]
        'grad_net is a MLP, not a plain TensorDictModule'
    """
    leaves, why = _leaf_layers(net)
    if why:
        return None, why
    kept = [(name, m) for name, m in leaves if not isinstance(m, nn.Identity)]
    standardize = None
    if kept and isinstance(kept[0][1], Standardize):
        key = tuple(kept[0][0].split("."))
        standardize = ((*key, "loc"), (*key, "scale"))
        kept = kept[1:]
    layers: list[list] = []
    for name, m in kept:
        if isinstance(m, nn.Linear):
            if layers and layers[-1][2] is None:
                return None, "two Linear layers without an activation between them"
            if m.bias is None:
                return None, "Linear layers without bias are not supported"
            key = tuple(name.split("."))
            layers.append([(*key, "weight"), (*key, "bias"), None])
        elif isinstance(m, ACTIVATIONS):
            if not layers or layers[-1][2] is not None:
                return None, f"{type(m).__name__} must follow a Linear layer"
            layers[-1][2] = type(m)
        else:
            return None, f"layer {type(m).__name__} is not supported (Standardize, Linear, ReLU, Tanh)"
    if not layers or layers[-1][2] is not None:
        return None, "f must end with a Linear layer"
    return MLPLayout(standardize, tuple(tuple(layer) for layer in layers)), None
