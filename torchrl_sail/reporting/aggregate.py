"""Aggregate a Hydra multirun: mean +- 95% CI over seeds per configuration.

Usage (``sail-aggregate`` is the same command)::

    python -m torchrl_sail.reporting.aggregate MULTIRUN_DIR [--metric return_exact] [--fig2 fig2.png]
    python -m torchrl_sail.reporting.aggregate RUNS_DIR --walker [--min-episodes 1000]
    python -m torchrl_sail.reporting.aggregate RUNS_DIR --compare [--metric failure_rate --lower-better] [--figure F.png]

Reads every ``results.json`` below ``MULTIRUN_DIR``, groups runs whose resolved
configs differ only in ``seed`` (and output paths), and prints (and writes
``aggregate.md`` / ``aggregate.json`` into ``MULTIRUN_DIR``) one row per group:
the metric of each evaluated policy, mean +- the 95% confidence half-width of
the mean (Student t over seeds; blank with one seed). ``--fig2`` also draws
the paper's Fig. 2 (return against unsupervised sample episodes, mean and a 95% CI band per
method) from runs that carry ``sample_episodes``, and writes its table ``fig2.md`` (per size:
mean +- CI and how many seeds ended at or above the supervised start). ``--walker`` instead tabulates walker evaluations (``mode=eval`` or
training runs) per training seed and evaluation seed, for BC and SAIL: falls, successes,
timeouts and mean return, then the mean +- 95% CI over training seeds of each, separately for
each seed's own traversals (evaluation seed = training seed + 10000) and each common set
(the same evaluation seed for every training seed, e.g. 20000); it writes
``walker_seeds.md`` / ``walker_seeds.json``. ``--compare`` puts the methods side by side
(:func:`compare_table`): each method's final metric, its metric at the smallest nonzero final
frame budget of all methods and its best point, mean +- 95% CI over seeds, the frames and the wall
time; ``--figure`` draws the curves of the metric against environment frames; it writes
``compare.md`` / ``compare.json``.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections import defaultdict

from ..utils.io import atomic_json_dump, atomic_write_bytes

__all__ = ["collect_runs", "aggregate", "fig2_markdown", "walker_seed_table", "compare_table", "method_label", "main"]

_T95 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262, 10: 2.228}


def _ci(xs: list[float]) -> tuple[float, float]:
    n = len(xs)
    mean = sum(xs) / n
    if n < 2:
        return mean, float("nan")
    sd = math.sqrt(sum((x - mean) ** 2 for x in xs) / (n - 1))
    return mean, _T95.get(n - 1, 1.96) * sd / math.sqrt(n)


def collect_runs(root: str) -> list[dict]:
    """Every parsed ``results.json`` below ``root`` (unreadable files are reported and skipped)."""
    runs = []
    for dirpath, _, files in os.walk(root):
        if "results.json" in files:
            path = os.path.join(dirpath, "results.json")
            try:
                with open(path) as fh:
                    runs.append(json.load(fh))
            except (OSError, json.JSONDecodeError) as err:
                print(f"warning: skipping unreadable {path}: {err}", file=sys.stderr)
    return runs


def _group_key(run: dict) -> str:
    cfg = dict(run.get("config", {}))
    cfg.pop("seed", None)
    cfg.get("demos", {}).pop("path", None) if isinstance(cfg.get("demos"), dict) else None
    return json.dumps({"domain": cfg.get("domain", {}).get("name"), "algo": cfg.get("algo"),
                       "trainer": cfg.get("trainer"), "demos": cfg.get("demos")}, sort_keys=True)


def _policy_metrics(run: dict, metric: str) -> dict[str, float]:
    out = {}
    for name, pol in run.get("policies", {}).items():
        if metric in pol:
            out[name] = pol[metric]
    return out


def aggregate(runs: list[dict], metric: str = "return_exact") -> list[dict]:
    """One row per configuration: ``{"algo", "sample_episodes", "seeds", metric per policy: (mean, ci)}``."""
    groups: dict[str, list[dict]] = defaultdict(list)
    for run in runs:
        groups[_group_key(run)].append(run)
    rows = []
    for key, members in groups.items():
        per_policy: dict[str, list[float]] = defaultdict(list)
        for run in members:
            for name, value in _policy_metrics(run, metric).items():
                per_policy[name].append(float(value))
        first = members[0]
        order = sorted(range(len(members)), key=lambda i: members[i].get("config", {}).get("seed", 0))
        values = defaultdict(list)
        for i in order:
            for name, value in _policy_metrics(members[i], metric).items():
                values[name].append(float(value))
        rows.append({
            "domain": first.get("domain"),
            "algo": first.get("algo"),
            "variant": method_label(first),
            "sample_episodes": first.get("sample_episodes"),
            "seeds": sorted(r.get("config", {}).get("seed") for r in members),
            "metrics": {name: _ci(vals) for name, vals in per_policy.items()},
            "values": dict(values),
        })
    rows.sort(key=lambda r: (str(r["variant"]), r["sample_episodes"] or 0))
    return rows


def _fmt(mean: float, ci: float) -> str:
    return f"{mean:.3f}" if math.isnan(ci) else f"{mean:.3f} +- {ci:.3f}"


def to_markdown(rows: list[dict], metric: str) -> str:
    names = sorted({n for r in rows for n in r["metrics"]}, key=lambda n: ("optimal", "supervised").index(n) if n in ("optimal", "supervised") else 9)
    head = ["algo", "sample episodes", "seeds"] + [f"{n} {metric}" for n in names]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [str(r.get("variant", r["algo"])), "" if r["sample_episodes"] is None else str(r["sample_episodes"]),
                 ",".join(map(str, r["seeds"]))]
        cells += [_fmt(*r["metrics"][n]) if n in r["metrics"] else "" for n in names]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


_FIG2_LABELS = {"sail_reuse": "SAIL, reuse of recent episodes", "sail_uniform": "SAIL, fixed uniform samples",
                "relent_irl": "RelEntIRL (bounded below by supervised)"}


def _fig2_series(rows: list[dict]) -> tuple[dict, dict]:
    """``{variant: [(size, mean, ci, values)]}`` of each off-policy method's score, and the references."""
    series, refs = defaultdict(list), defaultdict(list)
    for r in rows:
        if r["sample_episodes"] is None:
            continue
        pol = "relent_irl" if r["algo"] == "relent_irl" else "sail"
        if pol in r["metrics"]:
            series[r["variant"]].append((r["sample_episodes"], *r["metrics"][pol], r["values"].get(pol, [])))
        for ref in ("optimal", "supervised"):
            if ref in r["metrics"]:
                refs[ref].append(r["metrics"][ref][0])
    for pts in series.values():
        pts.sort(key=lambda p: p[0])
    return dict(series), {k: sum(v) / len(v) for k, v in refs.items() if v}


def _fig2_label(variant: str) -> str:
    base, _, rest = variant.partition(" ")
    return _FIG2_LABELS.get(base, base) + (f" {rest}" if rest else "")


def fig2_markdown(rows: list[dict]) -> str:
    """Fig. 2 as a table: a row per method, a column per sample size; each cell the mean +- 95% CI over
    seeds and how many seeds ended at or above the supervised start (SAIL) or above it (RelEntIRL, whose
    score the paper bounds below by it)."""
    series, refs = _fig2_series(rows)
    if not series:
        return ""
    sizes = sorted({p[0] for pts in series.values() for p in pts})
    sup = refs.get("supervised")
    head = ["method", *[str(n) for n in sizes]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for variant, pts in sorted(series.items()):
        by_size = {p[0]: p for p in pts}
        cells = [_fig2_label(variant)]
        for n in sizes:
            if n not in by_size:
                cells.append("")
                continue
            _, mean, ci, vals = by_size[n]
            cell = _fmt(mean, ci)
            if sup is not None and vals:
                above = (sum(v > sup + 1e-9 for v in vals) if variant.startswith("relent_irl")
                         else sum(v >= sup - 1e-9 for v in vals))
                cell += f" ({above}/{len(vals)} {'>' if variant.startswith('relent_irl') else '>='} sup.)"
            cells.append(cell)
        lines.append("| " + " | ".join(cells) + " |")
    notes = [f"{k} {v:.3f}" for k, v in refs.items()]
    return "\n".join(lines) + ("\n\n" + ", ".join(notes) + "\n" if notes else "\n")


def plot_fig2(rows: list[dict], path: str, ylim: tuple[float, float] | None = None) -> None:
    """Fig. 2: return against the number of unsupervised sample episodes (log x), a 95% CI band per method;
    ``ylim`` clips the axis (a collapsed seed's band can span tens of points)."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    series, refs = _fig2_series(rows)
    for i, (variant, pts) in enumerate(sorted(series.items())):
        xs = [p[0] for p in pts]
        ys = [p[1] for p in pts]
        cis = [0.0 if math.isnan(p[2]) else p[2] for p in pts]
        color = f"C{i + 1}"
        ax.plot(xs, ys, marker="o", label=_fig2_label(variant), color=color)
        if any(cis):  # the 95% CI over seeds, as a band
            ax.fill_between(xs, [y - c for y, c in zip(ys, cis)], [y + c for y, c in zip(ys, cis)],
                            color=color, alpha=0.2, lw=0)
    for ref, color, ls in (("optimal", "k", "--"), ("supervised", "C0", ":")):
        if ref in refs:
            ax.axhline(refs[ref], color=color, ls=ls, label=ref)
    ax.set_xscale("log")
    if ylim is not None:
        ax.set_ylim(*ylim)
    ax.set_xlabel("unsupervised sample episodes")
    ax.set_ylabel("exact expected return (500-step limit)")
    ax.set_title("Racetrack, off-policy (paper Fig. 2)")
    ax.legend(fontsize=8)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


_WALKER_METRICS = ("failure_rate", "success_rate", "timeouts", "return_mean")


#: The walker policies --walker tabulates, and their names in its tables.
_WALKER_POLICY_LABELS = {"bc": "BC", "sail": "SAIL", "sail_best": "SAIL, best snapshot"}


def walker_seed_table(runs: list[dict], min_episodes: int = 1000) -> dict:
    """Walker evaluations per (training seed, evaluation set, policy) and their mean +- CI over training seeds.

    Only evaluations of BC, SAIL and SAIL's best snapshot (``sail_best``, from
    ``python -m studies.best_snapshot`` in the repository) of at least ``min_episodes`` traversals count; a
    repeated (training seed, evaluation seed, policy) keeps the last one read.
    Returns ``{"rows": [...], "summary": [...]}``; an evaluation set is ``"own"`` when its
    seed is the training seed + 10000, else its seed.
    """
    cells: dict[tuple, dict] = {}
    for run in runs:
        if run.get("domain") != "walker":
            continue
        seed = run.get("config", {}).get("seed")
        for name, pol in run.get("policies", {}).items():
            if name not in _WALKER_POLICY_LABELS or int(pol.get("episodes", 0)) < min_episodes or seed is None:
                continue
            eval_seed = pol.get("eval_seed")
            if eval_seed is None:
                continue
            cells[(int(seed), int(eval_seed), name)] = {k: pol.get(k) for k in (*_WALKER_METRICS, "falls",
                                                                                "reached_end", "episodes")}
    rows = [{"seed": s, "eval_seed": e, "eval_set": "own" if e == s + 10000 else str(e), "policy": p, **v}
            for (s, e, p), v in sorted(cells.items())]
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for r in rows:
        groups[(r["eval_set"], r["policy"])].append(r)
    summary = []
    for (eval_set, policy), members in sorted(groups.items(), key=lambda kv: (kv[0][0] != "own", kv[0])):
        summary.append({"eval_set": eval_set, "policy": policy, "seeds": [m["seed"] for m in members],
                        **{k: _ci([float(m[k]) for m in members]) for k in _WALKER_METRICS}})
    return {"rows": rows, "summary": summary}


def walker_markdown(table: dict) -> str:
    lines = ["| training seed | evaluation seed | policy | falls (failure rate) | reached the end (success rate) "
             "| timeouts | mean return |", "|---|---|---|---|---|---|---|"]
    for r in table["rows"]:
        lines.append(f"| {r['seed']} | {r['eval_seed']} | {_WALKER_POLICY_LABELS[r['policy']]} "
                     f"| {r['falls']} / {r['episodes']} ({r['failure_rate']:.3f}) | {r['reached_end']} "
                     f"({r['success_rate']:.3f}) | {r['timeouts']} | {r['return_mean']:.1f} |")
    lines += ["", "| evaluation set | policy | training seeds | failure rate | success rate | timeouts | mean return |",
              "|---|---|---|---|---|---|---|"]
    for r in table["summary"]:
        label = "each seed's own (seed + 10000)" if r["eval_set"] == "own" else f"common, seed {r['eval_set']}"
        lines.append(f"| {label} | {_WALKER_POLICY_LABELS[r['policy']]} | "
                     f"{','.join(map(str, r['seeds']))} | {_fmt(*r['failure_rate'])} | {_fmt(*r['success_rate'])} | "
                     f"{_fmt(*r['timeouts'])} | {_fmt(*r['return_mean'])} |")
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------- --compare
#: The options that make two runs of one algorithm different methods in a comparison.
METHOD_OPTIONS = {"gail": ("reward", "start"), "sqil": ("start", "bc_weight"), "sail_uniform": ("split_half",),
                  "sail": ("trust_radius",),
                  "sail_reuse": ("replay_capacity", "replay_ratio", "replay_frames", "gamma", "trust_radius")}
#: Values of those options that leave the method as published (or at its default): not named in its label.
OPTION_OFF = {"bc_weight": 0.0, "replay_frames": 100000, "gamma": 1.0}
#: The domain's behaviour-cloning options (tuned BC) that set apart a start, and with it every method from it:
#: named in the label where they differ from the default (the paper's BC).
BC_OPTIONS = {"bc_holdout": 0.0, "bc_patience": None, "bc_weight_decay": 0.0}
#: Methods that use information the others do not: labelled as references.
REFERENCE_NOTES = {"dagger": "oracle as interactive expert: a reference"}


def method_label(run: dict) -> str:
    """``sail``, ``gail (reward=logit, start=bc)``, ...: the algorithm and the options that set it apart."""
    algo = run.get("config", {}).get("algo", {}) or {}
    name = algo.get("name") or str(run.get("algo"))
    extra = [f"{k}={algo[k]}" for k in METHOD_OPTIONS.get(name, ())
             if algo.get(k) is not None and algo.get(k) != OPTION_OFF.get(k)]
    extra += _tuned_bc(run)
    if name in REFERENCE_NOTES:
        extra.append(REFERENCE_NOTES[name])
    return f"{name} ({', '.join(extra)})" if extra else name


def _tuned_bc(run: dict) -> list[str]:
    """``["bc_holdout=0.1", ...]``: the run's BC options that differ from the default BC (none on the racetrack)."""
    domain = run.get("config", {}).get("domain", {}) or {}
    return [f"{k}={domain[k]}" for k, off in BC_OPTIONS.items() if k in domain and domain[k] != off]


def _curve(run: dict, policy: str, metric: str) -> list[tuple[int, float]]:
    frames, iterations = run.get("timings", {}).get("frames"), run.get("timings", {}).get("iterations")
    pts = []
    for h in run.get("history", []):
        if metric not in h:
            continue
        if "frames" in h:
            pts.append((int(h["frames"]), float(h[metric])))
        elif frames and iterations:  # results written before the history kept frames: the run's mean rate
            pts.append((round(int(h["iteration"]) * frames / iterations), float(h[metric])))
    final = _policy_metrics(run, metric).get(policy)
    if final is not None and frames is not None:
        pts = [p for p in pts if p[0] != int(frames)] + [(int(frames), float(final))]
    return sorted(pts)


def _at(curve: list[tuple[int, float]], frames: int) -> float | None:
    """The curve's value at the last evaluation at or before ``frames``."""
    before = [v for f, v in curve if f <= frames]
    return before[-1] if before else None


def compare_table(runs: list[dict], metric: str = "return_exact", lower_better: bool = False,
                  budget_method: str | None = None) -> dict:
    """Methods side by side: ``{"metric", "budget", "rows": [...], "curves": {...}}``.

    Each row: the method (:func:`method_label`), its seeds, mean frames and wall seconds, the
    final metric of its trained policy, the metric at ``budget`` (the smallest nonzero final frame
    count of all methods, or of ``budget_method``'s runs) from the evaluations during training, and
    the best point of its mean curve; all as mean +- 95% CI over seeds. The supervised baseline
    each run starts from is a row of its own (``bc``, frames 0), one value per training seed: from a
    run whose test evaluation measured it (``final_evaluation_policies``) where the seed has one. Runs
    with a tuned BC (``domain.bc_holdout`` etc., named in their label) do not give that row: an
    ``algo=bc`` run of them is a method at 0 frames, and a method started from one is its own row.
    """
    groups: dict[str, list[dict]] = defaultdict(list)
    for run in runs:
        if run.get("policies") and run.get("timings"):
            groups[method_label(run)].append(run)
    # one start per training seed; the runs of a seed share it (same seed, same file), but some measured
    # it by a test evaluation (studies/with_test_eval.py lists the policies it replaced in
    # final_evaluation_policies) and others only by the run's own short final evaluation: the test is
    # preferred, so one table never mixes the two
    starts: dict = {}
    for members in groups.values():
        for run in members:
            if _tuned_bc(run):  # a tuned BC is a method of its own (its row), not the default start
                continue
            seed = run.get("config", {}).get("seed")
            for name in ("bc", "supervised"):
                v = run.get("policies", {}).get(name, {}).get(metric)
                tested = name in run.get("final_evaluation_policies", ())
                if v is not None and (seed not in starts or (tested and not starts[seed][0])):
                    starts[seed] = (tested, float(v))
    baseline = [v for _, v in starts.values()]
    seen_seeds = set(starts)
    if budget_method is not None and budget_method not in groups:
        raise ValueError(f"--budget-method {budget_method!r} is not one of the methods: {', '.join(sorted(groups))}")
    chosen = groups.values() if budget_method is None else [groups[budget_method]]
    # a method without environment frames (a BC run) has no curve to read at a budget: it does not set one
    budget = min((int(r["timings"]["frames"]) for m in chosen for r in m if int(r["timings"]["frames"]) > 0), default=0)
    best = min if lower_better else max
    rows, curves = [], {}
    for label, members in sorted(groups.items()):
        algo = members[0].get("algo")
        policy = "sail" if str(algo).startswith("sail") else str(algo)
        per_seed = [_curve(r, policy, metric) for r in members]
        finals = [c[-1][1] for c in per_seed if c]
        at_budget = [v for v in (_at(c, budget) for c in per_seed) if v is not None]
        grid = sorted({f for c in per_seed for f, _ in c})
        mean_curve = []
        for f in grid:
            vals = [v for v in (_at(c, f) for c in per_seed) if v is not None]
            if len(vals) == len(per_seed):
                mean_curve.append((f, *_ci(vals)))
        curves[label] = mean_curve
        top = best(mean_curve, key=lambda p: p[1]) if mean_curve else None
        rows.append({
            "method": label, "seeds": sorted(r.get("config", {}).get("seed") for r in members),
            "frames": sum(int(r["timings"]["frames"]) for r in members) / len(members),
            "wall_seconds": sum(float(r.get("wall_seconds", float("nan"))) for r in members) / len(members),
            "final": _ci(finals) if finals else None, "at_budget": _ci(at_budget) if at_budget else None,
            "best": None if top is None else {"frames": top[0], "mean": top[1], "ci": top[2]},
        })
    if baseline:
        rows.insert(0, {"method": "bc (the start)", "seeds": sorted(s for s in seen_seeds if s is not None),
                        "frames": 0, "wall_seconds": float("nan"), "final": _ci(baseline),
                        "at_budget": _ci(baseline), "best": None})
    return {"metric": metric, "lower_better": lower_better, "budget": budget, "rows": rows, "curves": curves}


def compare_markdown(table: dict) -> str:
    m = table["metric"]
    head = ["method", "seeds", "frames", f"final {m}", f"{m} at {table['budget'] / 1e6:.2f}M frames",
            f"best {m} (at frames)", "wall s"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in table["rows"]:
        best = "" if r["best"] is None else f"{_fmt(r['best']['mean'], r['best']['ci'])} ({r['best']['frames'] / 1e6:.2f}M)"
        cells = [r["method"], ",".join(map(str, r["seeds"])), f"{r['frames'] / 1e6:.2f}M",
                 "" if r["final"] is None else _fmt(*r["final"]),
                 "" if r["at_budget"] is None else _fmt(*r["at_budget"]), best,
                 "" if math.isnan(r["wall_seconds"]) else f"{r['wall_seconds']:.0f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_compare(table: dict, path: str, references: dict[str, float] | None = None,
                 ylim: tuple[float, float] | None = None, extra: list[dict] | tuple = (),
                 logx: bool = False) -> None:
    """Each method's mean curve (95% CI band) of the metric against environment frames (``ylim``: the y range;
    a method that leaves it is named in the legend as off the chart where it does). ``extra``: more
    :func:`compare_table` results over the same runs, one panel each to the right (same colours per method;
    ``references`` and ``ylim`` belong to the first panel). ``logx``: frames on a logarithmic axis (linear
    below 0.1M, so the starts at 0 frames stay on it), for methods whose budgets differ many-fold."""
    import matplotlib

    matplotlib.use("Agg")
    import io

    import matplotlib.pyplot as plt

    tables = [table, *extra]
    fig, axes = plt.subplots(1, len(tables), figsize=(7 * len(tables), 4.2), squeeze=False)
    colours = {}
    for k, (tab, ax) in enumerate(zip(tables, axes[0])):
        lim = ylim if k == 0 else None
        for label, curve in tab["curves"].items():
            if not curve:
                continue
            f = [p[0] / 1e6 for p in curve]
            mean = [p[1] for p in curve]
            ci = [0.0 if math.isnan(p[2]) else p[2] for p in curve]
            outside = lim is not None and any(not lim[0] <= m <= lim[1] for m in mean)
            line, = ax.plot(f, mean, label=label + (" (partly off the chart)" if outside else ""),
                            color=colours.get(label), marker="o" if len(f) == 1 else None)  # one point: a BC
            colours.setdefault(label, line.get_color())
            ax.fill_between(f, [a - b for a, b in zip(mean, ci)], [a + b for a, b in zip(mean, ci)],
                            color=line.get_color(), alpha=0.2)
        for name, value in (references or {}).items() if k == 0 else ():
            ax.axhline(value, ls="--", lw=1, color="grey")
            ax.annotate(name, (0, value), fontsize=8, color="grey", va="bottom")
        if lim is None and tab["metric"].endswith("_rate"):  # a rate lives in [0, 1]: a 2-seed t band need not
            lim = (0.0, 1.0)
        if lim is not None:
            ax.set_ylim(*lim)
        if logx:
            ax.set_xscale("symlog", linthresh=0.1)
            ax.set_xlim(left=0.0)  # frames are never negative
        ax.set_xlabel("environment frames (millions" + (", log scale above 0.1)" if logx else ")"))
        ax.set_ylabel(tab["metric"])
        ax.legend(fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def _emit(root: str, stem: str, md: str, table) -> None:
    """Print a table and write it atomically as ``<root>/<stem>.md`` and ``.json``."""
    print(md, end="")
    atomic_write_bytes(os.path.join(root, f"{stem}.md"), md.encode())
    atomic_json_dump(table, os.path.join(root, f"{stem}.json"))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m torchrl_sail.reporting.aggregate",
        description="Tabulate the runs below a folder (a Hydra multirun, or any folder holding results.json "
                    "files): by default one row per configuration with each policy's metric as mean +- 95% CI "
                    "over seeds (aggregate.md / aggregate.json in the folder); --walker: the walker's "
                    "per-seed test table; --compare: methods side by side against environment frames.",
        epilog="example: sail -m domain=racetrack algo=sail seed=0,1,2 hydra.sweep.dir=multirun/sail && "
               "python -m torchrl_sail.reporting.aggregate multirun/sail")
    parser.add_argument("root", help="a Hydra multirun directory (or any folder of runs); the tables are written "
                                     "into it")
    parser.add_argument("--metric", default="return_exact",
                        help="the policy metric to tabulate, a key of results.json's policies entries "
                             "(return_exact on the racetrack, failure_rate or success_rate on the walker, "
                             "return_mean on gym tasks; default: %(default)s)")
    parser.add_argument("--fig2", default=None, help="also draw the paper's Fig. 2 (return against sample episodes) to this PNG and "
                                                         "write its table fig2.md")
    parser.add_argument("--walker", action="store_true", help="the walker's test table per training and evaluation "
                                                                        "seed, and the mean +- CI over training seeds "
                                                                        "(walker_seeds.md / .json)")
    parser.add_argument("--min-episodes", type=int, default=1000, help="--walker: count only evaluations of at least this "
                                                                                  "many traversals (default: %(default)s)")
    parser.add_argument("--compare", action="store_true", help="methods side by side: final, at the common frame "
                                                                  "budget, best; curves against frames")
    parser.add_argument("--lower-better", action="store_true", help="--compare: a smaller metric is better "
                                                                       "(e.g. failure_rate)")
    parser.add_argument("--figure", default=None, help="--compare: draw each method's mean curve against "
                                                                       "frames to this PNG")
    parser.add_argument("--budget-method", default=None, help="--compare: read every method at this method's final "
                                                               "frames (default: the smallest of all)")
    parser.add_argument("--reference", action="append", default=[], metavar="NAME=VALUE",
                        help="--compare: a horizontal reference line on the figure (repeatable), e.g. "
                             "'on-policy SAIL, 22.8M frames=0.095'")
    parser.add_argument("--also-plot", action="append", default=[], metavar="METRIC",
                        help="--compare --figure: one more panel with this metric's curves (repeatable), e.g. "
                             "success_rate beside failure_rate")
    parser.add_argument("--ylim", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                        help="--compare / --fig2: the figure's y range")
    parser.add_argument("--logx", action="store_true",
                        help="--compare --figure: frames on a log axis (linear below 0.1M)")
    args = parser.parse_args(argv)
    if args.logx and not (args.compare and args.figure):
        print("error: --logx is for --compare --figure (no other output has a frames axis)", file=sys.stderr)
        return 2
    if not os.path.isdir(args.root):
        print(f"error: {args.root} is not a directory", file=sys.stderr)
        return 2
    runs = collect_runs(args.root)
    if not runs:
        print(f"error: no results.json below {args.root}", file=sys.stderr)
        return 2
    if args.walker:
        table = walker_seed_table(runs, args.min_episodes)
        if not table["rows"]:
            print(f"error: no walker evaluation of >= {args.min_episodes} traversals below {args.root}", file=sys.stderr)
            return 2
        _emit(args.root, "walker_seeds", walker_markdown(table), table)
        return 0
    metric = args.metric
    if args.compare:
        try:
            table = compare_table(runs, metric, lower_better=args.lower_better, budget_method=args.budget_method)
        except ValueError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        _emit(args.root, "compare", compare_markdown(table), table)
        if args.figure:
            refs = {}
            for run in runs:
                opt = run.get("policies", {}).get("optimal", {}).get(metric)
                if opt is not None:
                    refs["optimal"] = float(opt)
            for ref in args.reference:
                name, sep, value = ref.rpartition("=")
                try:
                    refs[name] = float(value)
                except ValueError:
                    sep = ""
                if not sep or not name:
                    print(f"error: --reference {ref!r} is not NAME=VALUE with a number", file=sys.stderr)
                    return 2
            extra = []
            for name in args.also_plot:
                more = compare_table(runs, name)
                if not any(more["curves"].values()):
                    print(f"error: --also-plot {name}: no run has a curve of it", file=sys.stderr)
                    return 2
                extra.append(more)
            plot_compare(table, args.figure, refs, ylim=None if args.ylim is None else tuple(args.ylim), extra=extra,
                         logx=args.logx)
            print(f"figure: {args.figure}")
        return 0
    rows = aggregate(runs, metric)
    _emit(args.root, "aggregate", to_markdown(rows, metric), rows)
    if args.fig2:
        md = fig2_markdown(rows)
        if md:
            print()
            atomic_write_bytes(os.path.join(args.root, "fig2.md"), md.encode())
            print(md, end="")
        plot_fig2(rows, args.fig2, ylim=None if args.ylim is None else tuple(args.ylim))
        print(f"figure: {args.fig2}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
