"""The aggregate command: its errors, its plain per-configuration table, its help and its console script."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from torchrl_sail.reporting.aggregate import main


def _run(root, name: str, seed: int, value: float, metric: str = "return_exact") -> None:
    run = root / name
    run.mkdir()
    (run / "results.json").write_text(json.dumps({
        "domain": "racetrack", "algo": "bc", "policies": {"supervised": {metric: value}},
        "config": {"seed": seed, "domain": {"name": "racetrack"}, "algo": {"name": "bc"}}}))


def test_aggregate_errors_and_a_plain_table(tmp_path, capsys):
    assert main([str(tmp_path / "nope")]) == 2 and "not a directory" in capsys.readouterr().err
    assert main([str(tmp_path)]) == 2 and "no results.json" in capsys.readouterr().err
    for seed, value in ((0, 1.0), (1, 3.0)):
        _run(tmp_path, f"s{seed}", seed, value)
    assert main([str(tmp_path)]) == 0
    rows = json.loads((tmp_path / "aggregate.json").read_text())
    assert rows[0]["algo"] == "bc" and rows[0]["seeds"] == [0, 1]
    assert rows[0]["metrics"]["supervised"][0] == pytest.approx(2.0)
    assert "| bc |" in (tmp_path / "aggregate.md").read_text()


def test_old_metric_names_are_not_translated(tmp_path, capsys):
    # results name their metric as written: an old name is one metric among others, not renamed
    _run(tmp_path, "old", 0, 1.0, metric="score_exact")
    assert main([str(tmp_path)]) == 0
    assert json.loads((tmp_path / "aggregate.json").read_text())[0]["metrics"] == {}
    assert main([str(tmp_path), "--metric", "score_exact"]) == 0
    assert json.loads((tmp_path / "aggregate.json").read_text())[0]["metrics"]["supervised"][0] == 1.0


def test_every_option_is_described_in_help(tmp_path):
    out = subprocess.run([sys.executable, "-m", "torchrl_sail.reporting.aggregate", "--help"], capture_output=True,
                         text=True, check=True).stdout
    assert out.startswith("usage: python -m torchrl_sail.reporting.aggregate")
    assert "Tabulate the runs below a folder" in out
    from torchrl_sail.reporting import aggregate as agg
    import argparse

    captured = {}
    real = argparse.ArgumentParser.parse_args

    def spy(self, args=None, namespace=None):
        captured["parser"] = self
        return real(self, args, namespace)

    argparse.ArgumentParser.parse_args = spy
    try:
        agg.main([str(tmp_path / "absent")])
    finally:
        argparse.ArgumentParser.parse_args = real
    actions = [a for a in captured["parser"]._actions if not isinstance(a, argparse._HelpAction)]
    assert actions and all(a.help for a in actions), [a.dest for a in actions if not a.help]


def test_the_console_script_is_declared():
    import tomllib
    from pathlib import Path

    pyproject = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())
    assert pyproject["project"]["scripts"]["sail-aggregate"] == "torchrl_sail.reporting.aggregate:main"
