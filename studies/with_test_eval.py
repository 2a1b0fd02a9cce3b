"""Copy a run's results.json with its final policies' metrics taken from a 1000-traversal test evaluation.

    python scripts/with_test_eval.py RUN_RESULTS OUT_RESULTS [TEST_RESULTS ...]

The first TEST_RESULTS that exists (a ``mode=eval`` results.json, e.g. ``runs/walker5/eval_seed0_eval10000``'s
or its kept copy in ``checkpoints/``) replaces the metrics of each policy the run also has, so that
``python -m torchrl_sail.aggregate --compare`` reads the run's history (its training evaluations, the
curve) and the test as its final point. ``final_evaluation`` records which file gave them (None: none
existed and the run's own final evaluation stays) and ``final_evaluation_policies`` which policies it
replaced (a policy the test did not evaluate keeps the run's own, shorter, final evaluation). The
output is written atomically.
"""
from __future__ import annotations

import json
import os
import sys


def main(argv: list[str]) -> int:
    if len(argv) < 2:
        print(__doc__, file=sys.stderr)
        return 2
    src, dest, *tests = argv
    with open(src) as fh:
        run = json.load(fh)
    run["final_evaluation"], run["final_evaluation_policies"] = None, []
    for path in tests:
        if not os.path.exists(path):
            continue
        with open(path) as fh:
            test = json.load(fh)
        shared = [name for name in test.get("policies", {}) if name in run.get("policies", {})]
        if not shared:
            raise SystemExit(f"{path} evaluates {sorted(test.get('policies', {}))}, none of the run's "
                             f"{sorted(run.get('policies', {}))}")
        for name in shared:
            run["policies"][name] = test["policies"][name]
        run["final_evaluation"], run["final_evaluation_policies"] = path, sorted(shared)
        break
    os.makedirs(os.path.dirname(dest) or ".", exist_ok=True)
    with open(dest + ".tmp", "w") as fh:
        json.dump(run, fh)
    os.replace(dest + ".tmp", dest)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
