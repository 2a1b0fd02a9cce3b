"""Pick a training run's best policy snapshot by its held-out evaluations during training.

Usage::

    python -m studies.best_snapshot RUN_DIR [--metric success_rate] [--lower-better] [--window 3]

A walker (or gym) run evaluates its policy every ``trainer.eval_interval`` iterations on
traversals of its own (evaluation seed = training seed + 10001, disjoint from the test sets at
seed + 10000 and 20000) and keeps each evaluated policy in ``policies/<name>_policy_<iteration>.pt``;
``results.json`` records the evaluations in ``history``. This command chooses the iteration
whose evaluations were best, averaged over a centred window of ``--window`` consecutive
evaluations (a single 100-traversal evaluation of a rate near 0.05 or 0.95 has a standard error
of about 0.02, so the best of 30 of them mostly picks luck; the window trades that for a
delay of a point or two), ties going to the earlier iteration.

The default is the highest success rate (traversals that reached the end), not the lowest
failure rate: a walker that stands still until the time limit never falls, and on the walker's
``sail_reuse`` seed 2 the lowest-falls rule chose exactly such a policy (0.03 falls, no traversal
finished). Pass ``--metric failure_rate --lower-better`` for the falls-only rule. It copies that snapshot to
``<name>_best_policy.pt`` and writes ``best_snapshot.json`` (the rule, the chosen iteration, its
frames and the window's mean) beside it, both atomically.

The choice uses only the training-time evaluations, so a later ``mode=eval`` of the chosen file on
the test traversals is an unbiased figure for it; the selection itself is a step the final
iterate does not take, and reports should say which of the two they give.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import sys

from torchrl_sail.utils.io import atomic_json_dump, atomic_write_bytes

__all__ = ["SnapshotSelectionError", "choose_iteration", "select_best_snapshot", "main"]

_SNAPSHOT = re.compile(r"^(?P<name>.+)_policy_(?P<iteration>\d{6,})\.pt$")


class SnapshotSelectionError(ValueError):
    """The run cannot be searched for a best snapshot (no history, no snapshots, unknown metric)."""


def choose_iteration(history: list[dict], metric: str = "success_rate", lower_better: bool = False,
                     window: int = 3, available: set[int] | None = None) -> tuple[int, float]:
    """The iteration whose centred ``window`` of evaluations has the best mean ``metric``.

    ``history`` is ``results.json``'s list of evaluations (each with ``iteration`` and ``metric``);
    only iterations in ``available`` (those with a snapshot; default: all) may be chosen. The
    window is cut at both ends of the history. Returns ``(iteration, window mean)``.
    """
    if window < 1 or window % 2 == 0:
        raise SnapshotSelectionError(f"window must be a positive odd number of evaluations, got {window}")
    points = sorted((int(h["iteration"]), float(h[metric])) for h in history if metric in h)
    if not points:
        known = sorted({k for h in history for k in h})
        raise SnapshotSelectionError(f"no evaluation in the history has {metric!r} (it has: {known})")
    half = window // 2
    best = None
    for i, (iteration, _) in enumerate(points):
        if available is not None and iteration not in available:
            continue
        values = [v for _, v in points[max(0, i - half): i + half + 1]]
        mean = sum(values) / len(values)
        score = mean if lower_better else -mean
        if best is None or score < best[0]:  # strict: ties keep the earlier iteration
            best = (score, iteration, mean)
    if best is None:
        raise SnapshotSelectionError("no evaluated iteration has a kept policy snapshot")
    return best[1], best[2]


def _snapshots(run_dir: str, name: str | None) -> tuple[str, dict[int, str]]:
    folder = os.path.join(run_dir, "policies")
    if not os.path.isdir(folder):
        raise SnapshotSelectionError(f"{run_dir} has no policies/ folder of evaluated snapshots")
    found: dict[str, dict[int, str]] = {}
    for fname in os.listdir(folder):
        m = _SNAPSHOT.match(fname)
        if m:
            found.setdefault(m["name"], {})[int(m["iteration"])] = os.path.join(folder, fname)
    if name is None:
        if len(found) != 1:
            raise SnapshotSelectionError(f"{folder} holds snapshots of {sorted(found) or 'no policy'}: "
                                         "give --policy NAME")
        name = next(iter(found))
    if name not in found:
        raise SnapshotSelectionError(f"{folder} has no {name}_policy_<iteration>.pt (it has: {sorted(found)})")
    return name, found[name]


def select_best_snapshot(run_dir: str, metric: str = "success_rate", lower_better: bool = False,
                         window: int = 3, policy: str | None = None) -> dict:
    """Choose and copy ``run_dir``'s best snapshot (see the module's docstring); returns the record."""
    path = os.path.join(run_dir, "results.json")
    if not os.path.exists(path):
        raise SnapshotSelectionError(f"{run_dir} has no results.json (is the run finished?)")
    with open(path) as fh:
        history = json.load(fh).get("history") or []
    if not history:
        raise SnapshotSelectionError(f"{path} has no training-time evaluations (history is empty)")
    name, files = _snapshots(run_dir, policy)
    iteration, mean = choose_iteration(history, metric, lower_better, window, available=set(files))
    chosen = next(h for h in history if int(h["iteration"]) == iteration)
    with open(files[iteration], "rb") as fh:
        data = fh.read()
    out = os.path.join(run_dir, f"{name}_best_policy.pt")
    atomic_write_bytes(out, data)
    record = {"policy": name, "file": os.path.basename(out), "snapshot": os.path.relpath(files[iteration], run_dir),
              "iteration": iteration, "frames": chosen.get("frames"), "metric": metric,
              "lower_better": lower_better, "window": window, "window_mean": mean,
              "value_at_iteration": float(chosen[metric]), "evaluations": len(history),
              "last_iteration": max(int(h["iteration"]) for h in history)}
    atomic_json_dump(record, os.path.join(run_dir, "best_snapshot.json"))
    return record


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m studies.best_snapshot", description=__doc__.split("\n")[1])
    parser.add_argument("run_dir", help="a finished training run (results.json and policies/)")
    parser.add_argument("--metric", default="success_rate", help="a key of results.json's history entries")
    parser.add_argument("--lower-better", action="store_true", help="a smaller metric is better (e.g. failure_rate)")
    parser.add_argument("--window", type=int, default=3, help="odd number of consecutive evaluations averaged")
    parser.add_argument("--policy", default=None, help="snapshot name when policies/ holds several")
    args = parser.parse_args(argv)
    try:
        rec = select_best_snapshot(args.run_dir, args.metric, args.lower_better, args.window, args.policy)
    except SnapshotSelectionError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"{rec['policy']}: iteration {rec['iteration']} of {rec['last_iteration']} "
          f"(frames {rec['frames']}), {args.metric} {rec['value_at_iteration']:.3f} there, "
          f"{rec['window_mean']:.3f} over its window of {rec['window']} -> {os.path.join(args.run_dir, rec['file'])}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
