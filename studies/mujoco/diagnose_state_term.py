"""What SAIL's state term does on a MuJoCo env: the learnt ``f_w`` read back from run checkpoints.

SAIL's policy step follows ``mean_D[g(s, a)] + state_coef * (mean_D[f_w(s)] - mu)``: the first part is
behaviour cloning's gradient, the second the state term. This script loads the ``checkpoint.pt`` of
``sail`` / ``sail_reuse`` runs on the ``mujoco`` domain and measures, at each run's policy:

* ``|state|``: the norm of the state term on the run's demonstrations (and on the other shipped
  demonstration sets), ``|bc|``: the norm of behaviour cloning's gradient there, and their cosine;
* ``|theta - bc|``: how far the policy moved from its BC start (L2 over the trained parameters);
* ``|agent|``: the norm of ``mean f_w - mu`` over fresh states of the policy itself (stochastic
  actions, as the collector samples). The true ``grad log d`` has mean zero under ``d``, so this is zero
  for a perfect ``f_w`` and ``mu``; its size against ``|state|`` says how much of the state term is
  the estimator's own offset;
* ``|f - mu|`` on each demonstrated state of the first set, binned by the state's distance to the
  nearest of the policy's own states (in units of their per-coordinate standard deviation): TD trains
  ``f_w`` only where the agent goes, and elsewhere its output is the network's extrapolation.

* ``noisy len``: the mean length of those episodes (the policy SAIL differentiates samples its actions;
  where its episodes end early, most demonstrated states are outside what TD trains ``f_w`` on);
* ``return`` (with ``--return-episodes N``): the deterministic policy's normalised return over ``N`` episodes;
* for a checkpoint after another of the same run (``RUN/snaps/ck_*.pt`` copies, in order): the cosine of
  the state term with the one before (``cos(s,s-)``) and of the policy's move since then with the state
  term (``cos(d,s-)``) and with behaviour cloning's gradient (``cos(d,bc-)``) there.

A run with ``algo.policy_start_episodes`` larger than its episodes keeps its BC policy fixed, so its
``f_w`` is learnt for that one policy.

Run (with the ``mujoco`` extra; the runs from ``python -m torchrl_sail domain=mujoco ...``)::

    python studies/mujoco/diagnose_state_term.py --runs RUN_A RUN_B --labels A B --demos hopper_1 hopper_4 hopper_25 \
        --out state_term.json
    python studies/mujoco/diagnose_state_term.py --runs RUN/snaps/ck_*.pt --demos hopper_1 --return-episodes 5

It prints one table and writes the numbers as JSON. It is a study script, not part of the package.
"""
from __future__ import annotations

import argparse
import os
import sys

import torch

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)


def _sub(state: dict, prefix: str) -> dict:
    """The entries of a flat checkpoint dictionary under ``prefix`` (nested dicts flattened with dots)."""
    flat = {}

    def walk(d, p):
        for k, v in d.items():
            if isinstance(v, dict):
                walk(v, f"{p}{k}.")
            else:
                flat[f"{p}{k}"] = v

    walk(state, "")
    return {k[len(prefix):]: v for k, v in flat.items() if k.startswith(prefix)}


def run_command(run: str) -> str:
    """The ``sail`` command line of a run directory (its Hydra overrides, without the run directory)."""
    from omegaconf import OmegaConf

    overrides = [str(o) for o in OmegaConf.load(os.path.join(run, ".hydra", "overrides.yaml"))
                 if not str(o).startswith(("hydra.run.dir", "trainer.progress", "resume="))]
    # the policy rate the run used, also where it came from a preset (presets change; the record must not)
    rate = OmegaConf.load(os.path.join(run, ".hydra", "config.yaml")).algo.get("policy_lr")
    if rate is not None and not any(o.startswith("algo.policy_lr=") for o in overrides):
        overrides.append(f"algo.policy_lr={rate:g}")
    return " ".join(["sail", *overrides])


def split_run(path: str) -> tuple[str, str]:
    """``(run directory, checkpoint file)`` of a run directory (its ``checkpoint.pt``) or of a checkpoint file.

    A checkpoint file may be a copy kept anywhere under its run directory (``RUN/snaps/ck_007.pt``): the
    run directory is its nearest ancestor with a ``bc_policy.pt``.
    """
    if os.path.isdir(path):
        return path, os.path.join(path, "checkpoint.pt")
    run = os.path.dirname(os.path.abspath(path))
    while not os.path.isfile(os.path.join(run, "bc_policy.pt")):
        parent = os.path.dirname(run)
        if parent == run:
            raise SystemExit(f"{path}: no run directory (with bc_policy.pt) above this checkpoint")
        run = parent
    return run, path


def load_run(path: str, bc_policy_path: str | None = None):
    """``(actor, f, mu, meta)`` at a run's checkpoint (``path``: the run directory or a checkpoint file)."""
    run, checkpoint = split_run(path)
    from torchrl_sail.domains.gym import _policy_net, load_gym_policy
    from torchrl_sail.modules import make_mlp_grad_net

    ck = torch.load(checkpoint, weights_only=True, map_location="cpu")
    actor, meta = load_gym_policy(bc_policy_path or os.path.join(run, "bc_policy.pt"))
    _, net = _policy_net(actor)
    policy = _sub(ck, "step.objective.actor_network_params.module.0.module.")
    net.load_state_dict({**net.state_dict(), **policy})
    f_state = _sub(ck, "step.grad_net.module.")
    hidden = sorted({int(k.split(".")[1]) for k in f_state if k.startswith("1.") and k.endswith(".weight")})
    widths = [f_state[f"1.{i}.weight"].shape[0] for i in hidden[:-1]]
    in_features = f_state["1.0.weight"].shape[1]
    num_params = f_state[f"1.{hidden[-1]}.weight"].shape[0]
    f = make_mlp_grad_net(in_features, num_params, tuple(widths), input_norm="0.loc" in f_state)
    f.module.load_state_dict(f_state)
    mu = _sub(ck, "step.mu.")["mu"]
    return actor, f, mu, {"iteration": int(ck["state"]["iteration"]), "frames": int(ck["state"]["frames"]),
                          "env_id": meta["env_id"]}


@torch.no_grad()
def f_mean(f, observation: torch.Tensor, mu: torch.Tensor) -> torch.Tensor:
    from tensordict import TensorDict

    out = f(TensorDict({"observation": observation}, [observation.shape[0]]))["state_dist_grad"]
    return out.mean(0) - mu


@torch.no_grad()
def agent_states(actor, env_id: str, episodes: int, seed: int) -> torch.Tensor:
    """States of the policy's own episodes, actions sampled (as the collector does)."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from torchrl_sail.envs import make_gym_env

    env = make_gym_env(env_id, 1, seed=seed)
    obs = []
    for k in range(episodes):
        env.set_seed(seed + k)
        with set_exploration_type(ExplorationType.RANDOM):
            roll = env.rollout(1000, actor)
        obs.append(roll["observation"].reshape(-1, roll["observation"].shape[-1]))
    env.close()
    return torch.cat(obs)


@torch.no_grad()
def support_profile(f, mu: torch.Tensor, demo_obs: torch.Tensor, agent_obs: torch.Tensor,
                    edges=(0.0, 0.5, 1.0, 2.0, 4.0, float("inf"))) -> list[dict]:
    """``|f_w(s) - mu|`` on demonstrated states binned by their distance to the agent's own states.

    The distance is to the nearest agent state, in units of the agent states' per-coordinate standard
    deviation. TD trains ``f_w`` only where the agent goes; far from there its output is the network's
    extrapolation.
    """
    from tensordict import TensorDict

    scale = agent_obs.std(0).clamp_min(1e-6)
    dist = torch.cdist(demo_obs / scale, agent_obs / scale).min(1).values
    out = f(TensorDict({"observation": demo_obs}, [demo_obs.shape[0]]))["state_dist_grad"]
    norm = (out - mu).norm(dim=-1)
    bins = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        m = (dist >= lo) & (dist < hi)
        if m.any():
            bins.append({"distance": [lo, hi], "states": int(m.sum()), "f_minus_mu_norm": float(norm[m].mean()),
                         "state_term_norm": float((out[m].mean(0) - mu).norm())})
    return bins


def cosine(a: torch.Tensor, b: torch.Tensor) -> float:
    return float(torch.nn.functional.cosine_similarity(a, b, dim=0))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--runs", nargs="+", required=True, help="run directories with checkpoint.pt and bc_policy.pt")
    p.add_argument("--demos", nargs="+", default=["hopper_1", "hopper_4", "hopper_25"],
                   help="shipped demonstration sets (conf/demos/<name>) to evaluate the state term on")
    p.add_argument("--episodes", type=int, default=10, help="fresh episodes of each run's policy")
    p.add_argument("--seed", type=int, default=20_000, help="seed of the fresh episodes")
    p.add_argument("--return-episodes", type=int, default=0,
                   help="also the normalised return of the deterministic policy over this many episodes (0: not measured)")
    p.add_argument("--labels", nargs="+", default=None, help="a name for each run in the table (default: its folder)")
    p.add_argument("--out", default=None, help="write the numbers here as JSON")
    args = p.parse_args(argv)
    torch.set_num_threads(1)

    from studies.policy_drift import likelihood_gradient, parameter_vector
    from torchrl_sail.data import load_demonstrations
    from torchrl_sail.domains.gym import evaluate_return, load_gym_policy
    from torchrl_sail.domains.mujoco import normalised_return, reference_returns
    from torchrl_sail.envs import make_gym_env
    from torchrl_sail.utils.io import atomic_json_dump

    asset = os.path.join(ROOT, "torchrl_sail", "assets", "mujoco", "hopper")
    demo_sets = {}
    for name in args.demos:
        n = name.split("_")[-1]
        demo_sets[name] = load_demonstrations(os.path.join(asset, f"demos_{n}")).reshape(-1)

    if args.labels is not None and len(args.labels) != len(args.runs):
        p.error(f"--labels: {len(args.labels)} labels for {len(args.runs)} runs")
    labels = args.labels or [os.path.basename(os.path.normpath(r)) for r in args.runs]
    rows, previous = [], None
    for run, label in zip(args.runs, labels):
        actor, f, mu, meta = load_run(run)
        torch.manual_seed(args.seed)
        agent = agent_states(actor, meta["env_id"], args.episodes, args.seed)
        a_term = f_mean(f, agent, mu)
        run_dir, _ = split_run(run)
        start = parameter_vector(load_gym_policy(os.path.join(run_dir, "bc_policy.pt"))[0])
        row = {"run": os.path.basename(os.path.normpath(run_dir)), "label": label, "command": run_command(run_dir), **meta,
               "agent_states": int(agent.shape[0]), "noisy_episode_length": agent.shape[0] / args.episodes,
               "agent_norm": float(a_term.norm()), "distance_from_bc": float((parameter_vector(actor) - start).norm()),
               "sets": {}}
        if args.return_episodes:
            ref = reference_returns(meta["env_id"])
            env = make_gym_env(meta["env_id"], 1, seed=args.seed)
            ret = evaluate_return(env, actor, args.return_episodes, args.seed)["return_mean"]
            env.close()
            row["normalised_return"] = normalised_return(ret, ref["expert_return"], ref["random_return"])
        theta = parameter_vector(actor)
        # a checkpoint of the same run as the row before: how the policy moved since, against the terms there
        before = previous if previous is not None and previous["run_dir"] == run_dir else None
        current = {"run_dir": run_dir, "theta": theta}
        for name, demos in demo_sets.items():
            s_term = f_mean(f, demos["observation"], mu)
            g = likelihood_gradient(actor, demos)
            current[name] = (s_term, g)
            row["sets"][name] = {"state_norm": float(s_term.norm()), "bc_norm": float(g.norm()),
                                 "cos_state_bc": cosine(s_term, g), "cos_state_agent": cosine(s_term, a_term),
                                 "state_minus_agent_norm": float((s_term - a_term).norm())}
            if before is not None:
                step = theta - before["theta"]
                s_prev, g_prev = before[name]
                row["sets"][name].update(cos_state_previous=cosine(s_term, s_prev),
                                         cos_step_previous_state=cosine(step, s_prev),
                                         cos_step_previous_bc=cosine(step, g_prev))
        if before is not None:
            row["step_norm"] = float((theta - before["theta"]).norm())
        previous = current
        row["support"] = support_profile(f, mu, demo_sets[args.demos[0]]["observation"], agent)
        rows.append(row)

    print(f"{'run':34s} {'iter':>5s} {'demos':10s} {'|state|':>9s} {'|bc|':>9s} {'cos(s,bc)':>9s} "
          f"{'|agent|':>9s} {'cos(s,ag)':>9s} {'|theta-bc|':>10s} {'noisy len':>9s} {'return':>7s} "
          f"{'cos(s,s-)':>9s} {'cos(d,s-)':>9s} {'cos(d,bc-)':>10s}")
    for row in rows:
        for name, s in row["sets"].items():
            ret = row.get("normalised_return")
            print(f"{row['run'][:34]:34s} {row['iteration']:5d} {name:10s} {s['state_norm']:9.3g} {s['bc_norm']:9.3g} "
                  f"{s['cos_state_bc']:9.3f} {row['agent_norm']:9.3g} {s['cos_state_agent']:9.3f} {row['distance_from_bc']:10.3g} "
                  f"{row['noisy_episode_length']:9.1f} " + (f"{ret:7.3f} " if ret is not None else f"{'-':>7s} ")
                  + " ".join(f"{s[k]:{w}.3f}" if k in s else f"{'-':>{w}s}" for k, w in
                             (("cos_state_previous", 9), ("cos_step_previous_state", 9), ("cos_step_previous_bc", 10))))
    for row in rows:
        print(f"{row['run']}: |f(s) - mu| on {args.demos[0]} by distance to the agent's states (agent std units):")
        for b in row["support"]:
            print(f"    [{b['distance'][0]:g}, {b['distance'][1]:g}): {b['states']:5d} states, mean |f - mu| "
                  f"{b['f_minus_mu_norm']:9.3g}, |mean f - mu| {b['state_term_norm']:9.3g}")
    if args.out:
        atomic_json_dump({"demos": args.demos[0], "episodes": args.episodes, "seed": args.seed, "runs": rows}, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
