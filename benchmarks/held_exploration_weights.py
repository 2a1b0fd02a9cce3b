"""Which importance ratio for held exploration noise? An exact tabular analogue of the walker's held exploration."""

The walker's SAIL policy explores with Gaussian noise held for 8 frames: ``a_t = loc(s_t) + std * z``
with ``z`` redrawn every 8 frames. Off-policy SAIL (``algo=sail_reuse``) weighs a replayed frame by
the per-frame marginal ratio ``pi_new(a_t|s_t) / pi_old(a_t|s_t)`` (times the emphatic trace), as
if the behaviour were Markov in ``s``; it is not (``z`` is shared across the block). This script
measures what that costs, exactly, on small random MDPs:

* **Held policy**: ``u ~ U(0, 1)`` redrawn every ``k`` steps, action = the inverse CDF of
  ``softmax(theta[s])`` at ``u`` (the tabular analogue of ``loc + std * z``: marginally ``pi(a|s)``
  when ``u`` is independent of ``s``, but ``u`` is shared across the block). The process is Markov in
  ``x = (s, j, phase)`` where ``j`` is the interval of ``u`` between the sorted CDF values of all
  states, so its stationary law and everything below are exact linear algebra (float64).
* **Expected TD fixed points** of SAIL's semi-gradient rule with the paper's score
  ``g = grad log pi(a|s)`` (eq. 5, a table ``f``, centred under the target's state law):
  ``on(theta)``: on-policy data of the held ``theta`` policy; from the behaviour ``theta_b``'s data
  weighted by ``none`` (1), ``rho`` (the per-frame marginal ratio, what the package uses) and
  ``trace`` (``rho`` times the expected emphatic trace, beta 0.9, no truncation), and ``block trace``
  (the trace taking one ratio per held block, at the frame that redraws ``u``, times ``rho``).
* **Exact** ``grad_theta log d(s)`` of the held chain (autograd through the stationary solve).

Printed per hold ``k`` and policy change ``delta`` (``theta_t = theta_b + delta * N(0, 1)``):
``recovered`` = ``1 - ||f_w - on(theta_t)|| / ||on(theta_b) - on(theta_t)||`` (1: the weights turn
the behaviour's data into the target's on-policy fixed point; 0: no better than reusing the data
unweighted as if nothing had moved), and ``hold bias`` = ``||on(theta) - exact|| / ||exact||``, the
error on-policy SAIL itself makes by ignoring the hold (0 at ``k = 1``, where ``on`` is exact: a check
of this script).

Run: ``python benchmarks/held_exploration_weights.py [--states 8] [--actions 3] [--mdps 3]``.
"""
from __future__ import annotations

import argparse
import sys

import _common  # noqa: F401  (puts the checkout on sys.path)
import torch
from _common import machine_line

from torchrl_sail.tabular import random_mdp


def held_chain(P: torch.Tensor, theta: torch.Tensor, k: int):
    """The held policy's chain over ``x = (s, j, phase)``: ``T [X, X]``, the state of each ``x``, its action."""
    S, A, _ = P.shape
    pi = torch.softmax(theta, -1)
    cdf = pi.cumsum(-1)[:, :-1]  # [S, A-1] inner breakpoints
    pts = torch.cat([torch.zeros(1, dtype=theta.dtype), cdf.reshape(-1).sort().values, torch.ones(1, dtype=theta.dtype)])
    q = pts[1:] - pts[:-1]  # interval probabilities, differentiable in theta
    mid = ((pts[1:] + pts[:-1]) / 2).detach()
    J = q.shape[0]
    act = (cdf.detach()[:, None, :] < mid[None, :, None]).sum(-1)  # [S, J] the action u's interval picks in s
    X = S * J * k
    idx = torch.arange(X).reshape(S, J, k)
    rows, cols, vals = [], [], []
    for s in range(S):
        for j in range(J):
            a = int(act[s, j])
            for p in range(k):
                x = int(idx[s, j, p])
                p2 = (p + 1) % k
                for s2 in range(S):
                    if p2 == 0:  # the next step redraws u
                        for j2 in range(J):
                            rows.append(x), cols.append(int(idx[s2, j2, p2])), vals.append(P[s, a, s2] * q[j2])
                    else:
                        rows.append(x), cols.append(int(idx[s2, j, p2])), vals.append(P[s, a, s2] * torch.ones((), dtype=theta.dtype))
    T = torch.zeros(X, X, dtype=theta.dtype).index_put((torch.tensor(rows), torch.tensor(cols)), torch.stack(vals),
                                                       accumulate=True)
    state = idx.new_tensor([s for s in range(S) for _ in range(J * k)])
    action = act[:, :, None].expand(S, J, k).reshape(-1)
    return T, state, action


def stationary(T: torch.Tensor) -> torch.Tensor:
    X = T.shape[0]
    M = torch.cat([torch.eye(X, dtype=T.dtype) - T.T, torch.ones(1, X, dtype=T.dtype)])
    b = torch.zeros(X + 1, dtype=T.dtype)
    b[-1] = 1.0
    return torch.linalg.lstsq(M, b[:, None]).solution[:, 0]


def scores(theta: torch.Tensor) -> torch.Tensor:
    """``g[s, a] = grad_theta log softmax(theta[s])[a]``, ``[S, A, S*A]``."""
    S, A = theta.shape
    pi = torch.softmax(theta, -1)
    g = torch.zeros(S, A, S, A, dtype=theta.dtype)
    for s in range(S):
        g[s, :, s, :] = torch.eye(A, dtype=theta.dtype) - pi[s][None, :]
    return g.reshape(S, A, S * A)


def td_fixed_point(P, nu, state, action, w, g, centre):
    """Tabular f solving the expected semi-gradient TD equations of data ``nu(x)`` with weights ``w(x)``."""
    S = P.shape[0]
    c = (nu * w)[:, None] * P[state, action]  # [X, S']: mass of (x -> s')
    M = torch.zeros(S, S, dtype=P.dtype)
    b = torch.zeros(S, g.shape[-1], dtype=P.dtype)
    M += torch.diag(c.sum(0))
    M.index_add_(1, state, -c.T)  # - sum_x c(x, s') f(s_x)
    b += c.T @ g[state, action]
    M = torch.cat([M, centre[None, :]])
    b = torch.cat([b, torch.zeros(1, b.shape[1], dtype=b.dtype)])
    return torch.linalg.lstsq(M, b).solution


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--states", type=int, default=8)
    ap.add_argument("--actions", type=int, default=3)
    ap.add_argument("--mdps", type=int, default=3)
    ap.add_argument("--beta", type=float, default=0.9)
    args = ap.parse_args()
    torch.set_num_threads(1)
    print(machine_line())
    S, A = args.states, args.actions
    print(f"{args.mdps} random MDPs, {S} states x {A} actions; 'recovered' mean over MDPs (min..max)\n")
    print(f"{'hold k':>6} {'delta':>6} | {'none':>22} {'rho':>22} {'trace':>22} {'block trace':>22} | "
          "hold bias of on-policy SAIL")
    for k in (1, 4, 8):
        for delta in (0.1, 0.3):
            rec = {"none": [], "rho": [], "trace": [], "block": []}
            bias = []
            for m in range(args.mdps):
                mdp, theta_b = random_mdp(S, A, seed=m)
                P = mdp.chain_transition().double()
                theta_b = theta_b.double()
                theta_t = theta_b + delta * torch.randn(S, A, generator=torch.Generator().manual_seed(100 + m), dtype=torch.float64)
                on, chains = {}, {}
                for name, th in (("b", theta_b), ("t", theta_t)):
                    T, state, action = held_chain(P, th, k)
                    nu = stationary(T)
                    d = torch.zeros(S, dtype=nu.dtype).index_add_(0, state, nu)
                    chains[name] = (T, state, action, nu, d)
                d_t = chains["t"][4]
                for name, th in (("b", theta_b), ("t", theta_t)):
                    T, state, action, nu, _ = chains[name]
                    on[name] = td_fixed_point(P, nu, state, action, torch.ones_like(nu), scores(th), d_t)
                T, state, action, nu, _ = chains["b"]
                g_t = scores(theta_t)
                pi_b, pi_t = torch.softmax(theta_b, -1), torch.softmax(theta_t, -1)
                r = pi_t[state, action] / pi_b[state, action]
                u = torch.linalg.solve(torch.eye(T.shape[0], dtype=T.dtype) - args.beta * T.T * r[None, :],
                                       (1 - args.beta) * nu)  # nu * E[F | x]
                trace = u / nu.clamp_min(1e-300)
                redraw = torch.where(torch.arange(T.shape[0]) % k == 0, r, torch.ones_like(r))
                u = torch.linalg.solve(torch.eye(T.shape[0], dtype=T.dtype) - args.beta * T.T * redraw[None, :],
                                       (1 - args.beta) * nu)  # the same trace, one ratio per held block
                block_trace = u / nu.clamp_min(1e-300)
                scale = (on["b"] - on["t"]).norm()
                for name, w in (("none", torch.ones_like(nu)), ("rho", r), ("trace", trace * r), ("block", block_trace * r)):
                    f = td_fixed_point(P, nu, state, action, w, g_t, d_t)
                    rec[name].append(1 - float((f - on["t"]).norm() / scale))

                def log_d(th):
                    Tt, st, _ = held_chain(P, th, k)
                    return torch.zeros(S, dtype=th.dtype).index_add(0, st, stationary(Tt)).log()

                exact = torch.autograd.functional.jacobian(log_d, theta_t).reshape(S, S * A)
                bias.append(float((on["t"] - exact).norm() / exact.norm()))

            def fmt(xs):
                return f"{sum(xs) / len(xs):6.3f} ({min(xs):.2f}..{max(xs):.2f})"

            print(f"{k:>6} {delta:>6} | " + " ".join(f"{fmt(rec[n]):>22}" for n in ("none", "rho", "trace", "block"))
                  + f" | {sum(bias) / len(bias):.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
