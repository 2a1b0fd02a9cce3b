"""TensorDicts as plain state: nested dicts of tensors that ``torch.load(weights_only=True)`` reads."""
from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase

__all__ = ["tensordict_state", "tensordict_from_state"]


def tensordict_state(td: TensorDictBase | None) -> dict | None:
    """``{"batch_size": [...], "data": {nested dict of tensors}}`` (or None)."""
    if td is None:
        return None
    return {"batch_size": list(td.batch_size), "data": td.to_dict()}


def tensordict_from_state(state: dict | None) -> TensorDictBase | None:
    """The TensorDict :func:`tensordict_state` described."""
    if state is None:
        return None
    return TensorDict(state["data"], batch_size=torch.Size(state["batch_size"]))
