"""A finite MDP in successor-list form, dense or sparse alike.

Each state-action pair owns ``K`` successor slots: ``successors[s, a, k]`` is a
state index, ``probs[s, a, k]`` its probability and ``rewards[s, a, k]`` the
reward of that transition. A dense ``[S, A, S]`` model is the special case
``K = S``; the racetrack uses ``K = 2`` (the action succeeds or fails), which
keeps a 7425-state model in a few hundred kilobytes.

Episodes: entering a state flagged in ``terminal`` ends the episode. For the
stationary distribution (and so for ``grad log d^pi``) a finished episode
restarts from ``initial``: :meth:`TabularMDP.chain_transition` redirects the
probability of every transition into a terminal state onto ``initial``.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

__all__ = ["TabularMDP", "MDPValidationError", "ModelSampler"]


class MDPValidationError(ValueError):
    """A tabular MDP description is malformed (shape, dtype, normalisation)."""


@dataclass
class TabularMDP:
    """Finite MDP ``(successors, probs, rewards, initial, terminal)``.

    Args:
        successors: ``[S, A, K]`` int64 successor state indices.
        probs: ``[S, A, K]`` float, each ``[s, a]`` row sums to 1.
        rewards: ``[S, A, K]`` float reward of each successor transition.
        initial: ``[S]`` float, the initial state distribution.
        terminal: ``[S]`` bool, entering such a state ends the episode.

    Use :meth:`from_dense` for an ``[S, A, S]`` transition tensor.

    Examples:
        >>> import torch
        >>> from torchrl_sail.tabular import TabularMDP
        >>> P = torch.softmax(torch.randn(4, 2, 4), -1)
        >>> mdp = TabularMDP.from_dense(P, initial=torch.full((4,), 0.25))
        >>> mdp.num_states, mdp.num_actions
        (4, 2)
        >>> torch.allclose(mdp.dense_transition(), P)
        True
    """

    successors: torch.Tensor
    probs: torch.Tensor
    rewards: torch.Tensor
    initial: torch.Tensor
    terminal: torch.Tensor

    def __post_init__(self):
        self.validate()

    # ------------------------------------------------------------------ build
    @classmethod
    def from_dense(
        cls,
        transition: torch.Tensor,
        initial: torch.Tensor,
        reward: torch.Tensor | None = None,
        terminal: torch.Tensor | None = None,
    ) -> "TabularMDP":
        """Build from ``transition [S, A, S]``; ``reward`` is ``[S, A]`` or ``[S, A, S]``."""
        transition = torch.as_tensor(transition)
        if transition.ndim != 3 or transition.shape[0] != transition.shape[2]:
            raise MDPValidationError(
                f"'transition' must have shape [S, A, S], got {list(transition.shape)}"
            )
        if not transition.is_floating_point():
            raise MDPValidationError(
                f"'transition' must be a float tensor, got {transition.dtype}"
            )
        S, A, _ = transition.shape
        succ = torch.arange(S).expand(S, A, S).contiguous()
        if reward is None:
            rew = torch.zeros(S, A, S, dtype=transition.dtype)
        else:
            reward = torch.as_tensor(reward, dtype=transition.dtype)
            if reward.shape == (S, A):
                rew = reward[:, :, None].expand(S, A, S).contiguous()
            elif reward.shape == (S, A, S):
                rew = reward.clone()
            else:
                raise MDPValidationError(
                    f"'reward' must have shape [S, A] or [S, A, S] = [{S}, {A}] or "
                    f"[{S}, {A}, {S}], got {list(reward.shape)}"
                )
        if terminal is None:
            terminal = torch.zeros(S, dtype=torch.bool)
        return cls(succ, transition.clone(), rew, torch.as_tensor(initial), torch.as_tensor(terminal))

    # ------------------------------------------------------------ properties
    @property
    def num_states(self) -> int:
        return self.successors.shape[0]

    @property
    def num_actions(self) -> int:
        return self.successors.shape[1]

    def validate(self, atol: float = 1e-5) -> None:
        """Raise :class:`MDPValidationError` naming the first problem found."""
        succ, probs, rew = self.successors, self.probs, self.rewards
        if succ.ndim != 3:
            raise MDPValidationError(f"'successors' must be [S, A, K], got {list(succ.shape)}")
        S, A, K = succ.shape
        if succ.dtype not in (torch.int64, torch.int32):
            raise MDPValidationError(f"'successors' must be integer, got {succ.dtype}")
        for name, t in (("probs", probs), ("rewards", rew)):
            if t.shape != succ.shape:
                raise MDPValidationError(
                    f"'{name}' must have the shape of 'successors' {list(succ.shape)}, got {list(t.shape)}"
                )
            if not t.is_floating_point():
                raise MDPValidationError(f"'{name}' must be a float tensor, got {t.dtype}")
            if not torch.isfinite(t).all():
                raise MDPValidationError(f"'{name}' contains NaN or inf")
        if succ.numel() and (succ.min() < 0 or succ.max() >= S):
            raise MDPValidationError(f"'successors' must index states in [0, {S}), got [{int(succ.min())}, {int(succ.max())}]")
        if (probs < -atol).any():
            raise MDPValidationError("'transition' has negative probabilities")
        rows = probs.sum(-1)
        bad = (rows - 1).abs() > atol
        if bad.any():
            s, a = bad.nonzero()[0].tolist()
            raise MDPValidationError(
                f"transition rows must sum to 1: row [s={s}, a={a}] sums to {rows[s, a].item():.6g}"
            )
        if self.initial.shape != (S,):
            raise MDPValidationError(f"'initial' must have shape [S] = [{S}], got {list(self.initial.shape)}")
        if not self.initial.is_floating_point():
            raise MDPValidationError(f"'initial' must be a float tensor, got {self.initial.dtype}")
        if not torch.isfinite(self.initial).all() or (self.initial < -atol).any():
            raise MDPValidationError("'initial' must be finite and non-negative")
        if abs(self.initial.sum().item() - 1) > atol:
            raise MDPValidationError(f"'initial' must sum to 1, sums to {self.initial.sum().item():.6g}")
        if self.terminal.shape != (S,):
            raise MDPValidationError(f"'terminal' must have shape [S] = [{S}], got {list(self.terminal.shape)}")
        self.terminal = self.terminal.to(torch.bool)
        if (self.initial[self.terminal] > 0).any():
            raise MDPValidationError("'initial' puts probability on a terminal state")

    # ----------------------------------------------------------------- views
    def dense_transition(self, dtype: torch.dtype | None = None) -> torch.Tensor:
        """``[S, A, S]`` transition probabilities (memory ``S * A * S``)."""
        S, A, _ = self.successors.shape
        dtype = dtype or self.probs.dtype
        P = torch.zeros(S, A, S, dtype=dtype)
        P.scatter_add_(2, self.successors.long(), self.probs.to(dtype))
        return P

    def chain_transition(self, dtype: torch.dtype = torch.float64) -> torch.Tensor:
        """``[S, A, S]`` transitions of the restart chain: terminal -> ``initial``.

        Probability of entering a terminal state is moved onto ``initial``, so
        terminal states have zero stationary probability, and rows of terminal
        states themselves are set to ``initial`` (they are never visited).
        """
        P = self.dense_transition(dtype)
        # rows pass validation within atol (float32 storage): renormalise in the
        # wide dtype so the chain is exactly stochastic, as the env samples it
        P = P / P.sum(-1, keepdim=True)
        term = self.terminal.to(dtype)
        into_terminal = P @ term  # [S, A]
        P = P * (1 - term) + into_terminal[..., None] * self.initial.to(dtype)
        P[self.terminal] = self.initial.to(dtype)
        return P

    def expected_reward(self) -> torch.Tensor:
        """``[S, A]`` expected immediate reward."""
        return (self.probs * self.rewards).sum(-1)


class ModelSampler:
    """Draws initial states and successors of a :class:`TabularMDP` by inverse CDF (float32 tables).

    Shared by :class:`~torchrl_sail.tabular.TabularEnv` and
    :class:`~torchrl_sail.tabular.collector.TabularModelCollector`, so both step
    the model the same way.

    Examples:
        >>> import torch
        >>> from torchrl_sail.tabular.mdp import ModelSampler, TabularMDP
        >>> P = torch.zeros(2, 1, 2); P[0, 0, 1] = 1; P[1, 0, 1] = 1
        >>> sampler = ModelSampler(TabularMDP.from_dense(P, torch.tensor([1.0, 0.0])))
        >>> nxt, k = sampler.successors_of(torch.tensor([0]), torch.tensor([0]), torch.tensor([0.5]))
        >>> nxt.tolist(), sampler.initial(2, torch.Generator()).tolist()
        ([1], [0, 0])
    """

    def __init__(self, mdp: TabularMDP) -> None:
        self.num_states = mdp.num_states
        self.cdf = mdp.probs.to(torch.float32).cumsum(-1)
        self.cdf[..., -1] = 1.0 + 1e-6  # round-off never leaves a row unsampled
        self.successors = mdp.successors.long()
        self.rewards = mdp.rewards.to(torch.float32)
        self.terminal = mdp.terminal
        self.initial_cdf = mdp.initial.to(torch.float64).cumsum(0)

    def initial(self, n: int, generator: torch.Generator) -> torch.Tensor:
        """``n`` initial states."""
        u = torch.rand(n, generator=generator, dtype=torch.float64) * self.initial_cdf[-1]
        return torch.searchsorted(self.initial_cdf, u, right=True).clamp_max(self.num_states - 1)

    def successors_of(self, s: torch.Tensor, a: torch.Tensor, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(s', k)``: the successor of each ``(s, a)`` for uniforms ``u`` and its slot ``k``."""
        k = (u.unsqueeze(-1) >= self.cdf[s, a]).sum(-1)
        return self.successors[s, a, k], k
