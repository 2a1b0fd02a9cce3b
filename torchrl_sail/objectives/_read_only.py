"""What both losses do with the networks they read but never train (f_w in the SAIL loss, the
policy in the TD loss): those parameters stay registered (``.to()``, ``state_dict()``, ``deepcopy``
see them) but are left out of ``parameters()``, so an optimiser built on the loss trains only its
own network."""
from __future__ import annotations

import copy

from torch import nn
from torchrl.objectives.common import LossModule


def trainable_named_parameters(loss: LossModule, read_only: tuple[str, ...], prefix: str = "",
                               recurse: bool = True):
    """``loss``'s named parameters (``LossModule``'s: without target copies) without those under the
    ``read_only`` submodule names."""
    skip = tuple(f"{prefix}.{n}" if prefix else n for n in read_only)
    for name, p in LossModule.named_parameters(loss, prefix=prefix, recurse=recurse):
        if not name.startswith(skip):
            yield name, p


def deepcopy_relinked(loss: nn.Module, memo: dict, networks: tuple[str, ...]):
    """A deep copy of ``loss`` whose functional networks (``<name>`` with ``<name>_params``) hold
    the copy's parameters, so that what the copy's score function and ``mu`` read is its own."""
    copied = copy._reconstruct(loss, memo, *loss.__reduce_ex__(4))
    for name in networks:
        params = copied._modules.get(f"{name}_params")
        if params is not None:
            params.to_module(copied.__dict__[name], preserve_module_state=False)
    return copied
