"""TD-update throughput of ``SequentialTabularTD`` (the online tabular update) at racetrack size.

Tabular ``f``: 7425 states x |theta| = 37125 (a softmax table of 7425 x 5
logits), dense float32, 1.1 GB. Each call gets one trainer-shaped batch: 20
whole episodes (lengths 10..30, about 400 transitions) of racetrack-like
dynamics (33 x 9 grid, velocities in {-2..2}^2, the paper's action-failure
rule, position clipping at the borders, so self-loops s == s' occur), with the
last transition of each episode linked back to the start state (the trainer's
``first_state="restart"``), and the keys a collector adds. gamma = 1, lr = 0.1.

Variants, alternated in one run (median of the repeats):

* ``plain-torch reference``: the same math written as simply as a user would,
  one python loop over transitions with the block-sparse score added into a
  copy of ``f[s]``.
* ``SequentialTabularTD``: the package's updater, validation and the finiteness check of every written row included.
* ``forward + SGD(sparse)`` (information only: a batch update, not the
  sequential rule): ``StateDistGradLoss(reduction="sum")`` + backward +
  ``torch.optim.SGD`` on the sparse table gradient.

Run: ``python benchmarks/bench_td_tabular.py [--quick] [--threads N]``.
The figures are only comparable within one run (shared, noisy machine).
"""
from __future__ import annotations

import argparse
import time

import _common  # noqa: F401  (puts the checkout on sys.path)
import torch
from _common import interleaved, print_table
from tensordict import TensorDict

from torchrl_sail.modules import TabularSoftmaxPolicy, make_tabular_actor, make_tabular_grad_net
from torchrl_sail.objectives import StateDistGradLoss
from torchrl_sail.updaters import SequentialTabularTD

W, H, MAXV = 33, 9, 2
NV = 2 * MAXV + 1
S = W * H * NV * NV  # 7425
A = 5
START = ((1 * H + 6) * NV + MAXV) * NV + MAXV  # x=1, y=6, v=(0, 0)


def encode(x: int, y: int, vx: int, vy: int) -> int:
    return ((x * H + y) * NV + (vx + MAXV)) * NV + (vy + MAXV)


def racetrack_like_batch(gen: torch.Generator, episodes: int = 20, min_len: int = 10, max_len: int = 30) -> TensorDict:
    """One flat batch of whole episodes, concatenated in time order, restart-linked."""
    obs, act, nxt, ends = [], [], [], []
    for _ in range(episodes):
        length = int(torch.randint(min_len, max_len + 1, (), generator=gen))
        x, y, vx, vy = 1, 6, 0, 0
        for t in range(length):
            a = int(torch.randint(0, A, (), generator=gen))
            s = encode(x, y, vx, vy)
            x, y = min(max(x + vx, 0), W - 1), min(max(y + vy, 0), H - 1)
            fail = 0.8 if max(abs(vx), abs(vy)) == MAXV else 0.1
            if a != 4 and float(torch.rand((), generator=gen)) >= fail:
                dvx, dvy = ((1, 0), (-1, 0), (0, 1), (0, -1))[a]
                vx, vy = min(max(vx + dvx, -MAXV), MAXV), min(max(vy + dvy, -MAXV), MAXV)
            obs.append(s)
            act.append(a)
            nxt.append(START if t == length - 1 else encode(x, y, vx, vy))  # restart link
            ends.append(t == length - 1)
    n = len(obs)
    done = torch.tensor(ends).unsqueeze(-1)
    return TensorDict(
        {
            "observation": torch.tensor(obs),
            "action": torch.tensor(act),
            "logits": torch.zeros(n, A),
            "action_log_prob": torch.zeros(n),
            "next": {
                "observation": torch.tensor(nxt),
                "reward": torch.zeros(n, 1),
                "done": done,
                "terminated": done.clone(),
                "truncated": torch.zeros(n, 1, dtype=torch.bool),
                "restart": done.clone(),
            },
        },
        [n],
    )


def policy_logits(actor) -> torch.Tensor:
    return next(m for m in actor.modules() if isinstance(m, TabularSoftmaxPolicy)).logits.detach()


def reference_update(table: torch.Tensor, logits: torch.Tensor, td: TensorDict, lr: float, gamma: float) -> None:
    """The plain-torch loop a user would write: f[s'] = (1-c) f[s'] + c (gamma f[s] + g(s, a))."""
    probs = torch.softmax(logits, -1)
    c = min(lr, 1.0)
    for s, a, s2 in zip(td["observation"].tolist(), td["action"].tolist(), td["next", "observation"].tolist()):
        g = -probs[s]
        g[a] += 1.0
        target = gamma * table[s]
        target[s * A : (s + 1) * A] += g
        table[s2] = (1 - c) * table[s2] + c * target


def check_agreement(batches: list[TensorDict], lr: float) -> float:
    """Max |ours - reference| after the same updates on a copy of the same table."""
    gen = torch.Generator().manual_seed(1)
    actor = make_tabular_actor(S, A, torch.randn(S, A, generator=gen))
    f = make_tabular_grad_net(S, S * A)
    rows = torch.unique(torch.cat([torch.cat([b["observation"], b["next", "observation"]]) for b in batches]))
    # only the touched rows matter: compare them on a table holding random values there
    f.module.table.data[rows] = torch.randn(len(rows), S * A, generator=gen) * 0.01
    ref = f.module.table.data[rows].clone()
    ref_table = torch.zeros(S, S * A)  # lazily allocated pages: only touched rows cost memory
    ref_table[rows] = ref
    loss = StateDistGradLoss(f, actor, gamma=1.0)
    for b in batches:
        SequentialTabularTD(loss, lr=lr)(b)
        reference_update(ref_table, policy_logits(actor), b, lr, 1.0)
    diff = (f.module.table.data[rows] - ref_table[rows]).abs().max().item()
    del f, ref_table
    return diff


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="fewer batches and repeats")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--repeats", type=int, default=None)
    p.add_argument("--no-autograd", action="store_true", help="skip the forward+SGD information line")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    n_batches = 3 if args.quick else 10
    repeats = args.repeats or (3 if args.quick else 7)
    lr, gamma = 0.1, 1.0

    gen = torch.Generator().manual_seed(0)
    batches = [racetrack_like_batch(gen) for _ in range(n_batches)]
    n_trans = sum(b.numel() for b in batches)
    self_loops = sum(int((b["observation"] == b["next", "observation"]).sum()) for b in batches)

    diff = check_agreement(batches[:2], lr)
    print(f"agreement check (2 batches, touched rows): max |SequentialTabularTD - reference| = {diff:.2e}")
    if not diff < 1e-4:
        raise SystemExit("SequentialTabularTD and the reference loop disagree: the timings below would be meaningless")

    actor = make_tabular_actor(S, A, torch.randn(S, A, generator=gen) * 0.5)
    logits = policy_logits(actor)
    f = make_tabular_grad_net(S, S * A)
    t0 = time.perf_counter()
    f.module.table.data.uniform_(-1e-3, 1e-3)  # touch every page once
    fill_s = time.perf_counter() - t0
    table = f.module.table.data
    loss = StateDistGradLoss(f, actor, gamma=gamma)
    loss_sum = StateDistGradLoss(f, actor, gamma=gamma, reduction="sum")
    sgd = torch.optim.SGD(loss_sum.parameters(), lr=lr)

    def ours() -> int:
        for b in batches:
            SequentialTabularTD(loss, lr=lr)(b)
        return n_trans

    def reference() -> int:
        for b in batches:
            reference_update(table, logits, b, lr, gamma)
        return n_trans

    def autograd() -> int:
        for b in batches:
            out = loss_sum(b)
            sgd.zero_grad(set_to_none=True)
            out["loss_state_dist_grad"].backward()
            sgd.step()
        return n_trans

    variants = {"plain-torch reference": reference, "SequentialTabularTD (ours)": ours}
    if not args.no_autograd:
        variants["forward + SGD(sparse) [info]"] = autograd
    print(
        f"tabular f {S} x {S * A} float32 ({table.numel() * 4 / 1e9:.2f} GB, filled in {fill_s:.1f} s); "
        f"{n_batches} batches of 20 episodes, {n_trans / n_batches:.0f} transitions per batch, "
        f"{100 * self_loops / n_trans:.0f}% self-loops; gamma={gamma}, lr={lr}; "
        f"{torch.get_num_threads()} torch thread(s); median of {repeats} alternated repeats"
    )
    rates = interleaved(variants, repeats)
    med = print_table("TD update throughput", rates, "plain-torch reference", "transitions/s")
    ours_rate, ratio = med["SequentialTabularTD (ours)"], med["SequentialTabularTD (ours)"] / med["plain-torch reference"]
    print(
        f"\ntargets (issue): ours >= 0.5x reference -> {ratio:.2f}x ({'met' if ratio >= 0.5 else 'NOT met'}); "
        f"ours >= 20k transitions/s -> {ours_rate:,.0f} ({'met' if ours_rate >= 20_000 else 'NOT met'})"
    )


if __name__ == "__main__":
    main()
