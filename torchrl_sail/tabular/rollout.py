"""Monte-Carlo evaluation of a tabular policy straight from the model (no env overhead)."""
from __future__ import annotations

from dataclasses import dataclass

import torch

from .mdp import TabularMDP

__all__ = ["EpisodeStats", "sample_episodes"]


@dataclass
class EpisodeStats:
    """What :func:`sample_episodes` returns: per-episode returns, lengths, endings; visited states."""

    returns: torch.Tensor  # [n] undiscounted return of each episode
    lengths: torch.Tensor  # [n] steps of each episode
    terminated: torch.Tensor  # [n] bool: reached a terminal state before the limit
    visited: torch.Tensor  # [S] bool: states seen (before each step)


def sample_episodes(
    mdp: TabularMDP, probs: torch.Tensor, episodes: int, max_steps: int, *, seed: int = 0
) -> EpisodeStats:
    """Run ``episodes`` independent episodes of ``probs [S, A]`` for at most ``max_steps``.

    Examples:
        >>> import torch
        >>> from torchrl_sail.tabular import TabularMDP
        >>> from torchrl_sail.tabular.rollout import sample_episodes
        >>> P = torch.zeros(2, 1, 2); P[0, 0, 1] = 1; P[1, 0, 1] = 1
        >>> mdp = TabularMDP.from_dense(P, torch.tensor([1.0, 0.0]), reward=torch.ones(2, 1),
        ...                             terminal=torch.tensor([False, True]))
        >>> sample_episodes(mdp, torch.ones(2, 1), 3, 10).returns
        tensor([1., 1., 1.], dtype=torch.float64)
    """
    gen = torch.Generator().manual_seed(seed)
    S = mdp.num_states
    cdf = mdp.probs.to(torch.float32).cumsum(-1)
    cdf[..., -1] = 1.0 + 1e-6
    pcdf = probs.to(torch.float32).cumsum(-1)
    pcdf[..., -1] = 1.0 + 1e-6
    init = mdp.initial.to(torch.float64).cumsum(0)
    s = torch.searchsorted(init, torch.rand(episodes, generator=gen, dtype=torch.float64) * init[-1], right=True)
    s = s.clamp_max(S - 1)
    ret = torch.zeros(episodes, dtype=torch.float64)
    length = torch.zeros(episodes, dtype=torch.long)
    alive = torch.ones(episodes, dtype=torch.bool)
    visited = torch.zeros(S, dtype=torch.bool)
    for _ in range(max_steps):
        if not alive.any():
            break
        idx = alive.nonzero().squeeze(-1)
        cur = s[idx]
        visited[cur] = True
        a = (torch.rand(idx.numel(), generator=gen)[:, None] >= pcdf[cur]).sum(-1)
        k = (torch.rand(idx.numel(), generator=gen)[:, None] >= cdf[cur, a]).sum(-1)
        nxt = mdp.successors[cur, a, k]
        ret[idx] += mdp.rewards[cur, a, k].double()
        length[idx] += 1
        s[idx] = nxt
        alive[idx] = ~mdp.terminal[nxt]
    return EpisodeStats(ret, length, ~alive, visited)
