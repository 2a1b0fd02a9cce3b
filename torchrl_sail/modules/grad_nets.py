"""Gradient networks ``f_w(s) ~ grad_theta log d^pi(s)``: a table and an MLP."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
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

    ``state_dict()`` stores only the non-zero entries, bit for bit: the indices of
    the rows that hold one (``table_rows``), a bit mask of each such row's non-zero
    entries (``table_mask``, ``[rows, ceil(P / 8)]`` bytes, numpy's ``packbits``
    order) and their values in row-major order (``table_values``). At racetrack
    size the dense table is 1.1 GB; SAIL touches a part of its rows and a part of
    each touched row stays zero. An entry counts as non-zero by its bits, so
    ``-0.0`` and ``nan`` come back as they were. ``load_state_dict`` also accepts
    the non-zero rows alone (``table_rows``, ``table_values`` ``[rows, P]``) and the
    dense ``table``.

    Examples:
        >>> import torch
        >>> from torchrl_sail.modules import TabularGradNet
        >>> f = TabularGradNet(5, 10)
        >>> f(torch.tensor([0, 4])).shape
        torch.Size([2, 10])
        >>> with torch.no_grad():
        ...     f.table[3] = 1.0
        >>> sd = f.state_dict()
        >>> sorted(sd), sd["table_rows"], sd["table_mask"].shape, sd["table_values"].shape
        (['table_mask', 'table_rows', 'table_values'], tensor([3]), torch.Size([1, 2]), torch.Size([10]))
        >>> g = TabularGradNet(5, 10)
        >>> _ = g.load_state_dict(sd)
        >>> torch.equal(g.table, f.table)
        True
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
        rows, mask, values = _sparse_rows(self.table.detach())
        destination[prefix + "table_rows"] = rows
        destination[prefix + "table_mask"] = mask
        destination[prefix + "table_values"] = values

    def _load_from_state_dict(self, state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys,
                              error_msgs):
        rows_key, mask_key, values_key = (prefix + k for k in ("table_rows", "table_mask", "table_values"))
        if rows_key not in state_dict:  # the dense form
            super()._load_from_state_dict(state_dict, prefix, local_metadata, strict, missing_keys,
                                          unexpected_keys, error_msgs)
            return
        rows, values = state_dict[rows_key], state_dict[values_key]
        shape = list(self.table.shape)
        if mask_key not in state_dict:  # the non-zero rows alone
            if values.shape[-1:] != self.table.shape[-1:] or rows.numel() != values.shape[0] or not _fits(
                    rows, self.num_states):
                error_msgs.append(f"the saved table rows {list(values.shape)} (max row "
                                  f"{int(rows.max()) if rows.numel() else -1}) do not fit this table {shape}")
                return
            with torch.no_grad():
                self.table.zero_()
                self.table[rows.to(self.table.device)] = values.to(self.table)
            return
        mask = state_dict[mask_key]
        if mask.dtype != torch.uint8 or tuple(mask.shape) != (rows.numel(), -(-self.num_params // 8)) or (
                values.ndim != 1 or values.dtype != self.table.dtype or not _fits(rows, self.num_states)):
            error_msgs.append(f"the saved sparse table ({rows.numel()} rows, mask {list(mask.shape)} of "
                              f"{mask.dtype}, {values.numel()} values of {values.dtype}) does not fit this table "
                              f"{shape} of {self.table.dtype}")
            return
        bits = np.unpackbits(mask.numpy(), axis=1, count=self.num_params).view(bool)
        counts = bits.sum(1)
        if int(counts.sum()) != values.numel():
            error_msgs.append(f"the saved sparse table's mask marks {int(counts.sum())} entries and it holds "
                              f"{values.numel()} values")
            return
        with torch.no_grad():
            self.table.zero_()
            on_cpu = self.table.device.type == "cpu"
            target = self.table.detach() if on_cpu else torch.zeros(rows.numel(), self.num_params,
                                                                      dtype=self.table.dtype)
            dst = _as_int(target).numpy()
            src = _as_int(values).numpy()
            offset = 0
            for i, r in enumerate(rows.tolist()):
                n = int(counts[i])
                dst[r if on_cpu else i][bits[i]] = src[offset:offset + n]
                offset += n
            if not on_cpu:
                self.table[rows.to(self.table.device)] = target.to(self.table.device)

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



_INT_OF = {1: torch.uint8, 2: torch.int16, 4: torch.int32, 8: torch.int64}


def _as_int(t: torch.Tensor) -> torch.Tensor:
    """``t``'s bits as integers of its size (numpy has no bfloat16; ``-0.0`` and ``nan`` are non-zero bits)."""
    return t.view(_INT_OF[t.element_size()]) if t.is_floating_point() else t


def _bits(t: torch.Tensor) -> torch.Tensor:
    """Where ``t``'s entries are non-zero as bits (``-0.0`` and ``nan`` count)."""
    return _as_int(t) != 0


def _sparse_rows(table: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(rows, packed masks, values)`` of a 2-d table's non-zero entries (see :class:`TabularGradNet`).

    One row at a time through numpy views: gathering the touched rows first would copy them whole
    (a racetrack table's touched rows are hundreds of MB)."""
    if table.device.type == "cpu":
        src = _as_int(table).numpy()
        rows = torch.from_numpy(np.flatnonzero(src.any(1)))  # numpy's any stops at a row's first non-zero
        at = rows.tolist()
    else:
        rows = _bits(table).any(-1).nonzero().squeeze(-1)
        src = _as_int(table.index_select(0, rows)).cpu().numpy()
        at = range(rows.numel())
    mask = np.empty((rows.numel(), table.shape[-1]), dtype=bool)
    values = []
    for i, r in enumerate(at):
        row = src[r]
        np.not_equal(row, 0, out=mask[i])
        values.append(row[mask[i]])
    flat = np.concatenate(values) if values else np.empty(0, dtype=src.dtype)
    return (rows.cpu(), torch.from_numpy(np.packbits(mask, axis=1)),
            torch.from_numpy(flat).view(table.dtype))


def _fits(idx: torch.Tensor, size: int) -> bool:
    return idx.ndim == 1 and not idx.is_floating_point() and (
        idx.numel() == 0 or (int(idx.min()) >= 0 and int(idx.max()) < size))
