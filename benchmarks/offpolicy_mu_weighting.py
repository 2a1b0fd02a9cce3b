"""Which weighting of the behaviour data centres an off-policy ``f_w`` best?

Off-policy SAIL learns ``f_w ~ grad_theta log d^pi`` from behaviour-policy
transitions ``(s_t, a_t, s_{t+1})``, each weighted by ``w_t = F_t * min(c, rho_t)``
(:class:`torchrl_sail.data.OffPolicyWeights`). The learned ``f`` is then
centred, ``f - mu`` with ``mu = E_{d^pi}[f]`` estimated from the same data.
Three estimates of ``d^pi`` from the behaviour stream are compared:

* ``cur_w``:  current state ``s_t`` weighted by ``w_t``   (the replay trainer before this measurement)
* ``next_w``: next state ``s_{t+1}`` weighted by ``w_t``  (``verify`` and, since, the replay trainer)
* ``cur_F``:  current state ``s_t`` weighted by ``F_t``   (no ``rho``)

and, as the floor, ``exact``: centring with the true ``d^pi``
(``tabular.stationary_distribution``). All four centre ONE learned table, so
per run the differences between them are paired (same TD noise).

The learning loop follows ``torchrl_sail.verify.estimate_state_dist_grad``:
a TorchRL ``Collector`` over ``TabularEnv`` with the behaviour actor,
``OffPolicyWeights(target, carry=True)`` (defaults: trace, c=10, beta=0.9,
trace_clip=10), the per-transition tabular TD update, Polyak averaging of the
table every ``--average-every`` steps over the second half, and the weighted
visit counts accumulated over that same half. Reported per centring: the
relative error ``||f_centred - ref||_F / ||ref||_F`` against
``tabular.grad_log_stationary``, mean and spread over collection seeds.

Usage::

    python benchmarks/offpolicy_mu_weighting.py [--quick] [--transitions N] [--seeds 0 1 2] ...
"""
from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run as `python benchmarks/<name>.py` from a checkout
    sys.path.insert(0, str(ROOT))

import torch  # noqa: E402

from torchrl_sail.data import OffPolicyWeights  # noqa: E402
from torchrl_sail.modules import make_tabular_actor, make_tabular_grad_net  # noqa: E402
from torchrl_sail.objectives import StateDistGradLoss  # noqa: E402
from torchrl_sail.tabular import TabularEnv, grad_log_stationary, random_mdp, stationary_distribution  # noqa: E402

CENTRINGS = ("exact", "cur_w", "next_w", "cur_F")


def make_updater(loss: StateDistGradLoss, lr: float):
    """``(updater, name)``: the package's per-transition tabular TD."""
    from torchrl_sail.updaters import SequentialTabularTD

    return SequentialTabularTD(loss, lr=lr), "SequentialTabularTD"


def behaviour_logits(target: torch.Tensor, sigma: float, seed: int) -> torch.Tensor:
    """``target + sigma * N(0, 1)``; one noise draw per seed, scaled by sigma (near/far share a direction)."""
    noise = torch.randn(target.shape, generator=torch.Generator().manual_seed(10_000 + seed))
    return target + sigma * noise


def truncation_bias(mdp, target, behaviour, d_pi, c: float) -> dict:
    """TV from d^pi of each weighting's limit if F_t were the exact ratio d^pi/d^mu: the bias of truncating rho alone.

    cur_w -> d^pi(s) k(s) with k(s) = sum_a min(c mu(a|s), pi(a|s)); next_w -> sum_{s,a} d^pi(s) min(c mu, pi) P(s'|s,a);
    cur_F -> d^pi exactly (no rho).
    """
    pi, mu = target.double().softmax(-1), behaviour.double().softmax(-1)
    m = torch.minimum(c * mu, pi)  # mu(a|s) * min(c, rho(s, a))
    P = mdp.dense_transition(torch.float64)
    cur = d_pi * m.sum(-1)
    nxt = torch.einsum("s,sa,sap->p", d_pi, m, P)
    return {k: float(0.5 * (v / v.sum() - d_pi).abs().sum()) for k, v in (("cur_w", cur), ("next_w", nxt))}


def one_run(mdp, target, behaviour, *, ref, d_pi, seed, transitions, lr, num_envs, steps_per_batch,
            average_from, average_every) -> dict:
    """Learn ``f`` off-policy once; return each centring's relative error (and diagnostics)."""
    from torchrl.collectors import Collector

    torch.manual_seed(seed)
    S, A = mdp.num_states, mdp.num_actions
    env = TabularEnv(mdp, num_envs=num_envs, seed=seed)
    actor = make_tabular_actor(S, A, target)
    f = make_tabular_grad_net(S, S * A)
    loss = StateDistGradLoss(f, actor, gamma=1.0)
    weigher = OffPolicyWeights(actor, carry=True)
    loss.set_keys(weight=weigher.out_key)
    update, api = make_updater(loss, lr)
    behaviour_actor = make_tabular_actor(S, A, behaviour)

    frames_per_batch = num_envs * steps_per_batch
    n_batches = max(1, -(-transitions // frames_per_batch))
    start_avg = int(n_batches * average_from)
    table = f.module.table.data
    avg = torch.zeros_like(table, dtype=torch.float64)
    visits = {k: torch.zeros(S, dtype=torch.float64) for k in ("cur_w", "next_w", "cur_F")}
    n_avg = 0
    t0, c0 = time.perf_counter(), time.process_time()
    collector = Collector(env, behaviour_actor, frames_per_batch=frames_per_batch,
                          total_frames=n_batches * frames_per_batch)
    try:
        for i, batch in enumerate(collector):
            batch = weigher(batch)
            if i == 0:
                before = table.clone()
                update(batch)
                if torch.equal(before, table):
                    raise RuntimeError("the TD update did not change f.module.table: the benchmark reads the wrong table")
                continue
            if i < start_avg:
                update(batch)
                continue
            for chunk in batch.split(average_every, dim=-1):
                update(chunk)
                n_avg += 1
                avg += (table.double() - avg) / n_avg
            w = batch.get(weigher.out_key).reshape(-1).double()
            # F_t = w_t / min(c, rho_t); ratios() is stateless (the trace state is untouched)
            r = weigher.ratios(batch).reshape(-1).double().clamp_max(weigher.truncation)
            F = w / r
            if not bool(((F > 1.0 - weigher.beta - 1e-4) & (F < (weigher.trace_clip or float("inf")) + 1e-3)).all()):
                raise RuntimeError("recovered F_t outside [1 - beta, trace_clip]: w / min(c, rho) is not the trace")
            s = batch.get("observation").reshape(-1)
            sn = batch.get(("next", "observation")).reshape(-1)
            visits["cur_w"] += torch.bincount(s, weights=w, minlength=S)
            visits["next_w"] += torch.bincount(sn, weights=w, minlength=S)
            visits["cur_F"] += torch.bincount(s, weights=F, minlength=S)
    finally:
        collector.shutdown()
        torch.set_num_threads(1)
    seconds, cpu_seconds = time.perf_counter() - t0, time.process_time() - c0
    if n_avg == 0:
        raise RuntimeError("no averaging phase: raise --transitions or lower --average-from")

    ref_norm = ref.norm()
    dists = {"exact": d_pi, **{k: v / v.sum() for k, v in visits.items()}}
    out = {"seconds": seconds, "cpu_seconds": cpu_seconds, "transitions": n_batches * frames_per_batch, "api": api}
    mu_exact = d_pi @ avg
    for k, d in dists.items():
        mu = d @ avg
        out[k] = float((avg - mu - ref).norm() / ref_norm)              # the relative error of the centred f
        out[f"tv_{k}"] = float(0.5 * (d - d_pi).abs().sum())             # how far the weighting is from d^pi
        out[f"mu_{k}"] = float((mu - mu_exact).norm() * S ** 0.5 / ref_norm)  # the centring's own share of the error
    return out


def fmt(xs: list[float]) -> str:
    m = statistics.fmean(xs)
    sd = statistics.stdev(xs) if len(xs) > 1 else 0.0
    return f"{100 * m:.2f} ± {100 * sd:.2f}"


def sh(cmd: str) -> str:
    try:
        return subprocess.run(cmd, shell=True, capture_output=True, text=True, timeout=10).stdout.strip()
    except Exception as err:  # noqa: BLE001 - info only
        return f"({err})"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--states", type=int, default=10)
    p.add_argument("--actions", type=int, default=3)
    p.add_argument("--mdp-seeds", type=int, nargs="+", default=[0, 1])
    p.add_argument("--sigmas", type=float, nargs="+", default=[1.0, 2.0], help="behaviour = target + N(0, sigma^2)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="collection seeds per setting")
    p.add_argument("--transitions", type=int, default=1_000_000)
    p.add_argument("--lr", type=float, default=0.01)
    p.add_argument("--num-envs", type=int, default=256, help="verify uses 64; 256 halves the collector's cost")
    p.add_argument("--steps-per-batch", type=int, default=250)
    p.add_argument("--average-from", type=float, default=0.5)
    p.add_argument("--average-every", type=int, default=1,
                   help="env steps between snapshots (256 envs x 1 = verify's 64 x 4 transitions per snapshot)")
    p.add_argument("--quick", action="store_true", help="one MDP, one sigma, one seed, 100k transitions")
    p.add_argument("--json", default=None, help="also write every run's record to this file")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    if args.quick:
        args.mdp_seeds, args.sigmas, args.seeds, args.transitions = args.mdp_seeds[:1], args.sigmas[:1], args.seeds[:1], 100_000

    model = sh("lscpu | grep -m1 'Model name'").split(":", 1)[-1].strip() or platform.processor()
    print(f"machine: {model}")
    print(f"uptime: {sh('uptime')}")
    print(f"torch {torch.__version__}, threads {torch.get_num_threads()}; command: python {' '.join(sys.argv)}")
    print(f"{args.states} states, {args.actions} actions, {args.transitions:,} transitions per run, lr {args.lr}, "
          f"{args.num_envs} envs x {args.steps_per_batch} steps per batch, average over the last "
          f"{1 - args.average_from:.0%} every {args.average_every} steps\n", flush=True)

    records = []
    t_all, c_all = time.perf_counter(), time.process_time()
    for ms in args.mdp_seeds:
        mdp, target = random_mdp(args.states, args.actions, seed=ms)
        ref = grad_log_stationary(mdp, target)
        d_pi = stationary_distribution(mdp, target, require_positive=True)
        for sigma in args.sigmas:
            behaviour = behaviour_logits(target, sigma, ms)
            d_mu = stationary_distribution(mdp, behaviour, require_positive=True)
            max_rho = float((target.softmax(-1) / behaviour.softmax(-1)).max())
            max_ratio = float((d_pi / d_mu).max())
            tb = truncation_bias(mdp, target, behaviour, d_pi, OffPolicyWeights(make_tabular_actor(
                args.states, args.actions, target)).truncation)
            for seed in args.seeds:
                rec = one_run(mdp, target, behaviour, ref=ref, d_pi=d_pi, seed=seed, transitions=args.transitions,
                              lr=args.lr, num_envs=args.num_envs, steps_per_batch=args.steps_per_batch,
                              average_from=args.average_from, average_every=args.average_every)
                rec.update(mdp_seed=ms, sigma=sigma, seed=seed, max_rho=max_rho, max_state_ratio=max_ratio,
                           tvbias_cur_w=tb["cur_w"], tvbias_next_w=tb["next_w"])
                records.append(rec)
                print("run " + json.dumps({k: (round(v, 5) if isinstance(v, float) else v) for k, v in rec.items()}),
                      flush=True)
    total, cpu = time.perf_counter() - t_all, time.process_time() - c_all
    print(f"\nTD update: {records[0]['api']}; {len(records)} runs, wall {total:.0f} s, CPU {cpu:.0f} s "
          f"({cpu / len(records):.1f} s CPU per run); uptime now: {sh('uptime')}\n")

    settings = sorted({(r["mdp_seed"], r["sigma"]) for r in records})
    n = len(args.seeds)
    print(f"Relative error of the centred f, % (mean ± sd over {n} collection seed(s)):\n")
    print("| MDP seed | sigma | max rho | max d^pi/d^mu | exact (floor) | cur_w (trainer) | next_w (verify) | cur_F |")
    print("|---|---|---|---|---|---|---|---|")
    for ms, sg in settings:
        rs = [r for r in records if (r["mdp_seed"], r["sigma"]) == (ms, sg)]
        cells = " | ".join(fmt([r[k] for r in rs]) for k in CENTRINGS)
        print(f"| {ms} | {sg:g} | {rs[0]['max_rho']:.1f} | {rs[0]['max_state_ratio']:.2f} | {cells} |")

    print("\nCentring's own share, ||mu_hat - mu_exact|| * sqrt(S) / ||ref||, % (mean ± sd);"
          " total-variation distance of the weighting from d^pi, % (mean); and the TV that truncating rho at c\n"
          "alone would give with an exact state ratio (computed exactly; 0 for cur_F):\n")
    print("| MDP seed | sigma | mu cur_w | mu next_w | mu cur_F | TV cur_w | TV next_w | TV cur_F "
          "| trunc. bias TV cur_w | trunc. bias TV next_w |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for ms, sg in settings:
        rs = [r for r in records if (r["mdp_seed"], r["sigma"]) == (ms, sg)]
        mus = " | ".join(fmt([r[f"mu_{k}"] for r in rs]) for k in CENTRINGS[1:])
        tvs = " | ".join(f"{100 * statistics.fmean([r[f'tv_{k}'] for r in rs]):.2f}" for k in CENTRINGS[1:])
        print(f"| {ms} | {sg:g} | {mus} | {tvs} | {100 * rs[0]['tvbias_cur_w']:.2f} "
              f"| {100 * rs[0]['tvbias_next_w']:.2f} |")

    print("\nPaired differences (same learned table), error(x) - error(cur_w), percentage points, per seed:\n")
    print("| MDP seed | sigma | next_w - cur_w | cur_F - cur_w |")
    print("|---|---|---|---|")
    for ms, sg in settings:
        rs = [r for r in records if (r["mdp_seed"], r["sigma"]) == (ms, sg)]
        cols = []
        for k in ("next_w", "cur_F"):
            diffs = [100 * (r[k] - r["cur_w"]) for r in rs]
            cols.append(", ".join(f"{d:+.2f}" for d in diffs))
        print(f"| {ms} | {sg:g} | {cols[0]} | {cols[1]} |")
    if args.json:
        Path(args.json).write_text(json.dumps(records, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
