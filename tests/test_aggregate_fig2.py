"""aggregate --fig2: per method and sample size, mean +- 95% CI over seeds and the seeds at or above the
supervised start; methods told apart by their method-changing options."""
from __future__ import annotations

import json

from torchrl_sail.reporting.aggregate import aggregate, fig2_markdown, main


def _run(algo, n, seed, score, split_half=None):
    cfg_algo = {"name": algo, "sample_episodes": n}
    if split_half is not None:
        cfg_algo["split_half"] = split_half
    pol = "relent_irl" if algo == "relent_irl" else "sail"
    return {"algo": algo, "domain": "racetrack", "sample_episodes": n,
            "config": {"seed": seed, "algo": cfg_algo, "domain": {"name": "racetrack"}},
            "policies": {"optimal": {"return_exact": 4.795}, "supervised": {"return_exact": 2.926},
                         pol: {"return_exact": score}}}


def test_fig2_table_counts_seeds_at_or_above_the_start_per_method():
    runs = [_run("sail_uniform", 30, s, v, "off") for s, v in enumerate([1.2, -14.9, 3.6])]
    runs += [_run("sail_uniform", 30, s, v, "shrink") for s, v in enumerate([3.2, 3.0, 3.8])]
    runs += [_run("relent_irl", 30, s, 2.926) for s in range(3)]
    md = fig2_markdown(aggregate(runs))
    lines = {line.split(" | ")[0].lstrip("| "): line for line in md.splitlines() if line.startswith("| ")}
    off = lines["SAIL, fixed uniform samples (split_half=off)"]
    shrink = lines["SAIL, fixed uniform samples (split_half=shrink)"]
    assert "(1/3 >= sup.)" in off and "(3/3 >= sup.)" in shrink
    assert "3.333 +- " in shrink  # mean of 3.2, 3.0, 3.8 with a t-interval
    assert "2.926 +- 0.000 (0/3 > sup.)" in lines["RelEntIRL (bounded below by supervised)"]
    assert "supervised 2.926" in md


def test_fig2_cli_writes_the_table_and_the_banded_figure(tmp_path, capsys):
    for i, run in enumerate([_run("sail_uniform", n, s, 3.0 + 0.1 * s + n / 1000, "shrink")
                             for n in (10, 100) for s in range(3)]):
        d = tmp_path / f"r{i}"
        d.mkdir()
        (d / "results.json").write_text(json.dumps(run))
    assert main([str(tmp_path), "--fig2", str(tmp_path / "fig2.png")]) == 0
    assert (tmp_path / "fig2.png").stat().st_size > 1000
    table = (tmp_path / "fig2.md").read_text()
    assert table.splitlines()[0] == "| method | 10 | 100 |" and "(3/3 >= sup.)" in table
