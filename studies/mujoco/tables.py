"""The MuJoCo study's tables, built from its records: printed as markdown and written to ``tables.json``.

    python studies/mujoco/tables.py            # print the tables
    python studies/mujoco/tables.py --write    # also write studies/mujoco/tables.json

Each table is built from ``first_runs.json`` (Hopper-v4, one demonstration), ``hopper_v5_runs.json``
(Hopper-v5), ``selection_runs.json``, ``selection_walker2d_runs.json``, ``support_runs.json`` and
``support_runs_1229k.json``, ``gail_runs_1229k.json`` (``selection_record.py``'s: runs with ``trainer.select_by``),
``walker2d_v5_runs.json``, ``halfcheetah_v5_runs.json`` and the measurement records
(``state_term.json``, ``state_term_fall.json``: ``diagnose_state_term.py``'s; ``likelihood_steps_*.json``, ``perturb_*.json``). A run
recorded with a ``commit`` ran from that commit's code instead of its table's. Mean +- 95% CI over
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
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
if HERE not in sys.path:
    sys.path.insert(0, HERE)
#: The code the runs ran: ``first_runs.json``'s from a copy of main taken at about this commit,
#: ``hopper_v5_runs.json``'s and the measurements' from a copy of this one.
FIRST_RUNS_COMMIT = "c30c516"
V5_RUNS_COMMIT = "88f093f"
#: Walker2d-v5's and HalfCheetah-v5's runs: from a copy of this commit.
OTHER_ENVS_COMMIT = "645c0eb"
TITLE = "MuJoCo: SAIL against GAIL and BC from one and four demonstrations"
MACHINE = "AMD EPYC"
from plot_curves import T975  # noqa: E402  (one table of t quantiles for the study's scripts)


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


def best_of(run: dict) -> str:
    """The run's best training evaluation (5 episodes) and the frames it came at."""
    from plot_curves import curve_of

    curve = curve_of(run)
    if len(curve) < 2:
        return ""
    frames, value = max(curve[1:], key=lambda c: c[1])
    return f"{value:.3f} ({frames / 1e3:.0f}k)"


#: method -> the commit its runs came from, where a record's row says: filled by each :func:`per_seed_rows` call
#: and read by :func:`row_commits` right after it.
ROW_COMMITS: dict[str, str] = {}


def row_commits(rows: list[list[str]], default: str) -> list[str]:
    """Each row's commit: its runs' own where the record gives one, else the table's."""
    return [ROW_COMMITS.get(row[0], default) for row in rows]


def per_seed_rows(runs: list[dict], pick, best: bool = False) -> tuple[list[list[str]], list[list[str]]]:
    """One row per method: frames, seed 0 / 1 / 2 (normalised return [95% CI over episodes]), mean +- CI
    (and, with ``best``, each seed's best training evaluation); and each row's commands (its runs')."""
    groups: dict[str, dict[int, dict]] = {}
    bests: dict[str, dict[int, str]] = {}
    commands: dict[str, list[str]] = {}
    ROW_COMMITS.clear()  # read by row_commits right after this call
    for run in runs:
        got = pick(run)
        if got is not None:
            groups.setdefault(method_of(run), {})[seed_of(run)] = got
            bests.setdefault(method_of(run), {})[seed_of(run)] = best_of(run)
            commands.setdefault(method_of(run), []).append(run["command"])
            if "commit" in run:  # a run from later code than its record's other runs says so
                ROW_COMMITS[method_of(run)] = run["commit"]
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
        row = [name, label, *cells, mean_ci([e["normalised_return"] for e in by_seed.values()])]
        if best:
            row.append(" / ".join(bests[name].get(s, "") or "-" for s in (0, 1, 2)))
        rows.append(row)
    return rows, [commands[name] for name in groups]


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

    rows, commands = per_seed_rows(runs, at_300k)
    return {"id": "hopper_v4_1demo_300k", "title": "Hopper-v4, one demonstration, at about 300k frames",
            "columns": ["method", "frames", "seed 0", "seed 1", "seed 2", "mean +- 95% CI over seeds"], "rows": rows,
            "commands": commands, "commit": FIRST_RUNS_COMMIT, "row_commits": row_commits(rows, FIRST_RUNS_COMMIT)}


#: The Hopper-v4 differences at about 300k frames: (label, method a, method b) of ``first_runs.json``.
V4_DIFFERENCES = (
    ("SAIL with replay (policy_lr 1e-6, from BC) - GAIL (imitation, from scratch)",
     "SAIL with replay, policy_lr 1e-6, 1 demo", "GAIL (imitation 1.0.1, its tuned Hopper settings, from scratch), 1 demo"),
    ("SAIL with replay (policy_lr 1e-6, from BC) - GAIL (ours, from BC)",
     "SAIL with replay, policy_lr 1e-6, 1 demo", "GAIL (ours, survival reward, from BC), 1 demo"),
    ("GAIL (ours, from scratch) - GAIL (imitation, from scratch)",
     "GAIL (ours, survival reward, from scratch), 1 demo", "GAIL (imitation 1.0.1, its tuned Hopper settings, from scratch), 1 demo"),
    ("GAIL (ours, from BC) - GAIL (imitation, from scratch)",
     "GAIL (ours, survival reward, from BC), 1 demo", "GAIL (imitation 1.0.1, its tuned Hopper settings, from scratch), 1 demo"),
)


def difference_table(runs: list[dict], pairs, value, table_id: str, title: str, commit: str) -> dict:
    """Welch differences ``a - b`` of each ``(label, method a, method b)`` in ``pairs``, ``value(run)`` per seed."""
    rows, commands, commits = [], [], []
    for label, a, b in pairs:
        xa = [v for v in (value(r) for r in runs if method_of(r) == a) if v is not None]
        xb = [v for v in (value(r) for r in runs if method_of(r) == b) if v is not None]
        if len(xa) < 2 or len(xb) < 2:
            continue
        rows.append([label, f"{len(xa)} / {len(xb)}", welch(xa, xb)])
        commands.append([r["command"] for r in runs if method_of(r) in (a, b)])
        commits.append(next((r["commit"] for r in runs if method_of(r) == a and "commit" in r), commit))
    return {"id": table_id, "title": title, "columns": ["difference", "seeds", "mean difference [95% CI]"],
            "rows": rows, "commands": commands, "commit": commit, "row_commits": commits}


def v4_difference_table() -> dict:
    def at_300k(run) -> float | None:
        if "snapshots" in run:
            return snapshot_near(run, 307_200)["normalised_return"]
        f = run.get("final_at_150_iterations") or run.get("final")
        return f["normalised_return"] if f is not None and f.get("frames") == 307_200 else None

    return difference_table(load("first_runs.json")["runs"], V4_DIFFERENCES, at_300k, "hopper_v4_differences",
                            "Hopper-v4, one demonstration, about 300k frames: differences of the final policies' "
                            "normalised return (Welch 95% interval over seeds)", FIRST_RUNS_COMMIT)


def is_bc_tuning(run: dict) -> bool:
    """A run of the BC regularisation sweep (its own table)."""
    return run["method"].startswith("BC (ours, weight decay") or run["method"].startswith("BC (ours, hold-out")


def final_table(record: str, table_id: str, title: str, commit: str, keep=lambda run: True,
                best: bool = True) -> dict | None:
    """Final policies of a record's runs, one row per method (seeds 0 / 1 / 2)."""
    if not os.path.exists(os.path.join(HERE, record)):
        return None
    runs = [r for r in load(record)["runs"] if keep(r)]

    def final(run):
        f = run.get("final")
        if f is None:
            return None
        return {**f, "frames": 0 if run["method"].startswith("BC") else f["frames"]}

    rows, commands = per_seed_rows(runs, final, best=best)
    columns = ["method", "frames", "seed 0", "seed 1", "seed 2", "mean +- 95% CI over seeds"]
    if best:
        columns.append("best training evaluation, seeds 0 / 1 / 2 (at frames)")
    return {"id": table_id, "title": title, "columns": columns, "rows": rows, "commands": commands,
            "commit": commit, "row_commits": row_commits(rows, commit)}


def v5_table() -> dict | None:
    return final_table("hopper_v5_runs.json", "hopper_v5", "Hopper-v5, final policies", V5_RUNS_COMMIT,
                       keep=lambda run: not is_bc_tuning(run))


def bc_tuning_table() -> dict | None:
    return final_table("hopper_v5_runs.json", "hopper_v5_bc_tuning",
                       "Hopper-v5, one demonstration: BC's regularisation (final policies)", V5_RUNS_COMMIT,
                       keep=lambda run: is_bc_tuning(run) or run["method"] == "BC (ours), 1 demo, seed %d" % seed_of(run),
                       best=False)


def walker2d_table() -> dict | None:
    return final_table("walker2d_v5_runs.json", "walker2d_v5", "Walker2d-v5, final policies", OTHER_ENVS_COMMIT)


#: Walker2d-v5's differences of final policies: (label, method a, method b) of ``walker2d_v5_runs.json``.
WALKER2D_DIFFERENCES = (
    ("SAIL with replay - GAIL (ours), both from BC", "SAIL with replay, policy_lr 1e-6, 1 demo",
     "GAIL (ours, survival reward, from BC), 1 demo"),
    ("SAIL with replay - its BC start", "SAIL with replay, policy_lr 1e-6, 1 demo", "BC (ours), 1 demo"),
    ("GAIL (ours) - its BC start", "GAIL (ours, survival reward, from BC), 1 demo", "BC (ours), 1 demo"),
)


def walker2d_difference_table() -> dict | None:
    if not os.path.exists(os.path.join(HERE, "walker2d_v5_runs.json")):
        return None
    return difference_table(load("walker2d_v5_runs.json")["runs"], WALKER2D_DIFFERENCES,
                            lambda run: (run.get("final") or {}).get("normalised_return"), "walker2d_v5_differences",
                            "Walker2d-v5, one demonstration, 307k frames: differences of the final policies' "
                            "normalised return (Welch 95% interval over seeds)", OTHER_ENVS_COMMIT)


def halfcheetah_table() -> dict | None:
    return final_table("halfcheetah_v5_runs.json", "halfcheetah_v5", "HalfCheetah-v5, final policies",
                       OTHER_ENVS_COMMIT)


#: The four-demonstration runs continued to 1024k frames and our SQIL's runs: the commit of their last sitting
#: (each run's own commit is in its record).
LATE_COMMIT = "431ebea"
FOUR_DEMO_METHODS = ("SAIL with replay, policy_lr 1e-6, 4 demos", "GAIL (ours, survival reward, from BC), 4 demos")


def four_demo_table() -> dict | None:
    """Hopper-v5 from four demonstrations: the final policies of the runs continued to 1024k frames."""
    return final_table("hopper_v5_4demo_runs.json", "hopper_v5_4demo_1024k",
                       "Hopper-v5, four demonstrations, final policies at 1024k frames", LATE_COMMIT,
                       keep=lambda run: (run.get("final") or {}).get("frames") == 1_024_000)


def four_demo_difference_table() -> dict | None:
    if not os.path.exists(os.path.join(HERE, "hopper_v5_4demo_runs.json")):
        return None
    runs = [r for r in load("hopper_v5_4demo_runs.json")["runs"] if (r.get("final") or {}).get("frames") == 1_024_000]
    return difference_table(runs, (("SAIL with replay - GAIL (ours), both from BC", *FOUR_DEMO_METHODS),),
                            lambda run: run["final"]["normalised_return"], "hopper_v5_4demo_differences",
                            "Hopper-v5, four demonstrations, 1024k frames: difference of the final policies' "
                            "normalised return (Welch 95% interval over seeds)", LATE_COMMIT)


def four_demo_extra_table() -> dict | None:
    """Hopper-v5 from four demonstrations: tuned BC, on-policy SAIL and SQIL (final policies)."""
    return final_table("hopper_v5_4demo_runs.json", "hopper_v5_4demo_extra",
                       "Hopper-v5, four demonstrations: tuned BC, on-policy SAIL and our SQIL, final policies",
                       LATE_COMMIT, keep=lambda run: method_of(run) not in FOUR_DEMO_METHODS)


def sqil_table() -> dict | None:
    """Our SQIL on Hopper-v5 from one demonstration at one SAC step per 8 frames."""
    return final_table("sqil_runs.json", "sqil_hopper_v5", "Hopper-v5, one demonstration, our SQIL at one SAC "
                       "step per 8 frames: final policies", LATE_COMMIT)


#: ``selection_runs.json``'s runs: from a copy of this commit (``trainer.select_by`` and the state distance).
SELECTION_COMMIT = "9ffeb44"


def selection_table(record: str = "selection_runs.json", table_id: str = "selection",
                    env: str = "Hopper-v5", commit: str = SELECTION_COMMIT, what: str = "") -> dict | None:
    """Runs with ``trainer.select_by=state_distance``: the final and the kept policy of each method on unseen
    episodes, and where each seed's kept policy came from."""
    if not os.path.exists(os.path.join(HERE, record)):
        return None
    runs = load(record)["runs"]
    rows, commands = [], []
    for key, what in (("final_unseen", "final policy"), ("selected_unseen", "policy kept by state distance")):
        picked = [dict(r, method=re.sub(r"(, \d+ demos?, seed \d+)$", f", {what}\\1", r["method"])) for r in runs]
        got, cmds = per_seed_rows(picked, lambda run, key=key: dict(run[key], frames=run["frames"]))
        for row in got:
            kept = {seed_of(r): r["selection"] for r in picked if method_of(r) == row[0]}
            row.append(" / ".join(("start" if kept[s]["frames"] == 0 else f"{kept[s]['frames'] / 1e3:.0f}k")
                                  if s in kept else "-" for s in (0, 1, 2))
                       if key == "selected_unseen" else "")
        rows += got
        commands += cmds
    order = sorted(range(len(rows)), key=lambda i: (0 if rows[i][0].startswith("SAIL") else 1, i))
    rows, commands = [rows[i] for i in order], [commands[i] for i in order]
    return {"id": table_id, "title": f"{env}, one demonstration{what}: the final policy and the policy kept by "
            "its state distance (trainer.select_by=state_distance), 20 unseen episodes each",
            "columns": ["method", "frames", "seed 0", "seed 1", "seed 2", "mean +- 95% CI over seeds",
                        "kept at, seeds 0 / 1 / 2"],
            "rows": rows, "commands": commands, "commit": commit, "row_commits": [commit] * len(rows)}


def selection_difference_table() -> dict | None:
    if not os.path.exists(os.path.join(HERE, "selection_runs.json")):
        return None
    runs = load("selection_runs.json")["runs"]
    sail = [r for r in runs if r["method"].startswith("SAIL")]
    gail = [r for r in runs if r["method"].startswith("GAIL")]
    if not sail or not gail:
        return None
    kept = lambda rs: [r["selected_unseen"]["normalised_return"] for r in rs]  # noqa: E731
    final = lambda rs: [r["final_unseen"]["normalised_return"] for r in rs]  # noqa: E731
    by_seed = lambda rs: sorted(rs, key=seed_of)  # noqa: E731
    sail, gail = by_seed(sail), by_seed(gail)
    pairs = (("SAIL kept - GAIL kept", kept(sail), kept(gail), welch),
             ("SAIL kept - GAIL final", kept(sail), final(gail), welch),
             ("SAIL kept - SAIL final (paired by seed)", kept(sail), final(sail), paired),
             ("GAIL kept - GAIL final (paired by seed)", kept(gail), final(gail), paired))
    rows = [[label, f"{len(a)} / {len(b)}", test(a, b)] for label, a, b, test in pairs if len(a) > 1 and len(b) > 1]
    return {"id": "selection_differences", "title": "Hopper-v5, one demonstration, kept and final policies: "
            "differences of the normalised return on unseen episodes (95% interval over seeds: Welch between "
            "methods, paired t within one)",
            "columns": ["difference", "seeds", "mean difference [95% CI]"], "rows": rows,
            "commands": [[r["command"] for r in runs]] * len(rows), "commit": SELECTION_COMMIT,
            "row_commits": [SELECTION_COMMIT] * len(rows)}


#: ``support_runs.json`` / ``support_runs_1229k.json``: SAIL with ``algo.state_support=1`` (seeds 0 and 2, and
#: seed 1's second half, from a copy of this commit; seed 1's first 1200 iterations from 84c4912's code).
SUPPORT_COMMIT = "a895863"
SUPPORT_RECORDS = (("support_runs.json", "614k"), ("support_runs_1229k.json", "1229k"))
#: GAIL with the choice at each budget: the runs of ``selection_runs.json`` and the same runs continued
GAIL_RECORDS = {"614k": "selection_runs.json", "1229k": "gail_runs_1229k.json"}


def support_tables() -> list[dict]:
    """SAIL with the support-restricted state term: final and kept policies at each budget."""
    tables = [selection_table(rec, f"support_{budget}", "Hopper-v5", SUPPORT_COMMIT,
                              f", SAIL with the state term restricted to the reached demonstrated states "
                              f"(algo.state_support=1), {budget} frames") for rec, budget in SUPPORT_RECORDS]
    tables.append(selection_table(GAIL_RECORDS["1229k"], "gail_1229k", "Hopper-v5", SUPPORT_COMMIT,
                                  ", GAIL (the runs of the choice's table continued), 1229k frames"))
    return [t for t in tables if t is not None]


def support_difference_table() -> dict | None:
    """The restricted term against the paper's (paired by seed: the same BC starts) and against GAIL."""
    have = [rec for rec, _ in SUPPORT_RECORDS if os.path.exists(os.path.join(HERE, rec))]
    if not have or not os.path.exists(os.path.join(HERE, "selection_runs.json")):
        return None
    by_seed = lambda rs: sorted(rs, key=seed_of)  # noqa: E731
    base = load("selection_runs.json")["runs"]
    sail = by_seed([r for r in base if r["method"].startswith("SAIL")])
    kept = lambda rs: [r["selected_unseen"]["normalised_return"] for r in rs]  # noqa: E731
    final = lambda rs: [r["final_unseen"]["normalised_return"] for r in rs]  # noqa: E731
    rows, commands = [], []
    for rec, budget in SUPPORT_RECORDS:
        if rec not in have:
            continue
        sup = by_seed([r for r in load(rec)["runs"] if method_of(r) == "SAIL with replay, state_support 1, 1 demo"])
        if [seed_of(r) for r in sup] != [seed_of(r) for r in sail]:
            continue
        at = budget if os.path.exists(os.path.join(HERE, GAIL_RECORDS[budget])) else "614k"
        gail = by_seed([r for r in load(GAIL_RECORDS[at])["runs"] if r["method"].startswith("GAIL")])
        same = budget == "614k"  # the paper's term ran to 614k frames only
        pairs = (((f"restricted ({budget}) kept - the paper's term ({budget}) kept, paired by seed", kept(sup),
                   kept(sail), paired),
                  (f"restricted ({budget}) final - the paper's term ({budget}) final, paired by seed", final(sup),
                   final(sail), paired)) if same else ()) + (
                 (f"restricted ({budget}) kept - GAIL ({at}) kept", kept(sup), kept(gail), welch),
                 (f"restricted ({budget}) kept - GAIL ({at}) final", kept(sup), final(gail), welch),
                 (f"restricted ({budget}) final - GAIL ({at}) final", final(sup), final(gail), welch))
        for label, a, b, test in pairs:
            rows.append([label, f"{len(a)} / {len(b)}", test(a, b)])
            commands.append([r["command"] for r in sup] + [r["command"] for r in (sail if "paper" in label else gail)])
    if not rows:
        return None
    return {"id": "support_differences", "title": "Hopper-v5, one demonstration: SAIL with the restricted state "
            "term against SAIL with the paper's and against GAIL (normalised return on unseen episodes, 95% "
            "interval over seeds: paired t between the two SAIL terms, Welch against GAIL)",
            "columns": ["difference", "seeds", "mean difference [95% CI]"], "rows": rows, "commands": commands,
            "commit": SUPPORT_COMMIT, "row_commits": [SUPPORT_COMMIT] * len(rows)}


DECAY_COMMIT = "d2cb192"
DECAY_RECORDS = (("decay_runs.json", "1229k"), ("decay_runs_1843k.json", "1843k"))


def decay_tables() -> list[dict]:
    """The restricted term with a decaying policy rate: final and kept policies at each budget."""
    tables = [selection_table(rec, f"decay_{budget}", "Hopper-v5", DECAY_COMMIT,
                              f", SAIL with the restricted state term and a decaying policy rate "
                              f"(algo.policy_lr_decay=0.9993), {budget} frames") for rec, budget in DECAY_RECORDS]
    return [t for t in tables if t is not None]


def decay_difference_table() -> dict | None:
    """The decaying rate against the constant one (paired by seed: the same BC starts) and against GAIL, 1229k."""
    need = ("decay_runs.json", "support_runs_1229k.json", GAIL_RECORDS["1229k"])
    if not all(os.path.exists(os.path.join(HERE, rec)) for rec in need):
        return None
    by_seed = lambda rs: sorted(rs, key=seed_of)  # noqa: E731
    dec = by_seed([r for r in load("decay_runs.json")["runs"] if method_of(r) == DECAY_METHOD])
    sup = by_seed([r for r in load("support_runs_1229k.json")["runs"]
                   if method_of(r) == "SAIL with replay, state_support 1, 1 demo"])
    gail = by_seed([r for r in load(GAIL_RECORDS["1229k"])["runs"] if r["method"].startswith("GAIL")])
    if [seed_of(r) for r in dec] != [seed_of(r) for r in sup]:
        return None
    kept = lambda rs: [r["selected_unseen"]["normalised_return"] for r in rs]  # noqa: E731
    final = lambda rs: [r["final_unseen"]["normalised_return"] for r in rs]  # noqa: E731
    pairs = (("decaying rate kept - constant rate kept (1229k), paired by seed", kept(dec), kept(sup), paired, sup),
             ("decaying rate final - constant rate final (1229k), paired by seed", final(dec), final(sup), paired, sup),
             ("decaying rate kept - GAIL kept (1229k)", kept(dec), kept(gail), welch, gail),
             ("decaying rate final - GAIL final (1229k)", final(dec), final(gail), welch, gail))
    rows = [[label, f"{len(a)} / {len(b)}", test(a, b)] for label, a, b, test, _ in pairs]
    commands = [[r["command"] for r in dec] + [r["command"] for r in other] for *_, other in pairs]
    return {"id": "decay_differences", "title": "Hopper-v5, one demonstration, 1229k frames: the restricted term "
            "with a decaying policy rate against the constant rate and against GAIL (normalised return on unseen "
            "episodes, 95% interval over seeds: paired t between the two rates, Welch against GAIL)",
            "columns": ["difference", "seeds", "mean difference [95% CI]"], "rows": rows, "commands": commands,
            "commit": DECAY_COMMIT, "row_commits": [DECAY_COMMIT] * len(rows)}


def at_frames(run: dict, frames: int) -> float | None:
    """The run's training evaluation (5 episodes) at exactly ``frames``, if it has one."""
    from plot_curves import curve_of

    return next((v for f, v in curve_of(run) if f == frames), None)


def paired(a: list[float], b: list[float]) -> str:
    """``mean(a - b)`` over pairs (the same seed) with a paired-t 95% interval."""
    d = [x - y for x, y in zip(a, b, strict=True)]
    m = sum(d) / len(d)
    half = T975[len(d) - 1] * math.sqrt(sum((x - m) ** 2 for x in d) / (len(d) - 1)) / math.sqrt(len(d))
    return f"{m:+.3f} [{m - half:+.3f}, {m + half:+.3f}]"


def welch(a: list[float], b: list[float]) -> str:
    """``mean(a) - mean(b)`` with a Welch 95% interval (t at the floor of the Welch degrees of freedom)."""
    if len(a) < 2 or len(b) < 2:
        return ""
    ma, mb = sum(a) / len(a), sum(b) / len(b)
    va = sum((x - ma) ** 2 for x in a) / (len(a) - 1) / len(a)
    vb = sum((x - mb) ** 2 for x in b) / (len(b) - 1) / len(b)
    se = math.sqrt(va + vb)
    if se == 0:
        return f"{ma - mb:+.3f}"
    df = (va + vb) ** 2 / (va ** 2 / (len(a) - 1) + vb ** 2 / (len(b) - 1))
    t = T975.get(max(1, math.floor(df)), 1.96)
    return f"{ma - mb:+.3f} [{ma - mb - t * se:+.3f}, {ma - mb + t * se:+.3f}]"


#: The equal-frames comparisons: (demonstrations, (label, method in hopper_v5_runs.json) for SAIL and GAIL).
EQUAL_FRAMES = (
    ("1 demo", (("SAIL with replay, policy_lr 1e-6", "SAIL with replay, policy_lr 1e-6, 1 demo"),
                ("GAIL (ours, survival reward, from BC)", "GAIL (ours, survival reward, from BC), 1 demo"))),
    ("4 demos", (("SAIL with replay, policy_lr 1e-6", "SAIL with replay, policy_lr 1e-6, 4 demos"),
                 ("GAIL (ours, survival reward, from BC)", "GAIL (ours, survival reward, from BC), 4 demos"))),
)
BUDGETS = (307_200, 512_000, 1_024_000)


def equal_frames_table() -> dict | None:
    if not os.path.exists(os.path.join(HERE, "hopper_v5_runs.json")):
        return None
    runs = load("hopper_v5_runs.json")["runs"]
    rows, commands = [], []
    for demos, pair in EQUAL_FRAMES:
        values = {}
        for label, method in pair:
            mine = sorted((r for r in runs if method_of(r) == method), key=seed_of)
            cells = []
            for budget in BUDGETS:
                got = {seed_of(r): at_frames(r, budget) for r in mine}
                got = {k: v for k, v in got.items() if v is not None}
                values[(label, budget)] = list(got.values())
                per = " / ".join(f"{got[k]:.3f}" if k in got else "-" for k in (0, 1, 2))
                cells.append(f"{per}: {mean_ci(list(got.values()))}" if got else "")
            rows.append([f"{label}, {demos}", *cells])
            commands.append([r["command"] for r in mine])
        (sail, _), (gail, _) = pair
        rows.append([f"difference, SAIL - GAIL, {demos} (Welch 95%)",
                     *[welch(values[(sail, b)], values[(gail, b)]) for b in BUDGETS]])
        commands.append([c for cs in commands[-2:] for c in cs])
    return {"id": "equal_frames", "title": "Hopper-v5 at equal frames: training evaluations (5 episodes), seeds "
            "0 / 1 / 2, then mean +- 95% CI over seeds",
            "columns": ["method", *[f"{b / 1e3:.0f}k frames" for b in BUDGETS]],
            "rows": rows, "commands": commands, "commit": V5_RUNS_COMMIT}


DECAY_METHOD = "SAIL with replay, state_support 1, policy_lr_decay 0.9993, 1 demo"

#: The grid at equal frames, Hopper-v5: (row label, [(record, method in it), ...]). For each seed and budget
#: the first source with a training evaluation there gives the value; BC's final evaluation fills every budget.
GRID = (
    ("BC (ours), 1 demo", [("hopper_v5_runs.json", "BC (ours), 1 demo")]),
    ("BC (ours, weight decay 1e-3, hold-out 0.1, patience 30), 1 demo",
     [("hopper_v5_runs.json", "BC (ours, weight decay 1e-3, hold-out 0.1, patience 30), 1 demo")]),
    ("SAIL, on-policy (algo=sail), 1 demo", [("onpolicy_runs_1024k.json", "SAIL, on-policy, 1 demo"),
                                             ("onpolicy_runs.json", "SAIL, on-policy, 1 demo")]),
    ("SAIL with replay (algo=sail_reuse), 1 demo", [("hopper_v5_runs.json", "SAIL with replay, policy_lr 1e-6, 1 demo"),
                                                   ("selection_runs.json", "SAIL with replay, 1 demo")]),
    ("SAIL with replay, restricted state term (algo.state_support=1), 1 demo",
     [("support_runs_1229k.json", "SAIL with replay, state_support 1, 1 demo")]),
    ("SAIL with replay, restricted state term, decaying policy rate (algo.policy_lr_decay=0.9993), 1 demo",
     [("decay_runs.json", DECAY_METHOD)]),
    ("GAIL (ours, survival reward, from BC), 1 demo", [("gail_runs_1229k.json", "GAIL (ours, survival reward, from BC), 1 demo")]),
    ("SQIL (ours, one SAC step per 8 frames), 1 demo", [("sqil_runs.json", "SQIL (ours, one SAC step per 8 frames), 1 demo")]),
    ("BC (ours), 4 demos", [("hopper_v5_runs.json", "BC (ours), 4 demos")]),
    ("BC (ours, weight decay 1e-3, hold-out 0.1, patience 30), 4 demos",
     [("hopper_v5_4demo_runs.json", "BC (ours, weight decay 1e-3, hold-out 0.1, patience 30), 4 demos")]),
    ("SAIL, on-policy (algo=sail), 4 demos", [("hopper_v5_4demo_runs.json", "SAIL, on-policy, 4 demos")]),
    ("SQIL (ours, one SAC step per 8 frames), 4 demos",
     [("hopper_v5_4demo_runs.json", "SQIL (ours, one SAC step per 8 frames), 4 demos")]),
    ("SAIL with replay (algo=sail_reuse), 4 demos", [("hopper_v5_4demo_runs.json", "SAIL with replay, policy_lr 1e-6, 4 demos"),
                                                    ("hopper_v5_runs.json", "SAIL with replay, policy_lr 1e-6, 4 demos")]),
    ("GAIL (ours, survival reward, from BC), 4 demos", [("hopper_v5_4demo_runs.json", "GAIL (ours, survival reward, from BC), 4 demos"),
                                                       ("hopper_v5_runs.json", "GAIL (ours, survival reward, from BC), 4 demos")]),
)
GRID_BUDGETS = (307_200, 614_400, 1_024_000)
GRID_COMMIT = "fff09a6"


def grid_table() -> dict | None:
    """Every Hopper-v5 method at 307k, 614k and 1024k frames (training evaluations) and each run's own best."""
    from plot_curves import curve_of

    records = {}
    rows, commands = [], []
    for label, sources in GRID:
        runs = []
        for record, method in sources:
            if record not in records:
                records[record] = load(record)["runs"] if os.path.exists(os.path.join(HERE, record)) else []
            runs.append({seed_of(r): r for r in records[record] if method_of(r) == method})
        seeds = sorted({k for by_seed in runs for k in by_seed})
        if not seeds:
            continue
        cells, used = [], set()
        for budget in GRID_BUDGETS:
            got = {}
            for seed in seeds:
                for by_seed in runs:
                    run = by_seed.get(seed)
                    if run is None:
                        continue
                    if not curve_of(run) and run.get("final") is not None:  # BC: no training, one value
                        got[seed] = run["final"]["normalised_return"]
                    else:
                        got[seed] = at_frames(run, budget)
                    if got[seed] is not None:
                        used.add(run["command"])
                        break
            got = {k: v for k, v in got.items() if v is not None}
            per = " / ".join(f"{got[k]:.3f}" if k in got else "-" for k in (0, 1, 2))
            cells.append(f"{per}: {mean_ci(list(got.values()))}" if got else "")
        best = {}
        for seed in seeds:
            curves = [curve_of(by_seed[seed]) for by_seed in runs if seed in by_seed]
            points = [c for curve in curves for c in curve[1:] if c[0] <= max(GRID_BUDGETS)]
            if points:
                best[seed] = max(v for _, v in points)
        per = " / ".join(f"{best[k]:.3f}" if k in best else "-" for k in (0, 1, 2))
        rows.append([label, *cells, f"{per}: {mean_ci(list(best.values()))}" if best else "-"])
        commands.append(sorted(used))
    if not rows:
        return None
    return {"id": "grid", "title": "Hopper-v5, every method at equal frames: training evaluations (5 episodes; "
            "10 for the on-policy and restricted-term runs; BC: its final evaluation, 20 episodes), seeds 0 / 1 / 2, then "
            "mean +- 95% CI over seeds",
            "columns": ["method", *[f"{b / 1e3:.0f}k frames" for b in GRID_BUDGETS],
                        "own best up to 1024k frames (or the run's end)"],
            "rows": rows, "commands": commands, "commit": GRID_COMMIT}


def state_term_table() -> dict | None:
    if not os.path.exists(os.path.join(HERE, "state_term.json")):
        return None
    data = load("state_term.json")
    rows, commands = [], []
    diagnose = ("python studies/mujoco/diagnose_state_term.py --demos hopper_1 hopper_4 --episodes 10 "
                "--out studies/mujoco/state_term.json --runs RUN ... --labels LABEL ...")
    for r in data["runs"]:
        commands.append([r["command"], diagnose])
        s = r["sets"][data["demos"]]
        near = [b for b in r["support"] if b["distance"][1] <= 1.0]
        far = [b for b in r["support"] if b["distance"][0] >= 2.0]
        near_n = sum(b["states"] for b in near)
        far_n = sum(b["states"] for b in far)
        near_f = sum(b["f_minus_mu_norm"] * b["states"] for b in near) / near_n if near_n else float("nan")
        far_f = sum(b["f_minus_mu_norm"] * b["states"] for b in far) / far_n if far_n else float("nan")
        rows.append([r["label"], f"{r['frames'] / 1e3:.0f}k", f"{r['distance_from_bc']:.3f}", f"{s['state_norm']:.3g}", f"{s['bc_norm']:.3g}",
                     f"{s['state_norm'] / s['bc_norm']:.0f}", f"{s['cos_state_bc']:.2f}",
                     f"{near_f:.3g} ({near_n})" if near_n else "- (0)", f"{far_f:.3g} ({far_n})" if far_n else "- (0)"])
    return {"id": "state_term", "title": "SAIL's state term on the demonstrated states (demos=hopper_1)",
            "columns": ["run (policy and its f_w)", "frames", "|theta - BC|", "|state term|", "|BC gradient|", "ratio", "cosine",
                        "|f - mu| within 1 sd of the agent's states (states)", "|f - mu| beyond 2 sd (states)"],
            "rows": rows, "commands": commands, "commit": V5_RUNS_COMMIT}


#: ``state_term_fall.json``'s run and measurements: from a copy of this commit.
FALL_COMMIT = "90dc902"


def fall_table() -> dict | None:
    """One Hopper-v5 SAIL run's checkpoints every 25 iterations around its falls: what moved the policy."""
    if not os.path.exists(os.path.join(HERE, "state_term_fall.json")):
        return None
    data = load("state_term_fall.json")
    name = data["demos"]
    diagnose = ("python studies/mujoco/diagnose_state_term.py --demos hopper_1 --episodes 10 --return-episodes 5 "
                "--out studies/mujoco/state_term_fall.json --runs RUN/snaps/ck_*.pt (copies of RUN/checkpoint.pt "
                "as the run wrote it)")
    rows, commands = [], []
    for r in data["runs"]:
        s = r["sets"][name]
        prev = lambda k: f"{s[k]:.2f}" if k in s else "-"  # noqa: E731
        far = sum(b["states"] for b in r["support"] if b["distance"][0] >= 1.0)
        rows.append([f"{r['iteration']}", f"{r['frames'] / 1e3:.1f}k", f"{r['normalised_return']:.3f}",
                     f"{r['noisy_episode_length']:.0f}", f"{far}", f"{s['state_norm']:.3g}", f"{s['cos_state_bc']:.2f}",
                     prev("cos_state_previous"), prev("cos_step_previous_state"), prev("cos_step_previous_bc"),
                     f"{r['distance_from_bc']:.4f}"])
        commands.append([r["command"], diagnose])
    return {"id": "fall", "title": "Hopper-v5, one demonstration, SAIL with replay, seed 2: checkpoints every 25 "
            "iterations (12.8k frames) around its falls",
            "columns": ["iteration", "frames", "normalised return (5 episodes, mean action)",
                        "episode length, actions sampled (10 episodes)",
                        "demonstrated states beyond 1 sd of the agent's (of 1000)", "|state term|",
                        "cos(state term, BC gradient)", "cos(state term, the one before)",
                        "cos(policy's move since the checkpoint before, state term there)",
                        "cos(policy's move, BC gradient there)", "|theta - BC|"],
            "rows": rows, "commands": commands, "commit": FALL_COMMIT}


def write_json(name: str, obj) -> None:
    with open(os.path.join(HERE, name), "w") as fh:
        json.dump(obj, fh, indent=1)
        fh.write("\n")


def manifest(tables: list[dict]) -> dict:
    """The study's manifest: every table row with its commands, the commit its code came from and the machine."""
    rows = [{"table": t["id"], "row": str(i + 1), "command": cmds,
             "commit": (t.get("row_commits") or [t["commit"]] * len(t["commands"]))[i], "machine": MACHINE}
            for t in tables for i, cmds in enumerate(t["commands"])]
    files = sorted(str(os.path.relpath(os.path.join(dp, f), HERE)) for dp, _, fs in os.walk(HERE) for f in fs
                   if not f.endswith((".py", ".pyc")) and f != "manifest.json" and "__pycache__" not in dp)
    return {"study": "mujoco", "title": TITLE,
            "driver": "python studies/mujoco/tables.py --write",
            "machine_note": "'machine' is lscpu's model name (2 cores); MuJoCo episodes at one evaluation seed "
                            "repeat exactly only on the same CPU model",
            "tables": "tables.json: every table of docs/studies/mujoco.md built from the records",
            "rows": rows, "files": files}


def likelihood_table() -> dict | None:
    rows, commands = [], []
    for name, policy in (("likelihood_steps_hopper_1.json", "BC, 1 demo, seed 2"),
                         ("likelihood_steps_hopper_4.json", "BC, 4 demos, seed 0")):
        if not os.path.exists(os.path.join(HERE, name)):
            continue
        data = load(name)
        for run in data["runs"]:
            curve = run["curve"]
            rows.append([policy, f"{run['optimizer']} {run['lr']:g}",
                         *[f"{c['normalised_return']:.3f} ({c['distance']:.3f})" for c in curve]])
            commands.append([f"python studies/mujoco/likelihood_steps.py --policy {data['policy']} --demos {data['demos']} "
                             f"--runs {run['optimizer']}:{run['lr']:g} --out studies/mujoco/{name}"])
    if not rows:
        return None
    steps = [c["step"] for c in load("likelihood_steps_hopper_1.json")["runs"][0]["curve"]]
    return {"id": "likelihood_steps", "title": "Steps on the demonstration likelihood alone (no environment, "
            "no state term): normalised return over 5 episodes (L2 distance from the start)",
            "columns": ["start", "optimiser, learning rate", *[f"step {k}" for k in steps]],
            "rows": rows, "commands": commands, "commit": V5_RUNS_COMMIT}


def perturb_table() -> dict | None:
    if not os.path.exists(os.path.join(HERE, "perturb_hopper_1.json")):
        return None
    data = load("perturb_hopper_1.json")
    rows = [[f"{r['radius']:g}", str(len(r["normalised_returns"])), f"{r['mean']:.3f}", f"{r['min']:.3f}",
             f"{r['max']:.3f}"] for r in data["rows"]]
    cmd = (f"python studies/mujoco/perturb_policy.py --policy {data['policy']} --radii "
           + " ".join(f"{r['radius']:g}" for r in data["rows"]) + f" --draws 5 --episodes {data['episodes']} "
           "--out studies/mujoco/perturb_hopper_1.json")
    return {"id": "perturb", "title": f"Random moves of the BC policy (1 demo, seed 2; {data['parameters']} "
            f"parameters): normalised return over {data['episodes']} episodes",
            "columns": ["L2 radius", "random directions", "mean", "min", "max"], "rows": rows,
            "commands": [[cmd]] * len(rows), "commit": V5_RUNS_COMMIT}


def markdown(table: dict) -> str:
    lines = [f"**{table['title']}**", "", "| " + " | ".join(table["columns"]) + " |",
             "|" + "---|" * len(table["columns"])]
    lines += ["| " + " | ".join(row) + " |" for row in table["rows"]]
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--write", action="store_true", help="write studies/mujoco/tables.json and manifest.json")
    p.add_argument("--table", default=None, help="print only this table, without its title")
    args = p.parse_args(argv)
    tables = [t for t in (v4_table(), v4_difference_table(), v5_table(), bc_tuning_table(), equal_frames_table(), grid_table(),
                          selection_table(), selection_difference_table(), walker2d_table(),
                          selection_table("selection_walker2d_runs.json", "selection_walker2d", "Walker2d-v5"), walker2d_difference_table(),
                          *support_tables(), support_difference_table(), *decay_tables(), decay_difference_table(),
                          selection_table("onpolicy_runs_1024k.json", "onpolicy_1024k", "Hopper-v5", DECAY_COMMIT,
                                          ", on-policy SAIL (algo=sail, the preset), 1024k frames"),
                          four_demo_table(), four_demo_difference_table(), four_demo_extra_table(), sqil_table(),
                          halfcheetah_table(), state_term_table(), fall_table(), likelihood_table(), perturb_table())
              if t is not None]
    for t in tables:
        if args.table is None:
            print(markdown(t), end="\n\n")
        elif t["id"] == args.table:
            print(markdown(t).split("\n", 2)[2])
    if args.write:
        write_json("tables.json", {"source": "studies/mujoco/tables.py, from the study's records",
                                   "tables": [{k: t[k] for k in ("id", "title", "columns", "rows")} for t in tables]})
        write_json("manifest.json", manifest(tables))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
