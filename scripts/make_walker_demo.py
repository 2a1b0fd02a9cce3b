#!/usr/bin/env python
"""Record the walker's single demonstration: one successful noisy traversal by the oracle.

    python scripts/make_walker_demo.py                 # writes torchrl_sail/assets/walker/demo{,.json}

Runs the oracle (``scripts/train_walker_oracle.py``) deterministically on the NOISY walker
(torque noise N(0, 0.1^2) held 5 frames) with env seeds ``--seed``, ``--seed + 1``, ... and
keeps the first episode that reaches the far end. The clean (pre-noise) oracle actions are
stored. With ``--oracle-eval-episodes N`` it also measures the oracle's failure rate under
the noise and records it in the json.
"""
from __future__ import annotations

import argparse
import json
import os
import sys

import torch

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from torchrl_sail.data import save_demonstrations  # noqa: E402
from torchrl_sail.envs.bipedal import WALKER_ORACLE_PATH, load_walker_oracle  # noqa: E402
from torchrl_sail.domains.walker import (  # noqa: E402
    WALKER_DEMO_PATH,
    evaluate_failure_rate,
    make_walker_demonstration,
)
from torchrl_sail.utils.io import atomic_json_dump  # noqa: E402


def main(argv=None) -> int:
    torch.set_num_threads(1)
    torch.multiprocessing.set_sharing_strategy("file_system")  # the 2-worker evaluation (see make_walker_collector)
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--oracle", default=WALKER_ORACLE_PATH)
    p.add_argument("--out", default=WALKER_DEMO_PATH)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--oracle-eval-episodes", type=int, default=0)
    p.add_argument("--eval-workers", type=int, default=2)
    args = p.parse_args(argv)
    oracle = load_walker_oracle(args.oracle)
    demo, info = make_walker_demonstration(oracle, seed=args.seed)
    save_demonstrations(demo, args.out)
    info["oracle"] = os.path.relpath(args.oracle, ROOT)
    info["command"] = "python scripts/make_walker_demo.py " + " ".join(argv if argv is not None else sys.argv[1:])
    if args.oracle_eval_episodes:
        info["oracle_noisy_eval"] = evaluate_failure_rate(oracle, args.oracle_eval_episodes, seed=12345,
                                                          workers=args.eval_workers)
    atomic_json_dump(info, args.out + ".json")
    print(json.dumps({k: v for k, v in info.items() if k != "tries"}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
