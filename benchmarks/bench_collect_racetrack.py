"""Racetrack collection, with and without an exploring behaviour, vs a plain-torch rollout of the same math.

Off-policy SAIL on the racetrack (``algo=sail_reuse``) collects one 5-step batch per
iteration from one episode in flight; on-policy SAIL collects 20 episodes side by side.
``algo.behavior_epsilon`` makes the behaviour ``(1 - eps) pi + eps uniform``
(``make_epsilon_uniform_actor``, honoured by ``TabularModelCollector``). Variants, per shape:

* ``plain eps=E`` (the reference for its epsilon): a loop over the steps in plain torch
  that a user would write: the visited rows' softmax (mixed with the uniform policy),
  inverse-CDF actions and successors from the model's tables, resets, the stacked
  ``[N, T]`` columns and the behaviour's log-probabilities. No TensorDict, no TorchRL.
* ``collector eps=E``: :class:`~torchrl_sail.tabular.collector.TabularModelCollector` on the
  behaviour actor, the whole TensorDict batch with every key a TorchRL collector writes.
* ``torchrl Collector eps=E`` [info]: TorchRL's ``Collector`` over ``TabularEnv`` +
  ``StepCounter`` with the same actor (what the model collector replaces).

Before timing it checks that the plain loop and the collector draw the same batch from the
same seed (states, actions, log-probabilities), and exits if not. Printed: frames/s and the
ratio to the plain loop of the same epsilon and shape.

Run: ``python benchmarks/bench_collect_racetrack.py [--quick] [--threads N] [--epsilon E]``.
"""
from __future__ import annotations

import argparse
import sys

import _common  # noqa: F401
import torch
from _common import interleaved, machine_line, print_table

from torchrl_sail.envs import make_racetrack
from torchrl_sail.modules import find_tabular_policy, make_epsilon_uniform_actor, make_tabular_actor
from torchrl_sail.tabular.collector import TabularModelCollector


class PlainRollout:
    """``num_envs`` episodes of a softmax table mixed with the uniform policy, in plain torch.

    It consumes its generator as the collector does (the initial states, then ``T x N x 2``
    uniforms per batch), so from the same seed the two draw the same batch.
    """

    def __init__(self, mdp, logits, *, epsilon, num_envs, steps, max_steps, seed):
        self.cdf = mdp.probs.to(torch.float32).cumsum(-1)
        self.cdf[..., -1] = 1.0 + 1e-6
        self.succ, self.terminal = mdp.successors.long(), mdp.terminal
        self.initial_cdf = mdp.initial.to(torch.float64).cumsum(0)
        self.logits, self.eps = logits, float(epsilon)
        self.n, self.steps, self.max_steps = num_envs, steps, max_steps
        self.gen = torch.Generator().manual_seed(seed)
        self.state = self._initial(num_envs)
        self.count = torch.zeros(num_envs, dtype=torch.long)

    def _initial(self, n):
        u = torch.rand(n, generator=self.gen, dtype=torch.float64) * self.initial_cdf[-1]
        return torch.searchsorted(self.initial_cdf, u, right=True).clamp_max(len(self.initial_cdf) - 1)

    def rollout(self):
        A = self.logits.shape[-1]
        s_col, a_col, s2_col, done_col = [], [], [], []
        state, count = self.state, self.count
        for u in torch.rand(self.steps, self.n, 2, generator=self.gen).unbind(0):
            probs = torch.softmax(self.logits[state], -1)
            if self.eps:
                probs = (1 - self.eps) * probs + self.eps / A
            cdf = probs.cumsum(-1)
            cdf[:, -1] = 1.0 + 1e-6
            a = (u[:, :1] >= cdf).sum(-1)
            k = (u[:, 1:] >= self.cdf[state, a]).sum(-1)
            nxt = self.succ[state, a, k]
            done = self.terminal[nxt] | (count + 1 >= self.max_steps)
            s_col.append(state), a_col.append(a), s2_col.append(nxt), done_col.append(done)
            count = torch.where(done, 0, count + 1)
            if done.any():
                nxt = nxt.clone()
                nxt[done] = self._initial(int(done.sum()))
            state = nxt
        self.state, self.count = state, count
        s, a = torch.stack(s_col, 1), torch.stack(a_col, 1)
        probs = torch.softmax(self.logits[s], -1)
        if self.eps:
            probs = (1 - self.eps) * probs + self.eps / A
        log_prob = probs.gather(-1, a.unsqueeze(-1)).squeeze(-1).log()
        return {"s": s, "a": a, "s2": torch.stack(s2_col, 1), "done": torch.stack(done_col, 1), "log_prob": log_prob}


def torchrl_collector(mdp, behavior, *, num_envs, frames, max_steps, seed):
    from torchrl.collectors import Collector
    from torchrl.envs import StepCounter, TransformedEnv

    from torchrl_sail.tabular import TabularEnv

    env = TransformedEnv(TabularEnv(mdp, num_envs=num_envs, seed=seed), StepCounter(max_steps=max_steps))
    return Collector(env, behavior, frames_per_batch=frames, total_frames=-1, auto_register_policy_transforms=False)


def check_same_batch(mdp, actor, eps, num_envs, steps, max_steps):
    """The plain loop and the collector, from one seed: the same 20 batches."""
    plain = PlainRollout(mdp, find_tabular_policy(actor).logits.detach(), epsilon=eps, num_envs=num_envs, steps=steps,
                         max_steps=max_steps, seed=7)
    ours = TabularModelCollector(mdp, make_epsilon_uniform_actor(actor, eps), num_envs=num_envs,
                                 frames_per_batch=num_envs * steps, max_steps=max_steps, seed=7)
    for i in range(20):
        p, b = plain.rollout(), ours.rollout()
        same = (torch.equal(p["s"], b["observation"]) and torch.equal(p["a"], b["action"])
                and torch.equal(p["s2"], b["next", "observation"]) and torch.equal(p["done"], b["next", "done"].squeeze(-1)))
        if not same:
            sys.exit(f"eps={eps}, {num_envs} envs: batch {i} differs between the plain loop and the collector")
        err = (p["log_prob"] - b["action_log_prob"]).abs().max().item()
        if err > 1e-4:
            sys.exit(f"eps={eps}, {num_envs} envs: log-probabilities differ by {err:.2e} at batch {i}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer rounds and batches")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--epsilon", type=float, default=0.1, help="the exploring behaviour's epsilon (besides 0)")
    ap.add_argument("--no-torchrl", action="store_true", help="skip TorchRL's Collector (the slowest variant)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    print(machine_line())
    rt = make_racetrack()
    mdp = rt.mdp
    S, A = mdp.num_states, mdp.num_actions
    # a peaked table like the supervised start's (softmax(10 * onehot)), on random actions
    actor = make_tabular_actor(S, A, 10 * torch.nn.functional.one_hot(
        torch.randint(A, (S,), generator=torch.Generator().manual_seed(0)), A).float())
    logits = find_tabular_policy(actor).logits.detach()
    max_steps, steps = 500, 5
    repeats, batches = (3, 200) if args.quick else (7, 1000)
    for num_envs, what in ((1, "sail_reuse's shape: 1 episode in flight"), (20, "on-policy SAIL's shape: 20 episodes")):
        frames = num_envs * steps
        for eps in (0.0, args.epsilon):
            check_same_batch(mdp, actor, eps, num_envs, steps, max_steps)
            plain = PlainRollout(mdp, logits, epsilon=eps, num_envs=num_envs, steps=steps, max_steps=max_steps, seed=0)
            ours = TabularModelCollector(mdp, make_epsilon_uniform_actor(actor, eps), num_envs=num_envs,
                                         frames_per_batch=frames, max_steps=max_steps, seed=0)

            def run(fn, n=batches):
                for _ in range(n):
                    fn()
                return n * frames

            variants = {f"plain eps={eps:g}": lambda: run(plain.rollout), f"collector eps={eps:g}": lambda: run(ours.rollout)}
            if not args.no_torchrl:
                stream = iter(torchrl_collector(mdp, make_epsilon_uniform_actor(actor, eps), num_envs=num_envs,
                                                frames=frames, max_steps=max_steps, seed=0))
                variants[f"torchrl Collector eps={eps:g} [info]"] = lambda: run(lambda: next(stream), max(1, batches // 10))
            rates = interleaved(variants, repeats)
            print_table(f"{what}, {steps}-step batches, epsilon {eps:g} ({batches} batches per round, "
                        f"median of {repeats})", rates, f"plain eps={eps:g}", "frames/s")


if __name__ == "__main__":
    main()
