"""The replay side of tabular off-policy SAIL (``algo=sail_reuse`` on the racetrack), per iteration.

One iteration of :class:`~torchrl_sail.trainer.EpisodeReplaySource` at the racetrack's defaults,
after collection: store the new episode (restart-linked, padded to ``max_steps=500``) in the
buffer of the last 100, sample 20 distinct stored episodes, write the truncated ratio times the
emphatic trace under the current policy (:class:`~torchrl_sail.data.OffPolicyWeights`) and keep
the real steps. The episodes are real racetrack episodes, collected beforehand with
``TabularModelCollector`` from the supervised start (100 oracle demonstrations), explored with
epsilon 0.1 (as ``algo.behavior_epsilon=0.1``); the target policy is that table moved by
``N(0, 0.3^2)`` noise, so the ratios are not all 1.

Variants, same run, alternated (iterations/s, median of rounds):

* ``plain torch``: the reference, the same work on preallocated ``[100, 500]`` ring tensors:
  an index write of the padded episode, the restart link by one assignment, ``randperm``
  with the same generator, the longest sampled episode's prefix, the ratio from the table's
  softmax, the trace as a loop over columns, a boolean mask;
* ``EpisodeReplayBuffer + OffPolicyWeights``: what the trainer runs (TorchRL's
  ``TensorDictReplayBuffer`` over a ``LazyTensorStorage``, TensorDict padding and indexing).

Before timing, both store the same episodes and sample with the same seed for 50 iterations;
the sampled states and weights must agree (the run stops otherwise).

Run: ``python benchmarks/bench_episode_replay.py [--quick] [--threads N]``.
"""
from __future__ import annotations

import argparse
import sys
from types import SimpleNamespace

import _common  # noqa: F401  (puts the checkout on sys.path)
import torch
from _common import interleaved, machine_line, print_table

from torchrl_sail.baselines import tabular_supervised_logits
from torchrl_sail.data import EpisodeAssembler, EpisodeReplayBuffer, OffPolicyWeights
from torchrl_sail.domains.racetrack import build_racetrack, oracle_demonstrations
from torchrl_sail.modules import make_epsilon_uniform_actor, make_tabular_actor
from torchrl_sail.tabular.collector import TabularModelCollector

CAPACITY, SAMPLE, MAX_STEPS, EPSILON = 100, 20, 500, 0.1
BETA, C, CLIP = 0.9, 10.0, 10.0


def collect_episodes(n: int, seed: int = 0):
    """``n`` racetrack episodes of the explored supervised start, and the target policy's logits."""
    rt, oracle = build_racetrack(SimpleNamespace(track={"max_steps": MAX_STEPS}, oracle_gamma=0.99))
    mdp = rt.mdp
    S, A = mdp.num_states, mdp.num_actions
    gen = torch.Generator().manual_seed(seed)
    start = tabular_supervised_logits(oracle_demonstrations(rt, oracle, 100, seed), S, A, logit_scale=10.0)
    actor = make_tabular_actor(S, A, start)
    collector = TabularModelCollector(mdp, make_epsilon_uniform_actor(actor, EPSILON), num_envs=1,
                                      frames_per_batch=5, max_steps=MAX_STEPS, seed=seed)
    assembler, episodes = EpisodeAssembler(), []
    for batch in collector:
        episodes.extend(assembler(batch))
        if len(episodes) >= n:
            break
    target_logits = start + 0.3 * torch.randn(S, A, generator=gen)
    return episodes[:n], target_logits


class PlainEpisodeReplay:
    """The reference: the same ring, link, sampling and weights on plain tensors."""

    def __init__(self, target_logits: torch.Tensor, seed: int = 0):
        self.log_pi = torch.log_softmax(target_logits, -1)
        self.s = torch.zeros(CAPACITY, MAX_STEPS, dtype=torch.long)
        self.a = torch.zeros_like(self.s)
        self.s2 = torch.zeros_like(self.s)
        self.log_mu = torch.zeros(CAPACITY, MAX_STEPS)
        self.length = torch.zeros(CAPACITY, dtype=torch.long)
        self.cursor = self.size = 0
        self.gen = torch.Generator().manual_seed(seed)

    def extend(self, s, a, s2, log_mu, terminated) -> None:
        L, i = s.shape[0], self.cursor
        self.s[i, :L], self.a[i, :L], self.s2[i, :L], self.log_mu[i, :L] = s, a, s2, log_mu
        if terminated:
            self.s2[i, L - 1] = s[0]  # the restart link: the last step leads to the episode's own start
        self.length[i] = L
        self.cursor, self.size = (i + 1) % CAPACITY, min(self.size + 1, CAPACITY)

    def sample(self):
        idx = torch.randperm(self.size, generator=self.gen)[:SAMPLE]
        length = self.length[idx]
        T = int(length.max())
        s, a, log_mu = self.s[idx, :T], self.a[idx, :T], self.log_mu[idx, :T]
        r = (self.log_pi[s, a] - log_mu).exp().clamp_max(C)
        F, f = [], torch.ones(len(idx))
        for t in range(T):
            if t:
                f = (BETA * r[:, t - 1] * f + (1 - BETA)).clamp_max(CLIP)
            F.append(f)
        w = torch.stack(F, 1) * r
        valid = torch.arange(T) < length[:, None]
        return s[valid], self.s2[idx, :T][valid], w[valid]


def plain_arrays(ep):
    return (ep["observation"], ep["action"], ep["next", "observation"], ep["action_log_prob"],
            bool(ep["next", "terminated"][-1]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer rounds")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    print(machine_line())
    repeats, per_round = (3, 50) if args.quick else (7, 200)
    episodes, target_logits = collect_episodes(CAPACITY + 50 + per_round)
    lengths = torch.tensor([e.shape[0] for e in episodes], dtype=torch.float)
    print(f"{len(episodes)} racetrack episodes: length mean {lengths.mean():.0f}, max {lengths.max():.0f}")
    target = make_tabular_actor(*target_logits.shape, target_logits)

    def fresh():
        ours = EpisodeReplayBuffer(CAPACITY, MAX_STEPS, seed=0,
                                   transform=OffPolicyWeights(target, truncation=C, beta=BETA, trace_clip=CLIP))
        plain = PlainEpisodeReplay(target_logits, seed=0)
        for ep in episodes[:CAPACITY]:
            ours.extend([ep])
            plain.extend(*plain_arrays(ep))
        return ours, plain

    ours, plain = fresh()
    err = 0.0
    for k, ep in enumerate(episodes[CAPACITY:CAPACITY + 50]):
        ours.extend([ep])
        plain.extend(*plain_arrays(ep))
        got = ours.transitions(ours.sample(SAMPLE))
        s, s2, w = plain.sample()
        if not (torch.equal(got["observation"], s) and torch.equal(got["next", "observation"], s2)):
            sys.exit(f"iteration {k}: the two replays sampled different transitions")
        err = max(err, ((got["sail_weight"] - w).abs() / w.abs().clamp_min(1e-6)).max().item())
        if err > 1e-5:
            sys.exit(f"iteration {k}: the weights differ by {err:.2e} (relative)")
    print(f"check: 50 iterations, the same transitions and weights (largest relative difference {err:.1e})")

    ours, plain = fresh()
    stream = episodes[CAPACITY:]
    arrays = [plain_arrays(ep) for ep in stream]

    def run_ours():
        for ep in stream[:per_round]:
            ours.extend([ep])
            ours.transitions(ours.sample(SAMPLE))["sail_weight"]
        return per_round

    def run_plain():
        for arr in arrays[:per_round]:
            plain.extend(*arr)
            plain.sample()
        return per_round

    rates = interleaved({"plain torch": run_plain, "EpisodeReplayBuffer + OffPolicyWeights": run_ours}, repeats)
    print_table(f"store 1 episode, sample {SAMPLE} of the last {CAPACITY}, weigh ({per_round} iterations per round, "
                f"median of {repeats})", rates, "plain torch", "iterations/s")


if __name__ == "__main__":
    main()
