"""The TD objective for ``f_w(s) ~ grad_theta log d^pi(s)`` (paper eq. 5 and 6)."""
from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule, dispatch
from tensordict.utils import NestedKey
from torch import nn
from torchrl.objectives.common import LossModule
from torchrl.objectives.utils import _reduce

from .._validation import next_key, require_key
from ._read_only import deepcopy_relinked, trainable_named_parameters
from ..scores import ScoreFunction, make_score_function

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
    rules live in :mod:`torchrl_sail.updaters` (with a fused semi-gradient node
    for plain MLPs there); they also check, once per iteration, that ``f_w``
    stays finite.

    Both networks are registered as TorchRL functional modules: ``grad_net_params``
    (trained: ``parameters()`` is exactly ``f_w``'s) and ``policy_params`` (read,
    never trained: the scores are computed without gradient, and ``parameters()``
    leaves them out), so ``.to()``, ``.double()``, ``state_dict()``, ``deepcopy``,
    ``torch.compile`` and ``torch.func.functional_call`` see both.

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
        reduction (str, optional): ``"mean"`` (default, also for None), ``"sum"`` or
            ``"none"`` (the per-transition losses, batch-shaped; masked transitions are 0).
            With weights, ``"mean"`` is the weighted sum divided by the number of (unmasked)
            transitions, not by the sum of the weights: unnormalised, so a minibatch step and
            the per-transition rule agree.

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
            score (NestedKey): precomputed ``grad log pi(a|s)``, read when present (it replaces
                the policy's scores). Default ``"score"``.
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
    policy: TensorDictModule
    policy_params: TensorDictParams
    target_policy_params: TensorDictParams

    def __init__(
        self,
        grad_net: TensorDictModule,
        policy: nn.Module | None = None,
        *,
        gamma: float = 1.0,
        score_fn: ScoreFunction | None = None,
        num_params: int | None = None,
        reduction: str | None = None,
    ) -> None:
        if reduction is None:
            reduction = "mean"
        super().__init__()
        self._in_keys = None
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must lie in [0, 1], got {gamma}")
        if reduction not in ("mean", "sum", "none"):
            raise ValueError(f"reduction must be 'mean', 'sum' or 'none', got {reduction!r}")
        self.convert_to_functional(grad_net, "grad_net")
        if policy is not None:
            # registered (moved, copied and saved with the loss) but not trained: see named_parameters
            self.convert_to_functional(policy, "policy")
            if score_fn is None:
                score_fn = make_score_function(policy, action_key=self.tensor_keys.action)
        self.score_fn = score_fn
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

    def named_parameters(self, prefix: str = "", recurse: bool = True, remove_duplicate: bool = True):
        """``f_w``'s parameters only: the policy's are read (``policy_params``), never trained here."""
        return trainable_named_parameters(self, ("policy_params",), prefix, recurse)

    def __deepcopy__(self, memo):
        """A copy whose networks hold the copy's parameters (what its score function reads too)."""
        return deepcopy_relinked(self, memo, ("grad_net", "policy"))

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        self._in_keys = None
        if self.score_fn is not None and hasattr(self.score_fn, "action_key"):
            self.score_fn.action_key = self.tensor_keys.action

    def _set_in_keys(self) -> None:
        keys = [*self.grad_net.in_keys, *(next_key(k) for k in self.grad_net.in_keys)]
        if self.score_fn is None:
            keys.append(self.tensor_keys.score)
        else:
            keys.extend(getattr(self.score_fn, "in_keys", [self.tensor_keys.action]))
        for extra in (self.tensor_keys.weight, self.tensor_keys.mask):
            if extra is not None:
                keys.append(extra)
        self._in_keys = list(dict.fromkeys(keys))

    @property
    def in_keys(self):
        """What ``forward`` reads: ``f``'s inputs at ``s`` and ``("next", s')``, the scores' inputs
        (or ``score`` without a policy), and the weight and mask keys when set."""
        if self._in_keys is None:
            self._set_in_keys()
        return self._in_keys

    @in_keys.setter
    def in_keys(self, values) -> None:
        self._in_keys = values

    # ----------------------------------------------------------------- inputs
    def scores(self, tensordict: TensorDictBase, *, out: torch.Tensor | None = None) -> torch.Tensor:
        """``g(s, a)`` of each transition, ``[*B, |theta|]`` (read or computed, without gradient).

        ``out``: a ``[N, |theta|]`` buffer the computed scores are written into (see
        :class:`~torchrl_sail.scores.ScoreFunction`); scores read from the input are returned as they are."""
        owner = type(self).__name__
        g = tensordict.get(self.tensor_keys.score, default=None)
        if g is None:
            if self.score_fn is None:
                require_key(tensordict, self.tensor_keys.score, owner, "no policy was given to compute scores")
            for key in getattr(self.score_fn, "in_keys", [self.tensor_keys.action]):
                require_key(tensordict, key, owner)
            kwargs = {} if out is None else {"out": out}  # a score function of one's own need not take out=
            if "policy_params" in self._modules:
                with self.policy_params.to_module(self.policy, preserve_module_state=False):
                    g = self.score_fn(tensordict, **kwargs)
            else:
                g = self.score_fn(tensordict, **kwargs)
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

    def _f(self, td: TensorDictBase, batch_size: torch.Size) -> torch.Tensor:
        net = self.grad_net
        src = td.select(*net.in_keys).copy()
        src.batch_size = batch_size  # a ("next", ...) TensorDict may carry more dims than the transitions
        out = net(src).get(self.tensor_keys.state_dist_grad)
        if out.shape[-1] != self.num_params:
            raise ValueError(
                f"{type(self).__name__}: grad_net output has {out.shape[-1]} entries, "
                f"but the policy has |theta| = {self.num_params} parameters"
            )
        return out

    def inputs(self, tensordict: TensorDictBase) -> tuple:
        """``(next, g, w, mask)`` of a batch: the ``("next", ...)`` TensorDict, the scores, the weights and
        the mask (None when not set), after checking that ``f``'s inputs are there."""
        owner = type(self).__name__
        nxt = require_key(tensordict, "next", owner, "a transition needs its ('next', ...) state")
        for k in self.grad_net.in_keys:
            require_key(tensordict, k, owner)
            require_key(tensordict, next_key(k), owner)
        g = self.scores(tensordict)
        w = self._per_transition(tensordict, self.tensor_keys.weight)
        mask = self._per_transition(tensordict, self.tensor_keys.mask)
        return nxt, g, w, None if mask is None else mask.bool()

    def output(self, sq: torch.Tensor, w: torch.Tensor | None, mask: torch.Tensor | None) -> TensorDictBase:
        """The loss's output from the squared TD-error norms ``sq`` ``[*B]``, the weights and the mask."""
        loss = 0.5 * sq if w is None else 0.5 * sq * w
        if self.reduction == "none":
            if mask is not None:
                loss = torch.where(mask, loss, torch.zeros_like(loss))
        else:
            loss = _reduce(loss, self.reduction, mask=mask)
        err = sq.detach().sqrt()
        td_error = err[mask].mean() if mask is not None else err.mean()
        return TensorDict({"loss_state_dist_grad": loss, "td_error": td_error}, batch_size=[])

    # ---------------------------------------------------------------- forward
    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """``loss_state_dist_grad`` (and the detached metric ``td_error``, the mean TD-error norm)."""
        nxt, g, w, mask = self.inputs(tensordict)
        with self.grad_net_params.to_module(self.grad_net, preserve_module_state=False):
            with torch.no_grad():
                f_s = self._f(tensordict, tensordict.batch_size)
            f_next = self._f(nxt, tensordict.batch_size)
        with torch.no_grad():
            target = f_s + g if self.gamma == 1.0 else self.gamma * f_s + g
        sq = (target - f_next).pow(2).sum(-1)  # ||err||^2 per transition
        return self.output(sq, w, mask)
