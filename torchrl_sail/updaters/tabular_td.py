"""Per-transition in-place TD for a tabular ``f_w``: eq. 5 / 6 exactly, in collection order."""
from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase

from .._validation import next_key, require_key
from ..modules.grad_nets import find_tabular_grad_net
from ..scores import TabularSoftmaxScore
from .divergence import TDDivergenceError, check_weights, raise_nonfinite

__all__ = ["SequentialTabularTD"]

class SequentialTabularTD:
    """Plain per-transition SGD on a tabular ``f``, in place, in the given order.

    For each transition, with ``c = min(lr * w, max_gain)``::

        f[s'] <- (1 - c) f[s'] + c (gamma f[s] + g(s, a))

    which is one SGD step of :class:`~torchrl_sail.objectives.StateDistGradLoss`
    (``reduction="sum"``) on that transition alone, applied before the next
    transition is read (the paper's online rule, eq. 5). ``w`` is the loss's
    weight key when set (off-policy importance weights); ``max_gain`` caps
    ``lr * w`` so one large weight cannot overshoot the target.

    The learning rate is ``lr * lr_decay ** k`` after ``k`` calls of
    :meth:`end_iteration`. A non-finite ``f`` raises
    :class:`~torchrl_sail.updaters.TDDivergenceError` (or a ``ValueError`` naming a
    non-finite input): each row of ``f`` is checked the first time an update reads or
    writes it, before anything is written; after that, with every gain ``c <= 1`` (``max_gain <= 1``,
    the default) each update is a convex combination of finite rows plus ``c g``
    with ``g`` finite (checked every call; a softmax table's entries lie in [-1, 1]),
    so a finite table stays finite short of float overflow and no further check is
    needed; with ``max_gain > 1`` every row written is checked after each call.

    Args:
        td_loss: the :class:`~torchrl_sail.objectives.StateDistGradLoss` whose
            ``grad_net`` is a :class:`~torchrl_sail.modules.TabularGradNet`.

    Keyword Args:
        lr (float): the step size. lr_decay (float): per-iteration factor.
        max_gain (float): cap of ``lr * w``. Default 1.0.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.modules import make_tabular_actor, make_tabular_grad_net
        >>> from torchrl_sail.objectives import StateDistGradLoss
        >>> from torchrl_sail.updaters import SequentialTabularTD
        >>> actor, f = make_tabular_actor(4, 2), make_tabular_grad_net(4, 8)
        >>> td = SequentialTabularTD(StateDistGradLoss(f, actor), lr=0.1)
        >>> _ = td(TensorDict({"observation": torch.tensor([0, 1]), "action": torch.tensor([1, 0]),
        ...                    "next": {"observation": torch.tensor([1, 2])}}, [2]))
        >>> f.module.table.data[1, :2]  # 0.1 * (f(0) + g(0, 1)), g = e_1 - pi(.|0)
        tensor([-0.0500,  0.0500])
    """

    def __init__(self, td_loss, *, lr: float, lr_decay: float = 1.0, max_gain: float = 1.0) -> None:
        table_net = find_tabular_grad_net(td_loss.grad_net)
        if table_net is None:
            raise TypeError("SequentialTabularTD needs a TabularGradNet f: use MinibatchTD for other f")
        if lr <= 0 or lr_decay <= 0 or max_gain <= 0:
            raise ValueError(f"lr, lr_decay and max_gain must be positive, got {lr}, {lr_decay}, {max_gain}")
        self.td_loss = td_loss
        self.table_net = table_net
        self.base_lr, self.lr_decay, self.max_gain = float(lr), float(lr_decay), float(max_gain)
        self.iterations = 0
        self._checked_rows: set[int] = set()

    @property
    def lr(self) -> float:
        return self.base_lr * self.lr_decay ** self.iterations

    def end_iteration(self) -> dict:
        """Advance the learning-rate schedule by one iteration."""
        self.iterations += 1
        return {}

    def state_dict(self) -> dict:
        return {"iterations": self.iterations}

    def load_state_dict(self, state: dict) -> None:
        self.iterations = int(state["iterations"])
        self._checked_rows = set()  # f was probably loaded too: check its rows again as they are used

    @torch.no_grad()
    def __call__(self, transitions: TensorDictBase) -> dict:
        owner = type(self).__name__
        loss = self.td_loss
        td = transitions.reshape(-1)
        mask_key = loss.tensor_keys.mask
        if mask_key is not None:
            td = td[require_key(td, mask_key, owner).reshape(-1).bool()]
        key = loss.grad_net.in_keys[0]
        s = require_key(td, key, owner).reshape(-1).long()
        sn = require_key(td, next_key(key), owner).reshape(-1).long()
        S = self.table_net.num_states
        for name, idx in (("state", s), ("next state", sn)):
            if idx.numel() and (idx.min() < 0 or idx.max() >= S):
                raise IndexError(f"{owner}: {name} index out of range [0, {S}): [{int(idx.min())}, {int(idx.max())}]")
        lr = self.lr
        weight_key = loss.tensor_keys.weight
        if weight_key is None:
            gains = torch.full((s.numel(),), lr, device=s.device)
        else:
            w = require_key(td, weight_key, owner).reshape(-1)
            check_weights(owner, weight_key, w)
            gains = lr * w.to(torch.float32)
        gains = gains.clamp_max(self.max_gain)
        table = self.table_net.table.data
        gamma = loss.gamma
        # Speed (see benchmarks/bench_td_tabular.py): python lists instead of
        # per-step tensor indexing, one row view per distinct state, one fused
        # lerp pass for gamma == 1, no-op self-loop scalings skipped, and the
        # score added pre-scaled (c * g). With several torch threads each row
        # is handled in pieces below torch's parallel grain (32768 entries):
        # a parallel region per row op made this 15-25x slower on a busy
        # 2-core machine (one thread: one piece).
        P = table.shape[-1]
        n_pieces = 1 if torch.get_num_threads() == 1 else -(-P // 32768)
        bounds = [(k * P // n_pieces, (k + 1) * P // n_pieces) for k in range(n_pieces)]
        rows: dict[int, tuple[torch.Tensor, ...]] = {}

        def pieces_of(i: int) -> tuple[torch.Tensor, ...]:
            r = rows.get(i)
            if r is None:
                row = table[i]
                r = rows[i] = (row,) if n_pieces == 1 else tuple(row[a:b] for a, b in bounds)
            return r

        def bootstrap(si: int, ni: int, c: float) -> tuple[torch.Tensor, ...]:
            # row f[s'] <- (1 - c) f[s'] + c gamma f[s]; returns the pieces of f[s']
            dst = pieces_of(ni)
            if si == ni:  # aliasing: f[s] is f[s'] itself; a no-op when gamma == 1
                if gamma != 1.0:
                    for d in dst:
                        d.mul_(1.0 - c + c * gamma)
            elif n_pieces == 1:
                if gamma == 1.0:
                    dst[0].lerp_(pieces_of(si)[0], c)
                else:
                    dst[0].mul_(1.0 - c).add_(pieces_of(si)[0], alpha=c * gamma)
            else:
                for d, q in zip(dst, pieces_of(si)):
                    if gamma == 1.0:
                        d.lerp_(q, c)
                    else:
                        d.mul_(1.0 - c).add_(q, alpha=c * gamma)
            return dst

        score_fn = loss.score_fn
        s_list, sn_list, gain_list = s.tolist(), sn.tolist(), gains.tolist()
        # every row is checked the first time an update reads or writes it, before anything is written
        unchecked = set(s_list).union(sn_list).difference(self._checked_rows)
        for i in unchecked:
            if not all(bool(torch.isfinite(piece).all()) for piece in pieces_of(i)):  # once per row: exact
                raise TDDivergenceError(f"{owner}: f_w row {i} holds NaN or inf before this update: it was set or "
                                        f"loaded non-finite; nothing was written")
        self._checked_rows.update(unchecked)
        if loss.tensor_keys.score not in td.keys(True) and isinstance(score_fn, TabularSoftmaxScore):
            bs, vals = score_fn.blocks(td)
            A = vals.shape[-1]
            if not bool(torch.isfinite(vals).all()):
                raise ValueError(f"{owner}: the policy's scores hold NaN or inf")
            scaled = (vals * gains[:, None]).unbind(0)  # c * g block per transition
            if table.is_contiguous():  # block s of row s' as one slice of the flat table
                flat = table.view(-1)
                offsets = (sn * P + bs * A).tolist()
                if n_pieces == 1 and gamma == 1.0:  # the common case, inlined (a call per transition shows)
                    get = rows.get
                    for si, ni, c, o, v in zip(s_list, sn_list, gain_list, offsets, scaled):
                        if si != ni:
                            (get(ni) or pieces_of(ni))[0].lerp_((get(si) or pieces_of(si))[0], c)
                        flat[o : o + A].add_(v)
                else:
                    for si, ni, c, o, v in zip(s_list, sn_list, gain_list, offsets, scaled):
                        bootstrap(si, ni, c)
                        flat[o : o + A].add_(v)
            else:
                for si, ni, c, lo, v in zip(s_list, sn_list, gain_list, (bs * A).tolist(), scaled):
                    bootstrap(si, ni, c)
                    table[ni, lo : lo + A].add_(v)
        else:
            g = loss.scores(td)
            if not bool(torch.isfinite(g).all()):
                raise_nonfinite(owner, loss, td)
            for si, ni, c, gi in zip(s_list, sn_list, gain_list, g.unbind(0)):
                for d, (a, b) in zip(bootstrap(si, ni, c), bounds):
                    d.add_(gi[a:b] if n_pieces > 1 else gi, alpha=c)
        if self.max_gain > 1.0:
            # a gain above 1 can grow f geometrically: every row written, each once, through the cached
            # row views (a row's sum is finite exactly when the row is: NaN and inf propagate; a finite row
            # overflows its float32 sum only far past any value TD reaches before diverging)
            for ni in set(sn_list):
                for piece in pieces_of(ni):
                    if not math.isfinite(piece.sum().item()):
                        raise_nonfinite(owner, loss, td)
        return {"td_transitions": len(s_list)}
