"""The SAIL policy objective (paper eq. 7, Algorithm 1 line 7) as a LossModule."""
from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule, dispatch
from tensordict.utils import NestedKey
from torchrl.objectives.common import LossModule
from torchrl.objectives.utils import _reduce

from .._validation import require_key
from ..updaters.state_dist_mean import MU_MODES, StateDistMean

__all__ = ["SAILObjective"]


class SAILObjective(LossModule):
    """Demonstration likelihood + state term + Gaussian prior for the policy.

    Minimising the sum of the returned ``loss_*`` terms follows the SAIL
    gradient of Algorithm 1, line 7 (ascent on ``log p(theta | S_D, A_D)``)::

        grad = mean_D[ g(s, a) ] + state_coef * (mean_D[ f_w(s) ] - mu) - prior_weight * theta

    * ``loss_likelihood = -mean_D log pi(a|s)``.
    * ``loss_state = -state_coef * < sg(mean_D f_w(s) - mu), theta >``: its
      gradient with respect to ``theta`` is exactly ``-state_coef (mean_D f - mu)``
      (``theta`` in ``parameters_to_vector(actor.parameters())`` order).
    * ``loss_prior = 0.5 * prior_weight * ||theta||^2`` (``-log`` of an
      isotropic Gaussian prior with variance ``1 / prior_weight``).

    ``mu`` estimates ``E_{d^pi}[f_w]``. It is READ here from a
    :class:`~torchrl_sail.updaters.StateDistMean` (``state_dist_mean``; one
    is made from ``mu_mode`` / ``mu_decay`` when none is given) and never
    written by ``forward``: refresh it with ``state_dist_mean.update(states)``
    (or the shortcut :meth:`update_mu`) on each new batch of sampled states.
    ``f_w`` and ``mu`` are held outside this module's parameters, so an
    optimiser over ``objective.parameters()`` updates only the policy. The
    forward pass is pure and does not synchronise with the host.

    Args:
        actor_network (TensorDictModule): the probabilistic policy ``pi_theta``.
        grad_net (TensorDictModule): ``f_w``, writing ``state_dist_grad``.

    Keyword Args:
        state_dist_mean (StateDistMean, optional): where ``mu`` is read.
        state_coef (float): weight of the state term (1.0 in the paper).
        prior_weight (float): precision of the Gaussian prior (0 disables it).
        mu_mode (str): ``"batch"`` or ``"ema"``, for the estimator made when none is given.
        mu_decay (float): EMA decay, likewise.
        reduction (str): ``"mean"`` (the paper's average over pairs) or ``"sum"``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.modules import make_tabular_actor, make_tabular_grad_net
        >>> from torchrl_sail.objectives import SAILObjective
        >>> from torchrl_sail.updaters import StateDistMean
        >>> actor = make_tabular_actor(4, 2)
        >>> f = make_tabular_grad_net(4, 8)
        >>> mu = StateDistMean(f)
        >>> objective = SAILObjective(actor, f, state_dist_mean=mu, prior_weight=1e-3)
        >>> _ = mu.update(TensorDict({"observation": torch.tensor([0, 2, 3])}, [3]))  # sampled states
        >>> demos = TensorDict({"observation": torch.tensor([0, 1]), "action": torch.tensor([1, 1])}, [2])
        >>> losses = objective(demos)
        >>> sorted(losses.keys())
        ['loss_likelihood', 'loss_prior', 'loss_state']
        >>> sum(v for k, v in losses.items() if k.startswith("loss")).backward()
    """

    @dataclass
    class _AcceptedKeys:
        """Tensordict keys the objective reads.

        Attributes:
            action (NestedKey): demonstrated action. Default ``"action"``.
            state_dist_grad (NestedKey): output key of ``grad_net``. Default ``"state_dist_grad"``.
        """

        action: NestedKey = "action"
        state_dist_grad: NestedKey = "state_dist_grad"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    out_keys = ["loss_likelihood", "loss_state", "loss_prior"]

    actor_network: TensorDictModule
    actor_network_params: TensorDictParams
    target_actor_network_params: TensorDictParams

    def __init__(
        self,
        actor_network: TensorDictModule,
        grad_net: TensorDictModule,
        *,
        state_dist_mean: StateDistMean | None = None,
        state_coef: float = 1.0,
        prior_weight: float = 0.0,
        mu_mode: str = "batch",
        mu_decay: float = 0.99,
        reduction: str = "mean",
    ) -> None:
        super().__init__()
        if reduction not in ("mean", "sum"):
            raise ValueError(f"reduction must be 'mean' or 'sum', got {reduction!r}")
        # parameter order of parameters_to_vector(actor.parameters())
        self._param_names = [n for n, p in actor_network.named_parameters() if p.requires_grad]
        self.num_params = sum(p.numel() for p in actor_network.parameters() if p.requires_grad)
        self.convert_to_functional(actor_network, "actor_network")
        if state_dist_mean is None:
            if mu_mode not in MU_MODES:
                raise ValueError(f"mu_mode must be one of {MU_MODES}, got {mu_mode!r}")
            if not 0.0 <= mu_decay < 1.0:
                raise ValueError(f"mu_decay must lie in [0, 1), got {mu_decay}")
            state_dist_mean = StateDistMean(grad_net, mode=mu_mode, decay=mu_decay, num_params=self.num_params)
        if state_dist_mean.num_params != self.num_params:
            raise ValueError(f"state_dist_mean has {state_dist_mean.num_params} entries, the policy |theta| = {self.num_params}")
        # read-only here, not submodules: f_w is trained by the TD updater, mu by its own update
        self.__dict__["grad_net"] = grad_net
        self.__dict__["state_dist_mean"] = state_dist_mean
        self.state_coef = float(state_coef)
        self.prior_weight = float(prior_weight)
        self.reduction = reduction

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    @property
    def in_keys(self):
        return [*self.actor_network.in_keys, self.tensor_keys.action]

    @property
    def mu(self) -> torch.Tensor:
        """The current ``mu`` (the buffer of ``state_dist_mean``)."""
        return self.state_dist_mean.mu

    # ------------------------------------------------------------ shortcuts
    def mean_state_dist_grad(self, tensordict: TensorDictBase, weights: torch.Tensor | None = None) -> torch.Tensor:
        """(Weighted) mean of ``f_w`` over the states of ``tensordict`` (``[|theta|]``)."""
        return self.state_dist_mean.mean(tensordict, weights)

    def update_mu(self, sampled: TensorDictBase, weights: torch.Tensor | None = None) -> torch.Tensor:
        """Shortcut for ``state_dist_mean.update(sampled, weights)`` (not called by ``forward``)."""
        return self.state_dist_mean.update(sampled, weights)

    # -------------------------------------------------------------- forward
    def _theta(self) -> list[torch.Tensor]:
        return [self.actor_network_params.get(tuple(n.split("."))) for n in self._param_names]

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        owner = type(self).__name__
        if tensordict.batch_size.numel() == 0:
            raise ValueError(f"{owner}: the demonstration batch is empty")
        if not self.state_dist_mean.is_set:
            raise RuntimeError(f"{owner}: mu is not set: call state_dist_mean.update(sampled_states) first")
        demos = tensordict.reshape(-1)
        action = require_key(demos, self.tensor_keys.action, owner)
        for k in self.actor_network.in_keys:
            require_key(demos, k, owner)
        with self.actor_network_params.to_module(self.actor_network, preserve_module_state=False):
            dist = self.actor_network.get_dist(demos.copy())
            log_prob = dist.log_prob(action)
        if log_prob.shape != demos.batch_size:
            log_prob = log_prob.reshape(*demos.batch_size, -1).sum(-1)
        loss_likelihood = _reduce(-log_prob, self.reduction)
        f_demo = self.state_dist_mean.mean(demos)
        if self.reduction == "sum":
            f_demo = f_demo * demos.batch_size.numel()
            direction = f_demo - demos.batch_size.numel() * self.mu
        else:
            direction = f_demo - self.mu
        theta = self._theta()
        chunks = direction.split([p.numel() for p in theta])
        loss_state = -self.state_coef * sum((c.view_as(p) * p).sum() for c, p in zip(chunks, theta))
        loss_prior = 0.5 * self.prior_weight * sum(p.pow(2).sum() for p in theta)
        return TensorDict(
            {"loss_likelihood": loss_likelihood, "loss_state": loss_state, "loss_prior": loss_prior},
            batch_size=[],
        )
