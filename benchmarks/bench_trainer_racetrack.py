"""Racetrack SAIL through the trainer vs a plain-torch loop of the same algorithm.

Both start from the supervised policy and run Algorithm 1 with the paper's
setting (20 parallel episodes per iteration, per-transition SGD lr 0.1 on a
dense 7426 x 37130 f, RMSprop lr 0.01 on the policy):

* ``trainer``: the package's pieces as ``sail domain=racetrack algo=sail`` builds
  them: a ``ResumableCollector`` over the batched :class:`TabularEnv` in an
  ``OnPolicySource`` (restart link), ``SequentialTabularTD`` on
  ``StateDistGradLoss``, ``StateDistMean``, ``SAILLoss``, ``SAILStep``, ``SAILTrainer``.
* ``plain``: the same math in plain torch: env stepping on the model's
  successor arrays, a Python loop of row updates, the closed-form policy
  gradient, the same optimiser. No TensorDict, no TorchRL.

Each variant first runs ``--warmup`` untimed iterations (first touches of the 1.1 GB table's
pages and the TD's one-time check of each row it meets are start-up costs, at most about
0.5 s in a whole run), then each round runs ``--chunk`` iterations of each variant
(alternating), continuing its own run. Printed: iterations/s and env steps/s, and their
ratio to plain.

Run: ``python benchmarks/bench_trainer_racetrack.py [--quick]``.
"""
from __future__ import annotations

import argparse
import time

import _common  # noqa: F401
import torch
from _common import machine_line
from tensordict import TensorDict

from torchrl_sail.baselines import tabular_supervised_logits
from torchrl_sail.domains.racetrack import build_racetrack, oracle_demonstrations
from torchrl_sail.modules import make_tabular_actor, make_tabular_grad_net
from torchrl_sail.objectives import SAILLoss, StateDistGradLoss
from torchrl_sail.tabular.collector import TabularModelCollector
from torchrl_sail.trainer import OnPolicySource, ResumableCollector, SAILStep, SAILTrainer
from torchrl_sail.updaters import SequentialTabularTD, StateDistMean


class PlainSAIL:
    """Algorithm 1 on a tabular MDP in plain torch (the benchmark's reference)."""

    def __init__(self, mdp, logits0, demo_s, demo_a, *, n_envs=20, steps=5, td_lr=0.1, policy_lr=0.01,
                 max_steps=500, seed=0):
        self.succ, self.cdf = mdp.successors, mdp.probs.float().cumsum(-1)
        self.cdf[..., -1] = 1 + 1e-6
        self.terminal = mdp.terminal
        self.start = int(mdp.initial.argmax())
        S, A = logits0.shape
        self.S, self.A = S, A
        self.table = torch.zeros(S, S * A)
        self.logits = logits0.clone().requires_grad_(True)
        self.opt = torch.optim.RMSprop([self.logits], lr=policy_lr)
        self.demo_s, self.demo_a = demo_s, demo_a
        self.n, self.steps, self.td_lr, self.max_steps = n_envs, steps, td_lr, max_steps
        self.state = torch.full((n_envs,), self.start)
        self.count = torch.zeros(n_envs, dtype=torch.long)
        self.gen = torch.Generator().manual_seed(seed)
        self.frames = 0

    def iteration(self):
        done_eps, sampled = 0, []
        while done_eps < self.n:
            s_hist, a_hist, n_hist = [], [], []
            with torch.no_grad():
                probs = torch.softmax(self.logits, -1)
                for _ in range(self.steps):
                    s = self.state
                    a = torch.multinomial(probs[s], 1, generator=self.gen).squeeze(-1)
                    k = (torch.rand(self.n, generator=self.gen)[:, None] >= self.cdf[s, a]).sum(-1)
                    nxt = self.succ[s, a, k]
                    self.count += 1
                    term = self.terminal[nxt]
                    done = term | (self.count >= self.max_steps)
                    reset = torch.where(done, torch.full_like(nxt, self.start), nxt)
                    # wrap: a terminating step leads to the reset state
                    s_hist.append(s)
                    a_hist.append(a)
                    n_hist.append(torch.where(term, reset, nxt))
                    self.state = reset
                    self.count = torch.where(done, torch.zeros_like(self.count), self.count)
                    done_eps += int(done.sum())
                ss = torch.stack(s_hist, 1).reshape(-1).tolist()  # env-major, time-ordered
                aa = torch.stack(a_hist, 1).reshape(-1).tolist()
                nn_ = torch.stack(n_hist, 1).reshape(-1).tolist()
                A, c, T = self.A, self.td_lr, self.table
                G = -probs
                for s, a, sn in zip(ss, aa, nn_):
                    row = T[sn]
                    if s != sn:  # (a self-loop keeps the row: 1 - c + c * gamma = 1)
                        row.mul_(1 - c).add_(T[s], alpha=c)
                    blk = row[s * A:(s + 1) * A]
                    blk.add_(G[s], alpha=c)
                    blk[a] += c
                sampled.append(torch.tensor(ss))
                self.frames += len(ss)
        with torch.no_grad():
            mu = self.table[torch.cat(sampled)].mean(0)
            direction = self.table[self.demo_s].mean(0) - mu
        logp = torch.log_softmax(self.logits[self.demo_s], -1).gather(-1, self.demo_a[:, None]).mean()
        loss = -logp - (direction * self.logits.flatten()).sum()
        self.opt.zero_grad()
        loss.backward()
        self.opt.step()


class TunedPlainSAIL(PlainSAIL):
    """:class:`PlainSAIL` with every speed-up the package's own pieces have, still plain torch.

    Env stepping: actions by inverse CDF of the visited rows' softmax (no
    ``multinomial``), both draws from one ``rand`` call. TD: the tricks of
    ``SequentialTabularTD`` (Python lists, one cached row view per state, one
    ``lerp_`` per transition for gamma = 1, self-loops skipped, the score added as
    one pre-scaled ``A``-wide block of the flat table). ``mu`` and the
    demonstrations' mean of ``f`` by ``embedding_bag`` (no gathered rows), each distinct
    state read once with its count as weight (as ``TabularGradNet.weighted_mean``).
    """

    def td_update(self, ss, aa, nn_, logits, row=None) -> None:
        """Eq. 5 per transition, in order, on the table (gamma = 1, lr ``td_lr``)."""
        T, A, c = self.table, self.A, self.td_lr
        flat, P = T.view(-1), T.shape[1]
        row = row or (lambda i: T[i])
        vals = -torch.softmax(logits[ss], -1)
        vals[torch.arange(ss.numel()), aa] += 1.0
        vals *= c
        offsets = (nn_ * P + ss * A).tolist()
        for si, ni, o, v in zip(ss.tolist(), nn_.tolist(), offsets, vals.unbind(0)):
            if si != ni:
                row(ni).lerp_(row(si), c)
            flat[o:o + A].add_(v)

    def _mean_rows(self, idx: torch.Tensor) -> torch.Tensor:
        rows, counts = torch.unique(idx, return_counts=True)  # each distinct row read once
        bag = torch.nn.functional.embedding_bag(rows, self.table, torch.zeros(1, dtype=torch.long), mode="sum",
                                                per_sample_weights=counts.to(self.table.dtype))[0]
        return bag / idx.numel()

    def iteration(self):
        done_eps, sampled = 0, []
        T = self.table
        rows: dict[int, torch.Tensor] = {}

        def row(i):
            r = rows.get(i)
            if r is None:
                r = rows[i] = T[i]
            return r

        with torch.no_grad():
            logits = self.logits.detach()
            while done_eps < self.n:
                s_hist, a_hist, n_hist = [], [], []
                for _ in range(self.steps):
                    s = self.state
                    cdf = torch.softmax(logits[s], -1).cumsum_(-1)
                    cdf[:, -1] = 1 + 1e-6
                    u = torch.rand(self.n, 2, generator=self.gen)
                    a = (u[:, :1] >= cdf).sum(-1)
                    k = (u[:, 1:] >= self.cdf[s, a]).sum(-1)
                    nxt = self.succ[s, a, k]
                    self.count += 1
                    term = self.terminal[nxt]
                    done = term | (self.count >= self.max_steps)
                    reset = torch.where(done, self.start, nxt)
                    s_hist.append(s)
                    a_hist.append(a)
                    n_hist.append(torch.where(term, reset, nxt))  # the restart link
                    self.state = reset
                    self.count.masked_fill_(done, 0)
                    done_eps += int(done.sum())
                ss = torch.stack(s_hist, 1).reshape(-1)  # env-major, time-ordered
                aa = torch.stack(a_hist, 1).reshape(-1)
                nn_ = torch.stack(n_hist, 1).reshape(-1)
                self.td_update(ss, aa, nn_, logits, row)
                sampled.append(ss)
                self.frames += ss.numel()
            direction = self._mean_rows(self.demo_s) - self._mean_rows(torch.cat(sampled))
        logp = torch.log_softmax(self.logits[self.demo_s], -1).gather(-1, self.demo_a[:, None]).mean()
        loss = -logp - (direction * self.logits.flatten()).sum()
        self.opt.zero_grad()
        loss.backward()
        self.opt.step()


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--chunk", type=int, default=50)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--warmup", type=int, default=20, help="untimed iterations per variant first")
    args = parser.parse_args()
    torch.set_num_threads(1)
    chunk, rounds, warmup = (10, 2, 2) if args.quick else (args.chunk, args.rounds, args.warmup)
    from types import SimpleNamespace

    rt, oracle = build_racetrack(SimpleNamespace(track={"max_steps": 500}, oracle_gamma=0.99))
    demos = oracle_demonstrations(rt, oracle, 100, 0)
    S, A = rt.mdp.num_states, rt.num_actions
    logits0 = tabular_supervised_logits(demos, S, A, logit_scale=10.0)  # the racetrack's default start

    def make_trainer(collector_kind: str):
        actor, f = make_tabular_actor(S, A, logits0), make_tabular_grad_net(S, S * A)
        objective = SAILLoss(actor, f, state_dist_mean=StateDistMean(f))
        td_loss = StateDistGradLoss(f, actor)
        step = SAILStep(SequentialTabularTD(td_loss, lr=0.1), objective,
                        torch.optim.RMSprop(objective.parameters(), lr=0.01), demos, grad_net=f)
        if collector_kind == "model":
            collector = TabularModelCollector(rt.mdp, actor, num_envs=20, frames_per_batch=20 * 5, max_steps=500, seed=0)
        else:
            collector = ResumableCollector(rt.make_env(num_envs=20, seed=0), actor, frames_per_batch=20 * 5,
                                           total_frames=-1)
        return SAILTrainer(OnPolicySource(collector, episodes_per_iteration=20, transition_keys=td_loss.in_keys),
                           step, iterations=10**9)

    # the tuned reference must compute our update: one batch of transitions through both TD rules
    check = TunedPlainSAIL(rt.mdp, logits0, demos["observation"], demos["action"])
    gen = torch.Generator().manual_seed(1)
    ss, aa = torch.randint(0, 40, (300,), generator=gen), torch.randint(0, A, (300,), generator=gen)
    nn_ = torch.where(torch.rand(300, generator=gen) < 0.2, ss, torch.randint(0, 40, (300,), generator=gen))
    check.table.normal_(generator=gen)
    ours_actor, ours_f = make_tabular_actor(S, A, logits0), make_tabular_grad_net(S, S * A)
    with torch.no_grad():
        ours_f.module.table.copy_(check.table)
    SequentialTabularTD(StateDistGradLoss(ours_f, ours_actor), lr=0.1)(
        TensorDict({"observation": ss, "action": aa, "next": {"observation": nn_}}, [300]))
    check.td_update(ss, aa, nn_, logits0)
    diff = (check.table - ours_f.module.table.detach()).abs().max().item()
    print(f"agreement: tuned plain TD vs SequentialTabularTD on 300 transitions, max difference {diff:.1e}")
    if diff > 1e-5:
        raise SystemExit("the tuned reference computes a different update")

    runners = {
        "trainer (collector=model, default)": make_trainer("model"),
        "trainer (collector=torchrl)": make_trainer("torchrl"),
        "plain torch, tuned (reference)": TunedPlainSAIL(rt.mdp, logits0, demos["observation"], demos["action"]),
        "plain torch, simple": PlainSAIL(rt.mdp, logits0, demos["observation"], demos["action"]),
    }
    rates = {name: {"it": [], "steps": []} for name in runners}

    def frames(r):
        return r.state.frames if isinstance(r, SAILTrainer) else r.frames

    def run(name):
        r = runners[name]
        f0, t0 = frames(r), time.perf_counter()
        for _ in range(chunk):
            r.run_iteration() if isinstance(r, SAILTrainer) else r.iteration()
        dt = time.perf_counter() - t0
        rates[name]["it"].append(chunk / dt)
        rates[name]["steps"].append((frames(r) - f0) / dt)

    print(machine_line())
    names = list(runners)
    for name in names:
        for _ in range(warmup):
            runners[name].run_iteration() if isinstance(runners[name], SAILTrainer) else runners[name].iteration()
    for r in range(rounds):
        for name in (names if r % 2 == 0 else names[::-1]):
            run(name)
    ref = "plain torch, tuned (reference)"
    print(f"\nracetrack SAIL, {warmup} warm-up iterations, then {rounds} rounds x {chunk} iterations per variant "
          "(medians; alternated)")
    print(f"{'variant':<38}{'iterations/s':>14}{'env steps/s':>14}{'it/s vs ref':>13}{'steps/s vs ref':>16}")
    med = {n: {k: sorted(v)[len(v) // 2] for k, v in d.items()} for n, d in rates.items()}
    for n in names:
        print(f"{n:<38}{med[n]['it']:>14.1f}{med[n]['steps']:>14,.0f}"
              f"{med[n]['it'] / med[ref]['it']:>12.2f}x{med[n]['steps'] / med[ref]['steps']:>15.2f}x")
    print("per-round iterations/s:", {n: [round(x, 1) for x in d["it"]] for n, d in rates.items()})
    for n in names[:2]:
        print(f"time split of {n} (s):", {k: round(v, 2) for k, v in runners[n].timings.items()})
        runners[n].source.shutdown()
    print(machine_line())


if __name__ == "__main__":
    main()
