"""The study drivers (python -m studies.<study>): their arguments, the commands they start, the record they keep,
and tables built from small fixture records. Nothing here trains or evaluates: every run is a dry run."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from studies import _runs
from studies._runs import Record, StudyError, eval_seeds, keep_run, relative
from studies.fig2_racetrack.__main__ import main as fig2_main
from studies.peers.__main__ import main as peers_main, parse_run
from studies.walker.__main__ import main as walker_main
from studies.walker_reuse.__main__ import Spec, main as reuse_main

ROOT = Path(__file__).resolve().parents[1]


def _commands(capsys) -> list[str]:
    return [line[2:] for line in capsys.readouterr().out.splitlines() if line.startswith("+ ")]


@pytest.mark.parametrize("sets, expected", [
    (["own"], [10003]), (["own", "common"], [10003, 20000]), (["common"], [20000]), (["common", "own"], [20000, 10003]),
])
def test_eval_seeds_maps_set_names_to_evaluation_seeds(sets, expected):
    assert eval_seeds(3, sets) == expected


def test_eval_seeds_rejects_an_unknown_set_name():
    with pytest.raises(StudyError, match="'comon' is not one of own, common"):
        eval_seeds(3, ["own", "comon"])


@pytest.mark.parametrize("argv, message", [
    (["-m", "studies.walker_reuse", "eval", "4:9", "--sets", "both"], "'both' is not one of own, common"),
    (["-m", "studies.walker_reuse", "run", "3:0"], "ratio 3 is not one of 2, 4, 8"),
    (["-m", "studies.walker_reuse", "run", "4"], "is not RATIO:SEED"),
    (["-m", "studies.peers", "walker", "run", "ppo:0"], "is not METHOD:SEED"),
    (["-m", "studies.walker", "eval", "3", "--sets", "all"], "'all' is not one of own, common"),
])
def test_drivers_fail_on_bad_input_before_anything_runs(argv, message, tmp_path):
    out = subprocess.run([sys.executable, *argv, "--runs", str(tmp_path / "runs")], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 2 and message in out.stderr
    assert not (tmp_path / "runs").exists()  # nothing restored, read or started


def test_every_driver_option_is_described_in_help():
    for argv in (["studies.walker"], ["studies.walker_reuse"], ["studies.peers", "walker"],
                 ["studies.peers", "racetrack"], ["studies.peers", "pendulum"], ["studies.fig1_racetrack"],
                 ["studies.fig2_racetrack"]):
        out = subprocess.run([sys.executable, "-m", *argv, "--help"], cwd=ROOT, capture_output=True, text=True,
                             timeout=120, check=True).stdout
        for option in ("--runs", "--record", "--dry-run", "--frozen"):
            assert option in out, (argv, option)
        # argparse prints an option without help= as its bare name: every option line carries text
        lines = [l for l in out.splitlines() if l.startswith("  -")]
        assert lines and all(len(l.split()) > 1 or "," in l for l in lines if not l.strip().endswith("]")), argv


def test_reuse_run_specs_name_their_folder_and_options():
    spec = Spec.parse("4:2:::0.25:0.1")
    assert spec.name == "r4_t0.25_h0.1_seed2"
    assert {"algo.trust_radius=0.25", "domain.bc_holdout=0.1", "domain.bc_patience=300", "domain.num_envs=8",
            "algo.replay_ratio=4", "seed=2"} <= set(spec.overrides())
    assert Spec.parse("8:0:25000").name == "r8_f25000_seed0"
    assert "trainer.eval_interval=1000" in Spec.parse("8:0").overrides()
    assert parse_run("sqil_bc:2") == ("sqil_bc", 2)


def test_walker_run_starts_each_unfinished_seed_and_skips_a_finished_one(tmp_path, capsys):
    runs = tmp_path / "runs"
    (runs / "seed2").mkdir(parents=True)
    (runs / "seed2" / "results.json").write_text("{}")
    assert walker_main(["run", "0", "2", "--runs", str(runs), "--record", str(tmp_path / "rec"), "--dry-run"]) == 0
    cmds = _commands(capsys)
    assert len(cmds) == 1 and cmds[0].startswith("sail domain=walker algo=sail")
    assert "seed=0" in cmds[0] and f"hydra.run.dir={runs / 'seed0'}" in cmds[0] and cmds[0].endswith("resume=false")


def test_a_run_kept_part_way_resumes_from_inprogress_and_leaves_it_when_finished(tmp_path, capsys):
    runs, rec, partial = tmp_path / "runs", Record(tmp_path / "rec"), tmp_path / "inprogress"
    run = runs / "r4_t0.25_seed1"
    run.mkdir(parents=True)
    (run / "checkpoint.pt").write_bytes(b"state")
    (run / "app.log").write_text("log")
    kept = keep_run(run, rec, run.name, "walker_reuse", partial)
    assert Path(kept) == partial / "walker_reuse" / run.name
    assert (Path(kept) / "checkpoint.pt").read_bytes() == b"state" and not (Path(kept) / "app.log").exists()
    # another machine: a fresh runs/ folder resumes from the in-progress copy
    fresh = tmp_path / "fresh"
    assert reuse_main(["run", "4:1:::0.25", "--runs", str(fresh), "--record", str(rec.root), "--inprogress",
                       str(partial), "--dry-run"]) == 0
    assert _commands(capsys)[0].endswith("resume=true")
    # finished there: keep moves its final files into the record and deletes the in-progress copy
    done = fresh / run.name
    torch.save({"w": torch.ones(2)}, done / "sail_policy.pt")
    torch.save({"w": torch.zeros(2)}, done / "bc_policy.pt")
    (done / "results.json").write_text(json.dumps({"domain": "walker", "figure": "/abs/fig3.png", "config": {
        "demos": {"path": f"{ROOT}/torchrl_sail/assets/walker/demo"}}}))
    assert keep_run(done, rec, run.name, "walker_reuse", partial) == str(rec.run_dir(run.name))
    assert not (partial / "walker_reuse" / run.name).exists()
    assert sorted(p.name for p in rec.run_dir(run.name).iterdir()) == ["bc_policy.pt", "results.json", "sail_policy.pt"]
    kept_results = json.loads((rec.run_dir(run.name) / "results.json").read_text())
    assert kept_results == {"domain": "walker", "config": {"demos": {"path": "torchrl_sail/assets/walker/demo"}}}


def test_relative_rewrites_build_machine_paths():
    assert relative({"a": [f"{ROOT}/runs/x/bc_policy.pt", "/elsewhere/checkout/torchrl_sail/assets/w.pt", 3],
                     "b": str(ROOT), "c": "domain=walker"}) == {
        "a": ["runs/x/bc_policy.pt", "torchrl_sail/assets/w.pt", 3], "b": ".", "c": "domain=walker"}


def test_eval_skips_tests_the_record_holds_and_reuses_an_identical_bc(tmp_path, capsys):
    rec = Record(tmp_path / "rec")
    runs = tmp_path / "runs"
    rec.run_dir("seed3").mkdir(parents=True)
    (rec.run_dir("seed3") / "results.json").write_text(json.dumps({"domain": "walker"}))
    rec.add_test("eval_seed3_eval10003", {"policies": {"bc": {}, "sail": {}}})
    assert walker_main(["eval", "3", "--runs", str(runs), "--record", str(rec.root), "--dry-run"]) == 0
    cmds = _commands(capsys)
    assert len(cmds) == 1 and "eval.seed=20000" in cmds[0] and "domain.eval_policies=[bc,sail]" in cmds[0]
    assert f"domain.checkpoints.bc={(runs / 'seed3' / 'bc_policy.pt').resolve()}" in cmds[0]
    bc, same, other = tmp_path / "bc.pt", tmp_path / "same.pt", tmp_path / "other.pt"
    torch.save({"w": torch.ones(3), "meta": {"when": 1}}, bc)
    torch.save({"w": torch.ones(3), "meta": {"when": 2}}, same)
    torch.save({"w": torch.zeros(3)}, other)
    assert _runs.same_policy_file(bc, same) and not _runs.same_policy_file(bc, other)
    tested_bc = {"policies": {"bc": {"falls": 1}}}
    assert _runs.tested_bc(bc, [(other, tested_bc), (same, tested_bc)])
    assert not _runs.tested_bc(bc, [(same, {"policies": {"sail": {}}}), (other, tested_bc)])


def _walker_test(seed: int, eval_seed: int, policy: str, falls: int, timeouts: int = 0) -> dict:
    n = 1000
    return {"domain": "walker", "config": {"seed": seed}, "policies": {policy: {
        "episodes": n, "eval_seed": eval_seed, "falls": falls, "failure_rate": falls / n, "reached_end": n - falls - timeouts,
        "success_rate": (n - falls - timeouts) / n, "timeouts": timeouts, "return_mean": 200.0 + seed}}}


def test_walker_table_from_a_fixture_record(tmp_path):
    rec = Record(tmp_path / "rec")
    for seed, bc, sail in ((0, 100, 40), (1, 300, 60)):
        rec.add_test(f"eval_seed{seed}_eval{seed + 10000}_bc", _walker_test(seed, seed + 10000, "bc", bc))
        rec.add_test(f"eval_seed{seed}_eval{seed + 10000}", _walker_test(seed, seed + 10000, "sail", sail))
    runs = tmp_path / "runs"
    runs.mkdir()
    # a test done here but not kept yet joins the record's
    (runs / "eval_seed2_eval10002").mkdir()
    (runs / "eval_seed2_eval10002" / "results.json").write_text(json.dumps(_walker_test(2, 10002, "sail", 80)))
    assert walker_main(["table", "--runs", str(runs), "--record", str(rec.root)]) == 0
    table = json.loads((tmp_path / "runs_table" / "walker_seeds.json").read_text())
    summary = {(r["eval_set"], r["policy"]): r for r in table["summary"]}
    assert summary[("own", "sail")]["seeds"] == [0, 1, 2]
    assert summary[("own", "sail")]["failure_rate"][0] == pytest.approx(0.06)
    assert summary[("own", "bc")]["failure_rate"][0] == pytest.approx(0.2)


def test_walker_table_of_the_record_gives_the_five_seed_table(tmp_path):
    # the committed record reproduces the study's five-seed table (SAIL on each seed's own set: 0.061 +- 0.051)
    assert walker_main(["table", "--runs", str(tmp_path / "runs")]) == 0
    table = json.loads((tmp_path / "runs_table" / "walker_seeds.json").read_text())
    summary = {(r["eval_set"], r["policy"]): r for r in table["summary"]}
    mean, ci = summary[("own", "sail")]["failure_rate"]
    assert summary[("own", "sail")]["seeds"] == [0, 1, 2, 3, 4]
    assert (round(mean, 3), round(ci, 3)) == (0.061, 0.051)


def test_peers_walker_table_from_the_record_reads_each_runs_test_as_its_final_point(tmp_path):
    assert peers_main(["walker", "table", "--runs", str(tmp_path / "cw"), "--figure", str(tmp_path / "f.png")]) == 0
    table = json.loads((tmp_path / "cw_table" / "compare.json").read_text())
    rows = {r["method"]: r for r in table["rows"]}
    gail = rows["gail (reward=logit, start=bc)"]
    assert gail["seeds"] == [0, 1, 2] and round(gail["final"][0], 3) == 0.145
    assert (tmp_path / "f.png").stat().st_size > 0


def test_fig2_run_starts_only_missing_points(tmp_path, capsys):
    runs = tmp_path / "fig2"
    (runs / "paper" / "n10_s0").mkdir(parents=True)
    (runs / "paper" / "n10_s0" / "results.json").write_text("{}")
    assert fig2_main(["run", "--methods", "paper", "relent", "--seeds", "0", "--sizes", "10", "--runs", str(runs),
                      "--dry-run"]) == 0
    cmds = _commands(capsys)
    assert len(cmds) == 1 and "algo=relent_irl algo.trials=4 algo.sample_episodes=10 seed=0" in cmds[0]


def test_peers_racetrack_runs_missing_sweeps_then_the_table(tmp_path, capsys):
    (tmp_path / "cr" / "sail").mkdir(parents=True)
    assert peers_main(["racetrack", "--runs", str(tmp_path / "cr"), "--dry-run"]) == 0
    cmds = _commands(capsys)
    assert [c.split()[3] for c in cmds[:3]] == ["algo=gail", "algo=gail", "algo=dagger"]
    assert "--budget-method sail" in cmds[-1] and "docs/studies/img/compare_racetrack.png" in cmds[-1]


def test_frozen_runs_import_a_copy_of_the_package(tmp_path):
    runner = _runs.Runner(frozen=True, cwd=tmp_path)
    snap = Path(runner.env["PYTHONPATH"].split(":")[0])
    assert snap.parent == tmp_path / "runs" / "_frozen" and (snap / "torchrl_sail" / "__init__.py").is_file()
    assert runner.env["PYTHONSAFEPATH"] == "1" and not list(snap.rglob("__pycache__"))
    out = subprocess.run([sys.executable, "-c", "import torchrl_sail; print(torchrl_sail.__file__)"], cwd=ROOT,
                         env=runner.env, capture_output=True, text=True, check=True).stdout
    assert out.strip().startswith(str(snap))


def test_train_log_means_reads_a_record_file(tmp_path, capsys):
    import gzip

    from studies.train_log_means import main as means_main

    path = tmp_path / "train_scalars.csv.gz"
    rows = ["run,iteration,td_error,loss_state"] + [f"a,{i},{i},-1" for i in range(0, 20, 10)] + ["b,0,5,"]
    with gzip.open(path, "wt") as fh:
        fh.write("\n".join(rows) + "\n")
    assert means_main(["a", "b", "--from", str(path), "--scalars", "td_error", "--block", "20"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[2] == "| 0-19 | 5 | 5 |"
    with pytest.raises(SystemExit, match="no run 'c'"):
        means_main(["c", "--from", str(path)])


def _snapshot_run(run: Path, final_equals_last: bool) -> None:
    (run / "policies").mkdir(parents=True)
    history = [{"iteration": i, "success_rate": v, "frames": 10 * i} for i, v in ((0, 0.1), (500, 0.5), (1000, 0.9))]
    (run / "results.json").write_text(json.dumps({"domain": "walker", "history": history}))
    for i in (0, 500, 1000):
        torch.save({"w": torch.full((2,), float(i))}, run / "policies" / f"sail_policy_{i:06d}.pt")
    torch.save({"w": torch.full((2,), 1000.0 if final_equals_last else -1.0)}, run / "sail_policy.pt")


def test_best_copies_the_final_test_when_the_rule_picks_the_final_iterate(tmp_path, capsys):
    run, out = tmp_path / "run", tmp_path / "best"
    _snapshot_run(run, final_equals_last=True)
    final = {"policies": {"sail": {"falls": 7}}, "checkpoints": {"sail": "x.pt"}, "sail": {"seconds": 1}}
    _runs.eval_best(_runs.Runner(dry_run=True), run, out, 0, 10000, final, "eval_run_eval10000")
    copied = json.loads((out / "results.json").read_text())
    assert copied["policies"] == {"sail_best": {"falls": 7}} and copied["copied_from"] == "eval_run_eval10000"
    assert "sail" not in copied and copied["sail_best"] == {"seconds": 1}
    assert json.loads((run / "best_snapshot.json").read_text())["iteration"] == 1000
    assert not _commands(capsys)  # nothing re-run


def test_best_tests_a_snapshot_that_is_not_the_final_iterate(tmp_path, capsys):
    run, out = tmp_path / "run", tmp_path / "best"
    _snapshot_run(run, final_equals_last=False)
    _runs.eval_best(_runs.Runner(dry_run=True), run, out, 0, 10000, {"policies": {"sail": {}}}, "final")
    cmds = _commands(capsys)
    assert len(cmds) == 1 and "domain.eval_policies=[sail_best]" in cmds[0] and not out.exists()


def test_runs_given_as_one_quoted_argument_still_map_one_to_one(tmp_path, capsys):
    # the shell drivers took "8:1:::0.25 8:2:::0.25" as one argument; the Python ones take it either way
    assert reuse_main(["run", "8:1:::0.25 8:2:::0.25", "--runs", str(tmp_path), "--record", str(tmp_path / "r"),
                       "--dry-run"]) == 0
    assert [c.split("hydra.run.dir=")[1].split()[0] for c in _commands(capsys)] == [
        str(tmp_path / "r8_t0.25_seed1"), str(tmp_path / "r8_t0.25_seed2")]
    assert walker_main(["run", "0 3", "--runs", str(tmp_path / "w"), "--record", str(tmp_path / "r"), "--dry-run"]) == 0
    assert len(_commands(capsys)) == 2
