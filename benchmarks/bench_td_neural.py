"""TD-step throughput of ``StateDistGradLoss`` for a neural ``f`` (the walker setting).

``f = make_mlp_grad_net(24, P, hidden=(80, 80))`` and the paper's policy
``make_gaussian_actor(24, 4, hidden=(100,), std=0.1)`` (fixed noise, so
``P = |theta| = 2904``; with ``learn_std=True`` it would be 2908). One TD step =
closed-form scores (``GaussianMLPScore``, computed inside the loss) +
``StateDistGradLoss.forward`` + backward + ``torch.optim.RMSprop(lr=1e-4)``
step, at batch sizes 16 (the paper's minibatch) and 256.

Reference, in the same run: the same math in plain torch (an ``nn.Sequential``
``f``, the closed-form scores written inline, the semi-gradient loss
``0.5 ||sg(gamma f(s) + g) - f(s')||^2`` by hand, the same optimiser).
The optimiser is tried as RMSprop's default CPU loop and with
``foreach=True`` (RMSprop has no ``fused`` option in this torch).

Then the score functions alone (samples/s): a per-sample autograd loop (the
reference), ``FuncScore`` (vmap of grad), ``GaussianMLPScore``, and for
information the inline closed form of the TD reference (``torch.cat`` of
batched outer products, fixed to this 1-hidden-layer shape).

Run: ``python benchmarks/bench_td_neural.py [--quick] [--threads N]``.
The figures are only comparable within one run (shared, noisy machine).
"""
from __future__ import annotations

import argparse

import _common  # noqa: F401  (puts the checkout on sys.path)
import torch
from _common import interleaved, print_table
from tensordict import TensorDict
from torch import nn

from torchrl_sail.modules import GaussianMLP, make_gaussian_actor, make_mlp_grad_net
from torchrl_sail.objectives import StateDistGradLoss
from torchrl_sail.scores import FuncScore, GaussianMLPScore, num_parameters

OBS, ACT, STD = 24, 4, 0.1


def make_batches(n: int, batch: int, gen: torch.Generator) -> list[TensorDict]:
    out = []
    for _ in range(n):
        x = torch.randn(batch, OBS, generator=gen)
        out.append(
            TensorDict(
                {
                    "observation": x,
                    "action": torch.randn(batch, ACT, generator=gen).clamp(-1, 1),
                    "next": {"observation": x + 0.1 * torch.randn(batch, OBS, generator=gen)},
                },
                [batch],
            )
        )
    return out


def inline_scores(W1, b1, W2, b2, x, a, inv_var):
    """Closed-form grad log N(a; W2 tanh(W1 x + b1) + b2, sigma^2), columns in parameters() order."""
    h = torch.tanh(x @ W1.T + b1)
    loc = h @ W2.T + b2
    d2 = (a - loc) * inv_var
    d1 = (d2 @ W2) * (1 - h * h)
    B = x.shape[0]
    return torch.cat([(d1[:, :, None] * x[:, None, :]).reshape(B, -1), d1, (d2[:, :, None] * h[:, None, :]).reshape(B, -1), d2], 1)


class PlainTD:
    """The plain-torch reference TD step."""

    def __init__(self, actor_net: GaussianMLP, P: int, opt_kwargs: dict, gamma: float = 1.0):
        lin = [m for m in actor_net.net if isinstance(m, nn.Linear)]
        self.W1, self.b1, self.W2, self.b2 = (t.detach() for t in (lin[0].weight, lin[0].bias, lin[1].weight, lin[1].bias))
        self.inv_var = float(torch.exp(-2 * actor_net.log_std[0]))
        self.f = nn.Sequential(nn.Linear(OBS, 80), nn.ReLU(), nn.Linear(80, 80), nn.ReLU(), nn.Linear(80, P))
        nn.init.zeros_(self.f[-1].weight)
        nn.init.zeros_(self.f[-1].bias)
        self.opt = torch.optim.RMSprop(self.f.parameters(), lr=1e-4, **opt_kwargs)
        self.gamma = gamma

    def loss(self, x, a, xn):
        g = inline_scores(self.W1, self.b1, self.W2, self.b2, x, a, self.inv_var)
        with torch.no_grad():
            target = self.gamma * self.f(x) + g
        return 0.5 * (target - self.f(xn)).pow(2).sum(-1).mean()

    def step(self, td: TensorDict) -> None:
        loss = self.loss(td["observation"], td["action"], td["next", "observation"])
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()


class OursTD:
    def __init__(self, actor, P: int, opt_kwargs: dict, gamma: float = 1.0):
        self.f = make_mlp_grad_net(OBS, P, hidden=(80, 80))
        self.loss = StateDistGradLoss(self.f, actor, gamma=gamma)
        self.opt = torch.optim.RMSprop(self.loss.parameters(), lr=1e-4, **opt_kwargs)

    def step(self, td: TensorDict) -> None:
        out = self.loss(td)
        self.opt.zero_grad(set_to_none=True)
        out["loss_state_dist_grad"].backward()
        self.opt.step()


def per_sample_autograd_scores(net: GaussianMLP, x, a) -> torch.Tensor:
    params = [p for p in net.parameters() if p.requires_grad]
    rows = []
    for i in range(x.shape[0]):
        loc, scale = net(x[i : i + 1])
        lp = torch.distributions.Normal(loc, scale).log_prob(a[i : i + 1]).sum()
        rows.append(torch.cat([gr.reshape(-1) for gr in torch.autograd.grad(lp, params)]))
    return torch.stack(rows)


def check_agreement(actor, net: GaussianMLP, P: int) -> tuple[float, float]:
    """(max score difference, loss difference) between ours and the reference on one batch."""
    td = make_batches(1, 32, torch.Generator().manual_seed(3))[0]
    ours = OursTD(actor, P, {})
    ref = PlainTD(net, P, {})
    with torch.no_grad():  # same random f in both (the last layer is no longer zero)
        for p in ours.loss.grad_net_params.values(True, True):
            p.normal_(0, 0.1)
        for q, p in zip(ref.f.parameters(), ours.f.module.parameters()):
            q.copy_(p)
    x, a = td["observation"], td["action"]
    s_ours = GaussianMLPScore(actor)(td)
    s_ref = inline_scores(ref.W1, ref.b1, ref.W2, ref.b2, x, a, ref.inv_var)
    s_auto = per_sample_autograd_scores(net, x, a)
    ds = max((s_ours - s_ref).abs().max().item(), (s_ours - s_auto).abs().max().item())
    dl = abs(ours.loss(td)["loss_state_dist_grad"].item() - ref.loss(x, a, td["next", "observation"]).item())
    return ds, dl


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="fewer steps and repeats")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--repeats", type=int, default=None)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    repeats = args.repeats or (3 if args.quick else 7)
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(0)

    actor = make_gaussian_actor(OBS, ACT, hidden=(100,), std=STD)
    net = next(m for m in actor.modules() if isinstance(m, GaussianMLP))
    P = num_parameters(actor)
    ds, dl = check_agreement(actor, net, P)
    print(f"agreement check: max score difference {ds:.1e}, loss difference {dl:.1e} (ours vs plain torch)")
    if not (ds < 1e-3 and dl < 1e-3 * 10):
        raise SystemExit("ours and the reference disagree: the timings below would be meaningless")
    print(f"|theta| = {P}, f: {OBS}-80-80-{P} ({sum(q.numel() for q in make_mlp_grad_net(OBS, P).parameters()):,} weights); "
          f"{torch.get_num_threads()} torch thread(s); median of {repeats} alternated repeats")

    opts = {"RMSprop": {}, "RMSprop(foreach)": {"foreach": True}}
    for batch in (16, 256):
        steps = (50 if batch == 16 else 10) * (1 if args.quick else 4)
        batches = make_batches(steps, batch, gen)
        variants = {}
        for oname, okw in opts.items():
            for label, cls in (("plain torch", PlainTD), ("ours", OursTD)):
                runner = (cls(net, P, okw) if cls is PlainTD else cls(actor, P, okw))

                def run(runner=runner):
                    for b in batches:
                        runner.step(b)
                    return steps * batch

                variants[f"{label}, {oname}"] = run
        rates = interleaved(variants, repeats)
        print_table(f"TD step (scores + loss + backward + optimiser step), batch {batch}",
                    rates, "plain torch, RMSprop", "transitions/s")

    for batch in (16, 256):
        td = make_batches(1, batch, gen)[0]
        x, a = td["observation"], td["action"]
        func, closed = FuncScore(actor), GaussianMLPScore(actor)
        loops = 3 if batch == 16 else 1
        n_fast = (400 if batch == 16 else 40) * (1 if args.quick else 3)

        def auto():
            for _ in range(loops):
                per_sample_autograd_scores(net, x, a)
            return loops * batch

        def vm():
            for _ in range(n_fast // 4):
                func(td)
            return n_fast // 4 * batch

        def cf():
            for _ in range(n_fast):
                closed(td)
            return n_fast * batch

        lin = [m for m in net.net if isinstance(m, nn.Linear)]
        W1, b1, W2, b2 = (t.detach() for t in (lin[0].weight, lin[0].bias, lin[1].weight, lin[1].bias))
        inv_var = float(torch.exp(-2 * net.log_std[0]))

        def inline():
            for _ in range(n_fast):
                inline_scores(W1, b1, W2, b2, x, a, inv_var)
            return n_fast * batch

        rates = interleaved(
            {
                "per-sample autograd loop": auto,
                "FuncScore (vmap grad)": vm,
                "GaussianMLPScore": cf,
                "inline closed form, plain torch [info]": inline,
            },
            repeats,
        )
        print_table(f"score function grad log pi(a|s), batch {batch}", rates, "per-sample autograd loop", "samples/s")


if __name__ == "__main__":
    main()
