"""The MuJoCo study's tables, built from its records: printed as markdown and written to ``tables.json``.

    python studies/mujoco/tables.py            # print the tables
    python studies/mujoco/tables.py --write    # also write studies/mujoco/tables.json

Each table is built from ``first_runs.json`` (Hopper-v4, one demonstration), ``hopper_v5_runs.json``
(Hopper-v5) and ``state_term.json`` (``diagnose_state_term.py``'s measurements). Mean +- 95% CI over
seeds is Student's t; with three seeds the interquartile mean as ``rliable`` computes it
(``scipy.stats.trim_mean(scores, 0.25)``) cuts no score and equals the mean, so it is not a column of
its own. It is a study script, not part of the package.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re

HERE = os.path.dirname(os.path.abspath(__file__))
T975 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776}


def load(name: str) -> dict:
    with open(os.path.join(HERE, name)) as fh:
        return json.load(fh)


def mean_ci(xs: list[float]) -> str:
    if not xs:
        return ""
    m = sum(xs) / len(xs)
    if len(xs) == 1:
        return f"{m:.3f} (one seed)"
    sd = math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - 1))
    return f"{m:.3f} +- {T975[len(xs) - 1] * sd / math.sqrt(len(xs)):.3f}"


def seed_of(run: dict) -> int:
    return int(re.search(r"seed (\d+)$", run["method"]).group(1))


def method_of(run: dict) -> str:
    return re.sub(r", seed \d+$", "", run["method"])


def snapshot_near(run: dict, frames: int) -> dict:
    """The outside run's policy snapshot nearest to ``frames``."""
    snaps = [s for s in run["snapshots"] if s["frames"] is not None]
    return min(snaps, key=lambda s: abs(s["frames"] - frames))


def per_seed_rows(runs: list[dict], pick) -> list[list[str]]:
    """One row per method: frames, seed 0 / 1 / 2 (normalised return [95% CI over episodes]), mean +- CI."""
    groups: dict[str, dict[int, dict]] = {}
    for run in runs:
        got = pick(run)
        if got is not None:
            groups.setdefault(method_of(run), {})[seed_of(run)] = got
    rows = []
    for name, by_seed in groups.items():
        frames = sorted({e["frames"] for e in by_seed.values()})
        cells = []
        for s in (0, 1, 2):
            e = by_seed.get(s)
            cells.append("" if e is None else
                         f"{e['normalised_return']:.3f} [{e['normalised_return_ci95'][0]:.3f}, "
                         f"{e['normalised_return_ci95'][1]:.3f}]")
        label = "-" if frames == [0] else "/".join(f"{f / 1e3:.0f}k" for f in frames)
        rows.append([name, label, *cells, mean_ci([e["normalised_return"] for e in by_seed.values()])])
    return rows


def v4_table() -> dict:
    runs = load("first_runs.json")["runs"]

    def at_300k(run):
        if "snapshots" in run:
            s = snapshot_near(run, 307_200)
            return {**s, "frames": s["frames"]}
        if run["method"].startswith("BC"):
            f = run.get("final")
            return None if f is None else {**f, "frames": 0}
        f = run.get("final_at_150_iterations") or run.get("final")
        if f is None or f.get("frames") not in (307_200,):
            return None
        return f

    rows = per_seed_rows(runs, at_300k)
    return {"id": "hopper_v4_1demo_300k", "title": "Hopper-v4, one demonstration, at about 300k frames",
            "columns": ["method", "frames", "seed 0", "seed 1", "seed 2", "mean +- 95% CI over seeds"], "rows": rows}


def v5_table() -> dict | None:
    if not os.path.exists(os.path.join(HERE, "hopper_v5_runs.json")):
        return None
    runs = load("hopper_v5_runs.json")["runs"]

    def final(run):
        f = run.get("final")
        if f is None:
            return None
        return {**f, "frames": 0 if run["method"].startswith("BC") else f["frames"]}

    return {"id": "hopper_v5", "title": "Hopper-v5, final policies",
            "columns": ["method", "frames", "seed 0", "seed 1", "seed 2", "mean +- 95% CI over seeds"],
            "rows": per_seed_rows(runs, final)}


def state_term_table() -> dict | None:
    if not os.path.exists(os.path.join(HERE, "state_term.json")):
        return None
    data = load("state_term.json")
    rows = []
    for r in data["runs"]:
        s = r["sets"][data.get("demos", "hopper_1")] if "demos" in data else next(iter(r["sets"].values()))
        near = [b for b in r["support"] if b["distance"][1] <= 1.0]
        far = [b for b in r["support"] if b["distance"][0] >= 2.0]
        near_n = sum(b["states"] for b in near)
        far_n = sum(b["states"] for b in far)
        near_f = sum(b["f_minus_mu_norm"] * b["states"] for b in near) / near_n if near_n else float("nan")
        far_f = sum(b["f_minus_mu_norm"] * b["states"] for b in far) / far_n if far_n else float("nan")
        rows.append([r["label"], str(r["frames"]), f"{s['state_norm']:.3g}", f"{s['bc_norm']:.3g}",
                     f"{s['state_norm'] / s['bc_norm']:.0f}", f"{s['cos_state_bc']:.2f}",
                     f"{near_f:.3g} ({near_n})", f"{far_f:.3g} ({far_n})"])
    return {"id": "state_term", "title": "SAIL's state term on the demonstrated states (demos=hopper_1)",
            "columns": ["policy and f_w", "frames", "|state term|", "|BC gradient|", "ratio", "cosine",
                        "|f - mu| within 1 sd of the agent's states (states)", "|f - mu| beyond 2 sd (states)"],
            "rows": rows}


def markdown(table: dict) -> str:
    lines = [f"**{table['title']}**", "", "| " + " | ".join(table["columns"]) + " |",
             "|" + "---|" * len(table["columns"])]
    lines += ["| " + " | ".join(row) + " |" for row in table["rows"]]
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--write", action="store_true", help="write studies/mujoco/tables.json")
    args = p.parse_args(argv)
    tables = [t for t in (v4_table(), v5_table(), state_term_table()) if t is not None]
    for t in tables:
        print(markdown(t), end="\n\n")
    if args.write:
        with open(os.path.join(HERE, "tables.json"), "w") as fh:
            json.dump({"source": "studies/mujoco/tables.py, from the study's records", "tables": tables}, fh, indent=1)
            fh.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
