"""Copy a run's results.json with its final policies' metrics taken from a 1000-traversal test evaluation.

    python -m studies.with_test_eval RUN_RESULTS OUT_RESULTS [TEST_RESULTS ...]

The first TEST_RESULTS that exists (a ``mode=eval`` results.json, e.g. ``runs/walker5/eval_seed0_eval10000``'s)
replaces the metrics of each policy the run also has, so that
``python -m torchrl_sail.reporting.aggregate --compare`` reads the run's history (its training evaluations,
the curve) and the test as its final point. ``final_evaluation`` records which test gave them (None: none
existed and the run's own final evaluation stays) and ``final_evaluation_policies`` which policies it
replaced (a policy the test did not evaluate keeps the run's own, shorter, final evaluation). The
output is written atomically. The study drivers' ``table`` verbs use :func:`merge` directly.
"""
from __future__ import annotations

import argparse
import copy
import json
import os


def merge(run: dict, test: dict | None, test_name: str | None) -> dict:
    """``run`` (a parsed results.json) with the metrics of the policies it shares with ``test``."""
    run = copy.deepcopy(run)
    run["final_evaluation"], run["final_evaluation_policies"] = None, []
    if test is None:
        return run
    shared = [name for name in test.get("policies", {}) if name in run.get("policies", {})]
    if not shared:
        raise SystemExit(f"{test_name} evaluates {sorted(test.get('policies', {}))}, none of the run's "
                         f"{sorted(run.get('policies', {}))}")
    for name in shared:
        run["policies"][name] = test["policies"][name]
    run["final_evaluation"], run["final_evaluation_policies"] = test_name, sorted(shared)
    return run


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m studies.with_test_eval", description=__doc__.split("\n")[0])
    parser.add_argument("run_results", help="the training run's results.json")
    parser.add_argument("out_results", help="where to write the merged results.json")
    parser.add_argument("tests", nargs="*", help="test results.json files; the first that exists is used")
    args = parser.parse_args(argv)
    with open(args.run_results) as fh:
        run = json.load(fh)
    test = name = None
    for path in args.tests:
        if os.path.exists(path):
            with open(path) as fh:
                test, name = json.load(fh), path
            break
    out = merge(run, test, name)
    os.makedirs(os.path.dirname(args.out_results) or ".", exist_ok=True)
    with open(args.out_results + ".tmp", "w") as fh:
        json.dump(out, fh)
    os.replace(args.out_results + ".tmp", args.out_results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
