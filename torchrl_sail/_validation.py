"""Input checks shared by the losses, the loaders and the commands.

Every check raises an error whose message names the offending key and problem,
so a user feeding wrong data learns what is wrong, not where numpy fell over.
"""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

__all__ = ["require_key", "require_finite", "key_name", "next_key"]


def next_key(key: NestedKey) -> tuple:
    """``("next", *key)``: where a transition keeps its successor's entry."""
    return ("next", key) if isinstance(key, str) else ("next", *key)


def key_name(key: NestedKey) -> str:
    return repr(key) if isinstance(key, str) else repr(tuple(key))


def require_key(td: TensorDictBase, key: NestedKey, owner: str, hint: str = "") -> torch.Tensor:
    """``td[key]``, or a ``KeyError`` naming ``key`` and the keys that are there."""
    value = td.get(key, default=None)
    if value is None:
        have = sorted(str(k) for k in td.keys(include_nested=True, leaves_only=True))
        msg = f"{owner}: input is missing key {key_name(key)} (present: {have})"
        raise KeyError(msg + (f"; {hint}" if hint else ""))
    return value


def require_finite(value: torch.Tensor, key: NestedKey | str, owner: str) -> torch.Tensor:
    """``value`` unchanged, or a ``ValueError`` when it holds NaN or inf."""
    if value.is_floating_point() and not torch.isfinite(value).all():
        n_nan = int(torch.isnan(value).sum())
        n_inf = int(torch.isinf(value).sum())
        raise ValueError(f"{owner}: {key_name(key) if not isinstance(key, str) else repr(key)} holds {n_nan} NaN and {n_inf} inf value(s)")
    return value
