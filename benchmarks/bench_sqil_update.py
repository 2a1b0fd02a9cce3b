"""SQIL's SAC step at Hopper's shape, against a plain-torch loop of the same math.

What ``algo=sqil domain=mujoco`` builds for Hopper-v5 (``conf/domain/mujoco.yaml``,
``conf/algo_domain/sqil_mujoco.yaml``): the actor ``make_gaussian_actor(11, 3, hidden=(64, 64))``
with a learned scale (:func:`~torchrl_sail.modules.with_learned_scale`), two Q networks
``make_mlp_qvalue(11, 3, (256, 256))`` (ReLU, input standardised by the demonstrations, the
action clipped to [-1, 1]) and their targets, batches of 256 (128 demonstrated transitions with
reward 1, 128 of the agent's from a replay buffer with reward 0), Adam at 3e-4, a soft target
update (tau 0.005) after every step.

**Variants**, same run, alternated; each call takes ``--steps`` SAC steps (the rate is SAC steps/s):

* ``plain torch``: the reference, the same math in plain torch on the same networks
  (``nn.Module`` calls, ``torch.distributions.Normal``, the batches drawn by index from
  preallocated tensors, ``torch.optim.Adam``, the soft update by ``lerp_``);
* ``SQILUpdater``: what the trainer runs, :class:`~torchrl_sail.baselines.SQILUpdater` (TorchRL's
  ``SACLoss`` with its ``vmap`` over the two Q networks, a TorchRL ``ReplayBuffer``,
  ``SoftUpdate``), called with a collected batch of 64 frames as each round is.

Before timing, both start from the same weights and draw the same batches and the same noise
(one seed) for three steps; the run stops if their losses differ by more than 1e-4 (relative)
or a weight by more than 1e-4.

Run: ``python benchmarks/bench_sqil_update.py [--quick] [--threads N]``.
The figures are only comparable within one run (shared, noisy machine).
"""
from __future__ import annotations

import copy
import sys

import torch
from _common import interleaved, print_table, quick_args
from tensordict import TensorDict

from torchrl_sail.baselines.sqil import SQILUpdater, demonstration_transitions
from torchrl_sail.modules import GaussianMLP, make_gaussian_actor, make_mlp_qvalue, with_learned_scale

OBS, ACT, BATCH, FRAMES = 11, 3, 256, 64


def random_frames(n: int) -> TensorDict:
    """``n`` transitions of Hopper's shape (a collector batch, flat)."""
    term = torch.rand(n, 1) < 0.01
    return TensorDict({"observation": torch.randn(n, OBS), "action": torch.rand(n, ACT) * 2 - 1,
                       "next": {"observation": torch.randn(n, OBS), "reward": torch.randn(n, 1),
                                "terminated": term, "done": term.clone()}}, [n])


class PlainSAC:
    """SQIL's SAC step written in plain torch, from an updater's weights, buffers and random streams."""

    def __init__(self, up: SQILUpdater, actor_net: GaussianMLP, q_net: torch.nn.Module, capacity: int) -> None:
        loss = up.loss
        self.actor = copy.deepcopy(actor_net)
        self.q = [copy.deepcopy(q_net) for _ in range(2)]
        self.q_target = [copy.deepcopy(q_net) for _ in range(2)]
        with torch.no_grad():
            for i in range(2):
                TensorDict.from_module(self.q[i]).data.copy_(loss.qvalue_network_params[i].get("module").data)
                TensorDict.from_module(self.q_target[i]).data.copy_(loss.target_qvalue_network_params[i].get("module").data)
            TensorDict.from_module(self.actor).data.copy_(
                loss.actor_network_params.get(("module", "0", "module")).data)
        self.log_alpha = torch.nn.Parameter(loss.log_alpha.detach().clone())
        self.target_entropy = float(loss.target_entropy)
        self.gamma, self.tau = float(loss.value_estimator.gamma), 0.005
        params = list(self.actor.parameters()) + [p for q in self.q for p in q.parameters()] + [self.log_alpha]
        self.optimizer = torch.optim.Adam(params, lr=3e-4)
        d = up.demonstrations
        self.demo = [d.get("observation"), d.get("action"), d.get(("next", "observation")),
                     d.get(("next", "terminated")).reshape(-1).float()]
        self.buf = [torch.zeros(capacity, OBS), torch.zeros(capacity, ACT), torch.zeros(capacity, OBS),
                    torch.zeros(capacity)]
        self.size = 0
        self.generator = torch.Generator().manual_seed(0)

    def extend(self, frames: TensorDict) -> None:
        n = frames.shape[0]
        for buf, x in zip(self.buf, (frames.get("observation"), frames.get("action"),
                                     frames.get(("next", "observation")),
                                     frames.get(("next", "terminated")).reshape(-1).float())):
            buf[self.size:self.size + n] = x
        self.size += n

    def step(self) -> dict[str, torch.Tensor]:
        k = BATCH // 2
        di = torch.randint(self.demo[0].shape[0], (k,), generator=self.generator)
        ai = torch.randint(self.size, (k,))
        obs, act, nxt, term = (torch.cat([d[di], b[ai]]) for d, b in zip(self.demo, self.buf))
        reward = torch.cat([torch.ones(k), torch.zeros(k)])
        alpha = self.log_alpha.detach().exp()
        with torch.no_grad():
            dist = torch.distributions.Normal(*self.actor(nxt))
            a2 = dist.rsample()
            lp2 = dist.log_prob(a2).sum(-1)
            v = (torch.stack([q(nxt, a2).squeeze(-1) for q in self.q_target]) - alpha * lp2).min(0).values
            target = reward + self.gamma * (1 - term) * v
        pred = torch.stack([q(obs, act).squeeze(-1) for q in self.q])
        loss_q = (pred - target).pow(2).sum(0).mean()
        dist = torch.distributions.Normal(*self.actor(obs))
        a = dist.rsample()
        lp = dist.log_prob(a).sum(-1)
        for q in self.q:  # the actor's loss does not move the Q networks
            q.requires_grad_(False)
        qa = torch.stack([q(obs, a).squeeze(-1) for q in self.q]).min(0).values
        for q in self.q:
            q.requires_grad_(True)
        loss_actor = (alpha * lp - qa).mean()
        loss_alpha = (-self.log_alpha * (lp.detach() + self.target_entropy)).mean()
        self.optimizer.zero_grad(set_to_none=True)
        (loss_q + loss_actor + loss_alpha).backward()
        self.optimizer.step()
        with torch.no_grad():
            for q, qt in zip(self.q, self.q_target):
                for p, pt in zip(q.parameters(), qt.parameters()):
                    pt.lerp_(p, self.tau)
        return {"loss_qvalue": loss_q, "loss_actor": loss_actor, "loss_alpha": loss_alpha}


def build(steps: int, capacity: int, seed: int = 0):
    """The updater and the plain reference from one seed, with the same demonstrations and the same buffer."""
    torch.manual_seed(seed)
    demos = TensorDict({"observation": torch.randn(1000, OBS), "action": torch.rand(1000, ACT) * 2 - 1,
                        "episode": torch.zeros(1000, dtype=torch.long)}, [1000])
    actor = with_learned_scale(make_gaussian_actor(OBS, ACT, (64, 64), std=0.3))
    qvalue = make_mlp_qvalue(OBS, ACT, (256, 256), demonstrations=demonstration_transitions(demos),
                             action_bounds=(-1.0, 1.0))
    up = SQILUpdater(actor, qvalue, demos, batch_size=BATCH, updates_per_round=steps, buffer_capacity=capacity,
                     alpha_init=0.1, generator=torch.Generator().manual_seed(0))
    actor_net = next(m for m in actor.modules() if isinstance(m, GaussianMLP))
    plain = PlainSAC(up, actor_net, qvalue.module, capacity)
    first = random_frames(4096)
    up.extend(first)
    plain.extend(first)
    return up, plain


def check() -> None:
    """Three steps of each from the same weights, batches and noise: the same losses and weights."""
    up, plain = build(steps=1, capacity=10_000)
    for step in range(3):
        frames = random_frames(FRAMES)
        state = torch.random.get_rng_state()
        ours = up(frames)
        torch.random.set_rng_state(state)
        plain.extend(frames)
        ref = {k: float(v.detach()) for k, v in plain.step().items()}
        for key, value in ref.items():
            if abs(ours[key] - value) > 1e-4 * max(1.0, abs(value)):
                sys.exit(f"check failed at step {step}: {key} {ours[key]:.6g} (SQILUpdater) vs {value:.6g} (plain)")
    theirs = up.loss.qvalue_network_params[0].get("module").flatten_keys()
    mine = TensorDict.from_module(plain.q[0]).flatten_keys()
    worst = max(float((theirs[k] - mine[k]).detach().abs().max()) for k in mine.keys())
    if worst > 1e-4:
        sys.exit(f"check failed: the first Q network's weights differ by {worst:.3g} after 3 steps")
    print(f"check: 3 steps from the same weights, batches and noise: losses within 1e-4, weights within {worst:.1e}")


def main() -> None:
    args = quick_args()
    check()
    steps, repeats = (16, 3) if args.quick else (64, 7)
    up, plain = build(steps=steps, capacity=200_000)

    def ours() -> int:
        up(random_frames(FRAMES))
        return steps

    def reference() -> int:
        plain.extend(random_frames(FRAMES))
        for _ in range(steps):
            plain.step()
        return steps

    rates = interleaved({"plain torch": reference, "SQILUpdater": ours}, repeats=repeats)
    print_table(f"SQIL's SAC step, Hopper shape (batch {BATCH}, Q 256-256, actor 64-64), {steps} steps per call",
                rates, "plain torch", "SAC steps/s")


if __name__ == "__main__":
    main()
