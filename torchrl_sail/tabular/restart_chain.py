"""Exact ``grad log d^pi`` at racetrack scale: one LU of the restart chain, no ``[S, S*A]`` table.

:func:`~torchrl_sail.tabular.grad_log_stationary` returns the whole Jacobian
``[S, S*A]``; at the racetrack's 7425 states and 37125 logits that is 2.2 GB of
float64 and a solve with 37125 right-hand sides. The diagnostics of off-policy
SAIL need two cheaper things, both from one dense LU of the ``[S, S]`` chain:

* the gradient of a weighted sum ``sum_s c_s log d^pi(s)`` with respect to the
  logits (one adjoint solve): with ``c`` the demonstrations' state frequencies
  this is exactly the state term SAIL's policy step estimates by
  ``mean_D f_w(s) - mu``;
* directional derivatives ``grad log d^pi(s) . z`` for a few directions ``z``
  (one solve each): random ``z`` estimate the error of a learned ``f_w`` state
  by state (``E_z ||(f - f*) z||^2 = ||f - f*||^2`` for ``z ~ N(0, I)``).

The chain is the one :meth:`TabularMDP.chain_transition` defines (entering a
terminal state restarts from ``initial``; terminal rows are ``initial``), built
here from the successor lists without the ``[S, A, S]`` tensor.

With ``M = I - P^T + 1 1^T`` (non-singular when the chain has one closed class):
``d = M^{-1} 1``; the adjoint ``lambda`` of ``c^T log d`` solves
``M^T lambda = c / d - (sum c) 1`` and the gradient is, per state ``s`` and action ``b``,
``d_s pi(b|s) (Q(s, b) - sum_a pi(a|s) Q(s, a))`` with ``Q(s, a) = E[lambda(s') | s, a]``;
a direction's derivative of ``d`` solves ``M dd = P_z^T d`` with ``P_z`` the
chain's derivative along ``z``.
"""
from __future__ import annotations

import torch

from .exact import ChainError
from .mdp import TabularMDP

__all__ = ["RestartChain"]


class RestartChain:
    """The restart chain of ``mdp`` under ``softmax(logits)``, solved once (float64, dense LU of ``[S, S]``).

    Args:
        mdp (TabularMDP): the model.
        logits (Tensor): ``[S, A]`` policy logits (``theta = logits.flatten()``).

    Attributes:
        d (Tensor): the stationary distribution ``[S]`` (zero on terminal and unreachable states).

    Examples:
        >>> import torch
        >>> from torchrl_sail.tabular import RestartChain, grad_log_stationary, random_mdp
        >>> mdp, logits = random_mdp(6, 3, seed=0)
        >>> chain = RestartChain(mdp, logits)
        >>> c = torch.tensor([0.5, 0.5, 0, 0, 0, 0], dtype=torch.float64)
        >>> exact = c @ grad_log_stationary(mdp, logits)  # the whole Jacobian, small MDPs only
        >>> torch.allclose(chain.log_stationary_grad(c).flatten(), exact, atol=1e-10)
        True
    """

    def __init__(self, mdp: TabularMDP, logits: torch.Tensor) -> None:
        S, A, K = mdp.successors.shape
        if tuple(logits.shape) != (S, A):
            raise ValueError(f"RestartChain: logits must be [S, A] = [{S}, {A}], got {list(logits.shape)}")
        logits = logits.detach().to("cpu", torch.float64)
        if not torch.isfinite(logits).all():
            raise ValueError("RestartChain: the logits contain NaN or inf")
        self.num_states, self.num_actions = S, A
        self.pi = torch.softmax(logits, -1)
        p = mdp.probs.to(torch.float64)
        p = p / p.sum(-1, keepdim=True)  # exactly stochastic, as chain_transition renormalises
        self.succ = mdp.successors.long()
        into_terminal = mdp.terminal[self.succ]
        self.p_live = torch.where(into_terminal, torch.zeros_like(p), p)  # [S, A, K]
        self.p_restart = (p * into_terminal).sum(-1)  # [S, A]: mass that restarts from `initial`
        term = mdp.terminal.to(torch.bool)
        self.p_live[term] = 0.0
        self.p_restart[term] = 1.0  # a terminal row is `initial`, whatever the action
        self.initial = mdp.initial.to(torch.float64)
        self.initial = self.initial / self.initial.sum()  # float32 storage: exactly stochastic rows
        # P = sum_a pi(a|s) T(s, a, .)
        P = self._per_action_transpose_apply(self.pi, rows_only=True)
        M = torch.eye(S, dtype=torch.float64) - P.T + 1.0
        lu, pivots, info = torch.linalg.lu_factor_ex(M)
        if int(info) != 0:
            raise ChainError("RestartChain: the chain has no unique stationary distribution (a singular system)")
        self._lu = (lu, pivots)
        d = torch.linalg.lu_solve(*self._lu, torch.ones(S, 1, dtype=torch.float64))[:, 0]
        residual = float((d - d @ P).abs().max()) if torch.isfinite(d).all() else float("inf")
        if not residual < 1e-8 or abs(float(d.sum()) - 1.0) > 1e-8:
            raise ChainError(f"RestartChain: the chain has no unique stationary distribution (residual {residual:.3g})")
        self.d = d.clamp_min(0.0)
        self.d[term] = 0.0

    # ------------------------------------------------------------ helpers
    def _per_action_transpose_apply(self, w: torch.Tensor, rows_only: bool = False) -> torch.Tensor:
        """``sum_{s, a} w[..., s, a] T(s, a, .)`` (``[..., S]``), or with ``rows_only`` the matrix
        ``[S, S']`` whose row ``s`` is ``sum_a w[s, a] T(s, a, .)``."""
        S = self.num_states
        if rows_only:
            out = torch.zeros(S, S, dtype=torch.float64)
            vals = (w[..., None] * self.p_live).reshape(S, -1)
            out.scatter_add_(1, self.succ.reshape(S, -1), vals)
            return out + (w * self.p_restart).sum(-1)[:, None] * self.initial[None]
        lead = w.shape[:-2]
        w2 = w.reshape(-1, S, self.num_actions)
        out = torch.zeros(w2.shape[0], S, dtype=torch.float64)
        vals = (w2[..., None] * self.p_live).reshape(w2.shape[0], -1)
        out.scatter_add_(1, self.succ.reshape(1, -1).expand(w2.shape[0], -1), vals)
        out = out + (w2 * self.p_restart).sum((-1, -2))[:, None] * self.initial[None]
        return out.reshape(*lead, S)

    def _expect(self, v: torch.Tensor) -> torch.Tensor:
        """``Q(s, a) = E[v(s') | s, a]`` under the restart chain, ``[S, A]``."""
        return (self.p_live * v[self.succ]).sum(-1) + self.p_restart * (self.initial @ v)

    # ------------------------------------------------------------ queries
    def log_stationary_grad(self, weights: torch.Tensor) -> torch.Tensor:
        """``grad_logits sum_s weights[s] log d^pi(s)``, float64 ``[S, A]``.

        ``weights`` (``[S]``, non-negative) may be non-zero only where ``d^pi > 0``.
        """
        c = torch.as_tensor(weights, dtype=torch.float64).reshape(-1)
        if c.numel() != self.num_states:
            raise ValueError(f"log_stationary_grad: {c.numel()} weights for {self.num_states} states")
        if not torch.isfinite(c).all() or (c < 0).any():
            raise ValueError("log_stationary_grad: weights must be finite and non-negative")
        support = c > 0
        if (self.d[support] <= 1e-300).any():
            n = int((self.d[support] <= 1e-300).sum())
            raise ChainError(f"log_stationary_grad: {n} weighted state(s) have zero stationary probability")
        u = torch.zeros_like(c)
        u[support] = c[support] / self.d[support]
        rhs = (u - c.sum())[:, None]
        lam = torch.linalg.lu_solve(*self._lu, rhs, adjoint=True)[:, 0]
        Q = self._expect(lam)
        adv = Q - (self.pi * Q).sum(-1, keepdim=True)
        return self.d[:, None] * self.pi * adv

    def log_stationary_jvp(self, directions: torch.Tensor) -> torch.Tensor:
        """``grad log d^pi(s) . z`` for each direction ``z`` (``[..., S, A]``, a logit perturbation):
        float64 ``[..., S]``, 0 where ``d^pi(s) = 0``."""
        z = torch.as_tensor(directions, dtype=torch.float64)
        if tuple(z.shape[-2:]) != (self.num_states, self.num_actions):
            raise ValueError(f"log_stationary_jvp: directions must end in [S, A] = "
                             f"[{self.num_states}, {self.num_actions}], got {list(z.shape)}")
        dpi = self.pi * (z - (self.pi * z).sum(-1, keepdim=True))
        rhs = self._per_action_transpose_apply(self.d[:, None] * dpi)  # [..., S]
        lead = rhs.shape[:-1]
        dd = torch.linalg.lu_solve(*self._lu, rhs.reshape(-1, self.num_states).T).T.reshape(*lead, self.num_states)
        live = self.d > 1e-300
        return torch.where(live, dd / torch.where(live, self.d, torch.ones_like(self.d)), torch.zeros_like(dd))
