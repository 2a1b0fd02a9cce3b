"""The tabular f's state: only its non-zero entries are saved, and they come back bit for bit."""
import math

import pytest
import torch

from torchrl_sail.modules import TabularGradNet


def _bits(t):
    return t.detach().view(torch.int32)


def _random_table(S, P, seed, rows=0.3, density=0.4):
    g = torch.Generator().manual_seed(seed)
    f = TabularGradNet(S, P)
    with torch.no_grad():
        live = torch.rand(S, generator=g) < rows
        keep = (torch.rand(S, P, generator=g) < density) & live[:, None]
        f.table.copy_(torch.where(keep, torch.randn(S, P, generator=g), 0.0))  # no -0.0 (a non-zero bit pattern)
    return f


def _roundtrip(f):
    g = TabularGradNet(f.num_states, f.num_params)
    with torch.no_grad():
        g.table.fill_(7.0)  # whatever was there before is replaced
    g.load_state_dict(f.state_dict())
    return g


@pytest.mark.parametrize("S,P,seed", [(1, 1, 0), (5, 8, 1), (13, 37, 2), (40, 1001, 3)])
def test_save_load_is_bit_exact(S, P, seed):
    f = _random_table(S, P, seed)
    g = _roundtrip(f)
    assert torch.equal(g.table, f.table) and torch.equal(_bits(g.table), _bits(f.table))


def test_signed_zeros_and_non_finite_entries_come_back_as_they_were():
    f = TabularGradNet(4, 10)
    with torch.no_grad():
        f.table[1, 3] = -0.0
        f.table[2, 0], f.table[2, 9], f.table[2, 5] = math.nan, math.inf, -math.inf
        f.table[3, 4] = 1e-45  # the smallest subnormal
    sd = f.state_dict()
    assert sd["table_rows"].tolist() == [1, 2, 3] and sd["table_values"].numel() == 5
    g = _roundtrip(f)
    assert torch.equal(_bits(g.table), _bits(f.table))


def test_an_empty_table_saves_nothing_dense():
    f = TabularGradNet(6, 9)
    sd = f.state_dict()
    assert sd["table_rows"].numel() == 0 and sd["table_values"].numel() == 0 and sd["table_mask"].shape == (0, 2)
    assert torch.equal(_roundtrip(f).table, torch.zeros(6, 9))


def test_the_saved_state_costs_what_it_holds():
    """Bytes: 4 per non-zero value plus one bit per entry of a touched row (and 8 per touched row)."""
    f = _random_table(200, 4000, 4, rows=0.1, density=0.05)
    sd = f.state_dict()
    nbytes = sum(t.numel() * t.element_size() for t in sd.values())
    rows, nnz = int((f.table != 0).any(-1).sum()), int((f.table != 0).sum())
    assert nbytes == 8 * rows + rows * 500 + 4 * nnz
    assert nbytes < 0.1 * f.table.numel() * 4


def test_the_older_forms_still_load():
    f = _random_table(9, 12, 5)
    rows = (f.table != 0).any(-1).nonzero().squeeze(-1)
    for old in ({"table_rows": rows, "table_values": f.table.detach()[rows].clone()},
                {"table": f.table.detach().clone()}):
        g = TabularGradNet(9, 12)
        g.load_state_dict(old)
        assert torch.equal(g.table, f.table)


def test_a_state_that_does_not_fit_is_refused():
    sd = _random_table(9, 12, 6).state_dict()
    with pytest.raises(RuntimeError, match="does not fit this table"):
        TabularGradNet(9, 20).load_state_dict(sd)  # the mask's width
    with pytest.raises(RuntimeError, match="does not fit this table"):
        TabularGradNet(int(sd["table_rows"].max()), 12).load_state_dict(sd)  # a row beyond the table
    short = dict(sd, table_values=sd["table_values"][:-1])
    with pytest.raises(RuntimeError, match="marks .* entries and it holds"):
        TabularGradNet(9, 12).load_state_dict(short)
