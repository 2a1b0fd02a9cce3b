"""SAIL's state term against the exact one, measured during training (tabular domains with a model).

:class:`StateTermDiagnostics` is a trainer hook. Every ``interval`` iterations it
solves the restart chain of the CURRENT policy (:class:`RestartChain`) and compares:

* the state term the policy step uses, ``v = mean_D f_w(s) - mu``, with the exact
  ``g* = grad_theta mean_D log d^pi(s)``: ``state_cos`` (cosine), ``state_rel_err``
  (``||v - g*|| / ||g*||``); ``state_rel_err_exact_mu`` is the same with ``mu``
  replaced by the exact ``E_{d^pi}[f_w]`` (so the difference is the centring's share);
* the whole policy direction (likelihood + ``state_coef`` times the state term) with
  its exact value: ``step_cos``;
* ``f_w`` state by state on the demonstrated states, centred by the exact ``E_{d^pi}``,
  against ``grad log d^pi`` along ``directions`` random Gaussian logit directions:
  ``f_err_demo`` (relative squared-error ratio, weighted by the demonstrations' state
  frequencies), split into the states ``f_w`` has ever been updated on
  (``f_err_covered``) and the others (``f_err_uncovered``); ``demo_coverage`` is the
  demonstration weight on updated states;
* the policy's movement: ``logit_rms_move`` (RMS change of the logits on demonstrated
  states since the start, each state's mean change removed: softmax ignores it) and ``kl_from_start`` (mean over demonstrated pairs of
  ``KL(pi_start || pi)``); ``return_exact``.

It reads ``f_w`` (a tabular grad net), ``mu`` (a ``StateDistMean``) and the actor; it
writes nothing they own. ``history`` is a list of dicts; ``state_dict`` carries it and
the starting logits, so a resumed run continues the same record.
"""
from __future__ import annotations

import time

import torch
from tensordict import TensorDictBase

from ..modules.grad_nets import find_tabular_grad_net
from .exact import finite_horizon_return
from .mdp import TabularMDP
from .restart_chain import RestartChain

__all__ = ["StateTermDiagnostics", "tabular_logits"]


def tabular_logits(actor) -> torch.Tensor:
    """The ``[S, A]`` logits of the :class:`~torchrl_sail.modules.TabularSoftmaxPolicy` inside ``actor`` (detached)."""
    from ..modules import find_tabular_policy

    found = find_tabular_policy(actor)
    if found is None:
        raise TypeError("not a tabular policy: no TabularSoftmaxPolicy inside the actor")
    return found.logits.detach()


class StateTermDiagnostics:
    """Trainer hook: SAIL's state term and ``f_w`` against the exact restart-chain gradient.

    Args:
        mdp (TabularMDP): the model (the racetrack's is known).
        actor: the tabular softmax actor being trained.
        grad_net: ``f_w``, a tabular grad net (``[S, |theta|]`` table), or a list of them
            (a split-half step's two; their average is measured).
        state_dist_mean: the ``StateDistMean`` whose ``mu`` the policy step uses.
        demonstrations (TensorDictBase): the demonstrated pairs (``observation``, ``action``).

    Keyword Args:
        interval (int): iterations between measurements (and one at the end).
        state_coef (float): the objective's weight of the state term (for ``step_cos``).
        directions (int): random directions for the state-by-state error.
        horizon (int, optional): step limit of ``return_exact`` (None: not computed).
        seed (int): seed of the random directions (the same directions at every measurement).

    Each measurement costs one dense LU of ``[S, S]`` (about 15 s at the racetrack's 7426
    states on one core), so keep ``interval`` coarse.
    """

    def __init__(self, mdp: TabularMDP, actor, grad_net, state_dist_mean, demonstrations: TensorDictBase, *,
                 interval: int, state_coef: float = 1.0, directions: int = 8, horizon: int | None = None,
                 seed: int = 0) -> None:
        if interval < 1:
            raise ValueError(f"StateTermDiagnostics: interval must be >= 1, got {interval}")
        if directions < 1:
            raise ValueError(f"StateTermDiagnostics: directions must be >= 1, got {directions}")
        nets = list(grad_net) if isinstance(grad_net, (list, tuple)) else [grad_net]
        tables = [find_tabular_grad_net(g) for g in nets]
        if not tables or any(t is None for t in tables):
            raise TypeError("StateTermDiagnostics needs a tabular grad net (one [S, |theta|] table), or a list "
                            "of them (averaged, as a split-half step uses them)")
        self.mdp, self.actor, self.state_dist_mean = mdp, actor, state_dist_mean
        self.__dict__["_tables"] = tables  # read-only
        self.interval, self.state_coef, self.horizon = int(interval), float(state_coef), horizon
        S, A = mdp.num_states, mdp.num_actions
        if demonstrations.batch_size.numel() == 0:
            raise ValueError("StateTermDiagnostics: the demonstrations are empty")
        demos = demonstrations.reshape(-1)
        self.demos = demos.select("observation", "action").to("cpu")
        obs, act = self.demos["observation"].long().reshape(-1), self.demos["action"].long().reshape(-1)
        self.demo_obs, self.demo_act = obs, act
        self.c = torch.bincount(obs, minlength=S).to(torch.float64) / obs.numel()
        self.demo_states = torch.nonzero(self.c > 0).squeeze(-1)
        gen = torch.Generator().manual_seed(int(seed))
        self.z = torch.randn(int(directions), S, A, generator=gen, dtype=torch.float64)
        self.start_logits = tabular_logits(actor).to("cpu", torch.float64).clone()
        self.history: list[dict] = []
        self.seconds = 0.0

    # --------------------------------------------------------------- hook
    def after_iteration(self, trainer, metrics: dict) -> None:
        if trainer.state.iteration % self.interval == 0:
            metrics.update({f"diag/{k}": v for k, v in self.measure(trainer).items()})

    def on_train_end(self, trainer) -> None:
        if not self.history or self.history[-1]["iteration"] != trainer.state.iteration:
            self.measure(trainer)

    def state_dict(self) -> dict:
        return {"history": list(self.history), "seconds": self.seconds, "start_logits": self.start_logits}

    def load_state_dict(self, state: dict) -> None:
        self.history, self.seconds = list(state["history"]), float(state["seconds"])
        self.start_logits = state["start_logits"].to(torch.float64)

    # ---------------------------------------------------------- measuring
    @torch.no_grad()
    def measure(self, trainer=None) -> dict:
        """One measurement (also appended to ``history`` with the trainer's counters)."""
        t0 = time.perf_counter()
        logits = tabular_logits(self.actor).to("cpu", torch.float64)
        chain = RestartChain(self.mdp, logits)
        S, A = logits.shape
        exact_state = chain.log_stationary_grad(self.c).reshape(-1)  # g*
        tables = [t.table.detach() for t in self._tables]
        table = tables[0]

        def avg(fn):  # the average over the tables of fn(table), in float64 on the CPU
            return sum(fn(t).to("cpu", torch.float64) for t in tables) / len(tables)

        f_demo = self.state_dist_mean.mean(self.demos.to(table.device)).to("cpu", torch.float64)
        mu = self.state_dist_mean.mu.to("cpu", torch.float64)
        d32 = chain.d.to(device=table.device, dtype=table.dtype)
        mu_exact = avg(lambda t: d32 @ t)  # E_{d^pi}[f_w]
        v, v_exact_mu = f_demo - mu, f_demo - mu_exact
        g_norm = float(exact_state.norm())

        # the likelihood term mean_D grad log pi(a|s), exactly
        pi = chain.pi
        lik = torch.zeros(S, A, dtype=torch.float64)
        lik.index_put_((self.demo_obs, self.demo_act), torch.ones(self.demo_obs.numel(), dtype=torch.float64),
                       accumulate=True)
        lik = (lik - self.c[:, None] * self.demo_obs.numel() * pi) / self.demo_obs.numel()
        lik = lik.reshape(-1)
        used, exact = lik + self.state_coef * v, lik + self.state_coef * exact_state

        # f_w state by state on the demonstrated states, along random directions
        states = self.demo_states
        zt = self.z.reshape(self.z.shape[0], -1).to(device=table.device, dtype=table.dtype).T  # [P, K]
        rows = states.to(table.device)
        f_z = avg(lambda t: t[rows] @ zt)  # [n, K]
        f_z = f_z - avg(lambda t: d32 @ (t @ zt))  # centred by the exact E_{d^pi}
        exact_z = chain.log_stationary_jvp(self.z)[:, states].T  # [n, K]
        w = self.c[states]
        covered = torch.stack([(t[rows] != 0).any(-1) for t in tables]).any(0).to("cpu")
        sq_err = ((f_z - exact_z) ** 2).sum(-1)
        sq_ref = (exact_z ** 2).sum(-1)

        def ratio(mask):
            den = float((w[mask] * sq_ref[mask]).sum())
            return float((w[mask] * sq_err[mask]).sum()) / den if den > 0 else float("nan")

        move = logits - self.start_logits
        move = move - move.mean(-1, keepdim=True)  # a shift of a state's logits changes nothing (softmax)
        p0 = torch.softmax(self.start_logits, -1)
        kl = (p0 * (torch.log_softmax(self.start_logits, -1) - torch.log_softmax(logits, -1))).sum(-1)
        out = {
            "state_cos": _cos(v, exact_state),
            "state_rel_err": float((v - exact_state).norm()) / g_norm,
            "state_rel_err_exact_mu": float((v_exact_mu - exact_state).norm()) / g_norm,
            "mu_err": float((mu - mu_exact).norm()) / g_norm,
            "state_norm": float(v.norm()),
            "exact_state_norm": g_norm,
            "step_cos": _cos(used, exact),
            "f_err_demo": ratio(torch.ones_like(covered)),
            "f_err_covered": ratio(covered),
            "f_err_uncovered": ratio(~covered),
            "demo_coverage": float(w[covered].sum()),
            "logit_rms_move": float(move[states].pow(2).mean().sqrt()),
            "kl_from_start": float(kl[self.demo_obs].mean()),
        }
        if self.horizon is not None:
            out["return_exact"] = finite_horizon_return(self.mdp, pi, int(self.horizon))
        dt = time.perf_counter() - t0
        self.seconds += dt
        counters = {} if trainer is None else {"iteration": trainer.state.iteration, "episodes": trainer.state.episodes,
                                                 "frames": trainer.state.frames}
        self.history.append({**counters, **out, "seconds": dt})
        return out


def _cos(a: torch.Tensor, b: torch.Tensor) -> float:
    den = float(a.norm() * b.norm())
    return float(a @ b) / den if den > 0 else float("nan")
