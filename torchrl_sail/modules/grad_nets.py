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
    also updated in place by :class:`~torchrl_sail.updaters.SequentialTabularTD`.

    ``state_dict()`` stores only the non-zero rows (``table_rows``, ``table_values``):
    at racetrack size the dense table is 1.1 GB, the rows SAIL has visited a
    small part of it. ``load_state_dict`` accepts that form and the dense ``table``.

    Examples:
        >>> import torch
        >>> from torchrl_sail.modules import TabularGradNet
        >>> f = TabularGradNet(5, 10)
        >>> f(torch.tensor([0, 4])).shape
        torch.Size([2, 10])
        >>> with torch.no_grad():
        ...     f.table[3] = 1.0
        >>> sorted(f.state_dict()), f.state_dict()["table_rows"]
        (['table_rows', 'table_values'], tensor([3]))
    """

    def __init__(self, num_states: int, num_params: int, *, sparse_grad: bool = True):
        super().__init__()
        self.num_states, self.num_params = num_states, num_params
        self.table = nn.Parameter(torch.zeros(num_states, num_params))
        self.sparse_grad = sparse_grad

    @property
    def out_features(self) -> int:
        return self.num_params

    def _save_to_state_dict(self, destination, prefix, keep_vars):
        table = self.table if keep_vars else self.table.detach()
        rows = (table != 0).any(-1).nonzero().squeeze(-1)
        destination[prefix + "table_rows"] = rows
        destination[prefix + "table_values"] = table[rows].clone()

    def _load_from_state_dict(self, state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys,
                              error_msgs):
        rows_key, values_key = prefix + "table_rows", prefix + "table_values"
        if rows_key not in state_dict:  # the dense form
            super()._load_from_state_dict(state_dict, prefix, local_metadata, strict, missing_keys,
                                          unexpected_keys, error_msgs)
            return
        rows, values = state_dict[rows_key], state_dict[values_key]
        if values.shape[-1:] != self.table.shape[-1:] or rows.numel() != values.shape[0] or (
                rows.numel() and int(rows.max()) >= self.num_states):
            error_msgs.append(f"the saved table rows {list(values.shape)} (max row "
                              f"{int(rows.max()) if rows.numel() else -1}) do not fit this table {list(self.table.shape)}")
            return
        with torch.no_grad():
            self.table.zero_()
            self.table[rows.to(self.table.device)] = values.to(self.table)

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        idx = observation.long()
        if idx.shape[-1:] == (1,) and idx.ndim > 1:
            idx = idx.squeeze(-1)
        return F.embedding(idx, self.table, sparse=self.sparse_grad)

    def weighted_mean(self, observation: torch.Tensor, weights: torch.Tensor | None = None) -> torch.Tensor:
        """``sum_i w_i f[s_i] / sum_i w_i`` without materialising the gathered rows.

        A state that repeats is read once, weighted by its count (or its summed weights):
        sampled and demonstrated racetrack states repeat a lot (the 920 demonstrated pairs
        visit 34 states), and reading a row is the cost (a racetrack row is 148 kB).
        """
        table = self.table.detach()
        idx = observation.reshape(-1).long().to(table.device)
        if weights is not None:
            weights = weights.reshape(-1).to(device=table.device, dtype=table.dtype)
            total = weights.sum()
        else:
            total = torch.tensor(float(idx.numel()), dtype=table.dtype, device=table.device)
        # folding needs the values (unique's output size depends on them): not on meta tensors, nor while
        # torch.compile traces (a data-dependent shape would break the graph); the plain sum is the same mean
        if idx.numel() > 1 and idx.device.type != "meta" and not torch.compiler.is_compiling():
            rows, inverse = torch.unique(idx, return_inverse=True)
            if rows.numel() < idx.numel():
                per_row = torch.ones_like(idx, dtype=table.dtype) if weights is None else weights
                weights = torch.zeros(rows.numel(), dtype=table.dtype, device=table.device).index_add_(
                    0, inverse, per_row)
                idx = rows
        out = F.embedding_bag(
            idx, table, torch.zeros(1, dtype=torch.long, device=table.device),
            mode="sum", per_sample_weights=weights,
        )[0]
        return out / total


def make_tabular_grad_net(
    num_states: int,
    num_params: int,
    *,
    in_key="observation",
    out_key="state_dist_grad",
    sparse_grad: bool = True,
    device: torch.device | str | None = None,
) -> TensorDictModule:
    """A :class:`TabularGradNet` as a ``TensorDictModule`` (``in_key -> out_key``) on ``device``."""
    module = TensorDictModule(
        TabularGradNet(num_states, num_params, sparse_grad=sparse_grad), in_keys=[in_key], out_keys=[out_key]
    )
    return module if device is None else module.to(device)


def make_mlp_grad_net(
    in_features: int,
    num_params: int,
    hidden: Sequence[int] = (80, 80),
    *,
    in_key="observation",
    out_key="state_dist_grad",
    zero_last: bool = True,
    input_norm: bool = False,
    device: torch.device | str | None = None,
) -> TensorDictModule:
    """The paper's walker gradient network: ``in -> 80 -> 80 -> |theta|`` (ReLU).

    With ``zero_last`` the output layer starts at zero, so ``f`` starts as the
    zero gradient rather than as noise of size ``|theta|``. With ``input_norm``
    a :class:`~torchrl_sail.modules.Standardize` comes first (the module's
    ``[0]``; set its statistics with ``f.module[0].set_(loc, scale)``). The network is
    initialised on the CPU (the same initial weights whatever the device) and then moved
    to ``device``.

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
    module = TensorDictModule(net, in_keys=[in_key], out_keys=[out_key])
    return module if device is None else module.to(device)


def find_tabular_grad_net(module: nn.Module) -> TabularGradNet | None:
    """The :class:`TabularGradNet` inside ``module`` if it is its only parametrised part."""
    tables = [m for m in module.modules() if isinstance(m, TabularGradNet)]
    if len(tables) == 1 and sum(p.numel() for p in module.parameters()) == tables[0].table.numel():
        return tables[0]
    return None
