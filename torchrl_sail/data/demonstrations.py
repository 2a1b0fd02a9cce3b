"""Demonstrations: one validating loader for every domain, and a saver.

A demonstration dataset is a flat TensorDict ``[N]`` of transitions with at
least the observation key(s) and the action; ``("next", ...)`` entries,
``("next", "done")`` and ``"episode"`` (episode index) are kept when present.
It is stored as a TensorDict memory-mapped directory (``TensorDict.memmap``),
a TensorDict or dict of tensors saved with ``torch.save`` (``.pt``, read with
``torch.load(weights_only=True)``: a file that holds anything else, e.g. a pickled
callable, is refused and nothing in it runs), a TorchRL replay
buffer dumped with ``rb.dumps(path)`` (its filled part is read), or a local
Minari dataset named ``"minari:DATASET_ID"`` (``MINARI_DATASETS_PATH`` says
where Minari looks).
"""
from __future__ import annotations

import os
import pickle
import re
import shutil
import tempfile

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Categorical, TensorSpec

__all__ = [
    "DemonstrationError",
    "UnsafeFileError",
    "load_demonstrations",
    "safe_torch_load",
    "validate_demonstrations",
    "save_demonstrations",
]


class DemonstrationError(ValueError):
    """Demonstrations are unusable; the message names the key and the problem."""


class UnsafeFileError(pickle.UnpicklingError):
    """A ``torch.save`` file holds objects other than tensors and plain containers.

    ``names`` lists the pickled globals (``module.name``) that were refused.
    """

    def __init__(self, message: str, names=()):
        super().__init__(message)
        self.names = list(names)


def _tensordict_safe_globals() -> list:
    """The tensordict objects that a TensorDict saved with ``torch.save`` pickles, and nothing else.

    ``torch.save(td)`` pickles ``_make_td(TensorDict, state)`` (a lazy stack: the same with
    ``LazyStackedTensorDict``; a locked TensorDict adds ``_LockedSchema``, a named tuple of its
    keys). ``_make_td`` only builds ``cls.__new__(cls)`` and calls ``__setstate__`` on it: with
    ``cls`` itself restricted to allowed globals that is what the weights-only unpickler's own
    BUILD does, so no other code can run. Memory-mapped tensors (they pickle ``getattr``) and
    non-tensor leaves are not allowed.
    """
    import tensordict

    found = []
    for module, name in (("tensordict._reductions", "_make_td"), ("tensordict.utils", "_LockedSchema")):
        try:
            found.append(getattr(__import__(module, fromlist=[name]), name))
        except (ImportError, AttributeError):  # another tensordict version: such files are refused
            pass
    return [*found, tensordict.TensorDict, tensordict.LazyStackedTensorDict]


def _one_line(err: BaseException) -> str:
    """The informative line of an error (torch's weights-only errors span many lines)."""
    boilerplate = ("Weights only load failed", "Please file an issue", "Check the documentation", "WeightsUnpickler error")
    lines = [line.strip() for line in str(err).splitlines() if line.strip()]
    useful = [line for line in lines if not line.startswith(boilerplate)]
    line = (useful or lines or [type(err).__name__])[0]
    if line.startswith("Unsupported operand"):
        line += " (not a torch.save file with its default pickle protocol, the only one torch.load(weights_only=True) reads)"
    return line


def safe_torch_load(path, map_location="cpu"):
    """``torch.load(path, weights_only=True)`` that also accepts a TensorDict saved with ``torch.save``.

    Tensors, plain containers (dict, list, tuple, numbers, strings) and TensorDicts load; a
    file that holds anything else (a pickled function or class, e.g. ``os.system`` or an object
    with ``__reduce__``) raises :class:`UnsafeFileError` before any of it runs. Other unreadable
    files raise what ``torch.load`` raises. The allowed tensordict globals are granted only
    inside this call (``torch.serialization.safe_globals``).

    Examples:
        >>> import os, tempfile, torch
        >>> from tensordict import TensorDict
        >>> path = os.path.join(tempfile.mkdtemp(), "td.pt")
        >>> torch.save(TensorDict({"a": torch.arange(3)}, [3]), path)
        >>> safe_torch_load(path)["a"]
        tensor([0, 1, 2])
        >>> torch.save({"f": os.system}, path)
        >>> try:
        ...     safe_torch_load(path)
        ... except UnsafeFileError as err:
        ...     print(err.names)
        ['posix.system']
    """
    path = os.fspath(path) if not hasattr(path, "read") else path
    # grant only what is not granted already: leaving the context removes what it added
    granted = torch.serialization.get_safe_globals()
    with torch.serialization.safe_globals([g for g in _tensordict_safe_globals() if g not in granted]):
        try:
            return torch.load(path, map_location=map_location, weights_only=True)
        except pickle.UnpicklingError as err:
            if "GLOBAL" not in str(err):
                raise
            try:  # a static scan of the pickle (nothing runs): every refused global, not just the first
                names = sorted(torch.serialization.get_unsafe_globals_in_checkpoint(path))
            except Exception:  # noqa: BLE001 - legacy (non-zip) format or a file object
                names = []
            names = names or sorted(set(re.findall(r"GLOBAL ([\w.]+)", str(err))))
            raise UnsafeFileError(
                f"{path!r} holds objects other than tensors ({', '.join(names) or 'unknown globals'}); "
                "it is not loaded for safety: torch.load(weights_only=True) refuses pickled code",
                names,
            ) from None


def _name(key: NestedKey) -> str:
    return repr(key) if isinstance(key, str) else repr(tuple(key))


def _read_replay_buffer_dump(path: str, storage: str) -> TensorDictBase:
    """The filled part of a TorchRL replay buffer written by ``rb.dumps(path)``."""
    import json

    try:
        with open(os.path.join(storage, "storage_metadata.json")) as fh:
            length = int(json.load(fh)["len"])
        data = TensorDict.load_memmap(storage)
    except Exception as err:  # noqa: BLE001
        raise DemonstrationError(f"{path!r} looks like a replay buffer dump but cannot be read: {err}") from None
    data = data[:length]
    if "index" in data.keys():
        data = data.exclude("index")
    return data


def _read_minari(dataset_id: str) -> TensorDictBase:
    """A local Minari dataset as flat transitions (observation, action, next: observation, reward, done...)."""
    try:
        import minari
    except ImportError:
        raise DemonstrationError("minari demonstrations need: pip install 'torchrl-sail[minari]'") from None
    try:
        dataset = minari.load_dataset(dataset_id)
    except Exception as err:  # noqa: BLE001 - unknown id, missing files, bad format
        raise DemonstrationError(f"cannot load the Minari dataset {dataset_id!r}: {str(err).splitlines()[0]}") from None
    parts = []
    for k, ep in enumerate(dataset.iterate_episodes()):
        obs = torch.as_tensor(ep.observations)
        if not isinstance(ep.observations, (list, tuple, dict)) and obs.shape[0] == len(ep.actions) + 1:
            T = len(ep.actions)
            term = torch.as_tensor(ep.terminations).bool().reshape(T, 1)
            trunc = torch.as_tensor(ep.truncations).bool().reshape(T, 1)
            parts.append(TensorDict({
                "observation": obs[:-1], "action": torch.as_tensor(ep.actions),
                "episode": torch.full((T,), k),
                "next": {"observation": obs[1:], "reward": torch.as_tensor(ep.rewards).reshape(T, 1).float(),
                         "terminated": term, "truncated": trunc, "done": term | trunc},
            }, [T]))
        else:
            raise DemonstrationError(f"Minari dataset {dataset_id!r}: only flat (Box/Discrete) observations are supported")
    if not parts:
        raise DemonstrationError(f"Minari dataset {dataset_id!r} has no episodes")
    return torch.cat(parts)


def _read(source) -> TensorDictBase:
    if isinstance(source, TensorDictBase):
        return source
    if isinstance(source, str) and source.startswith("minari:"):
        return _read_minari(source[len("minari:"):])
    path = os.fspath(source)
    if not os.path.exists(path):
        raise DemonstrationError(f"no demonstrations at {path!r}")
    if os.path.isdir(path):
        storage = os.path.join(path, "storage")
        if os.path.exists(os.path.join(path, "buffer_metadata.json")) and os.path.isdir(storage):
            return _read_replay_buffer_dump(path, storage)
        try:
            return TensorDict.load_memmap(path)
        except Exception as err:  # noqa: BLE001
            raise DemonstrationError(f"{path!r} is not a TensorDict memmap directory: {err}") from None
    try:
        obj = safe_torch_load(path)
    except UnsafeFileError as err:
        raise DemonstrationError(
            f"{path!r} holds objects other than tensors ({', '.join(err.names) or 'unknown globals'}); "
            "it is not loaded for safety (torch.load with weights_only=True refuses pickled code): "
            "save the demonstrations as a TensorDict or a dict of tensors"
        ) from None
    except Exception as err:  # noqa: BLE001
        raise DemonstrationError(f"cannot read demonstrations from {path!r}: {_one_line(err)}") from None
    if isinstance(obj, TensorDictBase):
        return obj
    if isinstance(obj, dict):
        try:
            return TensorDict(obj, batch_size=[]).auto_batch_size_(batch_dims=1)
        except Exception as err:  # noqa: BLE001
            raise DemonstrationError(f"{path!r}: the dict's tensors do not share a leading dimension: {err}") from None
    raise DemonstrationError(f"{path!r} holds a {type(obj).__name__}, expected a TensorDict or a dict of tensors")


def validate_demonstrations(
    demos: TensorDictBase,
    *,
    observation_keys: tuple[NestedKey, ...] | list[NestedKey] = ("observation",),
    action_key: NestedKey = "action",
    action_spec: TensorSpec | None = None,
    observation_shapes: dict | None = None,
) -> TensorDictBase:
    """Check keys, shapes, dtypes, finiteness, non-emptiness and the action range.

    Returns the demonstrations flattened to ``[N]``; raises
    :class:`DemonstrationError` naming the first problem.
    """
    if demos.batch_dims == 0:
        raise DemonstrationError("demonstrations have no batch dimension: expected a TensorDict [N] of steps")
    if demos.batch_dims > 1:
        demos = demos.reshape(-1)
    if demos.batch_size.numel() == 0:
        raise DemonstrationError("demonstrations are empty: no steps")
    present = sorted(str(k) for k in demos.keys(True, True))
    for key in (*observation_keys, action_key):
        if key not in demos.keys(True):
            raise DemonstrationError(f"demonstrations are missing key {_name(key)} (present: {present})")
    for key in (*observation_keys, action_key):
        value = demos.get(key)
        if value.is_floating_point() and not torch.isfinite(value).all():
            n = int((~torch.isfinite(value)).sum())
            raise DemonstrationError(f"demonstrations key {_name(key)} holds {n} NaN/inf value(s)")
    for key, shape in (observation_shapes or {}).items():
        got = tuple(demos.get(key).shape[1:])
        if got != tuple(shape):
            raise DemonstrationError(f"demonstrations key {_name(key)} has per-step shape {list(got)}, expected {list(shape)}")
    action = demos.get(action_key)
    if action_spec is not None:
        if isinstance(action_spec, Categorical):
            if action.is_floating_point():
                raise DemonstrationError(f"demonstrations key {_name(action_key)} must hold integer actions, got {action.dtype}")
            if action.ndim > 1 and action.shape[1:] != (1,):
                raise DemonstrationError(f"demonstrations key {_name(action_key)} has per-step shape {list(action.shape[1:])}, expected []")
            n = action_spec.space.n
            if action.numel() and (action.min() < 0 or action.max() >= n):
                raise DemonstrationError(
                    f"demonstrations key {_name(action_key)} has actions in [{int(action.min())}, {int(action.max())}], outside the action spec [0, {n})"
                )
        else:
            want = tuple(action_spec.shape[-1:]) if action_spec.shape else ()
            if tuple(action.shape[1:]) != want:
                raise DemonstrationError(
                    f"demonstrations key {_name(action_key)} has per-step shape {list(action.shape[1:])}, the action spec wants {list(want)}"
                )
            if not action.is_floating_point():
                raise DemonstrationError(f"demonstrations key {_name(action_key)} must hold float actions, got {action.dtype}")
            low = getattr(action_spec.space, "low", None)
            high = getattr(action_spec.space, "high", None)
            if low is not None and want:  # a batched env's spec: bounds of one step
                low, high = low.reshape(-1, *want)[0], high.reshape(-1, *want)[0]
            if low is not None and ((action < low - 1e-6) | (action > high + 1e-6)).any():
                raise DemonstrationError(
                    f"demonstrations key {_name(action_key)} has actions outside the action spec bounds [{low.min().item()}, {high.max().item()}]"
                )
    return demos


def load_demonstrations(source, **checks) -> TensorDictBase:
    """Load demonstrations from a path or TensorDict and validate them.

    Keyword arguments are those of :func:`validate_demonstrations`.

    Examples:
        >>> import torch, tempfile, os
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.data import load_demonstrations, save_demonstrations
        >>> td = TensorDict({"observation": torch.tensor([0, 1]), "action": torch.tensor([1, 0])}, [2])
        >>> path = os.path.join(tempfile.mkdtemp(), "demos")
        >>> save_demonstrations(td, path)
        >>> load_demonstrations(path)["action"]
        tensor([1, 0])
    """
    return validate_demonstrations(_read(source), **checks).clone()


def save_demonstrations(demos: TensorDictBase, path: str) -> None:
    """Write ``demos`` as a TensorDict memmap directory, atomically (rename)."""
    path = os.fspath(path)
    parent = os.path.dirname(os.path.abspath(path))
    os.makedirs(parent, exist_ok=True)
    tmp = tempfile.mkdtemp(dir=parent, prefix=".tmp-demos-")
    try:
        demos.memmap(tmp)
        if os.path.isdir(path):
            old = tempfile.mkdtemp(dir=parent, prefix=".old-demos-")
            os.rename(path, os.path.join(old, "d"))
            os.rename(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.rename(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
