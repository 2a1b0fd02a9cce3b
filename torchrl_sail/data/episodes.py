"""Episode bookkeeping on trajectory-shaped TensorDicts (``[*B, T]``)."""
from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey, unravel_key

from .._validation import next_key as _next
from ..utils.state import tensordict_from_state, tensordict_state

__all__ = ["link_episode_restarts", "link_inner_restarts", "episode_starts", "RestartLinker", "flat_episode_steps"]


def episode_starts(trajectories: TensorDictBase, done_key: NestedKey = "done") -> torch.Tensor:
    """``[*B, T]`` bool: True at the first step of each episode.

    The first step of every row counts as a start, so rows must begin at an
    episode start (as ``env.rollout`` and a collector with ``trajs_per_batch``
    produce them).
    """
    done = trajectories.get(_next(done_key))
    done = done.reshape(trajectories.batch_size)
    start = torch.zeros_like(done)
    start[..., 0] = True
    start[..., 1:] = done[..., :-1]
    return start


def link_episode_restarts(
    trajectories: TensorDictBase,
    observation_keys: list[NestedKey] | tuple[NestedKey, ...] = ("observation",),
    *,
    terminated_key: NestedKey = "terminated",
    done_key: NestedKey = "done",
) -> TensorDictBase:
    """Redirect each terminating transition to its episode's first state.

    The stationary distribution of an episodic task is that of the chain in
    which a finished episode restarts from the initial distribution. Its
    restart transitions are ``(s_last, a_last) -> s_0``, where ``s_0`` is an
    independent draw from the initial distribution: the episode's own first
    state is such a draw. This returns a shallow copy of ``trajectories``
    (``[*B, T]``, time last) in which ``("next", obs)`` of every transition with
    ``("next", terminated_key)`` set is replaced by the first observation of the
    same episode, and ``("next", "restart")`` marks those transitions.
    Truncated episodes (``done`` without ``terminated``) are left as they are:
    their last transition is a real one.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.data import link_episode_restarts
        >>> td = TensorDict({
        ...     "observation": torch.tensor([[0, 1, 2, 0, 3]]),
        ...     "next": {
        ...         "observation": torch.tensor([[1, 2, 9, 3, 4]]),
        ...         "terminated": torch.tensor([[False, False, True, False, False]]).unsqueeze(-1),
        ...         "done": torch.tensor([[False, False, True, False, False]]).unsqueeze(-1),
        ...     },
        ... }, [1, 5])
        >>> link_episode_restarts(td)["next", "observation"]
        tensor([[1, 2, 0, 3, 4]])
    """
    if trajectories.ndim < 1:
        raise ValueError("link_episode_restarts needs a trajectory-shaped tensordict [*B, T]")
    out = trajectories.copy()
    nxt = out.get("next").copy()
    out.set("next", nxt)
    shape = trajectories.batch_size
    T = shape[-1]
    term = trajectories.get(_next(terminated_key)).reshape(shape)
    start = episode_starts(trajectories, done_key)
    pos = torch.arange(T, device=trajectories.device).expand(shape)
    first_t = torch.where(start, pos, torch.zeros_like(pos)).cummax(-1).values
    for key in observation_keys:
        obs = trajectories.get(key)
        extra = obs.shape[len(shape):]
        idx = first_t.reshape(*shape, *([1] * len(extra))).expand_as(obs)
        first_obs = obs.gather(len(shape) - 1, idx)
        mask = term.reshape(*shape, *([1] * len(extra)))
        nxt.set(key, torch.where(mask, first_obs, nxt.get(key)))
    nxt.set("restart", term.unsqueeze(-1))
    return out


def link_inner_restarts(batch: TensorDictBase, observation_keys=("observation",), *,
                        terminated_key: NestedKey = "terminated") -> tuple[TensorDictBase, torch.Tensor]:
    """Link the terminated transitions of a collector batch ``[N, T]`` to the reset state that follows them
    in the same row (the root observation one step later), and mark them ``("next", "restart")``.

    A terminated transition in the last column has its successor in the NEXT batch: it is left as it is
    (``restart`` False) and reported in the second output, ``[N]`` bool, for the caller to link once that
    batch arrives (:class:`RestartLinker` holds it back; :class:`~torchrl_sail.data.SegmentReplayBuffer`
    stores it masked and links it in place). Returns a shallow copy.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.data.episodes import link_inner_restarts
        >>> t = torch.tensor([[False, True, False, True]])[..., None]
        >>> b = TensorDict({"observation": torch.tensor([[0, 1, 0, 1]]),
        ...                 "next": {"observation": torch.tensor([[1, 9, 1, 9]]), "terminated": t}}, [1, 4])
        >>> out, pending = link_inner_restarts(b)
        >>> out["next", "observation"].tolist(), pending.tolist()
        ([[1, 0, 1, 9]], [True])
    """
    N, T = batch.shape
    term = batch.get(_next(terminated_key)).reshape(N, T)
    out = batch.copy()
    nxt = out.get("next").copy()
    out.set("next", nxt)
    inner = _inner_terminations(term)
    for key in observation_keys:
        nxt.set(key, _linked_next(batch.get(key), nxt.get(key), inner))
    nxt.set("restart", inner.unsqueeze(-1))
    return out, term[:, -1].clone()


def _inner_terminations(term: torch.Tensor) -> torch.Tensor:
    """``[N, T]`` terminations whose reset state is in the same batch (all but the last column)."""
    inner = term.clone()
    inner[:, -1] = False
    return inner


def _linked_next(obs: torch.Tensor, next_obs: torch.Tensor, inner: torch.Tensor) -> torch.Tensor:
    """``next_obs`` with each inner termination's entry replaced by the root observation one step later."""
    shifted = torch.cat([obs[:, 1:], obs[:, -1:]], 1)
    return torch.where(inner.reshape(*inner.shape, *([1] * (obs.ndim - 2))), shifted, next_obs)


class RestartLinker:
    """Streaming version of :func:`link_episode_restarts` for collector batches.

    A TorchRL collector in its ordinary (frames) mode yields ``[N, T]`` batches
    in which episodes run across batch boundaries and a finished env is reset
    in place, so the root observation after a terminating step is the reset
    state: a fresh draw from the initial distribution. The restart chain pairs
    the terminating ``(s_last, a_last)`` with exactly that state. This linker
    rewrites ``("next", obs)`` of each terminated transition to the following
    root observation of the same env; a terminated transition in a batch's
    last column is held back and emitted, linked, at the start of the next
    call. ``("next", "restart")`` marks linked transitions.

    Returns flat ``[M]`` transitions in env-major, time-ordered order.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.data import RestartLinker
        >>> def batch(obs, nxt, term):
        ...     t = torch.tensor(term)[..., None]
        ...     return TensorDict({"observation": torch.tensor(obs),
        ...                        "next": {"observation": torch.tensor(nxt), "terminated": t, "done": t}}, [1, 3])
        >>> linker = RestartLinker()
        >>> linker(batch([[0, 1, 0]], [[1, 9, 2]], [[False, True, False]]))["next", "observation"]
        tensor([1, 0, 2])
        >>> out = linker(batch([[2, 3, 9]], [[3, 9, 9]], [[False, True, True]]))
        >>> out["next", "observation"]  # the held [0,-1] transition is not terminated here
        tensor([3, 9])
    """

    def __init__(self, observation_keys=("observation",), *, terminated_key="terminated"):
        self.observation_keys = list(observation_keys)
        self.terminated_key = terminated_key
        self._held: TensorDictBase | None = None
        self._held_rows: torch.Tensor | None = None

    def reset(self) -> None:
        """Forget transitions held back from the last batch."""
        self._held, self._held_rows = None, None

    def state_dict(self) -> dict:
        """The transitions held back from the last batch (plain tensors)."""
        return {"held": tensordict_state(self._held), "held_rows": self._held_rows}

    def load_state_dict(self, state: dict) -> None:
        self._held, self._held_rows = tensordict_from_state(state["held"]), state["held_rows"]

    def __call__(self, batch: TensorDictBase) -> TensorDictBase:
        if batch.batch_dims != 2:
            batch = batch.reshape(-1, batch.shape[-1]) if batch.batch_dims > 2 else batch.unsqueeze(0)
        N, T = batch.shape
        # on the leaves as plain tensors, one TensorDict built at the end: per-op TensorDict
        # overhead was most of this call's cost (bench_trainer_racetrack.py)
        leaves = dict(batch.items(True, True))
        term = leaves[unravel_key(_next(self.terminated_key))].reshape(N, T)
        inner = _inner_terminations(term)
        for key in self.observation_keys:
            nk = unravel_key(_next(key))
            leaves[nk] = _linked_next(leaves[unravel_key(key)], leaves[nk], inner)
        leaves[("next", "restart")] = inner.unsqueeze(-1)
        flat = {k: v.reshape(N * T, *v.shape[2:]) for k, v in leaves.items()}
        held, held_rows = self._held, self._held_rows
        rows = term[:, -1].nonzero().squeeze(-1)
        if rows.numel():  # terminated in the last column: linked by the next batch's first states
            at = rows * T + (T - 1)
            keep = torch.ones(N * T, dtype=torch.bool, device=term.device)
            keep[at] = False
            self._held = TensorDict({k: v[at] for k, v in flat.items()}, batch_size=[rows.numel()], device=batch.device)
            self._held_rows = rows
            flat = {k: v[keep] for k, v in flat.items()}
        else:
            self._held, self._held_rows = None, None
        if held is not None:
            old = dict(held.items(True, True))
            for key in self.observation_keys:
                old[unravel_key(_next(key))] = leaves[unravel_key(key)][held_rows, 0]
            old[("next", "restart")] = torch.ones(held_rows.numel(), 1, dtype=torch.bool, device=term.device)
            missing = [k for k in flat if k not in old]
            if missing:
                raise KeyError(f"RestartLinker: this batch has keys {missing} that the previous batch's held "
                               "transitions lack; every batch must carry the same keys")
            flat = {k: torch.cat([old[k], v]) for k, v in flat.items()}
        # TensorDict takes nested keys as tuples directly
        return TensorDict(flat, batch_size=[next(iter(flat.values())).shape[0]], device=batch.device)


def flat_episode_steps(episodes: list[TensorDictBase]) -> TensorDictBase:
    """Episodes (``[T_i]`` TensorDicts, steps in time order) as one flat step TensorDict, with the
    episode's index under ``episode`` and the time index under ``step``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_sail.data.episodes import flat_episode_steps
        >>> eps = [TensorDict({"observation": torch.tensor([3, 4])}, [2]), TensorDict({"observation": torch.tensor([5])}, [1])]
        >>> td = flat_episode_steps(eps)
        >>> td["episode"].tolist(), td["step"].tolist()
        ([0, 0, 1], [0, 1, 0])
    """
    if not episodes:
        raise ValueError("flat_episode_steps: no episodes")
    out = []
    for i, ep in enumerate(episodes):
        ep = ep.reshape(-1).clone()
        n = ep.batch_size[0]
        if n == 0:
            raise ValueError(f"flat_episode_steps: episode {i} has no steps")
        ep.set("episode", torch.full((n,), i, dtype=torch.int64, device=ep.device))
        ep.set("step", torch.arange(n, device=ep.device))
        out.append(ep)
    return torch.cat(out)
