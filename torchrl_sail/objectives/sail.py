"""The SAIL policy loss (paper eq. 7, Algorithm 1 line 7) as a TorchRL LossModule."""
from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule, dispatch
from tensordict.utils import NestedKey, unravel_key
from torch import nn
from torchrl.objectives.common import LossModule
from torchrl.objectives.utils import _reduce

from .._validation import require_key
from ._read_only import deepcopy_relinked, trainable_named_parameters
from ..modules.grad_nets import find_tabular_grad_net

__all__ = ["SAILLoss"]


class SAILLoss(LossModule):
    """Demonstration likelihood + state term + Gaussian prior for the policy.

    Minimising the sum of the returned ``loss_*`` terms follows the SAIL
    gradient of Algorithm 1, line 7 (ascent on ``log p(theta | S_D, A_D)``)::

        grad = mean_D[ g(s, a) ] + state_coef * (mean_D[ f_w(s) ] - mu) - prior_weight * theta

    * ``loss_likelihood = -mean_D log pi(a|s)``: the number TorchRL's
      :class:`~torchrl.objectives.BCLoss` gives a stochastic actor (its ``loss_bc``).
    * ``loss_state = -state_coef * < sg(mean_D f_w(s) - mu), theta >``: its
      gradient with respect to ``theta`` is exactly ``-state_coef (mean_D f - mu)``
      (``theta`` in ``parameters_to_vector(actor.parameters())`` order).
    * ``loss_prior = 0.5 * prior_weight * ||theta||^2`` (``-log`` of an
      isotropic Gaussian prior with variance ``1 / prior_weight``).

    ``mu`` estimates ``E_{d^pi}[f_w]``. It is the loss's buffer ``mu`` (zeros
    until written), or, with ``state_dist_mean`` given, that module's ``mu``
    (a :class:`~torchrl_sail.updaters.StateDistMean` registered as a submodule:
    its ``update(states)`` writes the buffer this loss reads), or, after
    ``set_keys(state_dist_mean=key)``, an entry of the input (``[*B, |theta|]``,
    averaged over the batch). ``forward`` never writes it.

    After ``set_keys(state_weight=key)``, each demonstrated state's part of the state term is scaled by
    that entry (``[*B]``, finite, >= 0; on an accelerator checked asynchronously, so that the forward pass
    still does not wait for it): ``mean_D[ w(s) (f_w(s) - mu) ]``, e.g. the weights of a
    :class:`~torchrl_sail.updaters.DemoStateSupport`, which restrict the term to the demonstrated states
    the agent's own states come near (where ``f_w`` is fitted rather than extrapolated). Unset (the
    default), every state weighs 1, the paper's term.

    ``mean_D f_w(s)`` is the mean of ``f_w``'s rows, or, for a tabular ``f`` (and any
    ``grad_net`` module with a ``weighted_mean(observation)`` method), that method's.
    ``f_w`` is registered as a functional module (``grad_net_params``) and read
    without gradient: ``parameters()`` is exactly the policy's, so an optimiser
    over them trains only the policy, while ``.to()``, ``.double()``,
    ``state_dict()`` and ``deepcopy`` carry ``f_w`` and ``mu`` along. The forward
    pass is pure and does not synchronise with the host.

    Args:
        actor_network (TensorDictModule): the probabilistic policy ``pi_theta``.
        grad_net (TensorDictModule): ``f_w``, writing ``state_dist_grad``.

    Keyword Args:
        state_dist_mean (nn.Module, optional): where ``mu`` is read (its ``mu``).
        state_coef (float): weight of the state term (1.0 in the paper).
        prior_weight (float): precision of the Gaussian prior (0 disables it).
        reduction (str, optional): ``"mean"`` (default, also for None: the paper's
            average over pairs), ``"sum"`` or ``"none"`` (``loss_likelihood`` and
            ``loss_state`` per pair with the batch shape; ``loss_prior``, which is not a
            sum over pairs, broadcast to it; under ``"sum"`` it counts once).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.modules import make_tabular_actor, make_tabular_grad_net
        >>> from torchrl_sail.objectives import SAILLoss
        >>> from torchrl_sail.updaters import StateDistMean
        >>> actor = make_tabular_actor(4, 2)
        >>> f = make_tabular_grad_net(4, 8)
        >>> mu = StateDistMean(f)
        >>> loss = SAILLoss(actor, f, state_dist_mean=mu, prior_weight=1e-3)
        >>> _ = mu.update(TensorDict({"observation": torch.tensor([0, 2, 3])}, [3]))  # sampled states
        >>> demos = TensorDict({"observation": torch.tensor([0, 1]), "action": torch.tensor([1, 1])}, [2])
        >>> losses = loss(demos)
        >>> sorted(losses.keys())
        ['loss_likelihood', 'loss_prior', 'loss_state']
        >>> sum(v for k, v in losses.items() if k.startswith("loss")).backward()
    """

    @dataclass
    class _AcceptedKeys:
        """Tensordict keys the loss reads.

        Attributes:
            action (NestedKey): demonstrated action. Default ``"action"``.
            state_dist_grad (NestedKey): output key of ``grad_net``. Default ``"state_dist_grad"``.
            state_dist_mean (NestedKey, optional): ``mu`` as an input entry. Default ``None``
                (the loss's ``mu``).
            state_weight (NestedKey, optional): a weight per demonstrated state of the state term.
                Default ``None`` (every state weighs 1).
        """

        action: NestedKey = "action"
        state_dist_grad: NestedKey = "state_dist_grad"
        state_dist_mean: NestedKey | None = None
        state_weight: NestedKey | None = None

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    out_keys = ["loss_likelihood", "loss_state", "loss_prior"]

    actor_network: TensorDictModule
    actor_network_params: TensorDictParams
    target_actor_network_params: TensorDictParams
    grad_net: TensorDictModule
    grad_net_params: TensorDictParams
    target_grad_net_params: TensorDictParams

    def __init__(
        self,
        actor_network: TensorDictModule,
        grad_net: TensorDictModule,
        *,
        state_dist_mean: nn.Module | None = None,
        state_coef: float = 1.0,
        prior_weight: float = 0.0,
        reduction: str | None = None,
    ) -> None:
        if reduction is None:
            reduction = "mean"
        super().__init__()
        self._in_keys = None
        if reduction not in ("mean", "sum", "none"):
            raise ValueError(f"reduction must be 'mean', 'sum' or 'none', got {reduction!r}")
        # parameter order of parameters_to_vector(actor.parameters())
        self._param_names = [n for n, p in actor_network.named_parameters() if p.requires_grad]
        self.num_params = sum(p.numel() for p in actor_network.parameters() if p.requires_grad)
        self.convert_to_functional(actor_network, "actor_network")
        # a tabular f is averaged by its own method (a repeated state is read once), and so is a plain
        # TensorDictModule whose module has one (``weighted_mean(observation)``): its path in grad_net
        table = find_tabular_grad_net(grad_net)
        if table is None and type(grad_net) is TensorDictModule and len(grad_net.in_keys) == 1:
            table = grad_net.module if callable(getattr(grad_net.module, "weighted_mean", None)) else None
        self._table_path = None if table is None else next(n for n, m in grad_net.named_modules() if m is table)
        # registered (moved, copied and saved with the loss) but not trained: see named_parameters
        self.convert_to_functional(grad_net, "grad_net")
        if state_dist_mean is None:
            ref = next(iter(actor_network.parameters()), None)
            self.register_buffer("mu", torch.zeros(self.num_params, dtype=None if ref is None else ref.dtype,
                                                   device=None if ref is None else ref.device))
        else:
            if getattr(state_dist_mean, "num_params", self.num_params) != self.num_params:
                raise ValueError(f"state_dist_mean has {state_dist_mean.num_params} entries, "
                                 f"the policy |theta| = {self.num_params}")
            self.state_dist_mean = state_dist_mean
        self.state_coef = float(state_coef)
        self.prior_weight = float(prior_weight)
        self.reduction = reduction

    def __getattr__(self, item):
        if item == "mu":
            modules = self.__dict__.get("_modules", {})
            if "state_dist_mean" in modules:
                return modules["state_dist_mean"].mu
        return super().__getattr__(item)

    def named_parameters(self, prefix: str = "", recurse: bool = True, remove_duplicate: bool = True):
        """The policy's parameters only: ``f_w`` (``grad_net_params``) and ``mu`` are read, never trained here."""
        return trainable_named_parameters(self, ("grad_net_params", "state_dist_mean"), prefix, recurse)

    def __deepcopy__(self, memo):
        """A copy whose networks hold the copy's parameters (what its score function and ``mu`` read too)."""
        return deepcopy_relinked(self, memo, ("actor_network", "grad_net"))

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        self._in_keys = None
        if "state_dist_mean" in self._modules:  # the estimator of mu reads f's output under the same key
            for m in self.state_dist_mean.modules():
                if hasattr(m, "out_key"):
                    m.out_key = self.tensor_keys.state_dist_grad

    def _set_in_keys(self) -> None:
        keys = [*self.actor_network.in_keys, self.tensor_keys.action, *self.grad_net.in_keys]
        for key in (self.tensor_keys.state_dist_mean, self.tensor_keys.state_weight):
            if key is not None:
                keys.append(key)
        self._in_keys = list(dict.fromkeys(keys))

    @property
    def in_keys(self):
        """What ``forward`` reads: the actor's inputs, the action, ``f``'s inputs (and ``mu``'s key when set)."""
        if self._in_keys is None:
            self._set_in_keys()
        return self._in_keys

    @in_keys.setter
    def in_keys(self, values) -> None:
        self._in_keys = values

    # ------------------------------------------------------------ f_w and mu
    @torch.no_grad()
    def _f_rows(self, demos: TensorDictBase) -> torch.Tensor:
        """``f_w`` at each demonstrated state, ``[N, |theta|]``."""
        net = self.grad_net
        f = net(demos.select(*net.in_keys).copy()).get(self.tensor_keys.state_dist_grad)
        if f.shape[-1] != self.num_params:
            raise ValueError(f"{type(self).__name__}: grad_net output has {f.shape[-1]} entries, "
                             f"expected |theta| = {self.num_params}")
        return f

    @torch.no_grad()
    def _f_mean(self, demos: TensorDictBase) -> torch.Tensor:
        """``mean_D f_w(s)``, ``[|theta|]``."""
        writes = [unravel_key(k) for k in self.grad_net.out_keys]
        if self._table_path is not None and unravel_key(self.tensor_keys.state_dist_grad) in writes:
            key = self.grad_net.in_keys[0]
            return self.grad_net.get_submodule(self._table_path).weighted_mean(demos.get(key))
        return self._f_rows(demos).mean(0)

    def _mu(self, demos: TensorDictBase) -> torch.Tensor:
        """``mu``: ``[|theta|]`` (the loss's), or ``[N, |theta|]`` (the input's entry)."""
        key = self.tensor_keys.state_dist_mean
        if key is None:
            return self.mu
        mu = require_key(demos, key, type(self).__name__)
        if mu.shape != (*demos.batch_size, self.num_params):
            raise ValueError(f"{type(self).__name__}: {key!r} has shape {list(mu.shape)}, expected "
                             f"{[*demos.batch_size, self.num_params]}")
        return mu.detach()

    def _state_weight(self, demos: TensorDictBase) -> torch.Tensor | None:
        """The input's weight per demonstrated state, ``[N]`` (None: the key is unset)."""
        key = self.tensor_keys.state_weight
        if key is None:
            return None
        owner = type(self).__name__
        w = require_key(demos, key, owner)
        if w.shape != demos.batch_size:
            raise ValueError(f"{owner}: {key!r} has shape {list(w.shape)}, expected {list(demos.batch_size)} "
                             "(one weight per demonstrated state)")
        bad = f"{owner}: {key!r} holds a NaN, infinite or negative weight"
        ok = (torch.isfinite(w) & (w >= 0)).all()
        if w.device.type == "cpu":
            if not ok:
                raise ValueError(bad)
        else:  # checked without waiting for the device: a bad weight fails at a later synchronisation
            torch._assert_async(ok, bad)
        return w.detach()

    # -------------------------------------------------------------- forward
    def _theta(self) -> list[torch.Tensor]:
        return [self.actor_network_params.get(tuple(n.split("."))) for n in self._param_names]

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        owner = type(self).__name__
        if tensordict.batch_size.numel() == 0:
            raise ValueError(f"{owner}: the demonstration batch is empty")
        batch = tensordict.batch_size
        demos = tensordict.reshape(-1)
        action = require_key(demos, self.tensor_keys.action, owner)
        for k in (*self.actor_network.in_keys, *self.grad_net.in_keys):
            require_key(demos, k, owner)
        mu = self._mu(demos)
        weight = self._state_weight(demos)
        with self.actor_network_params.to_module(self.actor_network, preserve_module_state=False):
            dist = self.actor_network.get_dist(demos.copy())
            log_prob = dist.log_prob(action)
        if log_prob.shape != demos.batch_size:
            log_prob = log_prob.reshape(*demos.batch_size, -1).sum(-1)
        theta = self._theta()
        n = demos.batch_size.numel()
        with self.grad_net_params.to_module(self.grad_net, preserve_module_state=False):
            if self.reduction == "none" or weight is not None:
                direction = self._f_rows(demos) - mu  # [N, |theta|]
                if weight is not None:
                    direction = direction * weight.to(direction.dtype).unsqueeze(-1)
                if self.reduction != "none":
                    direction = direction.sum(0) if self.reduction == "sum" else direction.mean(0)
            else:
                f_demo = self._f_mean(demos)
                mu = mu if mu.ndim == 1 else mu.mean(0)
                if self.reduction == "sum":
                    direction = f_demo * n - n * mu
                else:
                    direction = f_demo - mu
        loss_prior = 0.5 * self.prior_weight * sum(p.pow(2).sum() for p in theta)
        if self.reduction == "none":
            flat_theta = torch.cat([p.reshape(-1) for p in theta])
            loss_state = (-self.state_coef * (direction @ flat_theta)).reshape(batch)
            loss_likelihood = (-log_prob).reshape(batch)
            loss_prior = loss_prior.expand(batch)
        else:
            loss_likelihood = _reduce(-log_prob, self.reduction)
            chunks = direction.split([p.numel() for p in theta])
            loss_state = -self.state_coef * sum((c.view_as(p) * p).sum() for c, p in zip(chunks, theta))
        return TensorDict(
            {"loss_likelihood": loss_likelihood, "loss_state": loss_state, "loss_prior": loss_prior},
            batch_size=[],
        )
