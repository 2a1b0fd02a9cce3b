"""Episode bookkeeping on trajectory-shaped TensorDicts (``[*B, T]``)."""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

__all__ = ["link_episode_restarts", "episode_starts"]


def _next(key: NestedKey) -> tuple:
    return ("next", key) if isinstance(key, str) else ("next", *key)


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
    pos = torch.arange(T).expand(shape)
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
