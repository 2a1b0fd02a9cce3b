"""aggregate --walker: the five-seed table of walker evaluations."""
import json
import math

import pytest

from torchrl_sail.reporting.aggregate import collect_runs, main, walker_seed_table


def write(tmp_path, name, seed, eval_seed, falls, episodes=1000, domain="walker"):
    pols = {}
    for policy, f in (("bc", falls[0]), ("sail", falls[1])):
        pols[policy] = {"failure_rate": f / episodes, "success_rate": (episodes - f - 10) / episodes, "timeouts": 10,
                        "return_mean": 250.0 - f / 10, "falls": f, "reached_end": episodes - f - 10,
                        "episodes": episodes, "eval_seed": eval_seed}
    d = tmp_path / name
    d.mkdir()
    (d / "results.json").write_text(json.dumps({"domain": domain, "mode": "eval", "config": {"seed": seed},
                                                "policies": pols}))


def test_rows_per_seed_and_mean_ci_over_seeds(tmp_path):
    falls = {0: (300, 100), 1: (356, 95), 2: (244, 60)}
    for s, f in falls.items():
        write(tmp_path, f"own{s}", s, s + 10000, f)
        write(tmp_path, f"common{s}", s, 20000, (f[0] + 5, f[1] + 5))
    write(tmp_path, "short", 3, 10003, (1, 1), episodes=50)  # a training-time evaluation: too short
    write(tmp_path, "race", 4, 10004, (1, 1), domain="racetrack")
    table = walker_seed_table(collect_runs(str(tmp_path)))
    assert len(table["rows"]) == 12 and {r["seed"] for r in table["rows"]} == {0, 1, 2}
    by = {(r["eval_set"], r["policy"]): r for r in table["summary"]}
    assert set(by) == {("own", "bc"), ("own", "sail"), ("20000", "bc"), ("20000", "sail")}
    rates = [f[1] / 1000 for f in falls.values()]
    mean = sum(rates) / 3
    sd = math.sqrt(sum((x - mean) ** 2 for x in rates) / 2)
    assert by[("own", "sail")]["failure_rate"] == pytest.approx((mean, 4.303 * sd / math.sqrt(3)))
    assert by[("20000", "bc")]["failure_rate"][0] == pytest.approx(sum(f[0] + 5 for f in falls.values()) / 3000)


def test_cli_writes_the_table_and_fails_clearly_without_walker_evaluations(tmp_path, capsys):
    write(tmp_path, "own0", 0, 10000, (300, 100))
    assert main([str(tmp_path), "--walker"]) == 0
    out = capsys.readouterr().out
    assert "| 0 | 10000 | BC | 300 / 1000 (0.300)" in out and "each seed's own" in out
    assert (tmp_path / "walker_seeds.md").read_text() == out
    assert json.loads((tmp_path / "walker_seeds.json").read_text())["rows"][0]["falls"] == 300
    empty = tmp_path / "none"
    empty.mkdir()
    write(empty, "race", 0, 10000, (1, 1), domain="racetrack")
    assert main([str(empty), "--walker"]) == 2
    assert "no walker evaluation" in capsys.readouterr().err


def test_a_best_snapshot_evaluation_is_its_own_row_beside_the_final_sail(tmp_path):
    write(tmp_path, "own0", 0, 10000, (80, 190))
    d = tmp_path / "best0"
    d.mkdir()
    best = {"failure_rate": 0.05, "success_rate": 0.9, "timeouts": 50, "return_mean": 260.0, "falls": 50,
            "reached_end": 900, "episodes": 1000, "eval_seed": 10000}
    (d / "results.json").write_text(json.dumps({"domain": "walker", "mode": "eval", "config": {"seed": 0},
                                                "policies": {"sail_best": best}}))
    table = walker_seed_table(collect_runs(str(tmp_path)))
    by = {r["policy"]: r for r in table["rows"]}
    assert by["sail"]["falls"] == 190 and by["sail_best"]["falls"] == 50  # neither overwrites the other
    assert main([str(tmp_path), "--walker"]) == 0
    assert "| 0 | 10000 | SAIL, best snapshot | 50 / 1000 (0.050)" in (tmp_path / "walker_seeds.md").read_text()
