"""The support-restricted state term's per-iteration cost (``algo.state_support`` on Hopper-v5).

Each iteration of ``algo=sail_reuse`` with ``algo.state_support`` updates a
:class:`~torchrl_sail.updaters.DemoStateSupport` on the iteration's sampled states: the distance from
each demonstrated state to the nearest of them (in the demonstrations' std units), a Gaussian kernel,
a running average. At Hopper-v5's preset (11 coordinates, ``replay_ratio`` 4 x 512 new frames = 2,048
sampled states) against 1,000 (one demonstration) and 25,000 (25) demonstrated states.

Variants, same run, alternated (updates/s, median of rounds):

* ``plain torch``: the reference, the same math in float32 on a preallocated standardised copy of
  the demonstrations (``torch.cdist(...).min(1)``, the kernel, ``mul_`` / ``add_``);
* ``DemoStateSupport.update``: what the trainer runs (float64 distances, the input checks, a
  TensorDict read).

For scale, the same run times the TD update of those 2,048 transitions at Hopper's shape
(``FlatMLPTD``, f 64-64, |theta| = 5,123, minibatch 16) and prints the support's cost as a fraction
of it. Before timing, both variants update from the same states and their weights are compared
(max abs difference printed; the run stops above 1e-4).

Run: ``python benchmarks/bench_demo_support.py [--quick] [--threads N]``.
"""
from __future__ import annotations

import sys

import _common  # noqa: F401  (puts the checkout on sys.path)
import torch
from _common import agree, interleaved, machine_line, print_share, print_table, quick_args
from tensordict import TensorDict

from torchrl_sail.modules import make_gaussian_actor, make_mlp_grad_net
from torchrl_sail.objectives import StateDistGradLoss
from torchrl_sail.scores import num_parameters
from torchrl_sail.updaters import DemoStateSupport, make_minibatch_td

OBS, ACT, STATES, RADIUS, DECAY = 11, 3, 2048, 1.0, 0.99


class PlainSupport:
    """The same update written out in float32."""

    def __init__(self, demos: torch.Tensor) -> None:
        std = demos.std(0, unbiased=False)
        self.scale = torch.where(std > 1e-8, std, torch.ones_like(std))
        self.demos = demos / self.scale
        self.weights = None

    def update(self, states: torch.Tensor) -> torch.Tensor:
        d = torch.cdist(self.demos, states / self.scale).min(1).values
        k = torch.exp(-0.5 * (d / RADIUS) ** 2)
        if self.weights is None:
            self.weights = k
        else:
            self.weights.mul_(DECAY).add_(k, alpha=1.0 - DECAY)
        return self.weights


def main() -> int:
    args = quick_args()
    gen = torch.Generator().manual_seed(0)
    batches = [torch.randn(STATES, OBS, generator=gen) * 1.5 for _ in range(8)]

    actor = make_gaussian_actor(OBS, ACT, hidden=(64, 64), std=0.3)
    f = make_mlp_grad_net(OBS, num_parameters(actor), (64, 64), input_norm=True)
    td = make_minibatch_td(StateDistGradLoss(f, actor), lr=1e-4, minibatch=16)
    obs = torch.randn(STATES + 1, OBS, generator=gen)
    sample = TensorDict({"observation": obs[:-1], "action": torch.rand(STATES, ACT, generator=gen) * 2 - 1,
                         "next": {"observation": obs[1:], "done": torch.zeros(STATES, 1, dtype=torch.bool)}},
                        [STATES])

    def run_td() -> int:
        td(sample)
        td.end_iteration()
        return 1

    repeats = 5 if args.quick else 15
    for n_demo in (1000, 25000):
        demos = torch.randn(n_demo, OBS, generator=gen)
        ours = DemoStateSupport(TensorDict({"observation": demos}, [n_demo]), radius=RADIUS, decay=DECAY)
        plain = PlainSupport(demos)
        for b in batches[:2]:
            w_ours, w_plain = ours.update(TensorDict({"observation": b}, [STATES])), plain.update(b)
        print()
        if not agree(f"({n_demo} demonstrated states) the two variants' weights", w_ours, w_plain, 1e-4):
            return 1
        k = {"n": 0}

        def run_ours(ours=ours) -> int:
            k["n"] += 1
            ours.update(TensorDict({"observation": batches[k["n"] % 8]}, [STATES]))
            return 1

        def run_plain(plain=plain) -> int:
            k["n"] += 1
            plain.update(batches[k["n"] % 8])
            return 1

        per_round = 3 if args.quick else 10

        def rounds(fn):
            return lambda: sum(fn() for _ in range(per_round))

        variants = {"plain torch": rounds(run_plain), "DemoStateSupport.update": rounds(run_ours),
                    "TD update of the sample (FlatMLPTD)": rounds(run_td)}
        rates = interleaved(variants, repeats=repeats)
        med = print_table(f"one iteration: {n_demo} demonstrated states against {STATES} sampled ones", rates,
                          reference="plain torch", unit="updates/s")
        print_share("support", med, "DemoStateSupport.update", "TD update of the sample (FlatMLPTD)")
    print(machine_line())
    return 0


if __name__ == "__main__":
    sys.exit(main())
