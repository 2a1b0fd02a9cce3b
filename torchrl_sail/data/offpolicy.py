"""Off-policy weights for the TD update of ``f_w`` (paper 4.1.2).

The TD target sits at the next state, so a transition must be weighted like
``d^pi(s) pi(a|s) p(s'|s,a)``: the exact weight from behaviour data is
``[d^pi(s_t) / d^mu(s_t)] * rho_t`` with ``rho_t = pi(a_t|s_t) / mu(a_t|s_t)``.
The state ratio is estimated by an emphatic follow-on trace of truncated
ratios (Sutton, Mahmood & White 2016; truncation as in Munos et al. 2016)::

    F_0 = 1,   F_t = beta * min(c, rho_{t-1}) * F_{t-1} + (1 - beta)   [clipped at trace_clip]
    w_t = F_t * min(c, rho_t)

:class:`OffPolicyWeights` is a TorchRL ``Transform``: append it to a
``TensorDictReplayBuffer`` (with a ``SliceSampler`` for contiguous slices)
and it writes ``w_t`` at sample time from the CURRENT policy and the stored
behaviour log-probabilities; or call it on collector batches ``[N, T]`` with
``carry=True`` so the trace runs on across batches.
"""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.envs import Transform

from .._validation import require_finite, require_key

__all__ = ["OffPolicyWeights", "emphatic_trace", "WEIGHT_MODES"]

WEIGHT_MODES = ("trace", "rho", "none")


def emphatic_trace(
    ratio: torch.Tensor,
    starts: torch.Tensor,
    *,
    beta: float,
    trace_clip: float | None = None,
    initial_trace: torch.Tensor | None = None,
    initial_ratio: torch.Tensor | None = None,
) -> torch.Tensor:
    """Follow-on trace ``F [N, T]`` of truncated ratios ``ratio [N, T]``.

    ``F`` restarts at 1 where ``starts`` is set. Row ``n`` continues from
    ``initial_trace[n]`` / ``initial_ratio[n]`` (the previous batch's last
    ``F`` and truncated ratio) when given and ``starts[n, 0]`` is not set.
    ``F`` has ``ratio``'s device and dtype.

    Examples:
        >>> import torch
        >>> from torchrl_sail.data.offpolicy import emphatic_trace
        >>> r = torch.tensor([[2.0, 2.0, 2.0]])
        >>> emphatic_trace(r, torch.tensor([[True, False, False]]), beta=0.5)
        tensor([[1.0000, 1.5000, 2.0000]])
    """
    N, T = ratio.shape
    one = torch.ones(N, dtype=ratio.dtype, device=ratio.device)
    # the columns with a restart, read on the host only where that costs no device sync
    restarts = starts.bool().any(0).tolist() if starts.device.type == "cpu" else [True] * T
    starts = starts.to(device=ratio.device, dtype=torch.bool)
    if initial_trace is None:
        prev_F, prev_r = one, one
    else:
        prev_F = initial_trace.to(device=ratio.device, dtype=ratio.dtype)
        prev_r = initial_ratio.to(device=ratio.device, dtype=ratio.dtype)
    if T == 0:
        return torch.empty_like(ratio)
    # Per step only what depends on the previous column: beta * r is taken for all columns at once, the
    # columns are views stacked once at the end, and the restart is applied only in columns that have
    # one. Each entry gets the same float operations as a plain loop.
    scaled = (beta * torch.cat([prev_r.unsqueeze(1), ratio[:, :-1]], 1)).unbind(1)
    start_columns = starts.unbind(1)
    columns = []
    for t in range(T):
        if t == 0 and initial_trace is None:
            f = one
        else:
            f = scaled[t] * prev_F + (1.0 - beta)
            if trace_clip is not None:
                f = f.clamp_max(trace_clip)
            if restarts[t]:
                f = torch.where(start_columns[t], one, f)
        columns.append(f)
        prev_F = f
    return torch.stack(columns, 1)


def _trace_by_segment(ratio: torch.Tensor, starts: torch.Tensor, *, beta: float,
                      trace_clip: float | None) -> torch.Tensor:
    """:func:`emphatic_trace` of ``ratio [N, T]`` (``starts[:, 0]`` all set) with its segments side by side.

    A segment runs from one start to the next. Laid out as the rows of a padded
    ``[segments, longest]`` matrix, the recurrence loops over the longest segment instead of ``T``:
    a flat sample of 20 racetrack episodes (``[1, ~1700]``) takes one step per frame of its longest
    episode. Every entry goes through the same float operations as in :func:`emphatic_trace`, so the
    values are identical.
    """
    N, T = ratio.shape
    flat_starts = starts.reshape(-1)
    segment = flat_starts.cumsum(0) - 1
    first = flat_starts.nonzero().squeeze(-1)
    position = torch.arange(N * T, device=ratio.device) - first[segment]
    longest = int(position.max()) + 1
    if longest >= T:
        return emphatic_trace(ratio, starts, beta=beta, trace_clip=trace_clip)
    padded = torch.ones(first.numel(), longest, dtype=ratio.dtype, device=ratio.device)
    padded[segment, position] = ratio.reshape(-1)
    padded_starts = torch.zeros(first.numel(), longest, dtype=torch.bool, device=ratio.device)
    padded_starts[:, 0] = True
    F = emphatic_trace(padded, padded_starts, beta=beta, trace_clip=trace_clip)
    return F[segment, position].reshape(N, T)


class OffPolicyWeights(Transform):
    """Write per-transition importance weights for :class:`~torchrl_sail.objectives.StateDistGradLoss`.

    Args:
        policy: the CURRENT (target) policy, a probabilistic actor with
            ``get_dist``; it is held outside the transform's module tree, so
            it is neither put in eval mode nor saved in the buffer's state.

    Keyword Args:
        mode (str): ``"trace"`` (``F_t * min(c, rho_t)``, default), ``"rho"``
            (``min(c, rho_t)`` only) or ``"none"`` (all ones).
        truncation (float): ``c``, the truncation of ``rho``. Default 10.
        beta (float): trace decay; 0 gives ``F = 1``. Default 0.9.
        trace_clip (float, optional): upper clip of ``F``. Default 10.
        behavior_log_prob_key (NestedKey): stored ``log mu(a|s)``. Default ``"action_log_prob"``.
        out_key (NestedKey): where the weight goes. Default ``"sail_weight"``.
        slice_len (int, optional): reshape flat samples to ``[-1, slice_len]``
            (a ``SliceSampler`` with that ``slice_len``); otherwise slices are
            found from ``("next", "done")`` / ``("next", "truncated")`` marks.
        carry (bool): keep each row's trace between calls (collector streams).
        hold (int, optional): the behaviour's exploration noise is held for ``hold`` frames and
            redrawn where ``step_count % hold == 0`` (:class:`~torchrl_sail.modules.HeldGaussianExploration`).
            The trace then takes one ratio per held block, the one of the frame that redrew the
            noise (``F_t = beta * r'_{t-1} * F_{t-1} + (1 - beta)`` with ``r' = min(c, rho)`` at
            redraw frames and 1 elsewhere); the weight stays ``F_t * min(c, rho_t)``. Compounding
            every frame's ratio over a block of correlated actions over-corrects: on an exact
            tabular analogue (``benchmarks/held_exploration_weights.py``, hold 8) the per-frame
            trace recovered 0.57-0.60 of the move to the target's TD fixed point, the block trace
            0.73-0.74, ``rho`` alone 0.69-0.70. None: every frame is its own draw.
        step_count_key (NestedKey): the step counter read with ``hold``. Default ``"step_count"``.

    The trace restarts at 1 at each slice or episode start, which biases the
    first few steps of a slice when its start is not an episode start; longer
    slices make that bias smaller.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, SliceSampler, TensorDictReplayBuffer
        >>> from torchrl_sail.modules import make_tabular_actor
        >>> from torchrl_sail.data import OffPolicyWeights
        >>> target = make_tabular_actor(3, 2, torch.tensor([[2.0, 0.0], [0.0, 0.0], [0.0, 2.0]]))
        >>> steps = TensorDict({
        ...     "observation": torch.tensor([0, 1, 2, 0, 1, 2]),
        ...     "action": torch.tensor([0, 1, 1, 0, 0, 1]),
        ...     "action_log_prob": torch.full((6,), -0.6931),  # a uniform behaviour policy
        ...     "episode": torch.tensor([0, 0, 0, 1, 1, 1]),
        ...     "next": {"observation": torch.tensor([1, 2, 0, 1, 2, 0]),
        ...              "done": torch.tensor([0, 0, 1, 0, 0, 1]).bool()[:, None]},
        ... }, [6])
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(10),
        ...     sampler=SliceSampler(slice_len=3, traj_key="episode"), batch_size=6)
        >>> _ = rb.extend(steps)
        >>> _ = rb.append_transform(OffPolicyWeights(target, slice_len=3))
        >>> rb.sample()["sail_weight"].shape
        torch.Size([6])
    """

    def __init__(
        self,
        policy,
        *,
        mode: str = "trace",
        truncation: float = 10.0,
        beta: float = 0.9,
        trace_clip: float | None = 10.0,
        behavior_log_prob_key: NestedKey = "action_log_prob",
        action_key: NestedKey = "action",
        out_key: NestedKey = "sail_weight",
        slice_len: int | None = None,
        carry: bool = False,
        hold: int | None = None,
        step_count_key: NestedKey = "step_count",
    ) -> None:
        super().__init__(in_keys=[behavior_log_prob_key, action_key], out_keys=[out_key])
        if mode not in WEIGHT_MODES:
            raise ValueError(f"mode must be one of {WEIGHT_MODES}, got {mode!r}")
        if not truncation > 0:  # written so that nan fails too
            raise ValueError(f"truncation c must be positive, got {truncation}")
        if not 0.0 <= beta < 1.0:
            raise ValueError(f"beta must lie in [0, 1), got {beta}")
        if trace_clip is not None and not trace_clip >= 1.0:  # nan fails too
            raise ValueError(f"trace_clip must be >= 1 (F starts at 1), got {trace_clip}")
        self.__dict__["_policy"] = policy  # not a submodule: see the class docstring
        self.mode, self.truncation, self.beta, self.trace_clip = mode, float(truncation), float(beta), trace_clip
        self.behavior_log_prob_key, self.action_key, self.out_key = behavior_log_prob_key, action_key, out_key
        self.slice_len, self.carry = slice_len, carry
        if hold is not None and int(hold) < 1:
            raise ValueError(f"hold must be >= 1 or None, got {hold}")
        self.hold, self.step_count_key = (None if hold is None else int(hold)), step_count_key
        self._last_F = self._last_r = None

    @property
    def policy(self):
        return self.__dict__["_policy"]

    def reset_trace(self) -> None:
        self._last_F = self._last_r = None

    @torch.no_grad()
    def ratios(self, td: TensorDictBase) -> torch.Tensor:
        """``rho = pi(a|s) / mu(a|s)`` of each transition (shape of ``td``)."""
        owner = type(self).__name__
        log_mu = require_finite(require_key(td, self.behavior_log_prob_key, owner,
                                            "the behaviour log-probabilities must be stored with the data"),
                                self.behavior_log_prob_key, owner)
        action = require_key(td, self.action_key, owner)
        flat = td.reshape(-1)
        dist = self.policy.get_dist(flat.copy())
        log_pi = dist.log_prob(action.reshape(flat.shape[0], *action.shape[td.batch_dims:]))
        log_pi = log_pi.reshape(td.batch_size) if log_pi.numel() == td.batch_size.numel() else log_pi.reshape(*td.batch_size, -1).sum(-1)
        return (log_pi - log_mu.reshape(td.batch_size).to(log_pi.device)).clamp_max(50.0).exp()

    def _starts(self, td2: TensorDictBase, device: torch.device) -> torch.Tensor:
        N, T = td2.shape
        starts = torch.zeros(N, T, dtype=torch.bool, device=device)
        starts[:, 0] = True
        end = torch.zeros(N, T, dtype=torch.bool, device=device)
        for key in (("next", "done"), ("next", "truncated")):
            v = td2.get(key, default=None)
            if v is not None:
                end |= v.reshape(N, T).bool().to(device)
        starts[:, 1:] |= end[:, :-1]
        return starts

    @torch.no_grad()
    def weights(self, td: TensorDictBase) -> torch.Tensor:
        """Weights ``w [*batch]`` of ``td`` (flat, ``[N, T]`` or slices).

        They lie on the device of the policy's log-probabilities (mode ``"none"``: on
        ``td``'s device, or that of its stored behaviour log-probabilities).
        """
        shape = td.batch_size
        if self.mode == "none":
            return torch.ones(shape, device=self._data_device(td))
        rho = self.ratios(td)
        r = rho.clamp_max(self.truncation)
        if self.mode == "rho":
            return r
        if td.batch_dims == 2:
            td2, r2 = td, r
        elif self.slice_len is not None:
            td2, r2 = td.reshape(-1, self.slice_len), r.reshape(-1, self.slice_len)
        else:
            td2, r2 = td.reshape(1, -1), r.reshape(1, -1)
        starts = self._starts(td2, r2.device)
        r_trace = r2
        if self.hold is not None and self.hold > 1:
            count = require_key(td2, self.step_count_key, type(self).__name__,
                                "hold= needs the step counter that decides when the noise was redrawn")
            redraw = (count.reshape(td2.shape) % self.hold == 0).to(r2.device)
            r_trace = torch.where(redraw, r2, torch.ones_like(r2))
        init_F = init_r = None
        if self.carry and self._last_F is not None and self._last_F.shape[0] == r2.shape[0]:
            init_F, init_r = self._last_F, self._last_r
            starts = starts.clone()
            starts[:, 0] = False
            first_after_end = (torch.zeros(r2.shape[0], dtype=torch.bool, device=r2.device)
                               if self._last_end is None else self._last_end.to(r2.device))
            starts[:, 0] = first_after_end
        if td.batch_dims == 1 and init_F is None:  # a flat sample: its episodes side by side
            F = _trace_by_segment(r_trace, starts, beta=self.beta, trace_clip=self.trace_clip)
        else:
            F = emphatic_trace(r_trace, starts, beta=self.beta, trace_clip=self.trace_clip,
                               initial_trace=init_F, initial_ratio=init_r)
        if self.carry:
            self._last_F, self._last_r = F[:, -1].clone(), r_trace[:, -1].clone()
            end = torch.zeros(r2.shape[0], dtype=torch.bool, device=r2.device)
            for key in (("next", "done"), ("next", "truncated")):
                v = td2.get(key, default=None)
                if v is not None:
                    end |= v.reshape(td2.shape)[:, -1].bool().to(r2.device)
            self._last_end = end
        return (F * r2).reshape(shape)

    _last_end = None

    def _data_device(self, td: TensorDictBase) -> torch.device | None:
        if td.device is not None:
            return td.device
        value = td.get(self.behavior_log_prob_key, default=None)
        return value.device if value is not None else None

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict.set(self.out_key, self.weights(tensordict))
        return tensordict

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self.forward(next_tensordict)

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        return tensordict  # nothing happens on write
