"""The SAIL policy objective (paper eq. 7, Algorithm 1 line 7) as a LossModule."""
from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule, dispatch
from tensordict.utils import NestedKey
from torchrl.objectives.common import LossModule

from .._validation import require_finite, require_key
from ..modules.grad_nets import find_tabular_grad_net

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

    ``mu`` estimates ``E_{d^pi}[f_w]``: the mean of ``f_w`` over the latest
    sampled (unsupervised) states (``mu_mode="batch"``) or an exponential moving
    average of those means (``mu_mode="ema"``, decay ``mu_decay``). Refresh it
    with :meth:`update_mu` on each new batch of sampled states; the input may
    also carry them as a sub-tensordict ``"sampled"`` when the input's batch
    size is ``[]`` and the demonstrations sit under ``"demonstrations"``.

    ``f_w`` is read, never trained, here: it is held outside this module's
    parameters, so an optimiser over ``objective.parameters()`` updates only
    the policy.

    Args:
        actor_network (TensorDictModule): the probabilistic policy ``pi_theta``.
        grad_net (TensorDictModule): ``f_w``, writing ``state_dist_grad``.

    Keyword Args:
        state_coef (float): weight of the state term (1.0 in the paper).
        prior_weight (float): precision of the Gaussian prior (0 disables it).
        mu_mode (str): ``"batch"`` or ``"ema"``.
        mu_decay (float): EMA decay for ``mu_mode="ema"``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.modules import make_tabular_actor, make_tabular_grad_net
        >>> from torchrl_sail.objectives import SAILObjective
        >>> actor = make_tabular_actor(4, 2)
        >>> f = make_tabular_grad_net(4, 8)
        >>> objective = SAILObjective(actor, f, prior_weight=1e-3)
        >>> demos = TensorDict({"observation": torch.tensor([0, 1]), "action": torch.tensor([1, 1])}, [2])
        >>> sampled = TensorDict({"observation": torch.tensor([0, 2, 3])}, [3])
        >>> mu = objective.update_mu(sampled)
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
            sampled (NestedKey): sub-tensordict of sampled states used to refresh ``mu``. Default ``"sampled"``.
            demonstrations (NestedKey): sub-tensordict of demonstrations when the input
                also carries ``sampled``. Default ``"demonstrations"``.
        """

        action: NestedKey = "action"
        state_dist_grad: NestedKey = "state_dist_grad"
        sampled: NestedKey = "sampled"
        demonstrations: NestedKey = "demonstrations"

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
        state_coef: float = 1.0,
        prior_weight: float = 0.0,
        mu_mode: str = "batch",
        mu_decay: float = 0.99,
    ) -> None:
        super().__init__()
        if mu_mode not in ("batch", "ema"):
            raise ValueError(f"mu_mode must be 'batch' or 'ema', got {mu_mode!r}")
        if not 0.0 <= mu_decay < 1.0:
            raise ValueError(f"mu_decay must lie in [0, 1), got {mu_decay}")
        # parameter order of parameters_to_vector(actor.parameters())
        self._param_names = [n for n, p in actor_network.named_parameters() if p.requires_grad]
        self.num_params = sum(p.numel() for p in actor_network.parameters() if p.requires_grad)
        self.convert_to_functional(actor_network, "actor_network")
        self.__dict__["grad_net"] = grad_net  # read-only here, not a submodule
        self.__dict__["_tabular"] = find_tabular_grad_net(grad_net)  # a view, not a submodule
        self.state_coef = float(state_coef)
        self.prior_weight = float(prior_weight)
        self.mu_mode = mu_mode
        self.mu_decay = float(mu_decay)
        self.register_buffer("mu", torch.zeros(self.num_params))
        self.register_buffer("mu_initialized", torch.zeros((), dtype=torch.bool))

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    @property
    def in_keys(self):
        return [*self.actor_network.in_keys, self.tensor_keys.action]

    # ------------------------------------------------------------------ f_w
    @torch.no_grad()
    def mean_state_dist_grad(self, tensordict: TensorDictBase, weights: torch.Tensor | None = None) -> torch.Tensor:
        """(Weighted) mean of ``f_w`` over the states of ``tensordict`` (``[|theta|]``)."""
        owner = type(self).__name__
        if tensordict.batch_size.numel() == 0:
            raise ValueError(f"{owner}: cannot average f_w over zero states")
        if weights is not None:
            weights = require_finite(weights.reshape(-1).to(torch.float32), "weights", owner)
            if weights.numel() != tensordict.batch_size.numel():
                raise ValueError(f"{owner}: {weights.numel()} weights for {tensordict.batch_size.numel()} states")
            if (weights < 0).any() or weights.sum() <= 0:
                raise ValueError(f"{owner}: weights must be non-negative with a positive sum")
        if self._tabular is not None:
            key = self.grad_net.in_keys[0]
            return self._tabular.weighted_mean(require_key(tensordict, key, owner), weights)
        flat = tensordict.reshape(-1).select(*self.grad_net.in_keys)
        for k in self.grad_net.in_keys:
            require_finite(require_key(flat, k, owner), k, owner)
        f = self.grad_net(flat.copy()).get(self.tensor_keys.state_dist_grad)
        if f.shape[-1] != self.num_params:
            raise ValueError(
                f"{owner}: grad_net output has {f.shape[-1]} entries, but the policy has |theta| = {self.num_params}"
            )
        if weights is None:
            return f.mean(0)
        return (weights[:, None] * f).sum(0) / weights.sum()

    @torch.no_grad()
    def update_mu(self, sampled: TensorDictBase, weights: torch.Tensor | None = None) -> torch.Tensor:
        """Refresh ``mu`` from the sampled states (batch mean or EMA).

        ``weights`` (e.g. off-policy importance weights) make it a weighted mean,
        an estimate of ``E_{d^pi}[f_w]`` from behaviour data.
        """
        m = self.mean_state_dist_grad(sampled, weights)
        if self.mu_mode == "batch" or not bool(self.mu_initialized):
            self.mu.copy_(m)
        else:
            self.mu.mul_(self.mu_decay).add_(m, alpha=1 - self.mu_decay)
        self.mu_initialized.fill_(True)
        return self.mu

    # -------------------------------------------------------------- forward
    def _theta(self) -> list[torch.Tensor]:
        return [self.actor_network_params.get(tuple(n.split("."))) for n in self._param_names]

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        owner = type(self).__name__
        sampled = tensordict.get(self.tensor_keys.sampled, default=None)
        demos = tensordict
        if sampled is not None:
            demos = require_key(tensordict, self.tensor_keys.demonstrations, owner,
                                "with 'sampled' the demonstrations go in a sub-tensordict")
        if demos.batch_size.numel() == 0:
            raise ValueError(f"{owner}: the demonstration batch is empty")
        if sampled is not None:
            self.update_mu(sampled)
        elif not bool(self.mu_initialized):
            raise RuntimeError(
                f"{owner}: mu is not set: pass sampled states as {self.tensor_keys.sampled!r} or call update_mu()"
            )
        demos = demos.reshape(-1)
        action = require_key(demos, self.tensor_keys.action, owner)
        require_finite(action, self.tensor_keys.action, owner)
        for k in self.actor_network.in_keys:
            require_finite(require_key(demos, k, owner), k, owner)
        with self.actor_network_params.to_module(self.actor_network, preserve_module_state=False):
            dist = self.actor_network.get_dist(demos.copy())
            log_prob = dist.log_prob(action)
        if log_prob.shape != demos.batch_size:
            log_prob = log_prob.reshape(*demos.batch_size, -1).sum(-1)
        loss_likelihood = -log_prob.mean()
        direction = self.mean_state_dist_grad(demos) - self.mu
        theta = self._theta()
        chunks = direction.split([p.numel() for p in theta])
        loss_state = -self.state_coef * sum((c.view_as(p) * p).sum() for c, p in zip(chunks, theta))
        loss_prior = 0.5 * self.prior_weight * sum(p.pow(2).sum() for p in theta)
        return TensorDict(
            {"loss_likelihood": loss_likelihood, "loss_state": loss_state, "loss_prior": loss_prior},
            batch_size=[],
        )
