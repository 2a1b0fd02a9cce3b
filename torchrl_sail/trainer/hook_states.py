"""The hooks' part of a trainer checkpoint: each stateful hook's state under its name.

A hook with a ``state_dict`` is saved under its class name (``"EvaluationHook"``; a second hook of the
same class under ``"EvaluationHook#2"``, and so on in list order), so a resume finds each state by what
it belongs to, not by where the hook sits in the list. A run resumed with other stateful hooks than the
ones that wrote the checkpoint (a policy selection added or dropped) is refused with both lists named,
instead of starting that hook over unnoticed.
"""
from __future__ import annotations

__all__ = ["CheckpointError", "hook_states", "load_hook_states"]


class CheckpointError(RuntimeError):
    """A checkpoint cannot be read or does not match the run resuming from it."""


def _named(hooks) -> dict:
    named, counts = {}, {}
    for hook in hooks:
        if not hasattr(hook, "state_dict"):
            continue
        cls = type(hook).__name__
        counts[cls] = counts.get(cls, 0) + 1
        named[cls if counts[cls] == 1 else f"{cls}#{counts[cls]}"] = hook
    return named


def hook_states(hooks) -> dict:
    """``{name: hook.state_dict()}`` for every hook that has a ``state_dict``."""
    return {name: hook.state_dict() for name, hook in _named(hooks).items()}


def load_hook_states(hooks, saved) -> None:
    """Load :func:`hook_states`' entries into ``hooks``; the names must be the same on both sides.

    ``saved`` may also be a list (the layout of earlier checkpoints: one entry per hook, ``None`` for a
    hook without state), which is loaded by position as it was written.
    """
    if isinstance(saved, (list, tuple)):
        for hook, state in zip(hooks, saved):
            if state is not None and hasattr(hook, "load_state_dict"):
                hook.load_state_dict(state)
        return
    named = _named(hooks)
    if set(named) != set(saved):
        raise CheckpointError(
            f"the checkpoint holds the states of the hooks [{', '.join(saved) or 'none'}] and this run has "
            f"[{', '.join(named) or 'none'}]: resume with the hooks the run was started with (from the "
            "command line: the same trainer.select_by and trainer.eval_interval)")
    for name, hook in named.items():
        if not hasattr(hook, "load_state_dict"):
            raise CheckpointError(f"hook {name} saves a state but cannot load one (no load_state_dict)")
        hook.load_state_dict(saved[name])
