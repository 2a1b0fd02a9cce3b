"""How far a walker SAIL run's policy moved from its BC start, and what pushed it.

    python -m studies.policy_drift RUN [RUN ...]

For each run (a folder with ``bc_policy.pt``, ``policies/sail_policy_*.pt`` and ``checkpoint.pt``):

* the L2 distance of every kept policy snapshot from the BC start (every 2000 iterations),
  and of the best snapshot (``best_snapshot.json``, when there is one);
* at the checkpoint's iteration, the two parts of the SAIL policy gradient on the demonstration:
  the state term ``c = mean_D f_w(s) - mu`` (read from the checkpoint's ``f_w`` and ``mu``) and
  the likelihood gradient ``mean_D grad log pi(a|s)`` of the policy saved with it; their norms and
  ratio, and how well ``c`` predicts the direction the policy moved (cosine, sign agreement).

The walker study page's account of why the policy drifts (studies/walker_reuse, table t06) was made with it.
"""
from __future__ import annotations

import argparse
import glob
import json
import os

import torch
from omegaconf import OmegaConf


def parameter_vector(actor) -> torch.Tensor:
    """The policy's trained parameters as one flat vector."""
    return torch.cat([p.detach().flatten() for p in actor.parameters() if p.requires_grad])


def likelihood_gradient(actor, demos) -> torch.Tensor:
    """``mean_D grad_theta log pi(a|s)`` over ``demos``, flat in ``parameters()`` order."""
    actor.zero_grad()
    obs = demos.select("observation").clone()
    actor.get_dist(obs).log_prob(demos.get("action")).mean().backward()
    return torch.cat([p.grad.flatten() for p in actor.parameters() if p.requires_grad])


def describe(run: str, demos) -> list[str]:
    from torchrl_sail.domains.walker import load_walker_policy
    from torchrl_sail.modules import make_mlp_grad_net

    bc = load_walker_policy(os.path.join(run, "bc_policy.pt"))[0]
    start = parameter_vector(bc)
    snaps = sorted(glob.glob(os.path.join(run, "policies", "sail_policy_*.pt")))
    lines = [f"## {run}"]
    drift = []
    for path in snaps:
        it = int(os.path.basename(path)[len("sail_policy_"):-3])
        if it % 2000 == 0:
            drift.append(f"{it}: {float((parameter_vector(load_walker_policy(path)[0]) - start).norm()):.3f}")
    lines.append("distance from BC by iteration: " + (", ".join(drift) or "no snapshots kept"))
    best = os.path.join(run, "best_snapshot.json")
    if os.path.exists(best):
        info = json.load(open(best))
        snap = load_walker_policy(os.path.join(run, info["snapshot"]))[0]
        lines.append(f"best snapshot: iteration {info['iteration']}, distance {float((parameter_vector(snap) - start).norm()):.3f}")
    ck = torch.load(os.path.join(run, "checkpoint.pt"), weights_only=False, map_location="cpu")
    step, it = ck["step"], ck["state"]["iteration"]
    weights = step["grad_net"]
    hidden = OmegaConf.load(os.path.join(run, ".hydra", "config.yaml")).domain.f_hidden
    f = make_mlp_grad_net(demos.get("observation").shape[-1], start.numel(), tuple(hidden), input_norm=True)
    f.load_state_dict(weights)
    with torch.no_grad():
        c = f(demos.select("observation").clone()).get("state_dist_grad").mean(0) - step["mu"]["mu"]
    at = os.path.join(run, "policies", f"sail_policy_{it:06d}.pt")
    policy = load_walker_policy(at if os.path.exists(at) else os.path.join(run, "sail_policy.pt"))[0]
    g = likelihood_gradient(policy, demos)
    moved = parameter_vector(policy) - start
    cos = torch.nn.functional.cosine_similarity(moved, c, 0)
    lines.append(f"at iteration {it}: |state term| {float(c.norm()):.4g}, |likelihood gradient| {float(g.norm()):.4g}, "
                 f"median per-coordinate ratio {float((c.abs() / g.abs().clamp_min(1e-12)).median()):.0f}; "
                 f"distance {float(moved.norm()):.3f}, cos(moved, state term) {float(cos):.2f}, "
                 f"same sign on {float((moved.sign() == c.sign()).float().mean()):.1%} of {start.numel()} coordinates")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="+")
    args = parser.parse_args(argv)
    from torchrl_sail.domains.walker import load_walker_demonstration

    torch.set_num_threads(1)
    demos = load_walker_demonstration(None)
    for run in args.runs:
        print("\n".join(describe(run, demos)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
