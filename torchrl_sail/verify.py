"""Check the package's TD estimator against the exact ``grad log d^pi`` of an MDP.

Usage::

    python -m torchrl_sail.verify --mdp FILE [--gamma G] [--transitions N] [--seed S] [--out OUT]
                                  [--behavior-logits-key KEY [--no-weights]]

``FILE`` is a dict saved with ``torch.save``, with ``transition [S, A, S]`` (each ``[s, a]``
row sums to 1), ``initial [S]`` and ``logits [S, A]`` (the policy), and optionally
``terminal [S]`` (bool: an episode ends on entering such a state and restarts
from ``initial``; the estimate and the reference are those of that restart
chain, 0 on terminal states); other keys are ignored. Transitions are collected on-policy by
:class:`~torchrl_sail.tabular.collector.TabularModelCollector` (a TorchRL collector that
steps the model's arrays) with the package's tabular actor, and fed to :class:`~torchrl_sail.objectives.StateDistGradLoss`
(per-transition SGD through the trainer's source and updater, then Polyak
averaging of ``f`` over the second half, centred by the trainer's ``mu`` estimator).
The centred estimate (``f`` minus its mean over the sampled states) is written
to ``OUT`` as a float tensor ``[S, S*A]`` (``theta = logits.flatten()``), and
one JSON line is printed with ``relative_error`` (``||est - ref||_F /
||ref||_F``; for ``gamma < 1`` the reference is that update's exact fixed
point) and ``transitions``. A bad file prints one line and exits with code 2.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import dataclass

import torch

from .modules import make_tabular_actor, make_tabular_grad_net
from .objectives import StateDistGradLoss
from .tabular import ChainError, MDPValidationError, TabularMDP, grad_log_stationary, td_fixed_point
from .utils.io import unreadable_line

__all__ = ["VerifyInputError", "load_mdp_file", "estimate_state_dist_grad", "verify", "main"]


class VerifyInputError(ValueError):
    """The MDP file cannot be verified (missing key, wrong shape, bad chain)."""


def load_mdp_file(path: str) -> tuple[TabularMDP, torch.Tensor, dict]:
    """Read and validate an MDP file: ``(mdp, logits, raw dict)``."""
    if not os.path.exists(path):
        raise VerifyInputError(f"no such file: {path}")
    try:
        raw = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 - any unreadable file is a user error here
        raise VerifyInputError(unreadable_line(path, err)) from None
    if not isinstance(raw, dict):
        raise VerifyInputError(f"{path} must hold a dict, found {type(raw).__name__}")
    for key in ("transition", "initial", "logits"):
        if key not in raw:
            raise VerifyInputError(f"{path} is missing key {key!r} (found {sorted(map(str, raw))})")
        if not isinstance(raw[key], torch.Tensor):
            raise VerifyInputError(f"{key!r} must be a tensor, found {type(raw[key]).__name__}")
    transition = raw["transition"]
    if transition.ndim != 3 or transition.shape[0] != transition.shape[2]:
        raise VerifyInputError(f"'transition' must have shape [S, A, S], got {list(transition.shape)}")
    S, A, _ = transition.shape
    logits = raw["logits"]
    if logits.shape != (S, A):
        raise VerifyInputError(f"'logits' must have shape [S, A] = [{S}, {A}], got {list(logits.shape)}")
    if not logits.is_floating_point() or not torch.isfinite(logits).all():
        raise VerifyInputError("'logits' must be a finite float tensor")
    terminal = raw.get("terminal")
    if terminal is not None and (not isinstance(terminal, torch.Tensor) or terminal.shape != (S,)):
        raise VerifyInputError(f"'terminal' must be a bool tensor of shape [S] = [{S}]")
    try:
        mdp = TabularMDP.from_dense(transition, raw["initial"],
                                    terminal=None if terminal is None else terminal.to(torch.bool))
    except MDPValidationError as err:
        raise VerifyInputError(str(err)) from None
    return mdp, logits.float(), raw


def reference(mdp: TabularMDP, logits: torch.Tensor, gamma: float) -> torch.Tensor:
    """The exact target of the estimator, ``[S, S*A]`` float64."""
    try:
        if gamma >= 1.0:
            return grad_log_stationary(mdp, logits)
        ref = td_fixed_point(mdp, logits, gamma)
    except ChainError as err:
        raise VerifyInputError(f"the policy's chain is not usable: {err}") from None
    return ref


@dataclass
class Estimate:
    """What :func:`estimate_state_dist_grad` returns: the centred estimate, its budget and time."""

    centred: torch.Tensor  # [S, P]
    transitions: int
    seconds: float


def estimate_state_dist_grad(
    mdp: TabularMDP,
    logits: torch.Tensor,
    *,
    gamma: float = 1.0,
    transitions: int = 1_000_000,
    seed: int = 0,
    num_envs: int = 64,
    lr: float = 0.05,
    average_from: float = 0.5,
    average_every: int = 4,
    behavior_logits: torch.Tensor | None = None,
    weighting: dict | None = None,
) -> Estimate:
    """Learn ``f`` on-policy with the trainer's pieces and return it centred.

    The transitions come from a
    :class:`~torchrl_sail.tabular.collector.TabularModelCollector` (the batches of a
    TorchRL ``Collector`` over :class:`~torchrl_sail.tabular.TabularEnv`, stepped on the
    model's arrays) through the trainer's
    :class:`~torchrl_sail.trainer.OnPolicySource` (restart-linked, so MDPs
    with terminal states are handled as the restart chain), in batches of
    ``average_every`` steps of each of the ``num_envs`` envs; each batch is one
    :class:`~torchrl_sail.updaters.SequentialTabularTD` call. After the
    ``average_from`` fraction of the budget the table is Polyak-averaged after
    every batch (snapshots must be closer than the ``1 / lr`` visits a
    constant-step TD iterate remembers, or averaging removes little noise), and
    centred by :class:`~torchrl_sail.updaters.StateDistMean` over the states
    sampled in that phase (each transition's next state).

    With ``behavior_logits`` the transitions come from that policy and are
    weighted by :class:`~torchrl_sail.data.OffPolicyWeights` (keyword
    arguments from ``weighting``; ``{"mode": "none"}`` turns them off), applied
    to each collector batch before linking; the centring then weights each
    transition's next state by the same weight, as the replay trainer does
    (see :class:`~torchrl_sail.trainer.EpisodeReplaySource`).
    """
    with torch.random.fork_rng(devices=[]):  # seeded sampling without touching the caller's RNG
        torch.manual_seed(seed)
        return _estimate(mdp, logits, gamma, transitions, seed, num_envs, lr, average_from, average_every,
                         behavior_logits, weighting)


def _estimate(mdp, logits, gamma, transitions, seed, num_envs, lr, average_from, average_every, behavior_logits,
              weighting) -> Estimate:
    from .tabular.collector import TabularModelCollector
    from .trainer import OnPolicySource
    from .updaters import SequentialTabularTD, StateDistMean

    S, A = mdp.num_states, mdp.num_actions
    actor = make_tabular_actor(S, A, logits)
    f = make_tabular_grad_net(S, S * A)
    loss = StateDistGradLoss(f, actor, gamma=gamma)
    behavior = actor if behavior_logits is None else make_tabular_actor(S, A, behavior_logits)
    weigher = None
    if behavior_logits is not None:
        from .data import OffPolicyWeights

        weigher = OffPolicyWeights(actor, carry=True, **(weighting or {}))
        loss.set_keys(weight=weigher.out_key)
    updater = SequentialTabularTD(loss, lr=lr)
    frames_per_batch = num_envs * average_every
    n_batches = max(1, -(-transitions // frames_per_batch))
    start_avg = int(n_batches * average_from)
    table = f.module.table.data
    avg = torch.zeros_like(table, dtype=torch.float64)
    states, weights = [], []
    t0 = time.perf_counter()
    collector = TabularModelCollector(mdp, behavior, num_envs=num_envs, frames_per_batch=frames_per_batch,
                                      max_steps=None, total_frames=n_batches * frames_per_batch, seed=seed,
                                      postproc=weigher)
    source = OnPolicySource(collector, episodes_per_iteration=None, first_state="restart")
    try:
        for i in range(n_batches):
            for part in source.iteration():
                updater(part.transitions)
                if i >= start_avg:
                    avg += (table.double() - avg) / (i - start_avg + 1)
                    states.append(part.transitions.get("next").select("observation"))
                    if weigher is not None:
                        weights.append(part.transitions.get(weigher.out_key))
    finally:
        collector.shutdown()
    seconds = time.perf_counter() - t0
    averaged = make_tabular_grad_net(S, S * A)
    averaged.module.table.data.copy_(avg)
    mean = StateDistMean(averaged).mean(torch.cat(states), torch.cat(weights) if weights else None)
    centred = avg - mean.double()
    centred[mdp.terminal.to(torch.bool)] = 0.0  # never occupied in the restart chain: no gradient there
    return Estimate(centred=centred.float(), transitions=n_batches * frames_per_batch, seconds=seconds)


def verify(
    path: str,
    *,
    gamma: float = 1.0,
    transitions: int = 1_000_000,
    seed: int = 0,
    out: str | None = None,
    behavior_logits_key: str | None = None,
    weighting: dict | None = None,
) -> dict:
    """Run the check on ``path``; write the estimate to ``out``; return the JSON record."""
    if not 0.0 <= gamma <= 1.0:
        raise VerifyInputError(f"--gamma must lie in [0, 1], got {gamma}")
    if transitions <= 0:
        raise VerifyInputError(f"--transitions must be positive, got {transitions}")
    mdp, logits, raw = load_mdp_file(path)
    behavior = None
    if behavior_logits_key is not None:
        if behavior_logits_key not in raw:
            raise VerifyInputError(f"{path} has no key {behavior_logits_key!r} for the behaviour logits (found {sorted(map(str, raw))})")
        behavior = raw[behavior_logits_key]
        if not isinstance(behavior, torch.Tensor) or behavior.shape != logits.shape:
            raise VerifyInputError(
                f"{behavior_logits_key!r} must be a tensor of shape [S, A] = {list(logits.shape)}, "
                f"got {list(behavior.shape) if isinstance(behavior, torch.Tensor) else type(behavior).__name__}"
            )
        if not behavior.is_floating_point() or not torch.isfinite(behavior).all():
            raise VerifyInputError(f"{behavior_logits_key!r} must be a finite float tensor")
        behavior = behavior.float()
        try:  # the behaviour policy must visit every non-terminal state too
            from .tabular import stationary_distribution

            d_mu = stationary_distribution(mdp, behavior)
            if (d_mu[~mdp.terminal.to(torch.bool)] < 1e-12).any():
                raise ChainError("some non-terminal state is never visited by the behaviour policy")
        except ChainError as err:
            raise VerifyInputError(f"the behaviour policy's chain is not usable: {err}") from None
    ref = reference(mdp, logits, gamma)
    est = estimate_state_dist_grad(mdp, logits, gamma=gamma, transitions=transitions, seed=seed,
                                   behavior_logits=behavior, weighting=weighting)
    err = (est.centred.double() - ref).norm() / ref.norm().clamp_min(1e-300)
    if out:
        from .utils.io import atomic_torch_save

        atomic_torch_save(est.centred, out)
    return {
        "relative_error": float(err),
        "transitions": est.transitions,
        "gamma": gamma,
        "states": mdp.num_states,
        "actions": mdp.num_actions,
        "seed": seed,
        "seconds": round(est.seconds, 3),
        "out": out,
        "off_policy": behavior_logits_key is not None,
        "weights": None if behavior_logits_key is None else (weighting or {}).get("mode", "trace"),
    }


def main(argv: list[str] | None = None) -> int:
    """The command line; process-wide settings (one torch thread) are made by ``__main__`` only."""
    parser = argparse.ArgumentParser(
        prog="python -m torchrl_sail.verify",
        description="Check the package's TD estimator of grad log d^pi against the exact gradient of a small "
                    "MDP: collect transitions with the policy, learn f with StateDistGradLoss, and print one JSON "
                    "line with relative_error = ||estimate - exact||_F / ||exact||_F (and the budget, seed, time).",
        epilog="The MDP file: a torch.save'd dict with transition [S, A, S] (rows sum to 1), initial [S], "
               "logits [S, A] and optionally terminal [S] (bool: episodes end there and restart from initial). "
               "A bad file prints one line and exits with code 2. Example: python -m torchrl_sail.verify "
               "--mdp mdp.pt --transitions 200000")
    parser.add_argument("--mdp", required=True, metavar="FILE",
                        help="the MDP and policy: a torch.save'd dict with transition, initial, logits (see below)")
    parser.add_argument("--gamma", type=float, default=1.0,
                        help="discount of the TD update in [0, 1]: 1 estimates grad log d^pi itself (the paper's "
                             "eq. 5), < 1 the discounted update's exact fixed point (eq. 6) (default: 1.0)")
    parser.add_argument("--transitions", type=int, default=1_000_000, metavar="N",
                        help="transitions to learn from (default: 1000000)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the collected transitions (default: 0)")
    parser.add_argument("--out", default=None, metavar="FILE",
                        help="also write the centred estimate, a float tensor [S, S*A], to FILE (default: none)")
    parser.add_argument("--behavior-logits-key", default=None, metavar="KEY",
                        help="learn off-policy: collect with the policy whose [S, A] logits are the file's entry "
                             "KEY, importance-weighted towards logits (default: on-policy)")
    parser.add_argument("--no-weights", action="store_true",
                        help="off-policy without importance weights (biased; for comparison)")
    parser.add_argument("--weight-mode", default="trace", choices=["trace", "rho"],
                        help="off-policy weights: trace (emphatic trace times truncated rho) or rho (truncated "
                             "rho alone) (default: trace)")
    parser.add_argument("--truncation", type=float, default=None, metavar="C",
                        help="c, the truncation of the importance ratio rho (default: 10)")
    parser.add_argument("--beta", type=float, default=None, help="decay of the emphatic trace (default: 0.9)")
    parser.add_argument("--trace-clip", type=float, default=None, help="upper clip of the trace F (default: 10)")
    args = parser.parse_args(argv)
    weighting = {"mode": "none" if args.no_weights else args.weight_mode}
    for name in ("truncation", "beta", "trace_clip"):
        if getattr(args, name) is not None:
            weighting[name] = getattr(args, name)
    if args.behavior_logits_key is None and (args.no_weights or len(weighting) > 1):
        print("error: --no-weights and the weight options need --behavior-logits-key", file=sys.stderr)
        return 2
    try:
        record = verify(args.mdp, gamma=args.gamma, transitions=args.transitions, seed=args.seed, out=args.out,
                        behavior_logits_key=args.behavior_logits_key, weighting=weighting)
    except VerifyInputError as err:
        print("error: " + " ".join(str(err).split()), file=sys.stderr)  # always one line
        return 2
    print(json.dumps(record))
    return 0


if __name__ == "__main__":
    torch.set_num_threads(1)  # tiny tabular ops: one thread is fastest
    sys.exit(main())
