"""The TD objective for ``f_w(s) ~ grad_theta log d^pi(s)`` (paper eq. 5 and 6)."""
from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule, dispatch
from tensordict.utils import NestedKey
from torch import nn
from torchrl.objectives.common import LossModule

from .._validation import require_finite, require_key
from ..modules.grad_nets import TabularGradNet, find_tabular_grad_net
from ..scores import ScoreFunction, TabularSoftmaxScore, make_score_function

__all__ = ["StateDistGradLoss", "TDDivergenceError"]


class TDDivergenceError(FloatingPointError):
    """The TD update of ``f_w`` produced NaN or inf."""


class StateDistGradLoss(LossModule):
    """Semi-gradient TD loss for the gradient network ``f_w`` (SAIL, eq. 5 and 6).

    For each transition ``(s, a, s')`` the target sits at the NEXT state and
    bootstraps from the PREVIOUS one::

        loss = 0.5 * w * || sg(gamma * f(s) + g(s, a)) - f(s') ||^2

    with ``g(s, a) = grad_theta log pi(a|s)`` (read from the ``score`` key when
    present, else computed from ``policy`` by :func:`~torchrl_sail.scores.make_score_function`)
    and ``w`` an optional per-transition weight (``set_keys(weight=...)``, used
    for off-policy importance weights). ``gamma = 1`` is eq. 5 (``f`` converges
    to ``grad log d^pi`` plus a constant: centre it with the mean over sampled
    states), ``gamma < 1`` is eq. 6.

    Episode boundaries: each transition pairs its own state with its own
    ``("next", ...)`` state, so the loss never bootstraps across an episode
    reset. An episode's first state has no predecessor inside the episode;
    :func:`torchrl_sail.data.link_episode_restarts` redirects the terminating
    transition of each episode to the episode's first state, which is the
    restart chain (terminal -> initial) that ``d^pi`` is defined on. Without it
    a first state receives no update at all.

    Two ways to apply the update:

    * ``forward(td)`` returns ``loss_state_dist_grad`` for any optimiser and any
      ``f`` (an MLP, or a :class:`~torchrl_sail.modules.TabularGradNet` with
      sparse gradients and ``torch.optim.SGD``).
    * :meth:`online_update_` applies plain per-transition SGD in place, in
      the order given, for a tabular ``f``; this is eq. 5 exactly and the fast
      path at racetrack size.

    Args:
        grad_net (TensorDictModule): ``f_w``; reads the observation keys, writes
            ``state_dist_grad`` with ``|theta|`` entries.
        policy (TensorDictModule, optional): the actor whose ``theta`` ``f``
            differentiates; needed unless every input carries ``score``.

    Keyword Args:
        gamma (float): discount of eq. 6; 1.0 is eq. 5. Default 1.0.
        score_fn (ScoreFunction, optional): overrides the score function.
        num_params (int, optional): ``|theta|`` when no policy is given.
        reduction (str): ``"mean"`` | ``"sum"`` | ``"none"`` over transitions.
        max_gain (float): cap of ``lr * w`` per transition in
            :meth:`online_update_`, so one large importance weight cannot
            overshoot the target. Default 1.0.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.modules import make_tabular_actor, make_tabular_grad_net
        >>> from torchrl_sail.objectives import StateDistGradLoss
        >>> actor = make_tabular_actor(4, 2)
        >>> f = make_tabular_grad_net(4, 8)
        >>> loss = StateDistGradLoss(f, actor)
        >>> td = TensorDict({
        ...     "observation": torch.tensor([0, 1, 2]),
        ...     "action": torch.tensor([1, 0, 1]),
        ...     "next": {"observation": torch.tensor([1, 2, 3])},
        ... }, [3])
        >>> out = loss(td)
        >>> out["loss_state_dist_grad"].backward()
        >>> loss.online_update_(td, lr=0.1)
        >>> f.module.table.data[1, :2]  # 0.1 * (f(0) + g(0, 1)), g = e_1 - pi(.|0)
        tensor([-0.0500,  0.0500])
    """

    @dataclass
    class _AcceptedKeys:
        """Tensordict keys the loss reads and writes.

        Attributes:
            state_dist_grad (NestedKey): output key of ``grad_net``. Default ``"state_dist_grad"``.
            score (NestedKey): precomputed ``grad log pi(a|s)``; computed when absent. Default ``"score"``.
            weight (NestedKey, optional): per-transition weight. Default ``None`` (all ones).
            action (NestedKey): the action scored. Default ``"action"``.
        """

        state_dist_grad: NestedKey = "state_dist_grad"
        score: NestedKey = "score"
        weight: NestedKey | None = None
        action: NestedKey = "action"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    out_keys = ["loss_state_dist_grad", "td_error"]

    grad_net: TensorDictModule
    grad_net_params: TensorDictParams
    target_grad_net_params: TensorDictParams

    def __init__(
        self,
        grad_net: TensorDictModule,
        policy: nn.Module | None = None,
        *,
        gamma: float = 1.0,
        score_fn: ScoreFunction | None = None,
        num_params: int | None = None,
        reduction: str = "mean",
        max_gain: float = 1.0,
    ) -> None:
        super().__init__()
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must lie in [0, 1], got {gamma}")
        if reduction not in ("mean", "sum", "none"):
            raise ValueError(f"reduction must be 'mean', 'sum' or 'none', got {reduction!r}")
        self.__dict__["_tabular"] = find_tabular_grad_net(grad_net)  # a view, not a submodule
        self.convert_to_functional(grad_net, "grad_net")
        if score_fn is None and policy is not None:
            score_fn = make_score_function(policy)
        # the policy is held outside the module tree: this loss never trains it
        self.__dict__["score_fn"] = score_fn
        if num_params is None:
            if score_fn is None:
                raise ValueError("StateDistGradLoss needs a policy, a score_fn or num_params")
            num_params = score_fn.num_params
        self.num_params = int(num_params)
        out = getattr(grad_net.module, "out_features", None) if hasattr(grad_net, "module") else None
        if out is not None and int(out) != self.num_params:
            raise ValueError(
                f"grad_net outputs {int(out)} entries per state but the policy has "
                f"|theta| = {self.num_params} parameters: they must be equal"
            )
        self.gamma = float(gamma)
        self.reduction = reduction
        self.max_gain = float(max_gain)

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    @property
    def in_keys(self):
        keys = list(self.grad_net.in_keys) + [("next", k) if isinstance(k, str) else ("next", *k) for k in self.grad_net.in_keys]
        keys.append(self.tensor_keys.action)
        if self.tensor_keys.weight is not None:
            keys.append(self.tensor_keys.weight)
        return keys

    # ----------------------------------------------------------------- inputs
    def _check_inputs(self, td: TensorDictBase) -> None:
        owner = type(self).__name__
        nxt = require_key(td, "next", owner, "a transition needs its ('next', ...) state")
        for k in self.grad_net.in_keys:
            require_finite(require_key(td, k, owner), k, owner)
            require_finite(require_key(nxt, k, owner + " ('next')"), ("next", k) if isinstance(k, str) else ("next", *k), owner)

    def _scores(self, td: TensorDictBase) -> torch.Tensor:
        owner = type(self).__name__
        g = td.get(self.tensor_keys.score, default=None)
        if g is None:
            if self.score_fn is None:
                require_key(td, self.tensor_keys.score, owner, "no policy was given to compute scores")
            require_key(td, self.tensor_keys.action, owner)
            g = self.score_fn(td)
        require_finite(g, self.tensor_keys.score, owner)
        if g.shape[-1] != self.num_params:
            raise ValueError(f"{owner}: score has {g.shape[-1]} entries, expected |theta| = {self.num_params}")
        return g

    def _weights(self, td: TensorDictBase) -> torch.Tensor | None:
        key = self.tensor_keys.weight
        if key is None:
            return None
        owner = type(self).__name__
        w = require_finite(require_key(td, key, owner), key, owner)
        if w.shape != td.batch_size:
            if w.shape == (*td.batch_size, 1):
                w = w.squeeze(-1)
            else:
                raise ValueError(f"{owner}: weight {key!r} has shape {list(w.shape)}, expected {list(td.batch_size)}")
        if (w < 0).any():
            raise ValueError(f"{owner}: weight {key!r} holds negative values")
        return w

    def _f(self, td: TensorDictBase) -> torch.Tensor:
        out = self.grad_net(td.select(*self.grad_net.in_keys).copy()).get(self.tensor_keys.state_dist_grad)
        if out.shape[-1] != self.num_params:
            raise ValueError(
                f"{type(self).__name__}: grad_net output has {out.shape[-1]} entries, "
                f"but the policy has |theta| = {self.num_params} parameters"
            )
        return out

    # ---------------------------------------------------------------- forward
    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """``loss_state_dist_grad`` (and the detached metric ``td_error``)."""
        # Speed (see benchmarks/bench_td_neural.py), with the results and errors
        # of the plain path: the finiteness of the scores is implied by that of
        # the loss (checked exactly, first, only when the loss is not finite),
        # and a plain TensorDictModule ``f`` whose parameters are
        # ``grad_net_params`` themselves is called on the tensors directly (no
        # ``to_module`` swap, no TensorDict round trip).
        from tensordict.utils import unravel_key
        from torch.nn.modules import module as torch_module

        owner = type(self).__name__
        self._check_inputs(tensordict)
        score_key = self.tensor_keys.score
        g = tensordict.get(score_key, default=None)
        if g is None:
            if self.score_fn is None:
                require_key(tensordict, score_key, owner, "no policy was given to compute scores")
            require_key(tensordict, self.tensor_keys.action, owner)
            g = self.score_fn(tensordict)
        if g.shape[-1] != self.num_params:
            require_finite(g, score_key, owner)
            raise ValueError(f"{owner}: score has {g.shape[-1]} entries, expected |theta| = {self.num_params}")
        w = self._weights(tensordict)
        nxt = tensordict.get("next")

        gn = self.grad_net
        direct = (
            type(gn) is TensorDictModule
            and gn._kwargs is None
            and gn.method is None
            and not gn.method_kwargs
            and not gn._get_kwargs
            and len(gn.out_keys) == 1
            and unravel_key(gn.out_keys[0]) == unravel_key(self.tensor_keys.state_dist_grad)
            and not (gn._forward_hooks or gn._forward_pre_hooks or gn._backward_hooks or gn._backward_pre_hooks)
            and not any(
                getattr(torch_module, h, None)  # torch's global module hooks
                for h in ("_global_forward_hooks", "_global_forward_pre_hooks", "_global_backward_hooks", "_global_backward_pre_hooks")
            )
        )
        if direct:
            own = dict(gn.named_parameters(remove_duplicate=False))
            own.update(gn.named_buffers(remove_duplicate=False))
            params = list(self.grad_net_params.items(True, True))
            direct = len(params) == len(own) and all(own.get(".".join(k)) is v for k, v in params)
        f_s = f_next = None
        if direct:
            in_keys = gn.in_keys
            with torch.no_grad():
                f_s = gn.module(*[tensordict.get(k) for k in in_keys])
            if isinstance(f_s, torch.Tensor):
                f_next = gn.module(*[nxt.get(k) for k in in_keys])
        if not isinstance(f_next, torch.Tensor):  # the general path
            with self.grad_net_params.to_module(gn, preserve_module_state=False):
                with torch.no_grad():
                    f_s = self._f(tensordict)
                f_next = self._f(nxt)
        else:
            for out in (f_s, f_next):
                if out.shape[-1] != self.num_params:
                    require_finite(g, score_key, owner)
                    raise ValueError(
                        f"{owner}: grad_net output has {out.shape[-1]} entries, "
                        f"but the policy has |theta| = {self.num_params} parameters"
                    )
        with torch.no_grad():
            target = f_s + g if self.gamma == 1.0 else self.gamma * f_s + g
        err = target - f_next
        sq = err.pow(2).sum(-1)  # ||err||^2 per transition
        loss = 0.5 * sq
        if w is not None:
            loss = loss * w
        if self.reduction == "mean":
            loss = loss.mean()
        elif self.reduction == "sum":
            loss = loss.sum()
        if not torch.isfinite(loss).all():
            require_finite(g, score_key, owner)
            raise TDDivergenceError(
                f"{owner}: the TD loss is not finite: f_w diverged (lower the TD learning rate)"
            )
        return TensorDict({"loss_state_dist_grad": loss, "td_error": sq.detach().sqrt().mean()}, batch_size=[])

    # ---------------------------------------------------- tabular fast path
    @torch.no_grad()
    def online_update_(self, tensordict: TensorDictBase, lr: float) -> None:
        """Per-transition SGD on a tabular ``f``, in place, in the given order.

        For each transition: ``c = min(lr * w, max_gain)`` and
        ``f[s'] <- (1 - c) f[s'] + c (gamma f[s] + g(s, a))``, which is one SGD
        step of :meth:`forward` (``reduction="sum"``) on that transition alone.
        Raises :class:`TDDivergenceError` when ``f`` becomes non-finite.
        """
        table_net = self._tabular
        if table_net is None:
            raise TypeError("online_update_ needs a TabularGradNet: use forward() with an optimiser for other f")
        td = tensordict.reshape(-1)
        self._check_inputs(td)
        key = self.grad_net.in_keys[0]
        s = td.get(key).reshape(-1).long()
        sn = td.get(("next", key) if isinstance(key, str) else ("next", *key)).reshape(-1).long()
        S = table_net.num_states
        for name, idx in (("state", s), ("next state", sn)):
            if idx.numel() and (idx.min() < 0 or idx.max() >= S):
                raise IndexError(f"{type(self).__name__}: {name} index out of range [0, {S}): [{int(idx.min())}, {int(idx.max())}]")
        w = self._weights(td)
        gains = torch.full((s.numel(),), lr) if w is None else (lr * w.to(torch.float32))
        gains = gains.clamp_max(self.max_gain)
        table = self.grad_net_params.get(("module", "table")).data if ("module", "table") in self.grad_net_params.keys(True) else table_net.table.data
        gamma = self.gamma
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

        if self.tensor_keys.score not in td.keys(True) and isinstance(self.score_fn, TabularSoftmaxScore):
            bs, vals = self.score_fn.blocks(td)
            A = vals.shape[-1]
            if not torch.isfinite(vals).all():
                raise ValueError(f"{type(self).__name__}: the policy's scores hold NaN or inf")
            scaled = (vals * gains[:, None]).unbind(0)  # c * g block per transition
            if table.is_contiguous():  # block s of row s' as one slice of the flat table
                flat = table.view(-1)
                offsets = (sn * P + bs * A).tolist()
                for si, ni, c, o, v in zip(s.tolist(), sn.tolist(), gains.tolist(), offsets, scaled):
                    bootstrap(si, ni, c)
                    flat[o : o + A].add_(v)
            else:
                for si, ni, c, lo, v in zip(s.tolist(), sn.tolist(), gains.tolist(), (bs * A).tolist(), scaled):
                    bootstrap(si, ni, c)
                    table[ni, lo : lo + A].add_(v)
        else:
            g = self._scores(td)
            for si, ni, c, gi in zip(s.tolist(), sn.tolist(), gains.tolist(), g.unbind(0)):
                for d, (a, b) in zip(bootstrap(si, ni, c), bounds):
                    d.add_(gi[a:b] if n_pieces > 1 else gi, alpha=c)
        if sn.numel() and not all(bool(torch.isfinite(q).all()) for q in pieces_of(int(sn[-1]))):
            raise TDDivergenceError(f"{type(self).__name__}: f_w became non-finite (lower the TD learning rate)")
