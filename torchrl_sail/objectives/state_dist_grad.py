"""The TD objective for ``f_w(s) ~ grad_theta log d^pi(s)`` (paper eq. 5 and 6)."""
from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule, dispatch
from tensordict.utils import NestedKey, unravel_key
from torch import nn
from torchrl.objectives.common import LossModule
from torchrl.objectives.utils import _reduce

from .._validation import next_key, require_key
from ..modules.mlp_layout import mlp_layout
from ..scores import ScoreFunction, make_score_function
from .mlp_semi_gradient import MLPSemiGradient

__all__ = ["StateDistGradLoss"]


class StateDistGradLoss(LossModule):
    """Semi-gradient TD loss for the gradient network ``f_w`` (SAIL, eq. 5 and 6).

    For each transition ``(s, a, s')`` the target sits at the NEXT state and
    bootstraps from the PREVIOUS one::

        loss = 0.5 * w * || sg(gamma * f(s) + g(s, a)) - f(s') ||^2

    with ``g(s, a) = grad_theta log pi(a|s)`` (read from the ``score`` key when
    present, else computed from ``policy`` by :func:`~torchrl_sail.scores.make_score_function`)
    and ``w`` an optional per-transition importance weight (``set_keys(weight=...)``).
    The weights multiply each transition's loss (they are not self-normalised),
    so a minibatch step and the per-transition step of
    :class:`~torchrl_sail.updaters.SequentialTabularTD` agree. An optional
    ``mask`` key (``set_keys(mask="valid")``) drops padded transitions from the
    reduction. ``gamma = 1`` is eq. 5 (``f`` converges to ``grad log d^pi`` plus
    a constant: centre it with :class:`~torchrl_sail.updaters.StateDistMean`),
    ``gamma < 1`` is eq. 6.

    The loss is pure: it reads its input and returns a TensorDict, with no
    host synchronisation and no state written. Optimisers and in-place update
    rules live in :mod:`torchrl_sail.updaters`; they also check, once per
    iteration, that ``f_w`` stays finite.

    Episode boundaries: each transition pairs its own state with its own
    ``("next", ...)`` state, so the loss never bootstraps across an episode
    reset. An episode's first state has no predecessor inside the episode;
    :class:`~torchrl_sail.data.RestartLinker` (streams) and
    :func:`~torchrl_sail.data.link_episode_restarts` (whole episodes) redirect
    each terminating transition to the reset state that follows it: the
    restart chain (terminal -> initial) that ``d^pi`` is defined on.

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
        implementation (str): how ``f(s)``, ``f(s')`` and the gradient are computed.
            ``"autograd"``: ``grad_net`` is called on both states and autograd records the
            graph. ``"fused"``: for a plain MLP ``f`` (what
            :func:`~torchrl_sail.modules.make_mlp_grad_net` builds), one stacked forward and a
            written-out semi-gradient backward
            (:class:`~torchrl_sail.objectives.mlp_semi_gradient.MLPSemiGradient`): the same
            values and gradients, fewer operations; an error naming the reason for another
            network. ``"auto"`` (default): fused where it applies, else autograd; autograd
            also when an input state requires grad. The fused node is differentiable once
            (no double backward through it): for higher-order gradients use ``"autograd"``.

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
        >>> round(out["loss_state_dist_grad"].item(), 4)  # 0.5 * ||g(s, a)||^2 = 0.5 * 2 * 0.5^2 at f = 0
        0.25
        >>> out["loss_state_dist_grad"].backward()
    """

    @dataclass
    class _AcceptedKeys:
        """Tensordict keys the loss reads and writes.

        Attributes:
            state_dist_grad (NestedKey): output key of ``grad_net``. Default ``"state_dist_grad"``.
            score (NestedKey): precomputed ``grad log pi(a|s)``; computed when absent. Default ``"score"``.
            weight (NestedKey, optional): per-transition weight. Default ``None`` (all ones).
            mask (NestedKey, optional): boolean mask of real transitions. Default ``None`` (all).
            action (NestedKey): the action scored. Default ``"action"``.
        """

        state_dist_grad: NestedKey = "state_dist_grad"
        score: NestedKey = "score"
        weight: NestedKey | None = None
        mask: NestedKey | None = None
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
        implementation: str = "auto",
    ) -> None:
        super().__init__()
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must lie in [0, 1], got {gamma}")
        if reduction not in ("mean", "sum", "none"):
            raise ValueError(f"reduction must be 'mean', 'sum' or 'none', got {reduction!r}")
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
        if implementation not in ("auto", "fused", "autograd"):
            raise ValueError(f"implementation must be 'auto', 'fused' or 'autograd', got {implementation!r}")
        self.implementation = implementation
        self.semi_gradient: MLPSemiGradient | None = None
        if implementation != "autograd":
            layout, why = mlp_layout(grad_net)
            if layout is not None and list(grad_net.out_keys) != [unravel_key(self.tensor_keys.state_dist_grad)]:
                layout, why = None, f"grad_net writes {grad_net.out_keys}, not {self.tensor_keys.state_dist_grad!r}"
            if layout is not None:
                out = self.grad_net_params.get(layout.layers[-1][0]).shape[0]
                if out != self.num_params:
                    raise ValueError(f"grad_net outputs {out} entries per state but the policy has "
                                     f"|theta| = {self.num_params} parameters: they must be equal")
                self.semi_gradient = MLPSemiGradient(layout, list(self.grad_net_params.keys(True, True)))
            elif implementation == "fused":
                raise TypeError(f"StateDistGradLoss(implementation='fused') needs a plain MLP grad_net: {why}")

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    @property
    def in_keys(self):
        keys = list(self.grad_net.in_keys) + [next_key(k) for k in self.grad_net.in_keys]
        keys.append(self.tensor_keys.action)
        for extra in (self.tensor_keys.weight, self.tensor_keys.mask):
            if extra is not None:
                keys.append(extra)
        return keys

    # ----------------------------------------------------------------- inputs
    def scores(self, tensordict: TensorDictBase) -> torch.Tensor:
        """``g(s, a)`` of each transition, ``[*B, |theta|]`` (read or computed)."""
        owner = type(self).__name__
        g = tensordict.get(self.tensor_keys.score, default=None)
        if g is None:
            if self.score_fn is None:
                require_key(tensordict, self.tensor_keys.score, owner, "no policy was given to compute scores")
            require_key(tensordict, self.tensor_keys.action, owner)
            g = self.score_fn(tensordict)
        if g.shape[-1] != self.num_params:
            raise ValueError(f"{owner}: score has {g.shape[-1]} entries, expected |theta| = {self.num_params}")
        return g

    def _per_transition(self, tensordict: TensorDictBase, key: NestedKey | None) -> torch.Tensor | None:
        if key is None:
            return None
        owner = type(self).__name__
        v = require_key(tensordict, key, owner)
        if v.shape != tensordict.batch_size:
            if v.shape == (*tensordict.batch_size, 1):
                v = v.squeeze(-1)
            else:
                raise ValueError(f"{owner}: {key!r} has shape {list(v.shape)}, expected {list(tensordict.batch_size)}")
        return v

    def _f(self, td: TensorDictBase) -> torch.Tensor:
        net = self.grad_net
        if type(net) is TensorDictModule and list(net.out_keys) == [unravel_key(self.tensor_keys.state_dist_grad)]:
            # a plain TensorDictModule: call its module on the tensors (what it does itself, without
            # building and merging output TensorDicts: that costs more than a walker-sized f's GEMMs)
            out = net.module(*(td.get(k) for k in net.in_keys))
        else:
            out = net(td.select(*net.in_keys).copy()).get(self.tensor_keys.state_dist_grad)
        if out.shape[-1] != self.num_params:
            raise ValueError(
                f"{type(self).__name__}: grad_net output has {out.shape[-1]} entries, "
                f"but the policy has |theta| = {self.num_params} parameters"
            )
        return out

    def _fused_squared_error(self, tensordict: TensorDictBase, nxt: TensorDictBase,
                             g: torch.Tensor) -> torch.Tensor | None:
        """``||err||^2`` per transition by the fused MLP node, or None where autograd must run."""
        if self.semi_gradient is None:
            return None
        key = self.grad_net.in_keys[0]
        x, x_next = tensordict.get(key), nxt.get(key)
        if x.requires_grad or x_next.requires_grad:  # the fused node has no gradient for the states
            return None
        return self.semi_gradient(self.grad_net_params, x, x_next, g, gamma=self.gamma)

    # ---------------------------------------------------------------- forward
    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """``loss_state_dist_grad`` (and the detached metric ``td_error``, the mean TD-error norm)."""
        owner = type(self).__name__
        nxt = require_key(tensordict, "next", owner, "a transition needs its ('next', ...) state")
        for k in self.grad_net.in_keys:
            require_key(tensordict, k, owner)
            require_key(tensordict, next_key(k), owner)
        g = self.scores(tensordict)
        w = self._per_transition(tensordict, self.tensor_keys.weight)
        mask = self._per_transition(tensordict, self.tensor_keys.mask)
        sq = self._fused_squared_error(tensordict, nxt, g)
        if sq is None:
            with self.grad_net_params.to_module(self.grad_net, preserve_module_state=False):
                with torch.no_grad():
                    f_s = self._f(tensordict)
                f_next = self._f(nxt)
            with torch.no_grad():
                target = f_s + g if self.gamma == 1.0 else self.gamma * f_s + g
            sq = (target - f_next).pow(2).sum(-1)  # ||err||^2 per transition
        loss = 0.5 * sq if w is None else 0.5 * sq * w
        if mask is not None:
            mask = mask.bool()
        loss = _reduce(loss, self.reduction, mask=mask)
        err = sq.detach().sqrt()
        td_error = err[mask].mean() if mask is not None else err.mean()
        return TensorDict({"loss_state_dist_grad": loss, "td_error": td_error}, batch_size=[])
