"""The error a TD update raises when ``f_w`` stops being finite, and its diagnosis."""
from __future__ import annotations

import torch
from tensordict import TensorDictBase

from .._validation import next_key, require_finite

__all__ = ["TDDivergenceError", "raise_nonfinite", "check_iteration"]


class TDDivergenceError(FloatingPointError):
    """The TD update of ``f_w`` produced NaN or inf."""


def raise_nonfinite(owner: str, td_loss, transitions: TensorDictBase | None) -> None:
    """Name why ``f_w`` is not finite: bad input (``ValueError`` naming the key) or divergence.

    Called only after a cheap check found a problem, so the exact input checks
    here (each a host synchronisation) cost nothing on the normal path.
    """
    if transitions is not None:
        for k in td_loss.grad_net.in_keys:
            for key in (k, next_key(k)):
                value = transitions.get(key, default=None)
                if value is not None:
                    require_finite(value, key, owner)
        weight_key = td_loss.tensor_keys.weight
        if weight_key is not None and transitions.get(weight_key, default=None) is not None:
            check_weights(owner, weight_key, transitions.get(weight_key))
        require_finite(td_loss.scores(transitions), td_loss.tensor_keys.score, owner)
    raise TDDivergenceError(f"{owner}: f_w became non-finite: the TD update diverged (lower the TD learning rate)")


def check_weights(owner: str, key, weights: torch.Tensor) -> None:
    """Importance weights must be finite and non-negative."""
    require_finite(weights, key, owner)
    if bool((weights < 0).any()):
        raise ValueError(f"{owner}: weight {key!r} holds negative values")


def check_iteration(owner: str, td_loss, errors: list[torch.Tensor], inputs: list[TensorDictBase]) -> float:
    """One host sync for an iteration of minibatch steps: the mean of ``errors``, or the error that names
    what went wrong (a non-finite input key, a negative weight, or divergence of ``f_w``)."""
    errs = torch.stack([e.reshape(()) for e in errors]) if errors[0].ndim == 0 else torch.cat(errors)
    weight_key = td_loss.tensor_keys.weight
    bad_weights = False
    if weight_key is not None:
        w = torch.cat([t.get(weight_key).reshape(-1) for t in inputs])
        bad_weights = bool(((w < 0) | ~torch.isfinite(w)).any())
    if bad_weights or not bool(torch.isfinite(errs).all()):
        for flat in inputs[:-1]:
            try:
                raise_nonfinite(owner, td_loss, flat)
            except TDDivergenceError:
                continue  # this part's inputs are fine
        raise_nonfinite(owner, td_loss, inputs[-1])
    return float(errs.mean())
