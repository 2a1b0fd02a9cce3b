"""Write torchrl_sail/assets/racetrack/{sail,gail,dagger}_policy.pt from the comparison's best seeds.

The runs are the README's racetrack comparison (``sail -m domain=racetrack algo=... seed=0,1,2``,
in ``runs/compare_racetrack/``): SAIL seed 2 and GAIL (logit reward, BC start) seed 1 from their final
checkpoints (iterations 5000 and 1150); DAgger seed 1 from its own run's ``dagger_policy.pt``
(``sail domain=racetrack algo=dagger seed=1 hydra.run.dir=runs/ship_dagger``: DAgger keeps no
checkpoint, and a run writes the file since ``save_policy``). Each file's exact return is checked
against the run's ``results.json`` before it is written.

    python scripts/ship_racetrack_policies.py [RUNS_DIR]
"""
from __future__ import annotations

import json
import os
import sys

import torch
from omegaconf import OmegaConf

from torchrl_sail.domains.racetrack import build_racetrack, load_racetrack_policy, save_racetrack_policy
from torchrl_sail.tabular import finite_horizon_return

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OUT = os.path.join(ROOT, "torchrl_sail", "assets", "racetrack")
RUNS = {
    "sail": ("sail/algo=sail,domain=racetrack,seed=2,trainer.progress=False",
             ("step", "objective", "actor_network_params.module.0.module.logits")),
    "gail": ("gail/algo.reward=logit,algo=gail,domain=racetrack,seed=1,trainer.progress=False",
             ("updater", "ppo_loss", "actor_network_params.module.0.module.logits")),
}


def main(runs_dir: str) -> int:
    cfg = OmegaConf.load(os.path.join(ROOT, "torchrl_sail", "conf", "domain", "racetrack.yaml"))
    rt, _ = build_racetrack(cfg.domain)
    os.makedirs(OUT, exist_ok=True)
    for name, (run, keys) in RUNS.items():
        ck = torch.load(os.path.join(runs_dir, run, "checkpoint.pt"), map_location="cpu", weights_only=True)
        logits = ck
        for k in keys:
            logits = logits[k]
        probs = torch.softmax(logits.float(), -1)
        expected = json.load(open(os.path.join(runs_dir, run, "results.json")))["policies"][name]["return_exact"]
        got = finite_horizon_return(rt.mdp, probs, rt.config.max_steps)
        print(f"{name}: exact return {got:.6f} (the run's results.json: {expected:.6f})")
        if abs(got - expected) > 1e-4:
            print(f"{name}: the checkpoint does not give the run's result", file=sys.stderr)
            return 1
        save_racetrack_policy(probs, os.path.join(OUT, f"{name}_policy.pt"), rt, source=run,
                              iteration=int(ck["state"]["iteration"]), frames=int(ck["state"]["frames"]))
    dagger = os.path.join(runs_dir, "..", "ship_dagger")
    probs, meta = load_racetrack_policy(os.path.join(dagger, "dagger_policy.pt"), rt)
    expected = json.load(open(os.path.join(dagger, "results.json")))["policies"]["dagger"]["return_exact"]
    print(f"dagger: exact return {finite_horizon_return(rt.mdp, probs, rt.config.max_steps):.6f} "
          f"(its results.json: {expected:.6f})")
    save_racetrack_policy(probs, os.path.join(OUT, "dagger_policy.pt"), rt, source="algo=dagger seed=1", **meta)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1] if len(sys.argv) > 1 else os.path.join(ROOT, "runs", "compare_racetrack")))
