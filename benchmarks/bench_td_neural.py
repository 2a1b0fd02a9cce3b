"""TD-step cost for a neural ``f`` (the walker's or Hopper's shape), against the floor of its arithmetic.

Two shapes (``--shape``, default ``walker``):

* ``walker``: ``f = make_mlp_grad_net(24, P, hidden=(80, 80), input_norm=True)`` (243,704
  weights) and the paper's policy ``make_gaussian_actor(24, 4, hidden=(100,), std=0.1)``
  (``P = |theta| = 2904``); the trainer's call takes an iteration's 1,520 transitions;
* ``hopper``: what ``domain=mujoco`` builds for Hopper-v5 with ``algo=sail_reuse``
  (``conf/domain/mujoco.yaml``, ``conf/algo_domain/sail_reuse_mujoco.yaml``): the policy
  ``make_gaussian_actor(11, 3, hidden=(64, 64), std=0.3)`` (tanh, ``P = 5123``) and
  ``f = make_mlp_grad_net(11, P, hidden=(64, 64), input_norm=True)`` (337,923 weights), both
  standardising their input by the same (here random) state mean and std; the trainer's call
  takes an iteration's 2,048 transitions (``replay_ratio`` 4 x 512 new frames). The
  transitions are unweighted (the trainer scales each by its off-policy weight: one
  per-row factor in each step).

One TD step at minibatch 16 = the scores ``g(s, a)``, ``f(s)`` without gradient, ``f(s')``
with it, the semi-gradient backward and one RMSprop step (lr 1e-4).

**The floor**, each part timed alone in this run:

* the GEMMs of the two forwards and the backward (``[32 x obs] -> hidden... -> P`` for both
  states stacked, then the weight gradients and the hidden-layer input gradients of the
  ``s'`` half: about 31 MFLOP for the walker, 43 for Hopper), into preallocated outputs;
* one optimiser pass over ``f``'s weights: RMSprop's arithmetic on flat buffers
  (four in-place ops), and, where a C++ compiler is present, the same pass as one
  ``torch.compile``-d loop; the faster counts.

floor = GEMMs + optimiser pass. Each variant below is reported as transitions/s and as the
fraction of the floor it reaches (floor time per step / its time per step; 1.0 = the floor).

**Variants**, same run, alternated:

* ``plain torch (autograd)``: the reference, the same math in plain torch (an
  ``nn.Sequential`` ``f``, the closed-form scores inline, the standardisation and the loss
  by hand, ``torch.optim.RMSprop``), per minibatch;
* ``README path``: ``StateDistGradLoss`` + ``torch.optim.RMSprop`` (default and
  ``foreach=True``) or :class:`~torchrl_sail.optim.FlatRMSprop`, per minibatch: what a
  TorchRL user writes, with the loss run as one fused node for an MLP ``f``
  (:class:`~torchrl_sail.updaters.FusedTDLoss`, what ``MinibatchTD`` does by default;
  ``implementation='autograd'`` is the loss's own forward, plain autograd); and the
  same update wrapped in ``torch.compile`` (as TorchRL's sota
  scripts compile theirs; compiled before the timing) where a compiler is present;
* ``trainer: FlatMLPTD``: what the trainer runs (``make_minibatch_td``, the default for an
  MLP ``f``), called on an iteration's transitions (scores included);
  ``compile=True`` too where a compiler is present; and ``MinibatchTD`` + RMSprop, the
  trainer's previous step, called the same way.

Before timing, the plain-torch reference's scores and loss are compared with the package's
(``GaussianMLPScore``, per-sample autograd, ``StateDistGradLoss``) at float32 and at float64,
``FlatMLPTD`` and ``MinibatchTD`` + ``torch.optim.RMSprop`` run the same
three iterations at float64 from the same ``f``, and the README path takes 20 RMSprop steps
with the fused and the autograd loss; the run stops if the weights of a pair differ by
more than 1e-10 (the float64 loss: relative). Then the score functions alone (samples/s).

Run: ``python benchmarks/bench_td_neural.py [--shape walker|hopper] [--quick] [--threads N] [--no-compile]``.
The figures are only comparable within one run (shared, noisy machine).
"""
from __future__ import annotations

import argparse
import copy
import shutil
import sys
from dataclasses import dataclass

import _common  # noqa: F401  (puts the checkout on sys.path)
import torch
from _common import interleaved, machine_line, median, print_table
from tensordict import TensorDict
from torch import nn

from torchrl_sail.modules import GaussianMLP, make_gaussian_actor, make_mlp_grad_net
from torchrl_sail.objectives import StateDistGradLoss
from torchrl_sail.optim import FlatRMSprop
from torchrl_sail.scores import FuncScore, GaussianMLPScore, num_parameters
from torchrl_sail.updaters import FlatMLPTD, FusedTDLoss, MinibatchTD, make_minibatch_td


@dataclass(frozen=True)
class Shape:
    """One setting's sizes: the policy's, ``f``'s hidden layers, the trainer's transitions per call."""

    obs: int
    act: int
    hidden: tuple[int, ...]  # the policy's hidden layers (tanh)
    std: float  # the policy's fixed std
    f_hidden: tuple[int, ...]  # f's hidden layers (ReLU)
    iteration: int  # transitions per trainer call
    obs_norm: bool  # the policy and f standardise their input (by the same mean and std)
    about: str


SHAPES = {
    # 22.8M frames / 15000 iterations = 1,520 transitions per walker iteration
    "walker": Shape(24, 4, (100,), 0.1, (80, 80), 1520, False, "the walker (the paper's policy and f)"),
    # domain=mujoco, algo=sail_reuse: replay_ratio 4 x (8 envs x 64 steps) = 2,048 TD transitions per iteration
    "hopper": Shape(11, 3, (64, 64), 0.3, (64, 64), 2048, True, "MuJoCo Hopper-v5 (domain=mujoco, algo=sail_reuse)"),
}
S = SHAPES["walker"]  # the selected shape (main sets it from --shape)
MB = 16
_NORM: tuple[torch.Tensor, torch.Tensor] | None = None


def state_norm() -> tuple[torch.Tensor, torch.Tensor] | None:
    """The states' (mean, std) the policy and f standardise by (None: no standardisation).

    The domain fits them to the demonstrated states; here a fixed random draw, far from (0, 1),
    so that a missing or misplaced standardisation shows in the agreement checks."""
    global _NORM
    if not S.obs_norm:
        return None
    if _NORM is None:
        gen = torch.Generator().manual_seed(11)
        _NORM = (torch.randn(S.obs, generator=gen), 0.2 + 2 * torch.rand(S.obs, generator=gen))
    return _NORM


def make_actor():
    """The shape's policy, as the domain builds it (its input standardisation set)."""
    actor = make_gaussian_actor(S.obs, S.act, hidden=S.hidden, std=S.std)
    norm = state_norm()
    if norm is not None:
        next(m for m in actor.modules() if isinstance(m, GaussianMLP)).input_norm.set_(*norm)
    return actor


def make_f(P: int, *, input_norm: bool = False, zero_last: bool = True):
    """The shape's f from ``make_mlp_grad_net``; with the shape's standardisation, as the domain sets it."""
    norm = state_norm()
    f = make_mlp_grad_net(S.obs, P, hidden=S.f_hidden, input_norm=input_norm or norm is not None,
                          zero_last=zero_last)
    if norm is not None:
        f.module[0].set_(norm[0].clone(), norm[1].clone())
    return f


def make_batches(n: int, batch: int, gen: torch.Generator) -> list[TensorDict]:
    norm = state_norm()
    out = []
    for _ in range(n):
        x = torch.randn(batch, S.obs, generator=gen)
        xn = x + 0.1 * torch.randn(batch, S.obs, generator=gen)
        a = torch.randn(batch, S.act, generator=gen).clamp(-1, 1)
        if norm is not None:  # states on the scale the standardisation undoes
            x, xn = norm[0] + norm[1] * x, norm[0] + norm[1] * xn
        out.append(TensorDict({"observation": x, "action": a, "next": {"observation": xn}}, [batch]))
    return out


@dataclass
class PolicyParts:
    """A GaussianMLP's pieces for the closed-form scores: ``(W, b)`` per layer, activation, input norm, 1/sigma^2."""

    layers: list[tuple[torch.Tensor, torch.Tensor]]
    activation: str
    norm: tuple[torch.Tensor, torch.Tensor] | None
    inv_var: float


def policy_parts(net: GaussianMLP) -> PolicyParts:
    mods = list(net.net)
    lin = [m for m in mods if isinstance(m, nn.Linear)]
    acts = {type(m) for m in mods if not isinstance(m, nn.Linear)}
    if acts - {nn.Tanh, nn.ReLU} or len(acts) > 1:
        raise TypeError(f"the inline scores support one Tanh or ReLU activation, found {acts}")
    activation = "relu" if nn.ReLU in acts else "tanh"
    norm = None
    if S.obs_norm:
        norm = (net.input_norm.loc.detach(), net.input_norm.scale.detach())
    return PolicyParts([(m.weight.detach(), m.bias.detach()) for m in lin], activation, norm,
                       float(torch.exp(-2 * net.log_std[0])))


def inline_scores(pol: PolicyParts, x, a):
    """Closed-form grad log N(a; mlp((x - loc) / scale), sigma^2), columns in parameters() order."""
    h = x if pol.norm is None else (x - pol.norm[0]) / pol.norm[1]
    last = len(pol.layers) - 1
    ins = []
    for i, (W, b) in enumerate(pol.layers):
        ins.append(h)
        h = h @ W.T + b
        if i < last:
            h = torch.tanh(h) if pol.activation == "tanh" else torch.relu(h)
    d = (a - h) * pol.inv_var
    B = x.shape[0]
    cols = []
    for i in range(last, -1, -1):
        below = ins[i]
        cols = [(d[:, :, None] * below[:, None, :]).reshape(B, -1), d] + cols
        if i:
            d = d @ pol.layers[i][0]
            d = d * (1 - below * below) if pol.activation == "tanh" else d * (below > 0)
    return torch.cat(cols, 1)


class PlainTD:
    """The plain-torch reference TD step."""

    def __init__(self, actor_net: GaussianMLP, P: int, opt_kwargs: dict, gamma: float = 1.0):
        self.pol = policy_parts(actor_net)
        self.norm = state_norm()
        dims = [S.obs, *S.f_hidden]
        mods = []
        for i, o in zip(dims, dims[1:]):
            mods += [nn.Linear(i, o), nn.ReLU()]
        self.f = nn.Sequential(*mods, nn.Linear(dims[-1], P))
        nn.init.zeros_(self.f[-1].weight)
        nn.init.zeros_(self.f[-1].bias)
        self.opt = torch.optim.RMSprop(self.f.parameters(), lr=1e-4, **opt_kwargs)
        self.gamma = gamma

    def loss(self, x, a, xn):
        g = inline_scores(self.pol, x, a)
        if self.norm is not None:
            loc, scale = self.norm
            x, xn = (x - loc) / scale, (xn - loc) / scale
        with torch.no_grad():
            target = self.gamma * self.f(x) + g
        return 0.5 * (target - self.f(xn)).pow(2).sum(-1).mean()

    def step(self, td: TensorDict) -> None:
        loss = self.loss(td["observation"], td["action"], td["next", "observation"])
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()


class OursTD:
    """The README path: ``StateDistGradLoss`` and a torch optimiser, one minibatch per call.

    ``optimizer`` is ``torch.optim.RMSprop`` or :class:`~torchrl_sail.optim.FlatRMSprop`;
    ``compile=True`` wraps the whole update (loss, backward, step) in ``torch.compile``, the
    way TorchRL's sota scripts compile theirs.
    """

    def __init__(self, actor, P: int, opt_kwargs: dict, gamma: float = 1.0, optimizer=torch.optim.RMSprop,
                 compile: bool = False, implementation: str = "auto"):
        self.f = make_f(P)
        self.loss = StateDistGradLoss(self.f, actor, gamma=gamma)
        self.run = self.loss if implementation == "autograd" else FusedTDLoss(self.loss)
        self.opt = optimizer(self.loss.parameters(), lr=1e-4, **opt_kwargs)
        self._update = torch.compile(self._eager) if compile else self._eager

    def _eager(self, td: TensorDict) -> None:
        out = self.run(td)
        self.opt.zero_grad(set_to_none=True)
        out["loss_state_dist_grad"].backward()
        self.opt.step()

    def step(self, td: TensorDict) -> None:
        self._update(td)


def per_sample_autograd_scores(net: GaussianMLP, x, a) -> torch.Tensor:
    params = [p for p in net.parameters() if p.requires_grad]
    rows = []
    for i in range(x.shape[0]):
        loc, scale = net(x[i : i + 1])
        lp = torch.distributions.Normal(loc, scale).log_prob(a[i : i + 1]).sum()
        rows.append(torch.cat([gr.reshape(-1) for gr in torch.autograd.grad(lp, params)]))
    return torch.stack(rows)


def check_agreement(actor, net: GaussianMLP, P: int, dtype=torch.float32) -> tuple[float, float, float]:
    """(max score difference, loss difference, loss) between ours and the reference on one batch, at ``dtype``."""
    if dtype != torch.float32:
        actor = copy.deepcopy(actor).to(dtype)
        net = next(m for m in actor.modules() if isinstance(m, GaussianMLP))
    td = make_batches(1, 32, torch.Generator().manual_seed(3))[0].to(dtype)
    f = make_f(P).to(dtype)
    loss = StateDistGradLoss(f, actor)
    ref = PlainTD(net, P, {})
    ref.f.to(dtype)
    with torch.no_grad():  # same random f in both (the last layer is no longer zero)
        for p in f.module.parameters():  # not the Standardize buffers
            p.normal_(0, 0.1)
        for q, p in zip(ref.f.parameters(), f.module.parameters(), strict=True):
            q.copy_(p)
    x, a = td["observation"], td["action"]
    s_ours = GaussianMLPScore(actor)(td)
    s_ref = inline_scores(ref.pol, x, a)
    s_auto = per_sample_autograd_scores(net, x, a)
    ds = max((s_ours - s_ref).abs().max().item(), (s_ours - s_auto).abs().max().item())
    value = loss(td)["loss_state_dist_grad"].item()
    dl = abs(value - ref.loss(x, a, td["next", "observation"]).item())
    return ds, dl, value


class Floor:
    """The step's GEMMs and one RMSprop pass on flat buffers, each alone, preallocated."""

    def __init__(self, P: int, gen: torch.Generator):
        dims = [S.obs, *S.f_hidden, P]
        sizes = [z for i, o in zip(dims, dims[1:]) for z in ((o, i), (o,))]
        n = sum(torch.Size(z).numel() for z in sizes)
        self.n = n
        self.flat = torch.randn(n, generator=gen) * 0.05
        self.grad = torch.randn(n, generator=gen) * 1e-3
        self.sa = torch.rand(n, generator=gen) * 1e-6
        self.denom = torch.empty(n)
        views, o = [], 0
        for z in sizes:
            k = torch.Size(z).numel()
            views.append((self.flat[o:o + k].view(z), self.grad[o:o + k].view(z)))
            o += k
        # per layer: (W, dW, b); the hidden outputs of the stacked forward; the backward's D per layer
        self.layers = [(views[2 * j][0], views[2 * j][1], views[2 * j + 1][0]) for j in range(len(dims) - 1)]
        self.X = torch.randn(2 * MB, S.obs, generator=gen)
        self.hs = [torch.empty(2 * MB, d) for d in dims[1:]]
        self.D = torch.randn(MB, P, generator=gen) * 1e-2
        self.ds = [torch.empty(MB, d) for d in dims[1:-1]]  # input gradients of the hidden layers
        mac = sum(i * o for i, o in zip(dims, dims[1:]))
        self.flops = 2 * (2 * MB * mac) + 2 * MB * (mac + sum(i * o for i, o in zip(dims[1:], dims[2:])))

    def gemms(self) -> None:
        B = MB
        h = self.X
        for (W, _, b), out in zip(self.layers, self.hs):
            torch.addmm(b, h, W.t(), out=out)
            h = out
        D = self.D
        for j in range(len(self.layers) - 1, -1, -1):
            W, dW, _ = self.layers[j]
            below = self.X if j == 0 else self.hs[j - 1]
            torch.mm(D.t(), below[B:], out=dW)
            if j:
                torch.mm(D, W, out=self.ds[j - 1])
                D = self.ds[j - 1]

    def rmsprop(self) -> None:
        self.sa.mul_(0.99).addcmul_(self.grad, self.grad, value=0.01)
        torch.sqrt(self.sa, out=self.denom)
        self.denom.add_(1e-8)
        self.flat.addcdiv_(self.grad, self.denom, value=-1e-4)


def _rmsprop_fused(flat, grad, sa, lr: float):
    sa.mul_(0.99).addcmul_(grad, grad, value=0.01)
    flat.addcdiv_(grad, sa.sqrt().add_(1e-8), value=-lr)


def check_flat_agreement(actor64, P: int) -> float:
    """Max weight difference of FlatMLPTD and MinibatchTD + RMSprop after 3 iterations, float64."""
    fs, ups = [], []
    for flat in (False, True):
        torch.manual_seed(5)
        f = make_f(P, input_norm=True, zero_last=False).to(torch.float64)
        loss = StateDistGradLoss(f, actor64)
        ups.append(FlatMLPTD(loss, lr=1e-4, minibatch=MB) if flat else
                   MinibatchTD(loss, torch.optim.RMSprop(loss.parameters(), lr=1e-4), minibatch=MB))
        fs.append(f)
    batch = torch.cat(make_batches(5, 37, torch.Generator().manual_seed(4))).to(torch.float64)
    for _ in range(3):
        for u in ups:
            u(batch)
            u.end_iteration()
    return max((p - q).abs().max().item() for p, q in zip(*(f.parameters() for f in fs)))


def readme_path_weights(actor64, P: int, variants: list[tuple[type, str]], seed: int, input_norm: bool) -> float:
    """Max weight difference between the README path's variants ``(optimiser class, implementation)``, 20 steps at float64."""
    fs = []
    batches = [b.to(torch.float64) for b in make_batches(20, MB, torch.Generator().manual_seed(seed))]
    for opt_cls, implementation in variants:
        torch.manual_seed(seed + 1)
        f = make_f(P, input_norm=input_norm, zero_last=False).to(torch.float64)
        loss = StateDistGradLoss(f, actor64)
        run = loss if implementation == "autograd" else FusedTDLoss(loss)
        opt = opt_cls(loss.parameters(), lr=1e-4)
        for b in batches:
            opt.zero_grad()
            run(b)["loss_state_dist_grad"].backward()
            opt.step()
        fs.append(f)
    return max((p - q).abs().max().item() for p, q in zip(*(f.parameters() for f in fs)))


def check_flat_optimizer_agreement(actor64, P: int) -> float:
    """The README path with FlatRMSprop against torch.optim.RMSprop (max weight difference, float64)."""
    return readme_path_weights(actor64, P, [(torch.optim.RMSprop, "auto"), (FlatRMSprop, "auto")], 6, False)


def check_fused_agreement(actor64, P: int) -> float:
    """The README path's loss with implementation 'fused' against 'autograd' (max weight difference, float64)."""
    return readme_path_weights(actor64, P, [(torch.optim.RMSprop, "fused"), (torch.optim.RMSprop, "autograd")], 8, True)


def main() -> None:
    global S
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--shape", choices=sorted(SHAPES), default="walker",
                   help="the policy's and f's sizes: the walker's (default) or Hopper-v5's (domain=mujoco)")
    p.add_argument("--quick", action="store_true", help="fewer steps and repeats")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--repeats", type=int, default=None)
    p.add_argument("--no-compile", action="store_true", help="skip the torch.compile variants")
    args = p.parse_args()
    S = SHAPES[args.shape]
    torch.set_num_threads(args.threads)
    repeats = args.repeats or (3 if args.quick else 7)
    compile_ok = not args.no_compile and (shutil.which("g++") or shutil.which("cc")) is not None
    print(machine_line())
    print(f"command: python benchmarks/bench_td_neural.py {' '.join(sys.argv[1:])}")
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(0)

    actor = make_actor()
    net = next(m for m in actor.modules() if isinstance(m, GaussianMLP))
    P = num_parameters(actor)
    pol = policy_parts(net)
    ds, dl, _ = check_agreement(actor, net, P)
    ds64, dl64, loss64 = check_agreement(actor, net, P, torch.float64)
    dl64 /= max(abs(loss64), 1.0)
    dflat = check_flat_agreement(copy.deepcopy(actor).to(torch.float64), P)
    dopt = check_flat_optimizer_agreement(copy.deepcopy(actor).to(torch.float64), P)
    dfused = check_fused_agreement(copy.deepcopy(actor).to(torch.float64), P)
    print(f"agreement: max score difference {ds:.1e}, loss difference {dl:.1e} (ours vs plain torch); "
          f"at float64 {ds64:.1e} and {dl64:.1e} (relative); "
          f"FlatMLPTD vs MinibatchTD + RMSprop after 3 iterations at float64: max weight difference {dflat:.1e}; "
          f"FlatRMSprop vs torch.optim.RMSprop after 20 minibatches at float64: {dopt:.1e}; "
          f"StateDistGradLoss fused vs autograd after 20 RMSprop steps at float64: {dfused:.1e}")
    if not (ds < 1e-3 and dl < 1e-3 * 10 and ds64 < 1e-10 and dl64 < 1e-10 and dflat < 1e-10 and dopt < 1e-10
            and dfused < 1e-10):
        raise SystemExit("the variants disagree: the timings below would be meaningless")
    f_dims = "-".join(str(d) for d in (S.obs, *S.f_hidden, P))
    print(f"shape: {args.shape}, {S.about}: policy {'-'.join(str(d) for d in (S.obs, *S.hidden, S.act))} "
          f"({pol.activation}, std {S.std}{', standardised inputs' if S.obs_norm else ''}); "
          f"the trainer's call: {S.iteration:,} transitions")
    print(f"|theta| = {P}, f: {f_dims} ({sum(q.numel() for q in make_f(P).parameters()):,} weights); "
          f"{torch.get_num_threads()} torch thread(s); median of {repeats} alternated repeats")

    # ------------------------------------------------------------- the floor
    floor = Floor(P, gen)
    k = 100 if args.quick else 300

    def loop(fn):
        def run():
            for _ in range(k):
                fn()
            return k
        return run

    parts = {"GEMMs (2 forwards + backward)": loop(floor.gemms), "RMSprop pass, flat eager (4 ops)": loop(floor.rmsprop)}
    if compile_ok:
        fused = torch.compile(_rmsprop_fused, fullgraph=True, dynamic=False)
        parts["RMSprop pass, torch.compile (one loop)"] = loop(lambda: fused(floor.flat, floor.grad, floor.sa, 1e-4))
    rates = interleaved(parts, repeats)
    ms = {n: 1e3 / median(v) for n, v in rates.items()}
    opt_ms = min(v for n, v in ms.items() if n.startswith("RMSprop"))
    floor_ms = ms["GEMMs (2 forwards + backward)"] + opt_ms
    print(f"\nfloor of one TD step at minibatch {MB} (each part alone)")
    for n, v in ms.items():
        extra = f"   {floor.flops / 1e6:.1f} MFLOP, {floor.flops / v / 1e6:.1f} GFLOP/s" if n.startswith("GEMMs") else \
            f"   {floor.n:,} weights"
        print(f"  {n:<42}{v:8.3f} ms{extra}")
    print(f"  {'floor = GEMMs + fastest optimiser pass':<42}{floor_ms:8.3f} ms  = {MB / floor_ms * 1e3:,.0f} transitions/s")

    # ------------------------------------------------------------- the steps
    per_mb = 40 if args.quick else 120
    batches = make_batches(per_mb, MB, gen)
    iteration = torch.cat(make_batches(S.iteration // MB, MB, gen))
    variants = {}
    readme = [("README path: StateDistGradLoss + RMSprop", {}, {}),
              ("README path, implementation='autograd': + RMSprop", {}, {"implementation": "autograd"}),
              ("README path: StateDistGradLoss + RMSprop(foreach)", {"foreach": True}, {}),
              ("README path: StateDistGradLoss + FlatRMSprop", {}, {"optimizer": FlatRMSprop})]
    if compile_ok:
        readme += [("README path, torch.compile(update): + RMSprop", {}, {"compile": True}),
                   ("README path, torch.compile(update): + FlatRMSprop", {}, {"compile": True, "optimizer": FlatRMSprop})]
    for label, okw, kw in [("plain torch (autograd), RMSprop", {}, {})] + readme:
        runner = PlainTD(net, P, okw) if label.startswith("plain") else OursTD(actor, P, okw, **kw)
        if kw.get("compile"):
            for b in batches[:3]:  # compile outside the timing
                runner.step(b)

        def run(runner=runner):
            for b in batches:
                runner.step(b)
            return per_mb * MB

        variants[label] = run

    def trainer_variant(make):
        loss = StateDistGradLoss(make_f(P, input_norm=True), actor)
        updater = make(loss)
        updater(iteration)
        updater.end_iteration()

        def run():
            updater(iteration)
            updater.end_iteration()
            return S.iteration

        return run

    variants["trainer: FlatMLPTD (default)"] = trainer_variant(lambda loss: make_minibatch_td(loss, lr=1e-4, minibatch=MB))
    if compile_ok:
        variants["trainer: FlatMLPTD(compile=True)"] = trainer_variant(
            lambda loss: FlatMLPTD(loss, lr=1e-4, minibatch=MB, compile=True))
    variants["trainer before: MinibatchTD + RMSprop"] = trainer_variant(
        lambda loss: MinibatchTD(loss, torch.optim.RMSprop(loss.parameters(), lr=1e-4), minibatch=MB))
    rates = interleaved(variants, repeats)
    med = print_table(f"TD step at minibatch {MB} (scores + forwards + backward + RMSprop)", rates,
                      "plain torch (autograd), RMSprop", "transitions/s")
    floor_rate = MB / floor_ms * 1e3
    print(f"\nfraction of the floor ({floor_rate:,.0f} transitions/s = {floor_ms:.3f} ms per step):")
    for n, r in med.items():
        print(f"  {n:<52}{r / floor_rate:6.2f}   ({MB / r * 1e3:.2f} ms per step)")
    print(machine_line())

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

        def inline():
            for _ in range(n_fast):
                inline_scores(pol, x, a)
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
