"""best_snapshot: the windowed choice of a run's best evaluated policy, and its files."""
from __future__ import annotations

import json
import os

import pytest

from studies.best_snapshot import SnapshotSelectionError, choose_iteration, main, select_best_snapshot


def _history(values, step=500, success=None):
    success = [1 - v for v in values] if success is None else success
    return [{"iteration": i * step, "frames": i * step * 384, "failure_rate": v, "success_rate": w}
            for i, (v, w) in enumerate(zip(values, success))]


FALLS = {"metric": "failure_rate", "lower_better": True}  # the falls-only rule


def test_the_window_passes_over_a_lucky_single_evaluation():
    # one lucky 0.0 among 0.12s, and a steady stretch of 0.03-0.05 later
    hist = _history([0.10, 0.12, 0.0, 0.12, 0.10, 0.05, 0.03, 0.04, 0.10])
    assert choose_iteration(hist, window=1, **FALLS) == (1000, 0.0)
    it, mean = choose_iteration(hist, window=3, **FALLS)
    assert it == 3000 and mean == pytest.approx(0.04)  # (0.05 + 0.03 + 0.04) / 3


def test_ties_keep_the_earlier_iteration_and_higher_better_flips_the_order():
    hist = _history([0.2, 0.1, 0.2, 0.1, 0.2])
    assert choose_iteration(hist, window=1, **FALLS)[0] == 500
    assert choose_iteration(hist, window=1)[0] == 500  # success 0.9 there, first
    assert choose_iteration(hist, metric="failure_rate", window=1, lower_better=False)[0] == 0


def test_the_window_is_cut_at_the_ends_of_the_history():
    hist = _history([0.0, 0.3, 0.3, 0.3])
    assert choose_iteration(hist, window=3, **FALLS) == (0, pytest.approx(0.15))


def test_only_iterations_with_a_snapshot_can_be_chosen():
    hist = _history([0.3, 0.0, 0.3])
    assert choose_iteration(hist, window=1, available={0, 1000}, **FALLS)[0] == 0
    with pytest.raises(SnapshotSelectionError, match="no evaluated iteration has a kept policy snapshot"):
        choose_iteration(hist, window=1, available={7})


def test_the_default_rule_does_not_choose_walkers_that_stand_still():
    """A policy that stands until the time limit never falls: the falls-only rule picks it, the default
    (highest success rate, i.e. reached the end) does not (the walker's sail_reuse seed 2 did exactly this)."""
    falls = [0.20, 0.10, 0.09, 0.10, 0.15, 0.05, 0.03, 0.02, 0.03]
    success = [0.80, 0.90, 0.91, 0.88, 0.60, 0.20, 0.02, 0.00, 0.00]  # the rest time out
    hist = _history(falls, success=success)
    assert choose_iteration(hist, **FALLS)[0] == 4000  # (0.02 + 0.03) / 2, the window cut at the end
    assert choose_iteration(hist) == (1000, pytest.approx((0.90 + 0.91 + 0.88) / 3))


@pytest.mark.parametrize("window", [0, 2, -3])
def test_a_window_that_cannot_be_centred_is_refused(window):
    with pytest.raises(SnapshotSelectionError, match="positive odd"):
        choose_iteration(_history([0.1]), window=window)


def test_an_unknown_metric_names_the_known_ones():
    with pytest.raises(SnapshotSelectionError, match=r"'return_exact'.*failure_rate"):
        choose_iteration(_history([0.1]), metric="return_exact")


def _run_dir(tmp_path, values, names=("sail",), missing=()):
    hist = _history(values)
    (tmp_path / "results.json").write_text(json.dumps({"history": hist}))
    (tmp_path / "policies").mkdir()
    for name in names:
        for h in hist:
            if h["iteration"] not in missing:
                (tmp_path / "policies" / f"{name}_policy_{h['iteration']:06d}.pt").write_bytes(
                    f"{name}@{h['iteration']}".encode())
    return tmp_path


def test_select_copies_the_chosen_snapshot_and_records_the_rule(tmp_path):
    run = _run_dir(tmp_path, [0.2, 0.1, 0.05, 0.06, 0.3], missing={1500})
    rec = select_best_snapshot(str(run), **FALLS)
    # window 3: 1000 -> (0.1+0.05+0.06)/3 = 0.07 is best; 1500's snapshot is missing anyway
    assert rec["iteration"] == 1000 and rec["frames"] == 1000 * 384
    assert (run / "sail_best_policy.pt").read_bytes() == b"sail@1000"
    saved = json.loads((run / "best_snapshot.json").read_text())
    assert saved == rec
    assert saved["window_mean"] == pytest.approx(0.07) and saved["value_at_iteration"] == 0.05
    assert saved["snapshot"] == os.path.join("policies", "sail_policy_001000.pt")
    assert not [f for f in os.listdir(run) if f.startswith(".tmp-")]


def test_several_policy_names_need_a_choice(tmp_path):
    run = _run_dir(tmp_path, [0.2, 0.1], names=("sail", "gail"))
    with pytest.raises(SnapshotSelectionError, match=r"\['gail', 'sail'\]: give --policy"):
        select_best_snapshot(str(run))
    assert select_best_snapshot(str(run), policy="gail", window=1, **FALLS)["policy"] == "gail"
    assert (run / "gail_best_policy.pt").read_bytes() == b"gail@500"
    with pytest.raises(SnapshotSelectionError, match="no sqil_policy"):
        select_best_snapshot(str(run), policy="sqil")


def test_a_run_without_history_or_snapshots_is_refused_by_the_command(tmp_path, capsys):
    assert main([str(tmp_path)]) == 2
    assert "no results.json" in capsys.readouterr().err
    (tmp_path / "results.json").write_text(json.dumps({"history": []}))
    assert main([str(tmp_path)]) == 2
    assert "history is empty" in capsys.readouterr().err
    (tmp_path / "results.json").write_text(json.dumps({"history": _history([0.1])}))
    assert main([str(tmp_path)]) == 2
    assert "no policies/ folder" in capsys.readouterr().err
    assert not (tmp_path / "sail_best_policy.pt").exists()


@pytest.mark.slow
def test_walker_mode_eval_runs_a_best_snapshot_under_its_own_name(tmp_path):
    """domain.checkpoints.sail_best: the chosen file is evaluated as ``sail_best``, on the same traversals as
    ``sail`` (here the same shipped file, so the same figures); an empty path is named."""
    import shutil

    from test_app import app
    from torchrl_sail.domains.walker import WalkerCheckpointError
    from torchrl_sail.app import _ASSETS

    best = tmp_path / "sail_best_policy.pt"
    shutil.copy(os.path.join(_ASSETS, "walker", "sail_policy.pt"), best)
    res = app(tmp_path / "e", "domain=walker", "algo=sail", "mode=eval", "domain.eval_policies=[sail,sail_best]",
              f"domain.checkpoints.sail_best={best}", "eval.episodes=2", "domain.eval_num_envs=2",
              "domain.eval_workers=1", "trainer.progress=false")
    same = {k: v for k, v in res["policies"]["sail"].items() if k != "seconds"}
    assert {k: res["policies"]["sail_best"][k] for k in same} == same
    assert res["checkpoints"]["sail_best"] == str(best) and res["policies"]["sail_best"]["episodes"] == 2
    with pytest.raises(WalkerCheckpointError, match="domain.checkpoints.sail_best is empty"):
        app(tmp_path / "f", "domain=walker", "algo=sail", "mode=eval", "domain.eval_policies=[sail_best]",
            "eval.episodes=1", "trainer.progress=false")
