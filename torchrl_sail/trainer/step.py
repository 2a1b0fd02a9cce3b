"""The SAIL step of one iteration: TD update of ``f_w``, refresh of ``mu``, policy step. No I/O."""
from __future__ import annotations

import torch
from tensordict import TensorDictBase

from ..objectives import SAILLoss

__all__ = ["SAILStep"]


class SAILStep:
    """Algorithm 1, lines 5-7, as three calls the loop makes in order.

    * :meth:`td_step` on each part of the iteration's transitions (line 5),
      then :meth:`end_td` once (divergence check, learning-rate schedule);
    * :meth:`refresh_mu` on the iteration's sampled states (line 6);
    * :meth:`policy_step` on the demonstrations (line 7): one optimiser step on
      the sum of the :class:`~torchrl_sail.objectives.SAILLoss` losses.

    Args:
        td_updater: a :class:`~torchrl_sail.updaters.SequentialTabularTD` or
            :class:`~torchrl_sail.updaters.MinibatchTD`.
        objective: the policy's :class:`~torchrl_sail.objectives.SAILLoss`, built with
            ``state_dist_mean=StateDistMean(f)``: the step refreshes that ``mu``, which the loss reads.
        policy_optimizer: optimiser over ``objective.parameters()``.
        demonstrations: flat TensorDict ``[N]`` of demonstrated pairs.

    Keyword Args:
        grad_net: ``f_w`` itself, so its state is checkpointed (a tabular ``f``
            saves only its non-zero rows).
        demo_batch_size (int, optional): demonstration pairs per policy step,
            drawn with replacement (None: all of them).
        generator (torch.Generator, optional): draws the demonstration batches.
        trust_region (ParameterTrustRegion, optional): projects the policy back within its
            radius of the start after every policy step (the step then also reports
            ``policy_drift``, the distance before projection). None: unbounded (the paper).
        policy_scheduler (torch.optim.lr_scheduler.LRScheduler, optional): stepped after every policy step
            (the step then also reports ``policy_lr``, the rate of the step it took) and checkpointed with the
            step. None: the optimiser's rate stays as it is.
        demo_support (DemoStateSupport, optional): restricts the state term to the demonstrated states
            the agent reaches: updated on the states :meth:`refresh_mu_from` reads, its weights written
            into each demonstration batch under the objective's ``state_weight`` key (which must be
            set); the policy step then also reports ``support_mass``, the mean weight. None: every
            demonstrated state weighs 1 (the paper).
    """

    def __init__(self, td_updater, objective: SAILLoss, policy_optimizer: torch.optim.Optimizer,
                 demonstrations: TensorDictBase, *, grad_net=None, demo_batch_size: int | None = None,
                 generator: torch.Generator | None = None, trust_region=None, demo_support=None,
                 policy_scheduler=None) -> None:
        if demonstrations.batch_size.numel() == 0:
            raise ValueError("SAILStep: the demonstrations are empty")
        from .._validation import require_finite, require_key

        flat = demonstrations.reshape(-1)
        for key in (*objective.actor_network.in_keys, objective.tensor_keys.action):
            require_finite(require_key(flat, key, "SAILStep demonstrations"), key, "SAILStep demonstrations")
        if demo_batch_size is not None and demo_batch_size < 1:
            raise ValueError(f"demo_batch_size must be >= 1 or None, got {demo_batch_size}")
        self.td_updater = td_updater
        self.objective = objective
        self.state_dist_mean = getattr(objective, "state_dist_mean", None)
        if self.state_dist_mean is None:
            raise ValueError("SAILStep: build the SAILLoss with state_dist_mean=StateDistMean(f) "
                             "(the step refreshes that mu)")
        self.policy_optimizer = policy_optimizer
        self.demonstrations = demonstrations.reshape(-1)
        self.grad_net = grad_net
        self.demo_batch_size = demo_batch_size
        self.generator = generator if generator is not None else torch.Generator().manual_seed(0)
        self.trust_region = trust_region
        if demo_support is not None:
            if objective.tensor_keys.state_weight is None:
                raise ValueError("SAILStep: a demo_support needs the objective's state_weight key set "
                                 "(objective.set_keys(state_weight=...)), where its weights are written")
            if demo_support.weights.shape[0] != self.demonstrations.batch_size.numel():
                raise ValueError(f"SAILStep: demo_support has {demo_support.weights.shape[0]} weights for "
                                 f"{self.demonstrations.batch_size.numel()} demonstrated pairs")
        self.demo_support = demo_support
        if policy_scheduler is not None and policy_scheduler.optimizer is not policy_optimizer:
            raise ValueError("SAILStep: policy_scheduler schedules another optimiser than policy_optimizer")
        self.policy_scheduler = policy_scheduler

    # ------------------------------------------------------------- line 5
    def td_step(self, transitions: TensorDictBase) -> dict:
        if transitions.batch_size.numel() == 0:
            return {}
        return self.td_updater(transitions)

    def end_td(self) -> dict:
        return self.td_updater.end_iteration()

    def td_part(self, part) -> dict:
        """:meth:`td_step` on a source's part (a :class:`~torchrl_sail.trainer.Transitions`)."""
        return self.td_step(part.transitions)

    # ------------------------------------------------------------- line 6
    def refresh_mu(self, states: TensorDictBase, weights: torch.Tensor | None = None) -> torch.Tensor:
        return self.state_dist_mean.update(states, weights)

    def refresh_mu_from(self, parts) -> torch.Tensor:
        """:meth:`refresh_mu` on the states (and weights) of an iteration's parts."""
        if not parts:
            raise ValueError("SAILStep: an iteration yielded no parts to estimate mu from")
        states, weights = _states_and_weights(parts)
        if self.demo_support is not None:
            self.demo_support.update(states)
        return self.refresh_mu(states, weights)

    # ------------------------------------------------------------- line 7
    def demo_batch(self) -> TensorDictBase:
        n, total = self.demo_batch_size, self.demonstrations.batch_size.numel()
        idx = None if n is None or n >= total else torch.randint(total, (n,), generator=self.generator)
        batch = self.demonstrations if idx is None else self.demonstrations[idx.to(self.demonstrations.device)]
        if self.demo_support is not None:
            batch = batch.clone(False) if idx is None else batch
            batch.set(self.objective.tensor_keys.state_weight, self.demo_support(idx).to(self.demonstrations.device))
        return batch

    def policy_step(self) -> dict:
        return self._step_on(self.demo_batch())

    def _step_on(self, demos: TensorDictBase) -> dict:
        losses = self.objective(demos)
        total = sum(v for k, v in losses.items() if k.startswith("loss_"))
        self.policy_optimizer.zero_grad(set_to_none=True)
        total.backward()
        self.policy_optimizer.step()
        out = {k: v.detach() for k, v in losses.items()}
        if self.policy_scheduler is not None:
            out["policy_lr"] = self.policy_optimizer.param_groups[0]["lr"]
            self.policy_scheduler.step()
        if self.demo_support is not None:
            out["support_mass"] = self.demo_support().mean()
        if self.trust_region is not None:
            out["policy_drift"] = self.trust_region.project_()
        return out

    # --------------------------------------------------------------- state
    def state_dict(self) -> dict:
        return {
            "objective": policy_state(self.objective),
            "grad_net": None if self.grad_net is None else self.grad_net.state_dict(),
            "mu": self.state_dist_mean.state_dict(),
            "td_updater": self.td_updater.state_dict(),
            "policy_optimizer": self.policy_optimizer.state_dict(),
            "generator": self.generator.get_state(),
            "trust_region": None if self.trust_region is None else self.trust_region.state_dict(),
            "demo_support": None if self.demo_support is None else self.demo_support.state_dict(),
            "policy_scheduler": None if self.policy_scheduler is None else self.policy_scheduler.state_dict(),
        }

    def load_state_dict(self, state: dict) -> None:
        load_policy_state(self.objective, state["objective"])
        if self.grad_net is not None and state["grad_net"] is not None:
            self.grad_net.load_state_dict(state["grad_net"])
        self.state_dist_mean.load_state_dict(state["mu"])
        self.td_updater.load_state_dict(state["td_updater"])
        self.policy_optimizer.load_state_dict(state["policy_optimizer"])
        self.generator.set_state(state["generator"])
        _load_optional(self.trust_region, state["trust_region"], "a trust region")
        _load_optional(self.demo_support, state.get("demo_support"), "a demo_support")
        _load_optional(self.policy_scheduler, state.get("policy_scheduler"), "a policy learning-rate schedule")


def _load_optional(part, saved, what: str) -> None:
    """Load an optional part's saved state; a checkpoint with the part and a step without it (or the
    reverse) is an error that says which."""
    if (saved is None) != (part is None):
        raise ValueError(f"SAILStep: the checkpoint was written {'without' if saved is None else 'with'} {what} "
                         f"and this step has {'one' if saved is None else 'none'}")
    if saved is not None:
        part.load_state_dict(saved)


def policy_state(objective) -> dict:
    """The policy's entries of the loss's ``state_dict`` (``f_w`` and ``mu`` are saved on their own)."""
    return {k: v for k, v in objective.state_dict().items() if k.startswith("actor_network_params.")}


def load_policy_state(objective, saved: dict) -> None:
    """Load :func:`policy_state`'s entries (every one of the policy's must be there, nothing else)."""
    missing, unexpected = objective.load_state_dict(saved, strict=False)
    missing = [k for k in missing if k.startswith("actor_network_params.")]
    if missing or unexpected:
        raise RuntimeError(f"the saved policy state does not fit this loss: missing {missing}, "
                           f"unexpected {unexpected}")


def _states_and_weights(parts) -> tuple:
    weights = [p.weights for p in parts]
    if any(w is not None for w in weights) and not all(w is not None for w in weights):
        raise ValueError("a source mixed weighted and unweighted parts in one iteration")
    states = [p.states for p in parts]
    return (torch.cat(states) if len(states) > 1 else states[0],
            None if weights[0] is None else (torch.cat(weights) if len(weights) > 1 else weights[0]))

