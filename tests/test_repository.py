"""The repository's shape: no build-machine paths in tracked files, a bounded file count, and a study record
whose manifests name a command and a commit for every table row and list only files that exist."""
from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
STUDIES = ["fig1_racetrack", "fig2_racetrack", "walker", "walker_reuse", "peers", "speed", "mujoco"]
#: Absolute paths as build machines write them.
ABSOLUTE = re.compile(r"(?<![\w.~-])/(work|root|home|tmp)/")
MAX_FILES = 600
MAX_RECORD_BYTES = 15 * 1024 * 1024


def tracked() -> list[str]:
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    return [p for p in out.decode().split("\0") if p and (ROOT / p).is_file()]


def _text(path: Path) -> str | None:
    data = path.read_bytes()
    if b"\0" in data[:8192]:
        return None  # binary (policies, figures)
    try:
        return data.decode()
    except UnicodeDecodeError:
        return None


def test_no_tracked_text_file_holds_an_absolute_build_machine_path():
    hits = []
    for rel in tracked():
        text = _text(ROOT / rel)
        if text is None:
            continue
        for n, line in enumerate(text.splitlines(), 1):
            if ABSOLUTE.search(line):
                hits.append(f"{rel}:{n}: {line.strip()[:120]}")
    assert not hits, "absolute paths in tracked files:\n" + "\n".join(hits)


def test_the_path_pattern_catches_build_machine_paths_only():
    root = "/"  # the samples are built here, so that this file holds none of them
    assert ABSOLUTE.search(f'"{root}work/main/runs/x.pt"') and ABSOLUTE.search(f"dir={root}tmp/run")
    assert ABSOLUTE.search(f"{root}root/.cache") and ABSOLUTE.search(f"at {root}home/me/repo")
    assert not ABSOLUTE.search("runs/walker5/seed0") and not ABSOLUTE.search(f"https://x.org{root}home/a")
    assert not ABSOLUTE.search(f"~{root}work/x") and not ABSOLUTE.search(f"a{root}tmp/b")


def test_the_repository_tracks_at_most_600_files():
    assert len(tracked()) <= MAX_FILES


def test_the_study_record_is_small_and_holds_no_run_scaffolding():
    files = [p for p in tracked() if p.startswith("studies/")]
    assert sum((ROOT / p).stat().st_size for p in files) <= MAX_RECORD_BYTES
    bad = [p for p in files if "/.hydra/" in p or p.endswith(".log") or p.endswith("checkpoint.pt")
           and not p.startswith("studies/_inprogress/")]
    assert not bad
    snapshots = [p for p in files if "/policies/" in p]
    # intermediate snapshots only where a table reads them (the drift table: every 4000 iterations from 2000)
    assert all(re.search(r"sail_policy_0(02|06|10|14)000\.pt$", p) for p in snapshots), snapshots


@pytest.mark.parametrize("study", STUDIES)
def test_every_study_has_a_manifest_whose_rows_name_a_command_and_a_commit(study):
    folder = ROOT / "studies" / study
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["study"] == study and manifest["rows"]
    commits = set()
    for row in manifest["rows"]:
        assert row["command"] and all(c.strip() for c in row["command"]), row
        assert re.fullmatch(r"[0-9a-f]{7,40}", row["commit"]), row
        assert row["machine"], row
        commits.add(row["commit"])
    for section in ("runs", "tests"):
        for name, entry in manifest.get(section, {}).items():
            assert entry["command"].strip() and re.fullmatch(r"[0-9a-f]{7,40}", entry["commit"]), (section, name)
    # every commit the manifest names is one of this repository's (where the history is there to ask)
    known = subprocess.run(["git", "cat-file", "--batch-check"], cwd=ROOT, input="\n".join(sorted(commits)),
                           capture_output=True, text=True)
    if known.returncode == 0 and "missing" in known.stdout and not (ROOT / ".git" / "shallow").exists():
        missing = [line for line in known.stdout.splitlines() if "missing" in line]
        assert not missing, missing


@pytest.mark.parametrize("study", STUDIES)
def test_every_file_a_manifest_lists_exists_and_every_record_file_is_listed(study):
    folder = ROOT / "studies" / study
    manifest = json.loads((folder / "manifest.json").read_text())
    listed = set(manifest["files"])
    for entry in manifest.get("runs", {}).values():
        assert set(entry["files"]) <= listed
    assert all((folder / f).is_file() for f in listed), [f for f in listed if not (folder / f).is_file()]
    on_disk = {str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file() and p.suffix not in {".py", ".pyc"}
               and p.name != "manifest.json"}
    assert on_disk == listed
    tests = json.loads((folder / "tests.json").read_text()) if (folder / "tests.json").exists() else {}
    assert set(manifest.get("tests", {})) == set(tests)
    # each test's checkpoints are files of the record or of the package's shipped assets
    for name, results in tests.items():
        for path in results.get("checkpoints", {}).values():
            assert (ROOT / path).is_file(), (name, path)


@pytest.mark.parametrize("study", STUDIES)
def test_every_table_of_the_study_has_manifest_rows(study):
    folder = ROOT / "studies" / study
    tables = json.loads((folder / "tables.json").read_text())["tables"]
    manifest = json.loads((folder / "manifest.json").read_text())
    per_table = {}
    for row in manifest["rows"]:
        per_table[row["table"]] = per_table.get(row["table"], 0) + 1
    assert {t["id"]: len(t["rows"]) for t in tables} == per_table
