"""Exact references for tabular MDPs under a softmax-table policy.

Everything here is computed in float64 from the model, never from samples, so
tests and :mod:`torchrl_sail.verify` can compare the TD estimators against it.

The parameter vector ``theta`` of a softmax table is ``logits.flatten()`` (state
major), so ``grad_theta log pi(a|s)`` is ``e_s (x) (e_a - pi(.|s))`` and every
gradient returned here has ``S * A`` columns in that order.
"""
from __future__ import annotations

import torch

from .mdp import TabularMDP

__all__ = [
    "ChainError",
    "policy_chain",
    "stationary_distribution",
    "softmax_scores",
    "reverse_transitions",
    "grad_log_stationary",
    "td_fixed_point",
    "value_iteration",
    "finite_horizon_return",
]


class ChainError(ValueError):
    """The Markov chain of a policy has no unique stationary distribution."""


def _probs(logits: torch.Tensor) -> torch.Tensor:
    return torch.softmax(logits.to(torch.float64), -1)


def policy_chain(mdp: TabularMDP, logits: torch.Tensor) -> torch.Tensor:
    """``[S, S]`` state transition matrix of the restart chain under ``softmax(logits)``."""
    return torch.einsum("sa,sat->st", _probs(logits), mdp.chain_transition())


def stationary_distribution(
    mdp: TabularMDP, logits: torch.Tensor, *, require_positive: bool = False
) -> torch.Tensor:
    """Stationary distribution ``d^pi`` of the restart chain, float64 ``[S]``.

    Solves ``d^T (I - P_pi) = 0, sum(d) = 1``. Raises :class:`ChainError` when the
    solution is not unique (several closed classes), and with
    ``require_positive=True`` also when some state has zero stationary
    probability (``log d`` and its gradient are then undefined there).
    """
    P = policy_chain(mdp, logits)
    S = P.shape[0]
    M = torch.eye(S, dtype=P.dtype) - P.T
    rank = torch.linalg.matrix_rank(M, atol=1e-9).item()
    if rank < S - 1:
        raise ChainError(
            f"the chain has no unique stationary distribution ({S - rank} closed classes)"
        )
    M = torch.cat([M, torch.ones(1, S, dtype=P.dtype)], 0)
    b = torch.zeros(S + 1, dtype=P.dtype)
    b[-1] = 1.0
    d = torch.linalg.lstsq(M, b[:, None]).solution[:, 0].clamp_min(0.0)
    d = d / d.sum()
    if require_positive and (d < 1e-12).any():
        n = int((d < 1e-12).sum())
        raise ChainError(
            f"{n} state(s) have zero stationary probability (transient or terminal): "
            "grad log d^pi is undefined there"
        )
    return d


def softmax_scores(logits: torch.Tensor) -> torch.Tensor:
    """``[S, A, S*A]`` scores ``grad_theta log pi(a|s)`` of the softmax table."""
    S, A = logits.shape
    pi = _probs(logits)
    G = torch.zeros(S, A, S, A, dtype=torch.float64)
    eye = torch.eye(A, dtype=torch.float64)
    idx = torch.arange(S)
    G[idx, :, idx, :] = eye - pi[:, None, :]
    return G.reshape(S, A, S * A)


def reverse_transitions(mdp: TabularMDP, logits: torch.Tensor, d: torch.Tensor | None = None):
    """Reverse kernel ``q(s, a | s')`` of the stationary restart chain, ``[S', S, A]``.

    States with zero stationary probability get an all-zero row.
    """
    if d is None:
        d = stationary_distribution(mdp, logits)
    joint = d[:, None, None] * _probs(logits)[:, :, None] * mdp.chain_transition()  # [S, A, S']
    dn = joint.sum((0, 1))  # equals d up to round-off
    q = joint / torch.where(dn > 0, dn, torch.ones_like(dn))
    return q.permute(2, 0, 1)


def grad_log_stationary(mdp: TabularMDP, logits: torch.Tensor) -> torch.Tensor:
    """Exact ``grad_theta log d^pi(s)``, float64 ``[S, S*A]`` (gamma = 1 target).

    Solves Morimura's fixed point ``f(s') = E_q[f(s) + g(s, a)]`` together with
    the constraint ``E_d[f] = 0`` as one non-singular system
    ``(I - Q + 1 d^T) f = Q_sa G``. Needs every non-terminal state to have
    positive stationary probability. Terminal states are never occupied in the
    restart chain (entering one restarts the episode), so ``log d^pi`` is
    undefined there; their rows are 0 (the system gives ``f(t) = -E_d[f] = 0``).
    """
    d = stationary_distribution(mdp, logits)
    live = ~mdp.terminal.to(torch.bool)
    if (d[live] < 1e-12).any():
        n = int((d[live] < 1e-12).sum())
        raise ChainError(f"{n} non-terminal state(s) have zero stationary probability (transient): "
                         "grad log d^pi is undefined there")
    q = reverse_transitions(mdp, logits, d)  # [S', S, A]
    S, A = logits.shape
    Qs = q.sum(-1)  # [S', S]
    rhs = q.reshape(S, S * A) @ softmax_scores(logits).reshape(S * A, S * A)
    M = torch.eye(S, dtype=torch.float64) - Qs + torch.ones(S, 1, dtype=torch.float64) * d[None]
    f = torch.linalg.solve(M, rhs)
    f[~live] = 0.0  # exactly (the solve leaves round-off of d's least-squares solution there)
    return f


def td_fixed_point(mdp: TabularMDP, logits: torch.Tensor, gamma: float) -> torch.Tensor:
    """Fixed point ``(I - gamma Q)^-1 Q_sa G`` of the discounted update (eq. 6), on-policy.

    For ``gamma < 1`` this is unique and already centred under ``d^pi``.
    """
    if not 0.0 <= gamma < 1.0:
        raise ValueError(f"td_fixed_point needs 0 <= gamma < 1, got {gamma}")
    d = stationary_distribution(mdp, logits)
    q = reverse_transitions(mdp, logits, d)
    S, A = logits.shape
    rhs = q.reshape(S, S * A) @ softmax_scores(logits).reshape(S * A, S * A)
    M = torch.eye(S, dtype=torch.float64) - gamma * q.sum(-1)
    return torch.linalg.solve(M, rhs)


def _backup(mdp: TabularMDP, V: torch.Tensor, gamma: float) -> torch.Tensor:
    """``Q[s, a] = sum_k p (r + gamma V[succ] [succ not terminal])``."""
    succ = mdp.successors
    cont = (~mdp.terminal).to(V.dtype)[succ]
    return (mdp.probs.to(V.dtype) * (mdp.rewards.to(V.dtype) + gamma * V[succ] * cont)).sum(-1)


def value_iteration(
    mdp: TabularMDP, gamma: float = 0.99, *, tol: float = 1e-10, max_iter: int = 100_000
) -> tuple[torch.Tensor, torch.Tensor]:
    """Optimal ``(V [S], Q [S, A])`` by value iteration; terminal states are worth 0."""
    V = torch.zeros(mdp.num_states, dtype=torch.float64)
    for _ in range(max_iter):
        Q = _backup(mdp, V, gamma)
        V_new = Q.max(-1).values
        V_new[mdp.terminal] = 0.0
        if (V_new - V).abs().max() < tol:
            V = V_new
            break
        V = V_new
    return V, _backup(mdp, V, gamma)


def finite_horizon_return(mdp: TabularMDP, policy_probs: torch.Tensor, horizon: int) -> float:
    """Exact expected undiscounted return from ``initial`` within ``horizon`` steps.

    Backward dynamic programming on the policy's own chain: ``P_pi[s, s'] =
    sum_a pi(a|s) P(s'|s, a)`` over non-terminal states (a terminal state's value
    is 0), kept in the MDP's successor-list form (``[S, A*K]`` weights and successor indices), then
    ``horizon`` backups ``V <- R_pi + P_pi V``, each a gather and a row sum.
    """
    S, A, K = mdp.successors.shape
    pi = policy_probs.to(torch.float64)
    live = ~mdp.terminal
    weights = (pi.unsqueeze(-1) * mdp.probs.to(torch.float64) * live[mdp.successors] * live[:, None, None])
    weights, successors = weights.reshape(S, A * K), mdp.successors.reshape(S, A * K).long()
    R = (pi * mdp.expected_reward().to(torch.float64)).sum(-1) * live
    V = torch.zeros(S, dtype=torch.float64)
    for _ in range(horizon):
        V = R + (weights * V[successors]).sum(-1)
    return float(mdp.initial.to(torch.float64) @ V)
