"""Whole-episode replay for off-policy SAIL: an assembler and a padded episode buffer."""
from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import LazyTensorStorage, RandomSampler, TensorDictReplayBuffer

from ..utils.state import tensordict_from_state, tensordict_state
from .episodes import link_episode_restarts

__all__ = ["EpisodeAssembler", "EpisodeReplayBuffer"]


class EpisodeAssembler:
    """Cut a collector's ``[N, T]`` stream into finished episodes.

    Steps of unfinished episodes are kept per env until their episode ends;
    :meth:`__call__` returns the episodes that finished in this batch, each a
    flat time-ordered TensorDict.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.data import EpisodeAssembler
        >>> asm = EpisodeAssembler()
        >>> b = TensorDict({"observation": torch.tensor([[0, 1, 2]]),
        ...                 "next": {"done": torch.tensor([[[False], [True], [False]]])}}, [1, 3])
        >>> [e["observation"].tolist() for e in asm(b)]
        [[0, 1]]
        >>> b2 = TensorDict({"observation": torch.tensor([[3]]), "next": {"done": torch.tensor([[[True]]])}}, [1, 1])
        >>> [e["observation"].tolist() for e in asm(b2)]
        [[2, 3]]
    """

    def __init__(self):
        self._pending: dict[int, list[TensorDictBase]] = {}

    def state_dict(self) -> dict:
        """The unfinished episodes' steps, per env (plain tensors)."""
        return {"pending": {int(n): [tensordict_state(p) for p in parts] for n, parts in self._pending.items()}}

    def load_state_dict(self, state: dict) -> None:
        self._pending = {int(n): [tensordict_from_state(p) for p in parts] for n, parts in state["pending"].items()}

    def __call__(self, batch: TensorDictBase) -> list[TensorDictBase]:
        if batch.batch_dims == 1:
            batch = batch.unsqueeze(0)
        done = batch.get(("next", "done")).reshape(batch.shape)
        out = []
        for n in range(batch.shape[0]):
            ends = done[n].nonzero().squeeze(-1).tolist()
            start = 0
            for e in ends:
                parts = self._pending.pop(n, []) + [batch[n, start : e + 1]]
                out.append(torch.cat(parts) if len(parts) > 1 else parts[0].clone())
                start = e + 1
            if start < batch.shape[1]:
                self._pending.setdefault(n, []).append(batch[n, start:].clone())
        return out


class EpisodeReplayBuffer:
    """The last ``capacity`` whole episodes, each padded to ``max_steps``.

    Built on TorchRL: a ``TensorDictReplayBuffer`` over a ``LazyTensorStorage``
    of ``[capacity, max_steps]`` items (round-robin writes, so the oldest episode
    goes first) with a ``RandomSampler``. Each stored episode has its
    terminating transition linked to its own first state
    (:func:`~torchrl_sail.data.link_episode_restarts`) and a ``"valid"`` mask
    marking real steps. ``transform`` (e.g. :class:`OffPolicyWeights`) is
    applied to sampled ``[B, max_steps]`` episodes. ``device`` (default: where
    the first episode is) is where the storage keeps them.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.data import EpisodeReplayBuffer
        >>> rb = EpisodeReplayBuffer(capacity=2, max_steps=4)
        >>> ep = TensorDict({"observation": torch.tensor([0, 1]), "action": torch.tensor([1, 1]),
        ...                  "next": {"observation": torch.tensor([1, 5]), "done": torch.tensor([[False], [True]]),
        ...                           "terminated": torch.tensor([[False], [True]])}}, [2])
        >>> rb.extend([ep, ep, ep])
        >>> len(rb), rb.transitions(rb.sample(1))["next", "observation"].tolist()
        (2, [1, 0])
    """

    def __init__(self, capacity: int, max_steps: int, *, transform=None, seed: int | None = None,
                 observation_keys=("observation",), device=None):
        self.capacity, self.max_steps = int(capacity), int(max_steps)
        self.observation_keys = list(observation_keys)
        storage = LazyTensorStorage(self.capacity) if device is None else LazyTensorStorage(self.capacity, device=device)
        self.rb = TensorDictReplayBuffer(storage=storage, sampler=RandomSampler(), batch_size=1)
        self.transform = transform
        self._gen = torch.Generator().manual_seed(0 if seed is None else seed)

    def __len__(self) -> int:
        return len(self.rb)

    def state_dict(self) -> dict:
        """The stored episodes and the sampling generator."""
        return {"storage": self.rb.state_dict(), "generator": self._gen.get_state()}

    def load_state_dict(self, state: dict) -> None:
        self.rb.load_state_dict(state["storage"])
        self._gen.set_state(state["generator"])

    def _pad(self, episode: TensorDictBase) -> TensorDictBase:
        L = episode.shape[0]
        if L > self.max_steps:
            raise ValueError(f"EpisodeReplayBuffer: an episode has {L} steps, more than max_steps={self.max_steps}")
        episode = link_episode_restarts(episode.unsqueeze(0), self.observation_keys)[0]
        if episode.get(("next", "restart"), default=None) is not None:
            episode.get("next").del_("restart")
        padded = episode[:1].expand(self.max_steps).clone()
        padded[:L] = episode
        padded.set("valid", torch.arange(self.max_steps, device=padded.device) < L)
        return padded

    def extend(self, episodes: list[TensorDictBase]) -> None:
        if not episodes:
            return
        keys = None
        items = []
        for ep in episodes:
            p = self._pad(ep)
            keys = keys or p.keys(True, True)
            items.append(p.select(*keys))
        self.rb.extend(torch.stack(items))

    def sample(self, n: int) -> TensorDictBase:
        """``n`` distinct episodes (all of them if fewer are stored), ``[n, L]``: padded to the longest
        of them, ``L <= max_steps`` (the transform's per-step trace then runs over ``L`` steps, not
        ``max_steps``: 500 on the racetrack, whose sampled episodes are mostly under 200)."""
        size = len(self.rb)
        if size == 0:
            raise RuntimeError("EpisodeReplayBuffer: sample() before any episode was stored")
        idx = torch.randperm(size, generator=self._gen)[: min(n, size)]
        batch = self.rb.storage[idx]
        longest = int(batch.get("valid").sum(-1).max())
        batch = batch[:, :longest]
        if self.transform is not None:
            batch = self.transform(batch)
        return batch

    @staticmethod
    def transitions(batch: TensorDictBase) -> TensorDictBase:
        """The real steps of sampled episodes, flat and time-ordered per episode."""
        return batch[batch.get("valid")]
