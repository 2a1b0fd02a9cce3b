"""The replay side of neural off-policy SAIL (``algo=sail_reuse`` on the walker), per iteration.

One iteration of :class:`~torchrl_sail.trainer.SegmentReplaySource` at the walker's defaults:
store one collector batch (8 walkers x 48 frames, restart-linked), sample
``replay_ratio * 384 / 48 = 32`` rows of 48 frames (1,536 transitions), recompute the current
policy's log-probabilities (24-100-4 tanh Gaussian) and write the truncated ratio times the
emphatic trace (:class:`~torchrl_sail.data.OffPolicyWeights`), keep the valid steps.

Variants, same run, alternated (iterations/s, median of rounds):

* ``plain torch``: the reference, the same work on preallocated ring tensors: index writes of
  the batch, the restart link by ``torch.where``, a ``randint`` gather, the Gaussian
  log-probability written out, the trace as a loop over the 48 columns;
* ``SegmentReplayBuffer + OffPolicyWeights``: what the trainer runs (TorchRL's
  ``TensorDictReplayBuffer`` over a ``LazyTensorStorage``, TensorDict indexing).

For scale, the same run times the TD update of those 1,536 transitions (``FlatMLPTD``,
minibatch 16) and prints the replay's cost as a fraction of it. Before timing, both variants
sample the same rows from the same stored batches and their weights are compared (max abs
difference printed; the run stops above 1e-5).

Run: ``python benchmarks/bench_segment_replay.py [--quick] [--threads N]``.
"""
from __future__ import annotations

import sys

import _common  # noqa: F401  (puts the checkout on sys.path)
import torch
from _common import agree, interleaved, machine_line, print_share, print_table, quick_args
from tensordict import TensorDict

from torchrl_sail.data import OffPolicyWeights, SegmentReplayBuffer
from torchrl_sail.modules import make_gaussian_actor, make_mlp_grad_net
from torchrl_sail.objectives import StateDistGradLoss
from torchrl_sail.scores import num_parameters
from torchrl_sail.updaters import make_minibatch_td

OBS, ACT, STD, N, T, RATIO, CAPACITY = 24, 4, 0.1, 8, 48, 4.0, 100_032


def make_batch(gen: torch.Generator, actor) -> TensorDict:
    obs = torch.randn(N, T + 1, OBS, generator=gen)
    term = torch.rand(N, T, 1, generator=gen) < 1 / 1000
    with torch.no_grad():
        td = actor(TensorDict({"observation": obs[:, :-1]}, [N, T]))
    return TensorDict({"observation": obs[:, :-1], "action": td["action"], "action_log_prob": td["action_log_prob"],
                       "next": {"observation": obs[:, 1:], "terminated": term, "done": term,
                                "truncated": torch.zeros_like(term)}}, [N, T])


class PlainReplay:
    """The reference: the same storage, link, sampling and weights on plain tensors."""

    def __init__(self, rows: int, actor, beta=0.9, c=10.0, clip=10.0):
        self.rows, self.cursor, self.size = rows, 0, 0
        self.obs = torch.empty(rows, T, OBS)
        self.nobs = torch.empty(rows, T, OBS)
        self.act = torch.empty(rows, T, ACT)
        self.logp = torch.empty(rows, T)
        self.end = torch.empty(rows, T, dtype=torch.bool)
        self.valid = torch.empty(rows, T, dtype=torch.bool)
        self.net = actor.module[0]
        self.beta, self.c, self.clip = beta, c, clip
        self.pending = None

    def extend(self, b: TensorDict) -> None:
        obs, nobs, term = b["observation"], b["next", "observation"].clone(), b["next", "terminated"][..., 0]
        inner = term.clone()
        inner[:, -1] = False
        nobs = torch.where(inner[..., None], torch.cat([obs[:, 1:], obs[:, -1:]], 1), nobs)
        if self.pending is not None:
            slots, rows = self.pending
            self.nobs[slots, -1] = obs[rows, 0]
            self.valid[slots, -1] = True
        idx = (torch.arange(N) + self.cursor) % self.rows
        self.obs[idx], self.nobs[idx], self.act[idx] = obs, nobs, b["action"]
        self.logp[idx], self.end[idx] = b["action_log_prob"], term
        self.valid[idx] = True
        self.valid[idx, -1] = ~term[:, -1]
        last = term[:, -1]
        self.pending = (idx[last], last.nonzero().squeeze(-1)) if last.any() else None
        self.cursor = (self.cursor + N) % self.rows
        self.size = min(self.size + N, self.rows)

    @torch.no_grad()
    def sample(self, idx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        obs, act, logp, end = self.obs[idx], self.act[idx], self.logp[idx], self.end[idx]
        out = self.net(TensorDict({"observation": obs}, obs.shape[:2]))
        loc, scale = out["loc"], out["scale"]
        log_pi = (-((act - loc) ** 2) / (2 * scale**2) - scale.log() - 0.5 * torch.log(torch.tensor(2 * torch.pi))).sum(-1)
        r = (log_pi - logp).clamp_max(50.0).exp().clamp_max(self.c)
        F = torch.empty_like(r)
        F[:, 0] = 1.0
        for t in range(1, T):
            f = (self.beta * r[:, t - 1] * F[:, t - 1] + (1 - self.beta)).clamp_max(self.clip)
            F[:, t] = torch.where(end[:, t - 1], torch.ones_like(f), f)
        valid = self.valid[idx]
        return (F * r)[valid], self.nobs[idx][valid]


def main() -> int:
    args = quick_args()
    gen = torch.Generator().manual_seed(0)
    actor = make_gaussian_actor(OBS, ACT, hidden=(100,), std=STD)
    behaviour = make_gaussian_actor(OBS, ACT, hidden=(100,), std=STD)
    behaviour.load_state_dict(actor.state_dict())
    with torch.no_grad():  # the current policy a little ahead of the one that collected
        for p in actor.parameters():
            p.add_(1e-2 * torch.randn(p.shape, generator=gen))
    batches = [make_batch(gen, behaviour) for _ in range(40)]
    rows = round(RATIO * N * T / T)
    weigher = OffPolicyWeights(actor)
    ours = SegmentReplayBuffer(CAPACITY, transform=weigher, seed=0)
    plain = PlainReplay(CAPACITY // T, actor)
    for b in batches[:20]:
        ours.extend(b)
        plain.extend(b)
    idx = torch.randint(len(ours), (rows,), generator=gen)
    w_ours = ours.transitions(ours.storage_rows(idx))[weigher.out_key]
    w_plain, _ = plain.sample(idx)
    if not agree("the two variants' weights on the same rows", w_ours, w_plain, 1e-5):
        return 1

    k = {"n": 20}

    def run_ours() -> int:
        ours.extend(batches[k["n"] % 40])
        k["n"] += 1
        flat = ours.transitions(ours.sample(rows))
        flat[weigher.out_key].sum().item()
        return 1

    def run_plain() -> int:
        plain.extend(batches[k["n"] % 40])
        k["n"] += 1
        w, _ = plain.sample(torch.randint(plain.size, (rows,), generator=gen))
        w.sum().item()
        return 1

    f = make_mlp_grad_net(OBS, num_parameters(actor), (80, 80), input_norm=True)
    td = make_minibatch_td(StateDistGradLoss(f, actor), lr=1e-4, minibatch=16)
    sample = ours.transitions(ours.sample(rows)).exclude(weigher.out_key)

    def run_td() -> int:
        td(sample)
        td.end_iteration()
        return 1

    repeats = 5 if args.quick else 15
    per_round = 10 if args.quick else 30

    def rounds(fn):
        return lambda: sum(fn() for _ in range(per_round))

    rates = interleaved({"plain torch": rounds(run_plain), "SegmentReplayBuffer + OffPolicyWeights": rounds(run_ours),
                         "TD update of the sample (FlatMLPTD)": rounds(run_td)}, repeats=repeats)
    med = print_table(f"one iteration: store {N}x{T} frames, sample {rows} rows ({rows * T} transitions) with weights",
                      rates, reference="plain torch", unit="iterations/s")
    print()
    print_share("replay side", med, "SegmentReplayBuffer + OffPolicyWeights", "TD update of the sample (FlatMLPTD)")
    print(machine_line())
    return 0


if __name__ == "__main__":
    sys.exit(main())
