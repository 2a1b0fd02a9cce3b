"""Means of a run's training scalars over blocks of iterations, runs side by side.

    python -m studies.train_log_means RUN [RUN ...] [--scalars loss_likelihood loss_state] [--block 1000]
    python -m studies.train_log_means r4_seed2 --from studies/walker_reuse/train_scalars.csv.gz --block 500

Reads TorchRL's CSVLogger files ``RUN/logs/scalars/train/<name>.csv`` (rows ``iteration,value``), or with
``--from`` a study record's ``train_scalars.csv.gz`` (columns run, iteration, one per scalar; RUN is then a
run's name there), and prints one line per block of ``--block`` iterations: the mean of each scalar in each run.
The walker study pages' accounts of the late drift (studies/walker_reuse, tables t05 and the likelihood means) were made with it.
"""
from __future__ import annotations

import argparse
import csv
import gzip
import os
import sys


def read_scalar(run: str, name: str) -> dict[int, float]:
    path = os.path.join(run, "logs", "scalars", "train", f"{name}.csv")
    if not os.path.exists(path):
        have = sorted(f[:-4] for f in os.listdir(os.path.dirname(path))) if os.path.isdir(os.path.dirname(path)) else []
        raise SystemExit(f"{path}: no such log (the run logs: {have or 'nothing under logs/scalars/train'})")
    with open(path) as fh:
        return {int(float(row[0])): float(row[1]) for row in csv.reader(fh) if row}


def read_record(path: str, run: str, name: str) -> dict[int, float]:
    """One scalar of one run from a record's ``train_scalars.csv.gz``."""
    with gzip.open(path, "rt") as fh:
        rows = [r for r in csv.DictReader(fh) if r["run"] == run]
    if not rows:
        raise SystemExit(f"{path}: no run {run!r}")
    if name not in rows[0]:
        raise SystemExit(f"{path}: no scalar {name!r} (it has: {sorted(k for k in rows[0] if k not in ('run', 'iteration'))})")
    return {int(r["iteration"]): float(r[name]) for r in rows if r[name] != ""}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m studies.train_log_means", description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="+", help="run folders (or, with --from, run names in the record's file)")
    parser.add_argument("--scalars", nargs="+", default=["loss_likelihood", "loss_state"],
                        help="training scalars to average (default: loss_likelihood loss_state)")
    parser.add_argument("--block", type=int, default=1000, help="iterations per block (default: %(default)s)")
    parser.add_argument("--from", dest="record", default=None, metavar="CSV_GZ",
                        help="read a study record's train_scalars.csv.gz instead of run folders")
    args = parser.parse_args(argv)
    read = (lambda r, s: read_record(args.record, r, s)) if args.record else read_scalar
    data = {(r, s): read(r, s) for r in args.runs for s in args.scalars}
    last = max(max(d, default=0) for d in data.values())
    cols = [(r, s) for r in args.runs for s in args.scalars]
    print("| iterations | " + " | ".join(f"{os.path.basename(os.path.normpath(r))} {s}" for r, s in cols) + " |")
    print("|---|" + "---|" * len(cols))
    for lo in range(0, last + 1, args.block):
        cells = []
        for key in cols:
            vals = [v for it, v in data[key].items() if lo <= it < lo + args.block]
            cells.append(f"{sum(vals) / len(vals):.4g}" if vals else "")
        print(f"| {lo}-{lo + args.block - 1} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
