"""Replay of a collector's recent stream for off-policy SAIL with a neural ``f_w``: restart-linked segments."""
from __future__ import annotations

from collections import OrderedDict

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import LazyTensorStorage, RandomSampler, TensorDictReplayBuffer

from .._validation import next_key, require_key
from .episodes import link_inner_restarts

__all__ = ["SegmentReplayBuffer"]


class SegmentReplayBuffer:
    """The last ``capacity`` frames of a collector's stream, kept as its rows: one env's ``T`` consecutive frames.

    A collector in frames mode yields ``[N, T]`` batches whose row ``n`` continues row ``n`` of the
    previous batch (episodes run across batches, a finished env is reset in place). Each row is stored
    as one item of a TorchRL ``TensorDictReplayBuffer`` over a ``LazyTensorStorage`` of
    ``capacity // T`` rows (round-robin writes: the oldest row goes first), so a sampled row keeps its
    frames in time order, which the emphatic trace of :class:`~torchrl_sail.data.OffPolicyWeights` and
    SAIL's sequential TD minibatches need.

    Restart link: each terminated transition's ``("next", obs)`` becomes the reset state that follows it
    (:func:`~torchrl_sail.data.episodes.link_inner_restarts`). A terminated transition in a row's last
    column has its successor in the next batch: it is stored with ``valid`` False, and linked in place
    (``valid`` True) when the next batch arrives; :meth:`transitions` drops steps that are not valid.

    ``transform`` (e.g. :class:`~torchrl_sail.data.OffPolicyWeights`) runs on the sampled ``[B, T]``
    rows: its trace restarts at each row's first frame and after each episode end.

    Args:
        capacity (int): frames kept (rounded down to whole rows; at least two batches' rows).

    Keyword Args:
        keys: the root entries stored besides the observation keys (default: the action and the
            behaviour log-probability ``"action_log_prob"``); every ``("next", obs)`` and the
            ``done`` / ``terminated`` / ``truncated`` flags are stored too.
        observation_keys: the keys ``f_w`` reads (linked at restarts).
        transform: applied to sampled rows.
        seed (int, optional): seed of the row sampler.
        device: where the storage keeps the rows (default: where the first batch is).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.data import SegmentReplayBuffer
        >>> def batch(obs, term):
        ...     t = torch.tensor(term)[..., None]
        ...     return TensorDict({"observation": torch.tensor(obs, dtype=torch.float32), "action": torch.zeros(1, 3),
        ...                        "action_log_prob": torch.zeros(1, 3),
        ...                        "next": {"observation": torch.tensor(obs, dtype=torch.float32) + 1,
        ...                                 "terminated": t, "done": t}}, [1, 3])
        >>> rb = SegmentReplayBuffer(6)
        >>> rb.extend(batch([[0, 1, 2]], [[False, False, True]]))  # the last step's successor comes next
        >>> rb.transitions(rb.sample(1))["next", "observation"].tolist()
        [1.0, 2.0]
        >>> rb.extend(batch([[7, 8, 9]], [[False, False, False]]))  # ... and is linked to the reset state 7
        >>> rb.transitions(rb.storage_rows(torch.tensor([0])))["next", "observation"].tolist()
        [1.0, 2.0, 7.0]
    """

    FLAGS = ("done", "terminated", "truncated")

    def __init__(self, capacity: int, *, keys: tuple[NestedKey, ...] = ("action", "action_log_prob"),
                 observation_keys: tuple[NestedKey, ...] = ("observation",), transform=None,
                 seed: int | None = None, device=None) -> None:
        if int(capacity) < 1:
            raise ValueError(f"SegmentReplayBuffer: capacity must be >= 1 frame, got {capacity}")
        self.capacity = int(capacity)
        self.keys, self.observation_keys = tuple(keys), tuple(observation_keys)
        self.transform, self.device = transform, device
        self.rb: TensorDictReplayBuffer | None = None
        self.segment_len: int | None = None
        self._gen = torch.Generator().manual_seed(0 if seed is None else int(seed))
        self._pending_slots: torch.Tensor | None = None  # storage rows whose last step awaits its link
        self._pending_rows: torch.Tensor | None = None   # ... and which env row of the next batch links it

    def __len__(self) -> int:
        """Stored rows."""
        return 0 if self.rb is None else len(self.rb)

    @property
    def frames(self) -> int:
        """Stored frames (rows times the row length)."""
        return len(self) * (self.segment_len or 0)

    def _build(self, batch: TensorDictBase) -> None:
        N, T = batch.shape
        rows = self.capacity // T
        if rows < 2 * N:
            raise ValueError(f"SegmentReplayBuffer: capacity={self.capacity} frames holds {rows} rows of {T} frames; "
                             f"it must hold at least two batches ({2 * N} rows, {2 * N * T} frames)")
        device = self.device if self.device is not None else batch.device
        storage = LazyTensorStorage(rows) if device is None else LazyTensorStorage(rows, device=device)
        self.rb = TensorDictReplayBuffer(storage=storage, sampler=RandomSampler(), batch_size=1)
        self.segment_len = T

    def _stored_keys(self, batch: TensorDictBase) -> list:
        owner = type(self).__name__
        keys = [*self.observation_keys, *self.keys, *(next_key(k) for k in self.observation_keys)]
        for key in keys:
            require_key(batch, key, owner)
        keys += [next_key(k) for k in self.FLAGS if batch.get(next_key(k), default=None) is not None]
        if next_key("terminated") not in keys:
            raise KeyError(f"{owner}: the batch has no ('next', 'terminated'): the restart link needs it")
        return keys

    def extend(self, batch: TensorDictBase) -> None:
        """Store a collector batch ``[N, T]`` (``[W, N, T]`` is flattened), linking the previous batch's
        pending last steps to this batch's first states."""
        if batch.batch_dims > 2:
            batch = batch.reshape(-1, batch.shape[-1])
        if batch.batch_dims != 2:
            raise ValueError(f"SegmentReplayBuffer.extend takes collector batches [N, T], got shape {tuple(batch.shape)}")
        if self.rb is None:
            self._build(batch)
        elif batch.shape[1] != self.segment_len:
            raise ValueError(f"SegmentReplayBuffer: rows of {batch.shape[1]} frames after rows of {self.segment_len}")
        keys = self._stored_keys(batch)
        self._link_pending(batch)
        linked, pending = link_inner_restarts(batch.select(*keys), self.observation_keys)
        valid = torch.ones(batch.shape, dtype=torch.bool, device=pending.device)
        valid[:, -1] = ~pending
        linked.set("valid", valid)
        slots = self.rb.extend(linked)
        slots = torch.as_tensor(slots).reshape(-1)
        if pending.any():
            self._pending_slots, self._pending_rows = slots[pending.cpu()].clone(), pending.nonzero().squeeze(-1).cpu()
        else:
            self._pending_slots = self._pending_rows = None

    def _link_pending(self, batch: TensorDictBase) -> None:
        if self._pending_slots is None:
            return
        if self._pending_rows.max() >= batch.shape[0]:
            raise ValueError(f"SegmentReplayBuffer: a batch of {batch.shape[0]} rows after one with a pending row "
                             f"{int(self._pending_rows.max())}: the collector's env order changed")
        storage = self.rb.storage
        rows = storage.get(self._pending_slots)
        nxt = rows.get("next")
        for key in self.observation_keys:
            value = nxt.get(key).clone()
            value[:, -1] = batch.get(key)[self._pending_rows.to(batch.device), 0].to(value.device)
            nxt.set(key, value)
        restart, valid = nxt.get("restart").clone(), rows.get("valid").clone()
        restart[:, -1] = True
        valid[:, -1] = True
        nxt.set("restart", restart)
        rows.set("valid", valid)
        storage.set(self._pending_slots, rows, set_cursor=False)  # rewrites rows: the stored count stays
        self._pending_slots = self._pending_rows = None

    def storage_rows(self, slots: torch.Tensor) -> TensorDictBase:
        """Stored rows at ``slots`` ``[B]``, ``[B, T]``, through ``transform``."""
        batch = self.rb.storage.get(slots)
        return self.transform(batch) if self.transform is not None else batch

    def sample(self, n: int) -> TensorDictBase:
        """``n`` rows drawn uniformly with replacement, ``[n, T]``, through ``transform``."""
        if len(self) == 0:
            raise RuntimeError("SegmentReplayBuffer: sample() before any batch was stored")
        if n < 1:
            raise ValueError(f"SegmentReplayBuffer.sample: n must be >= 1, got {n}")
        return self.storage_rows(torch.randint(len(self), (int(n),), generator=self._gen))

    @staticmethod
    def transitions(batch: TensorDictBase) -> TensorDictBase:
        """The valid steps of sampled rows, flat, each row's in time order."""
        return batch[batch.get("valid")]

    def state_dict(self) -> dict:
        """The stored rows, the pending links and the sampler's generator.

        Each ``("next", obs)`` is kept only where it is not the row's next ``obs`` (bit for bit): the last
        column, truncated steps, and any step whose successor differs; within an episode, and after the
        restart link, it equals the next frame's observation. That takes a walker run's checkpoint from 25 to
        16 MB (its observations are most of it); :meth:`load_state_dict` rebuilds the stored rows bit for bit."""
        storage, successors = (None, {}) if self.rb is None else _without_successors(self.rb.state_dict(),
                                                                                    self.observation_keys)
        return {"storage": storage, "successors": successors, "segment_len": self.segment_len,
                "pending": (self._pending_slots, self._pending_rows), "generator": self._gen.get_state()}

    def load_state_dict(self, state: dict) -> None:
        self._gen.set_state(state["generator"])
        self._pending_slots, self._pending_rows = state["pending"]
        self.segment_len = state["segment_len"]
        if state["storage"] is None:
            self.rb = None
            return
        if self.rb is None:
            rows = self.capacity // self.segment_len
            storage = LazyTensorStorage(rows) if self.device is None else LazyTensorStorage(rows, device=self.device)
            self.rb = TensorDictReplayBuffer(storage=storage, sampler=RandomSampler(), batch_size=1)
        self.rb.load_state_dict(_with_successors(state["storage"], state["successors"]))


def _flat_rows(buffer_state: dict) -> dict | None:
    """The flat ``{"key" or "next.key": tensor}`` rows of a replay buffer's state over a ``LazyTensorStorage``, or
    None where the state is laid out otherwise (another TorchRL version): then nothing is left out."""
    storage = buffer_state.get("_storage")
    flat = storage.get("_storage") if isinstance(storage, dict) else None
    return flat if isinstance(flat, dict) else None


def _with_rows(buffer_state: dict, items) -> dict:
    """``buffer_state`` with ``items`` (``(name, tensor)`` pairs) as its rows; the dicts on the way are copied (the live
    storage is untouched), and the rows keep the ``_metadata`` (batch size, device) a TensorDict state carries."""
    old = _flat_rows(buffer_state)
    flat = OrderedDict(items)
    if hasattr(old, "_metadata"):
        flat._metadata = old._metadata
    return dict(buffer_state, _storage=dict(buffer_state["_storage"], _storage=flat))


def _same_bits(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``[R, T]``: where ``a`` and ``b`` (``[R, T, ...]``) hold the same bytes (-0.0 and 0.0 differ, a NaN equals itself)."""
    R, T = a.shape[:2]
    return (a.contiguous().view(torch.uint8).reshape(R, T, -1) == b.contiguous().view(torch.uint8).reshape(R, T, -1)).all(-1)


def _without_successors(state: dict, observation_keys) -> tuple[dict, dict]:
    """A replay buffer's ``state`` without each stored ``("next", obs)``, and what rebuilds it from ``obs``."""
    flat = _flat_rows(state)
    if flat is None:
        return state, {}
    order, flat, parts = list(flat), dict(flat), {}
    for key in observation_keys:
        name = ".".join(key) if isinstance(key, tuple) else key
        obs, nxt = flat.get(name), flat.get(f"next.{name}")
        if not (isinstance(obs, torch.Tensor) and isinstance(nxt, torch.Tensor)) or obs.shape != nxt.shape \
                or obs.dtype != nxt.dtype or obs.dim() < 2 or obs.shape[1] < 2:
            continue
        differs = ~_same_bits(nxt[:, :-1], obs[:, 1:])
        differs[int(state["_storage"].get("_len", len(obs))):] = False  # rows not written yet: never read
        parts[f"next.{name}"] = {"of": name, "last": nxt[:, -1].clone(), "differs": differs,
                                 "values": nxt[:, :-1][differs].clone()}
        del flat[f"next.{name}"]
    return (_with_rows(state, flat.items()), {"order": order, "parts": parts}) if parts else (state, {})


def _with_successors(state: dict, successors: dict) -> dict:
    """The inverse of :func:`_without_successors`: the rows in their stored order."""
    if not successors:
        return state
    flat = dict(_flat_rows(state))
    for name, part in successors["parts"].items():
        obs = flat[part["of"]]
        inner = obs[:, 1:].clone()
        inner[part["differs"]] = part["values"]
        flat[name] = torch.cat([inner, part["last"].unsqueeze(1)], dim=1)
    return _with_rows(state, ((k, flat[k]) for k in successors["order"]))
