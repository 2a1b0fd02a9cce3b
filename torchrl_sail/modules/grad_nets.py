"""Gradient networks ``f_w(s) ~ grad_theta log d^pi(s)``: a table and an MLP."""
from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import MLP

from .standardize import Standardize

__all__ = ["TabularGradNet", "make_tabular_grad_net", "make_mlp_grad_net", "find_tabular_grad_net"]


class TabularGradNet(nn.Module):
    """An ``[S, P]`` table ``f[s]``: one row of ``|theta|`` entries per state.

    With ``sparse_grad=True`` (default) autograd returns a sparse gradient that
    touches only the looked-up rows (use ``torch.optim.SGD``); the table is
    also updated in place by :meth:`StateDistGradLoss.online_update_
    <torchrl_sail.objectives.StateDistGradLoss.online_update_>`.

    Examples:
        >>> import torch
        >>> from torchrl_sail.modules import TabularGradNet
        >>> f = TabularGradNet(5, 10)
        >>> f(torch.tensor([0, 4])).shape
        torch.Size([2, 10])
    """

    def __init__(self, num_states: int, num_params: int, *, sparse_grad: bool = True):
        super().__init__()
        self.num_states, self.num_params = num_states, num_params
        self.table = nn.Parameter(torch.zeros(num_states, num_params))
        self.sparse_grad = sparse_grad

    @property
    def out_features(self) -> int:
        return self.num_params

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        idx = observation.long()
        if idx.shape[-1:] == (1,) and idx.ndim > 1:
            idx = idx.squeeze(-1)
        return F.embedding(idx, self.table, sparse=self.sparse_grad)

    def weighted_mean(self, observation: torch.Tensor, weights: torch.Tensor | None = None) -> torch.Tensor:
        """``sum_i w_i f[s_i] / sum_i w_i`` without materialising the gathered rows."""
        idx = observation.reshape(-1).long()
        if weights is not None:
            weights = weights.reshape(-1).to(self.table.dtype)
            total = weights.sum()
        else:
            total = torch.tensor(float(idx.numel()))
        out = F.embedding_bag(
            idx, self.table.detach(), torch.zeros(1, dtype=torch.long),
            mode="sum", per_sample_weights=weights,
        )[0]
        return out / total


def make_tabular_grad_net(
    num_states: int, num_params: int, *, in_key="observation", out_key="state_dist_grad", sparse_grad: bool = True
) -> TensorDictModule:
    """A :class:`TabularGradNet` as a ``TensorDictModule`` (``in_key -> out_key``)."""
    return TensorDictModule(
        TabularGradNet(num_states, num_params, sparse_grad=sparse_grad), in_keys=[in_key], out_keys=[out_key]
    )


def make_mlp_grad_net(
    in_features: int,
    num_params: int,
    hidden: Sequence[int] = (80, 80),
    *,
    in_key="observation",
    out_key="state_dist_grad",
    zero_last: bool = True,
    input_norm: bool = False,
) -> TensorDictModule:
    """The paper's walker gradient network: ``in -> 80 -> 80 -> |theta|`` (ReLU).

    With ``zero_last`` the output layer starts at zero, so ``f`` starts as the
    zero gradient rather than as noise of size ``|theta|``. With ``input_norm``
    a :class:`~torchrl_sail.modules.Standardize` comes first (the module's
    ``[0]``; set its statistics with ``f.module[0].set_(loc, scale)``).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.modules import make_mlp_grad_net
        >>> f = make_mlp_grad_net(24, 2908)
        >>> f(TensorDict({"observation": torch.randn(3, 24)}, [3]))["state_dist_grad"].shape
        torch.Size([3, 2908])
    """
    net = MLP(in_features=in_features, out_features=num_params, num_cells=list(hidden), activation_class=nn.ReLU)
    if zero_last:
        nn.init.zeros_(net[-1].weight)
        nn.init.zeros_(net[-1].bias)
    if input_norm:
        net = nn.Sequential(Standardize(in_features), net)
    net.out_features = num_params
    return TensorDictModule(net, in_keys=[in_key], out_keys=[out_key])


def find_tabular_grad_net(module: nn.Module) -> TabularGradNet | None:
    """The :class:`TabularGradNet` inside ``module`` if it is its only parametrised part."""
    tables = [m for m in module.modules() if isinstance(m, TabularGradNet)]
    if len(tables) == 1 and sum(p.numel() for p in module.parameters()) == tables[0].table.numel():
        return tables[0]
    return None
