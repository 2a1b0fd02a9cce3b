"""aggregate --compare: methods side by side at the common frame budget, from synthetic results."""
from __future__ import annotations

import json
import math

import pytest

from torchrl_sail.reporting.aggregate import compare_table, main, method_label


def _run(algo: str, seed: int, curve: list[tuple[int, float]], final: float, extra: dict | None = None,
         policy: str | None = None, supervised: float = 1.0) -> dict:
    policy = policy or algo
    return {"algo": algo, "config": {"seed": seed, "algo": {"name": algo, **(extra or {})}},
            "policies": {"supervised": {"return_exact": supervised}, policy: {"return_exact": final}},
            "history": [{"iteration": i, "frames": f, "return_exact": v} for i, (f, v) in enumerate(curve)],
            "timings": {"frames": curve[-1][0], "iterations": len(curve) - 1}, "wall_seconds": 10.0 + seed}


def _runs():
    return [
        _run("sail", 0, [(0, 1.0), (100, 3.0), (200, 4.0)], 4.0),
        _run("sail", 1, [(0, 1.0), (100, 2.0), (200, 4.2)], 4.2),
        _run("gail", 0, [(0, 1.0), (150, 2.0), (300, 5.0)], 5.0, {"reward": "logit", "start": "bc"}),
        _run("gail", 1, [(0, 1.0), (150, 2.5), (300, 4.0)], 4.0, {"reward": "logit", "start": "bc"}),
        _run("gail", 0, [(0, 1.0), (300, -9.0)], -9.0, {"reward": "survival", "start": "bc"}),
    ]


def test_method_label_names_the_options_that_make_a_method():
    assert method_label(_runs()[0]) == "sail"
    assert method_label(_runs()[2]) == "gail (reward=logit, start=bc)"


def test_compare_table_reads_each_method_at_the_smallest_final_budget():
    table = compare_table(_runs())
    assert table["budget"] == 200  # SAIL's final frames, the smallest
    rows = {r["method"]: r for r in table["rows"]}
    assert rows["bc (the start)"]["final"][0] == 1.0
    sail = rows["sail"]
    assert sail["final"][0] == pytest.approx(4.1) and sail["at_budget"][0] == pytest.approx(4.1)
    # t(1 dof) * sd / sqrt(2) with sd = 0.1414: the 95% half-width of two seeds
    assert sail["final"][1] == pytest.approx(12.706 * math.sqrt(0.02) / math.sqrt(2))
    gail = rows["gail (reward=logit, start=bc)"]
    assert gail["final"][0] == pytest.approx(4.5)
    assert gail["at_budget"][0] == pytest.approx(2.25)  # its last evaluation at or before 200 frames: 150
    assert gail["best"] == {"frames": 300, "mean": pytest.approx(4.5), "ci": pytest.approx(gail["final"][1])}
    assert rows["gail (reward=survival, start=bc)"]["best"]["frames"] == 0  # its start was its best
    at_gail = compare_table(_runs(), budget_method="gail (reward=logit, start=bc)")
    assert at_gail["budget"] == 300
    assert {r["method"]: r for r in at_gail["rows"]}["sail"]["at_budget"][0] == pytest.approx(4.1)
    with pytest.raises(ValueError, match="is not one of the methods"):
        compare_table(_runs(), budget_method="sial")
    low = {r["method"]: r for r in compare_table(_runs(), lower_better=True)["rows"]}
    assert low["gail (reward=survival, start=bc)"]["best"]["mean"] == -9.0


def test_the_start_of_a_seed_comes_from_its_test_evaluation_where_one_exists():
    # seed 0's runs share one BC: a GAIL run read it from its own short final evaluation (0.6), a SAIL
    # run from a 1000-traversal test (0.2), and another run's test evaluated its own policy only (its
    # BC, 0.7, is the short one); the start row takes the test, whatever the runs' order
    short = _run("gail", 0, [(0, 0.6), (300, 0.4)], 0.4, {"reward": "logit", "start": "bc"}, supervised=0.6)
    tested = _run("sail", 0, [(0, 0.6), (200, 0.1)], 0.1, supervised=0.2)
    tested["final_evaluation"] = "runs/x/eval_seed0_eval10000/results.json"
    tested["final_evaluation_policies"] = ["sail", "supervised"]
    half = _run("gail", 0, [(0, 0.6), (300, 0.3)], 0.3, {"reward": "survival", "start": "bc"}, supervised=0.7)
    half["final_evaluation"], half["final_evaluation_policies"] = "runs/y/results.json", ["gail"]
    other = _run("sail", 1, [(0, 0.5), (200, 0.3)], 0.3, supervised=0.5)
    for runs in ([short, half, tested, other], [tested, short, half, other], [half, tested, other]):
        start = {r["method"]: r for r in compare_table(runs, lower_better=True)["rows"]}["bc (the start)"]
        assert start["seeds"] == [0, 1]
        assert start["final"][0] == pytest.approx((0.2 + 0.5) / 2)


def test_main_writes_the_table_and_figure(tmp_path, capsys):
    for i, run in enumerate(_runs()):
        d = tmp_path / f"run{i}"
        d.mkdir()
        (d / "results.json").write_text(json.dumps(run))
    fig = tmp_path / "cmp.png"
    assert main([str(tmp_path), "--compare", "--figure", str(fig), "--ylim", "0", "6"]) == 0
    out = capsys.readouterr().out
    assert "| sail | 0,1 | 0.00M |" in out and "gail (reward=survival, start=bc)" in out
    assert fig.stat().st_size > 10_000
    assert json.loads((tmp_path / "compare.json").read_text())["budget"] == 200


def test_logx_draws_a_log_frames_axis_and_is_refused_where_nothing_has_one(tmp_path, capsys, monkeypatch):
    import matplotlib.axes

    for i, run in enumerate(_runs()):
        d = tmp_path / f"run{i}"
        d.mkdir()
        (d / "results.json").write_text(json.dumps(run))
    scales = []
    real = matplotlib.axes.Axes.set_xscale
    monkeypatch.setattr(matplotlib.axes.Axes, "set_xscale",
                        lambda self, value, **kw: (scales.append((value, kw)), real(self, value, **kw))[1])
    assert main([str(tmp_path), "--compare", "--figure", str(tmp_path / "lin.png")]) == 0
    assert scales == []
    assert main([str(tmp_path), "--compare", "--figure", str(tmp_path / "log.png"), "--logx"]) == 0
    assert scales == [("symlog", {"linthresh": 0.1})]
    assert (tmp_path / "log.png").read_bytes() != (tmp_path / "lin.png").read_bytes()
    capsys.readouterr()
    assert main([str(tmp_path), "--compare", "--logx"]) == 2
    assert "--logx is for --compare --figure" in capsys.readouterr().err


def test_reference_lines_are_named_values(tmp_path, capsys):
    for i, run in enumerate(_runs()[:2]):
        d = tmp_path / f"run{i}"
        d.mkdir()
        (d / "results.json").write_text(json.dumps(run))
    fig = tmp_path / "cmp.png"
    assert main([str(tmp_path), "--compare", "--figure", str(fig), "--reference", "on-policy, 22.8M frames=0.095"]) == 0
    assert fig.stat().st_size > 10_000
    assert main([str(tmp_path), "--compare", "--figure", str(fig), "--reference", "no value"]) == 2
    assert "is not NAME=VALUE" in capsys.readouterr().err


def _png_width(path) -> int:
    return int.from_bytes(path.read_bytes()[16:20], "big")


def test_also_plot_adds_a_panel_per_metric(tmp_path, capsys):
    """--also-plot success_rate: a second panel with that metric's curves; a metric no run has is an error."""
    for i, run in enumerate(_runs()[:2]):
        for k, h in enumerate(run["history"]):
            h["success_rate"] = 0.5 + 0.1 * k
        d = tmp_path / f"run{i}"
        d.mkdir()
        (d / "results.json").write_text(json.dumps(run))
    one, two = tmp_path / "one.png", tmp_path / "two.png"
    assert main([str(tmp_path), "--compare", "--figure", str(one)]) == 0
    assert main([str(tmp_path), "--compare", "--figure", str(two), "--also-plot", "success_rate"]) == 0
    assert _png_width(two) == 2 * _png_width(one)
    assert main([str(tmp_path), "--compare", "--figure", str(two), "--also-plot", "sucess_rate"]) == 2
    assert "--also-plot sucess_rate: no run has a curve of it" in capsys.readouterr().err


def test_sqil_with_a_bc_term_is_its_own_method():
    plain = _run("sqil", 0, [(0, 1.0), (10, 2.0)], 2.0, {"start": "bc", "bc_weight": 0.0})
    with_bc = _run("sqil", 0, [(0, 1.0), (10, 2.0)], 2.0, {"start": "bc", "bc_weight": 2.5})
    assert method_label(plain) == "sqil (start=bc)"
    assert method_label(with_bc) == "sqil (start=bc, bc_weight=2.5)"


def test_a_smaller_replay_buffer_or_a_discount_is_its_own_reuse_method():
    opts = {"replay_ratio": 4.0, "replay_frames": 100000, "gamma": 1.0}
    default = _run("sail_reuse", 0, [(0, 1.0)], 1.0, dict(opts))
    small = _run("sail_reuse", 0, [(0, 1.0)], 1.0, dict(opts, replay_frames=25000))
    discounted = _run("sail_reuse", 0, [(0, 1.0)], 1.0, dict(opts, gamma=0.99))
    assert method_label(default) == "sail_reuse (replay_ratio=4.0)"
    assert method_label(small) == "sail_reuse (replay_ratio=4.0, replay_frames=25000)"
    assert method_label(discounted) == "sail_reuse (replay_ratio=4.0, gamma=0.99)"


def test_a_trust_radius_is_its_own_sail_method():
    bounded = _run("sail_reuse", 0, [(0, 1.0)], 1.0, {"replay_ratio": 4.0, "trust_radius": 0.25})
    assert method_label(bounded) == "sail_reuse (replay_ratio=4.0, trust_radius=0.25)"
    assert method_label(_run("sail", 0, [(0, 1.0)], 1.0, {"trust_radius": None})) == "sail"
    assert method_label(_run("sail", 0, [(0, 1.0)], 1.0, {"trust_radius": 0.25})) == "sail (trust_radius=0.25)"


def test_with_test_eval_takes_the_final_point_from_the_test(tmp_path):
    # studies/with_test_eval.py: the run's history stays, the policies it shares with the first existing test
    # evaluation take the test's metrics, and the compare table's final column then reads the test
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "studies" / "with_test_eval.py"
    run = _run("sail", 0, [(0, 1.0), (100, 3.0)], 3.0)
    (tmp_path / "run.json").write_text(json.dumps(run))
    (tmp_path / "test.json").write_text(json.dumps({"policies": {"sail": {"return_exact": 3.5}, "oracle": {}}}))
    out = tmp_path / "table" / "sail" / "results.json"
    subprocess.run([sys.executable, str(script), str(tmp_path / "run.json"), str(out), str(tmp_path / "absent.json"),
                    str(tmp_path / "test.json")], check=True)
    merged = json.loads(out.read_text())
    assert merged["policies"]["sail"] == {"return_exact": 3.5}
    assert merged["policies"]["supervised"] == {"return_exact": 1.0}  # not in the test: the run's own
    assert "oracle" not in merged["policies"] and merged["history"] == run["history"]
    assert merged["final_evaluation"].endswith("test.json") and merged["final_evaluation_policies"] == ["sail"]
    rows = {r["method"]: r for r in compare_table([merged])["rows"]}
    assert math.isclose(rows["sail"]["final"][0], 3.5)
    # no test at all: the run unchanged, final_evaluation None; a test of other policies only: an error
    subprocess.run([sys.executable, str(script), str(tmp_path / "run.json"), str(out)], check=True)
    assert json.loads(out.read_text())["policies"]["sail"] == {"return_exact": 3.0}
    assert json.loads(out.read_text())["final_evaluation"] is None
    assert json.loads(out.read_text())["final_evaluation_policies"] == []
    (tmp_path / "other.json").write_text(json.dumps({"policies": {"gail": {"return_exact": 1.0}}}))
    bad = subprocess.run([sys.executable, str(script), str(tmp_path / "run.json"), str(out), str(tmp_path / "other.json")],
                         capture_output=True, text=True)
    assert bad.returncode != 0 and "none of the run's" in bad.stderr


def _walker_run(algo: str, seed: int, final: float, bc: float, domain: dict | None = None) -> dict:
    frames = 0 if algo == "bc" else 1000
    pols = {"bc": {"failure_rate": bc}}
    if algo != "bc":
        pols[algo] = {"failure_rate": final}
    return {"algo": algo, "config": {"seed": seed, "algo": {"name": algo}, "domain": {"bc_holdout": 0.0, **(domain or {})}},
            "policies": pols, "history": [], "timings": {"frames": frames, "iterations": frames // 100},
            "wall_seconds": 1.0}


def test_a_tuned_bc_is_a_method_at_zero_frames_and_not_the_start():
    tuned = {"bc_holdout": 0.1, "bc_patience": 300}
    runs = [_walker_run("sail", 0, 0.05, bc=0.3), _walker_run("sail", 1, 0.07, bc=0.2),
            _walker_run("bc", 0, None, bc=0.1, domain=tuned), _walker_run("bc", 1, None, bc=0.15, domain=tuned),
            _walker_run("sail", 0, 0.02, bc=0.1, domain=tuned)]
    assert method_label(runs[2]) == "bc (bc_holdout=0.1, bc_patience=300)"
    assert method_label(runs[4]) == "sail (bc_holdout=0.1, bc_patience=300)"
    table = compare_table(runs, metric="failure_rate", lower_better=True)
    assert table["budget"] == 1000  # the 0-frame BC runs do not set the common budget
    rows = {r["method"]: r for r in table["rows"]}
    assert rows["bc (the start)"]["final"][0] == pytest.approx(0.25)  # the default BC of seeds 0 and 1 only
    tuned_row = rows["bc (bc_holdout=0.1, bc_patience=300)"]
    assert tuned_row["frames"] == 0 and tuned_row["final"][0] == pytest.approx(0.125)
    assert rows["sail (bc_holdout=0.1, bc_patience=300)"]["final"][0] == pytest.approx(0.02)
    assert rows["sail"]["final"][0] == pytest.approx(0.06)
