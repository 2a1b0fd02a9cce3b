"""The walker study scripts' shared shell helpers (scripts/_kept_runs.sh) and their bad-input errors."""
from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _bash(script: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", "-c", script], cwd=ROOT, capture_output=True, text=True,
                          env={**os.environ, **(env or {})}, timeout=60)


@pytest.mark.parametrize("sets, default, expected", [
    ("", "own", ["10003"]), ("", "own common", ["10003", "20000"]), ("common", "own", ["20000"]),
    ("common own", "own", ["20000", "10003"]),
])
def test_eval_seeds_maps_set_names_to_evaluation_seeds(sets, default, expected):
    env = {"EVAL_SETS": sets} if sets else {}
    out = _bash(f'. scripts/_kept_runs.sh; eval_seeds 3 "{default}"', env)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == expected


def test_eval_seeds_rejects_an_unknown_set_name():
    out = _bash('. scripts/_kept_runs.sh; eval_seeds 3 own', {"EVAL_SETS": "own comon"})
    assert out.returncode == 2
    assert "comon is not one of own, common" in out.stderr


@pytest.mark.parametrize("script, env, message", [
    ("scripts/reuse_walker.sh eval 4:9", {"EVAL_SETS": "both"}, "EVAL_SETS: both is not one of own, common"),
    ("scripts/compare_walker.sh table", {"TABLE_SET": "all"}, "TABLE_SET: all is not one of own, common"),
])
def test_walker_scripts_fail_on_an_unknown_evaluation_set(script, env, message):
    # the error comes before any run is restored, read or started (seed 9 has none), so runs/ is not touched
    out = _bash(script, env)
    assert out.returncode == 2
    assert message in out.stderr
