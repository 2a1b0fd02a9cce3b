"""A SAIL step whose policy step shrinks when the state term is uncertain (split-half estimate).

Off-policy SAIL from a small fixed sample set learns an ``f_w`` whose state term
``v = mean_D f_w(s) - mu`` is mostly noise (measured on the racetrack with
:class:`~torchrl_sail.tabular.StateTermDiagnostics`: with 30 uniform episodes its cosine
with the exact ``grad mean_D log d^pi`` stays within +-0.1 and its norm is 2-8 times the
exact one). An RMSprop policy step moves every logit by about ``lr`` whatever the
gradient's scale, so the policy walks a noise direction at full speed and collapses.

:class:`SplitHalfSAILStep` trains two ``f_w`` on two disjoint halves of the data (the
parts of group 0 and group 1, e.g. from a :class:`~torchrl_sail.trainer.GroupedSource`),
uses their average ``v = (v_A + v_B) / 2`` as the state term, and estimates its noise
from their disagreement: for independent halves ``E ||v_A - v_B||^2 / 4`` is the
variance of ``v`` (summed over ``theta``). With ``shrink=True`` the state term takes its
own step, at the rate ``lr * kappa`` with the positive-part James-Stein factor

    kappa = clamp(1 - ||v_A - v_B||^2 / (4 ||v||^2), 0, 1),

while the likelihood and prior terms, which are exact, keep the full step (a second
optimiser of the same kind holds the state term's own running statistics). So the
policy follows the demonstrations' likelihood where the halves disagree as much as they
agree, and SAIL's full step where they agree. Errors both halves share (the bias of
truncated importance weights) are not seen by it.
"""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn

from .step import SAILStep, _states_and_weights, load_policy_state, policy_state

__all__ = ["AveragedGradNet", "AveragedStateDistMean", "SplitHalfSAILStep"]


class _Average(nn.Module):
    def __init__(self, nets) -> None:
        super().__init__()
        self.nets = nn.ModuleList(nets)

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        return torch.stack([net(*inputs) for net in self.nets]).mean(0)

    @torch.no_grad()
    def weighted_mean(self, observation: torch.Tensor) -> torch.Tensor:
        """The average of the nets' means over ``observation`` (each by its own ``weighted_mean`` where it
        has one): what :class:`~torchrl_sail.objectives.SAILLoss` reads as ``mean_D f_w``."""
        means = [net.weighted_mean(observation) if callable(getattr(net, "weighted_mean", None))
                 else net(observation).mean(0) for net in self.nets]
        return torch.stack(means).mean(0)


def AveragedGradNet(grad_nets) -> TensorDictModule:
    """One ``f`` that is the average of several plain ``TensorDictModule`` ``f_w`` with the same keys
    (their parameters are shared, not copied): what :class:`~torchrl_sail.objectives.SAILLoss` reads
    for the state term of :class:`SplitHalfSAILStep`."""
    grad_nets = list(grad_nets)
    keys = {(tuple(f.in_keys), tuple(f.out_keys)) for f in grad_nets}
    if len(grad_nets) < 2 or len(keys) != 1:
        raise ValueError("AveragedGradNet needs at least two grad nets reading and writing the same keys")
    in_keys, out_keys = keys.pop()
    return TensorDictModule(_Average([f.module for f in grad_nets]), in_keys=list(in_keys), out_keys=list(out_keys))


class AveragedStateDistMean(nn.Module):
    """Several :class:`~torchrl_sail.updaters.StateDistMean` read as one: :meth:`mean` and ``mu``
    are their averages, which is what :class:`~torchrl_sail.objectives.SAILLoss` reads.
    Each is updated on its own data (:meth:`SplitHalfSAILStep.refresh_mu_from`)."""

    def __init__(self, means) -> None:
        super().__init__()
        self.means = nn.ModuleList(means)
        if len(self.means) < 2:
            raise ValueError("AveragedStateDistMean needs at least two StateDistMean")
        sizes = {m.num_params for m in self.means}
        if len(sizes) != 1:
            raise ValueError(f"AveragedStateDistMean: the means have different sizes {sorted(sizes)}")
        self.num_params = sizes.pop()

    @torch.no_grad()
    def mean(self, states: TensorDictBase, weights: torch.Tensor | None = None) -> torch.Tensor:
        return torch.stack([m.mean(states, weights) for m in self.means]).mean(0)

    @property
    def mu(self) -> torch.Tensor:
        return torch.stack([m.mu for m in self.means]).mean(0)

    @property
    def is_set(self) -> bool:
        return all(m.is_set for m in self.means)

    def update(self, states: TensorDictBase, weights: torch.Tensor | None = None):
        raise TypeError("AveragedStateDistMean: update each StateDistMean on its own half of the data")


class SplitHalfSAILStep(SAILStep):
    """:class:`SAILStep` with two ``f_w`` on disjoint halves and a policy step scaled by their agreement.

    Args:
        td_updaters: two TD updaters, one per ``f_w``; a part of group ``k`` trains updater ``k``.
        objective: the :class:`~torchrl_sail.objectives.SAILLoss`, built on
            ``AveragedGradNet([f_0, f_1])`` with ``state_dist_mean=AveragedStateDistMean([mu_0, mu_1])``
            (mu_k reads f_k).
        policy_optimizer: optimiser over ``objective.parameters()``: the whole step
            (``shrink=False``), or the likelihood and prior terms' step (``shrink=True``).
        demonstrations: flat TensorDict ``[N]`` of demonstrated pairs.

    Keyword Args:
        grad_nets: the two ``f_w`` (checkpointed).
        state_optimizer: with ``shrink=True``, the state term's optimiser over the same
            parameters; its learning rates at construction are the full step (``base_lrs``),
            scaled by ``kappa`` each iteration.
        shrink (bool): scale the state term's step by ``kappa`` (needs ``state_optimizer``).
            False: one step on the sum of the terms, as :class:`SAILStep`, with the averaged
            state term; ``kappa`` is only reported.
        demo_batch_size, generator: as for :class:`SAILStep`.

    :meth:`policy_step` reports ``step_scale`` (kappa), ``state_signal`` (``||v||^2``) and
    ``state_noise`` (``||v_A - v_B||^2 / 4``).
    """

    def __init__(self, td_updaters, objective, policy_optimizer: torch.optim.Optimizer,
                 demonstrations: TensorDictBase, *, grad_nets, state_optimizer: torch.optim.Optimizer | None = None,
                 shrink: bool = True, demo_batch_size: int | None = None,
                 generator: torch.Generator | None = None) -> None:
        td_updaters, grad_nets = list(td_updaters), list(grad_nets)
        if len(td_updaters) != 2 or len(grad_nets) != 2:
            raise ValueError(f"SplitHalfSAILStep needs two TD updaters and two grad nets, got "
                             f"{len(td_updaters)} and {len(grad_nets)}")
        averaged = getattr(getattr(objective, "grad_net", None), "module", None)
        if not (isinstance(averaged, _Average) and len(averaged.nets) == len(grad_nets)
                and all(a is f.module for a, f in zip(averaged.nets, grad_nets))):
            raise ValueError("SplitHalfSAILStep: build the objective on AveragedGradNet(grad_nets), the f_w "
                             "whose state term it averages")
        means = getattr(objective, "state_dist_mean", None)
        means = getattr(means, "means", None)
        if means is None or len(means) != 2:
            raise ValueError("SplitHalfSAILStep: build the objective with "
                             "state_dist_mean=AveragedStateDistMean([mu_0, mu_1])")
        super().__init__(td_updaters[0], objective, policy_optimizer, demonstrations, grad_net=None,
                         demo_batch_size=demo_batch_size, generator=generator)
        if shrink and state_optimizer is None:
            raise ValueError("SplitHalfSAILStep(shrink=True) needs a state_optimizer for the state term's own step")
        self.td_updaters, self.grad_nets, self.means = td_updaters, grad_nets, list(means)
        self.shrink = bool(shrink)
        self.state_optimizer = state_optimizer if shrink else None
        self.base_lrs = [] if self.state_optimizer is None else [float(g["lr"]) for g in state_optimizer.param_groups]

    def td_part(self, part) -> dict:
        if part.group not in (0, 1):
            raise ValueError(f"SplitHalfSAILStep: a part of group {part.group}; the halves are groups 0 and 1")
        if part.transitions.batch_size.numel() == 0:
            return {}
        return self.td_updaters[part.group](part.transitions)

    def end_td(self) -> dict:
        out: dict = {}
        for k, updater in enumerate(self.td_updaters):
            out.update({f"{key}_{k}": v for key, v in updater.end_iteration().items()})
        return out

    def refresh_mu_from(self, parts) -> torch.Tensor:
        for k, mean in enumerate(self.means):
            mine = [p for p in parts if p.group == k]
            if not mine:
                raise ValueError(f"SplitHalfSAILStep: the iteration yielded no part of group {k}")
            mean.update(*_states_and_weights(mine))
        return self.state_dist_mean.mu

    def agreement(self, demos: TensorDictBase) -> dict:
        """``kappa``, ``||v||^2`` and ``||v_A - v_B||^2 / 4`` on ``demos`` (changes nothing)."""
        with torch.no_grad():
            v = [m.mean(demos) - m.mu for m in self.means]
            signal = float((0.5 * (v[0] + v[1])).pow(2).sum())
            noise = float((v[0] - v[1]).pow(2).sum()) / 4.0
        kappa = 0.0 if signal <= 0 else min(1.0, max(0.0, 1.0 - noise / signal))
        return {"step_scale": kappa, "state_signal": signal, "state_noise": noise}

    def policy_step(self) -> dict:
        demos = self.demo_batch()
        info = self.agreement(demos)
        extra = {k: torch.tensor(v) for k, v in info.items()}
        if not self.shrink:
            return {**super()._step_on(demos), **extra}
        losses = self.objective(demos)
        params = [p for g in self.policy_optimizer.param_groups for p in g["params"]]
        exact = losses["loss_likelihood"] + losses["loss_prior"]
        g_exact = torch.autograd.grad(exact, params, allow_unused=True)
        g_state = torch.autograd.grad(losses["loss_state"], params, allow_unused=True)
        _apply(self.policy_optimizer, params, g_exact)
        kappa = info["step_scale"]
        if kappa > 0:  # no step at all at 0: the state term's running average is not fed a step it does not take
            for group, lr in zip(self.state_optimizer.param_groups, self.base_lrs):
                group["lr"] = lr * kappa
            _apply(self.state_optimizer, params, g_state)
        return {**{k: v.detach() for k, v in losses.items()}, **extra}

    def state_dict(self) -> dict:
        return {
            "objective": policy_state(self.objective),
            "grad_nets": [f.state_dict() for f in self.grad_nets],
            "mus": [m.state_dict() for m in self.means],
            "td_updaters": [u.state_dict() for u in self.td_updaters],
            "policy_optimizer": self.policy_optimizer.state_dict(),
            "state_optimizer": None if self.state_optimizer is None else self.state_optimizer.state_dict(),
            "base_lrs": list(self.base_lrs),
            "generator": self.generator.get_state(),
        }

    def load_state_dict(self, state: dict) -> None:
        load_policy_state(self.objective, state["objective"])
        for f, st in zip(self.grad_nets, state["grad_nets"]):
            f.load_state_dict(st)
        for m, st in zip(self.means, state["mus"]):
            m.load_state_dict(st)
        for u, st in zip(self.td_updaters, state["td_updaters"]):
            u.load_state_dict(st)
        self.policy_optimizer.load_state_dict(state["policy_optimizer"])
        if self.state_optimizer is not None:
            self.state_optimizer.load_state_dict(state["state_optimizer"])
        self.base_lrs = [float(x) for x in state["base_lrs"]]
        self.generator.set_state(state["generator"])


def _apply(optimizer: torch.optim.Optimizer, params, grads) -> None:
    """One ``optimizer`` step with ``grads`` as the parameters' gradients."""
    for p, g in zip(params, grads):
        p.grad = None if g is None else g.detach()
    optimizer.step()
    optimizer.zero_grad(set_to_none=True)
