"""Shared helpers of the benchmarks: timing, medians, table printing."""
from __future__ import annotations

import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run as `python benchmarks/<name>.py` from a checkout
    sys.path.insert(0, str(ROOT))


def interleaved(variants: dict[str, Callable[[], int]], repeats: int, warmup: int = 1) -> dict[str, list[float]]:
    """Items per second of each variant: ``fn()`` runs once and returns how many items it did.

    Variants run alternately (one round = each variant once, the order rotated
    every round), so a slow phase of the shared machine hits all of them.
    """
    names = list(variants)
    for _ in range(warmup):
        for n in names:
            variants[n]()
    rates: dict[str, list[float]] = {n: [] for n in names}
    for r in range(repeats):
        order = names[r % len(names):] + names[: r % len(names)]
        for n in order:
            t0 = time.perf_counter()
            items = variants[n]()
            rates[n].append(items / (time.perf_counter() - t0))
    return rates


def median(xs: list[float]) -> float:
    return statistics.median(xs)


def print_table(title: str, rates: dict[str, list[float]], reference: str, unit: str) -> dict[str, float]:
    """Print median rates and their ratio to ``reference``; returns the medians."""
    med = {n: median(v) for n, v in rates.items()}
    ref = med[reference]
    width = max(len(n) for n in med) + 2
    print(f"\n{title}")
    print(f"{'variant':<{width}}{unit:>16}{'vs reference':>14}   spread (min..max)")
    for n, m in med.items():
        lo, hi = min(rates[n]), max(rates[n])
        print(f"{n:<{width}}{m:>16,.0f}{m / ref:>13.2f}x   {lo:,.0f}..{hi:,.0f}")
    return med


def machine_line() -> str:
    """``lscpu``'s model name, the core count and ``uptime`` (load average): print it with every figure."""
    import os
    import platform
    import subprocess

    def sh(cmd: str) -> str:
        try:
            return subprocess.run(cmd, shell=True, capture_output=True, text=True, timeout=10).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""

    model = sh("lscpu | grep -m1 'Model name'").split(":", 1)[-1].strip() or platform.processor()
    return f"machine: {model}, {os.cpu_count()} cores; uptime: {sh('uptime')}"


def quick_args():
    """``--quick`` and ``--threads N`` (default 1) parsed, the torch threads set, the machine line printed."""
    import argparse

    import torch

    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    print(machine_line())
    return args


def print_share(label: str, med: dict[str, float], name: str, whole: str, reference: str = "plain torch") -> None:
    """One line: variant ``name``'s time per item (of the medians ``med``) as a fraction of ``whole``'s."""
    part_s, whole_s = 1 / med[name], 1 / med[whole]
    print(f"{label}: {part_s * 1e3:.1f} ms per iteration = {part_s / whole_s:.2f} of the TD update's "
          f"{whole_s * 1e3:.1f} ms ({reference}: {1e3 / med[reference]:.1f} ms)")


def agree(what: str, ours, reference, tol: float) -> bool:
    """Print the largest difference of two variants' results on the same input; False (and a note on stderr)
    above ``tol``, where a benchmark stops before timing."""
    diff = float((ours - reference).abs().max())
    print(f"check: {what} differ by at most {diff:.2e}")
    if diff > tol:
        print("the variants disagree: stopping", file=sys.stderr)
        return False
    return True
