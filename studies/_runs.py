"""What every study driver shares: run folders, the record, walker tests, the frozen package.

Three places, each with one job:

- ``runs/<study>/<run>/`` (ignored by git): where a run trains and a test writes its ``results.json``.
- ``studies/<study>/``: the record. ``runs/<run>/`` holds a finished run's final policies, its best
  snapshot, ``best_snapshot.json`` and its ``results.json`` (paths relative to the repository);
  ``tests.json`` holds every 1000-traversal test by its folder name; ``manifest.json`` says which
  command and commit made each table row.
- ``studies/_inprogress/<study>/<run>/``: a run stopped part-way that must resume on another machine
  (its ``checkpoint.pt`` and what resuming needs). ``run`` restores it into ``runs/``; ``keep`` of the
  finished run moves its files into the record and deletes this folder.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
RECORD = REPO / "studies"
INPROGRESS = RECORD / "_inprogress"

#: Files of a finished run that the record keeps (besides its reduced results.json).
FINAL_FILES = re.compile(r"^(\w+_policy\.pt|best_snapshot\.json)$")
#: Absolute paths as runs write them (Hydra's run folder, the package's assets).
_ABS = re.compile(r"^/.*?/(?=(runs|studies|torchrl_sail)/)")


class StudyError(RuntimeError):
    """A study command cannot go on (bad input, a missing run); the message says why."""


# ------------------------------------------------------------------ paths and the record
def relative(obj, repo: Path = REPO):
    """``obj`` (a parsed results.json) with every absolute path under ``repo`` (or any folder holding a
    ``runs/``, ``studies/`` or ``torchrl_sail/`` tree) rewritten relative to the repository."""
    if isinstance(obj, dict):
        return {k: relative(v, repo) for k, v in obj.items()}
    if isinstance(obj, list):
        return [relative(v, repo) for v in obj]
    if isinstance(obj, str) and obj.startswith("/"):
        if obj == str(repo):
            return "."
        if obj.startswith(str(repo) + os.sep):
            return os.path.relpath(obj, repo)
        return _ABS.sub("", obj)
    return obj


def _write_json(path: Path, data) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    with os.fdopen(fd, "w") as fh:
        json.dump(data, fh, indent=1, sort_keys=True)
        fh.write("\n")
    os.replace(tmp, path)


def load_json(path: Path):
    with open(path) as fh:
        return json.load(fh)


class Record:
    """One study's record folder (``studies/<study>/`` by default)."""

    def __init__(self, root: Path):
        self.root = Path(root)

    @property
    def tests_file(self) -> Path:
        return self.root / "tests.json"

    def tests(self) -> dict:
        return load_json(self.tests_file) if self.tests_file.exists() else {}

    def test(self, name: str) -> dict | None:
        return self.tests().get(name)

    def add_test(self, name: str, results: dict) -> None:
        tests = self.tests()
        tests[name] = relative(results)
        _write_json(self.tests_file, tests)

    def run_dir(self, name: str) -> Path:
        return self.root / "runs" / name

    def run_results(self, name: str) -> dict | None:
        path = self.run_dir(name) / "results.json"
        return load_json(path) if path.exists() else None

    def keep_finished(self, run: Path, name: str) -> list[str]:
        """Copy a finished run's final policies, best snapshot and reduced results.json into the record."""
        dest = self.run_dir(name)
        dest.mkdir(parents=True, exist_ok=True)
        kept = []
        for f in sorted(os.listdir(run)):
            if FINAL_FILES.match(f):
                shutil.copy2(run / f, dest / f)
                kept.append(f)
        results = load_json(run / "results.json")
        results.pop("figure", None)
        _write_json(dest / "results.json", relative(results))
        if (dest / "best_snapshot.json").exists():
            _write_json(dest / "best_snapshot.json", relative(load_json(dest / "best_snapshot.json")))
        return kept + ["results.json"]


def inprogress_dir(study: str, name: str, root: Path = INPROGRESS) -> Path:
    return Path(root) / study / name


def restore_run(run: Path, record: Record, name: str, study: str, inprogress: Path = INPROGRESS) -> bool:
    """Bring a kept run back into ``run``: a finished one from the record (its results and policies, for
    ``eval``/``best``/``table``), an unfinished one from ``_inprogress``. True when ``run`` then has a
    checkpoint to resume from."""
    run = Path(run)
    kept = record.run_dir(name)
    if not (run / "results.json").exists() and (kept / "results.json").exists():
        shutil.copytree(kept, run, dirs_exist_ok=True)
    partial = inprogress_dir(study, name, inprogress)
    if not (run / "checkpoint.pt").exists() and not (run / "results.json").exists() and partial.is_dir():
        shutil.copytree(partial, run, dirs_exist_ok=True)
    run.mkdir(parents=True, exist_ok=True)
    return (run / "checkpoint.pt").exists()


def keep_run(run: Path, record: Record, name: str, study: str, inprogress: Path = INPROGRESS) -> str:
    """A finished run's final files into the record (and its in-progress copy deleted); an unfinished
    run's checkpoint, policies and logs into ``studies/_inprogress/<study>/<name>/``. Returns where."""
    run = Path(run)
    partial = inprogress_dir(study, name, inprogress)
    if (run / "results.json").exists():
        record.keep_finished(run, name)
        if partial.is_dir():
            shutil.rmtree(partial)
        return str(record.run_dir(name))
    if not (run / "checkpoint.pt").exists():
        raise StudyError(f"{run}: neither finished (results.json) nor resumable (checkpoint.pt)")
    if partial.exists():
        shutil.rmtree(partial)
    partial.mkdir(parents=True)
    for f in os.listdir(run):
        src = run / f
        if f in {".hydra", "app.log"} or f.endswith(".tmp"):
            continue
        (shutil.copytree if src.is_dir() else shutil.copy2)(src, partial / f)
    return str(partial)


def keep_or_report(label: str, run: Path, record: Record, name: str, study: str, inprogress: Path = INPROGRESS) -> None:
    """``keep`` of one run: into the record (or ``_inprogress/`` while unfinished) if it exists, else say so."""
    if run.is_dir():
        print(f"{label}: kept in {keep_run(run, record, name, study, inprogress)}")
    else:
        print(f"{label}: no run in {run}")


def keep_run_tests(record: Record, runs_root: Path, name: str) -> list[str]:
    """The run ``name``'s final and best-snapshot tests (``eval_<name>_eval*``, ``best_<name>_eval*``)."""
    return keep_tests(record, runs_root, f"eval_{name}_eval*") + keep_tests(record, runs_root, f"best_{name}_eval*")


def keep_tests(record: Record, runs_root: Path, pattern: str) -> list[str]:
    """Every test folder ``runs_root/<pattern>`` with a results.json into the record's tests.json."""
    names = []
    for d in sorted(Path(runs_root).glob(pattern)):
        if (d / "results.json").exists():
            record.add_test(d.name, load_json(d / "results.json"))
            names.append(d.name)
    return names


def tested(out: Path, record: Record) -> dict | None:
    """The test ``out`` (a folder in runs/), done here, or kept in the record under its folder name."""
    out = Path(out)
    if (out / "results.json").exists():
        return load_json(out / "results.json")
    return record.test(out.name)


# ------------------------------------------------------------------ evaluation sets
def eval_seeds(seed: int, sets: list[str]) -> list[int]:
    """The evaluation seeds of ``sets``: ``own`` is the training seed + 10000, ``common`` the shared set 20000."""
    out = []
    for which in sets:
        if which == "own":
            out.append(seed + 10000)
        elif which == "common":
            out.append(20000)
        else:
            raise StudyError(f"evaluation set {which!r} is not one of own, common")
    return out


# ------------------------------------------------------------------ running the app
class Runner:
    """Starts the app (``python -m torchrl_sail``) as a child process, or only prints the commands.

    ``frozen``: every child imports a copy of the package made once, in ``runs/_frozen/``, so that
    editing the checkout during a long chain of runs cannot break the later ones at import.
    """

    def __init__(self, dry_run: bool = False, frozen: bool = False, cwd: Path = REPO):
        self.dry_run, self.cwd, self.env = dry_run, Path(cwd), dict(os.environ)
        self.commands: list[list[str]] = []
        if frozen and not dry_run:
            snap = Path(tempfile.mkdtemp(prefix="torchrl_sail_", dir=self._frozen_root()))
            shutil.copytree(REPO / "torchrl_sail", snap / "torchrl_sail",
                            ignore=shutil.ignore_patterns("__pycache__"))
            self.env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(snap), str(REPO), self.env.get("PYTHONPATH")]))
            self.env["PYTHONSAFEPATH"] = "1"  # the checkout's own torchrl_sail/ must not come first
            print(f"frozen package: {snap / 'torchrl_sail'}", file=sys.stderr)

    def _frozen_root(self) -> Path:
        root = self.cwd / "runs" / "_frozen"
        root.mkdir(parents=True, exist_ok=True)
        return root

    def sail(self, *overrides: str) -> None:
        self.run([sys.executable, "-m", "torchrl_sail", *overrides], shown=["sail", *overrides])

    def python(self, *args: str) -> None:
        self.run([sys.executable, *args], shown=["python", *args])

    def run(self, argv: list[str], shown: list[str] | None = None) -> None:
        self.commands.append(shown or argv)
        print("+ " + " ".join(shown or argv), flush=True)
        if not self.dry_run:
            subprocess.run(argv, cwd=self.cwd, env=self.env, check=True)


def walker_eval(runner: Runner, out: Path, seed: int, eval_seed: int, policies: list[str],
                checkpoints: dict[str, Path]) -> None:
    """``mode=eval`` of the walker ``policies`` on 1000 noisy traversals at ``eval_seed`` into ``out``."""
    runner.sail("domain=walker", "algo=sail", "mode=eval", f"seed={seed}", "eval.episodes=1000",
                f"eval.seed={eval_seed}", f"domain.eval_policies=[{','.join(policies)}]",
                *[f"domain.checkpoints.{k}={Path(v).resolve()}" for k, v in checkpoints.items()],
                "trainer.progress=false", f"hydra.run.dir={out}")


# ------------------------------------------------------------------ same policies, reused BC tests
def same_policy_file(a: Path, b: Path) -> bool:
    """The two saved policies are equal tensor for tensor, their ``meta`` entries aside."""
    import torch

    x, y = (torch.load(f, weights_only=True) for f in (a, b))
    for d in (x, y):
        if isinstance(d, dict):
            d.pop("meta", None)

    def equal(p, q) -> bool:
        if isinstance(p, dict):
            return isinstance(q, dict) and p.keys() == q.keys() and all(equal(p[k], q[k]) for k in p)
        if isinstance(p, torch.Tensor):
            return isinstance(q, torch.Tensor) and p.dtype == q.dtype and torch.equal(p, q)
        return p == q

    return equal(x, y)


def tested_bc(bc: Path, candidates: list[tuple[Path, dict | None]]) -> bool:
    """True (and says which) when one of ``candidates`` -- (another run's bc_policy.pt, its test at the same
    set) -- tested a BC file equal to ``bc``: that row then stands for this run's BC (``--bc reuse``)."""
    for other, test in candidates:
        if not Path(other).exists() or not test or "bc" not in test.get("policies", {}):
            continue
        if same_policy_file(bc, other):
            print(f"--bc reuse: {bc} equals {other}, whose test has a BC row")
            return True
    return False


def eval_best(runner: Runner, run: Path, out: Path, seed: int, eval_seed: int, final_test: dict | None,
              final_name: str | None = None) -> None:
    """Choose ``run``'s best snapshot (``studies.best_snapshot``: highest success rate over a window of 3
    training evaluations) and test it. When the rule picked the final iterate (its snapshot equals
    ``sail_policy.pt``) and ``final_test`` has the final policy's row on the same traversals, that row is
    copied as ``sail_best`` instead of running the same 1000 traversals again."""
    from .best_snapshot import SnapshotSelectionError, select_best_snapshot

    try:  # writes only the run's own sail_best_policy.pt and best_snapshot.json
        best = select_best_snapshot(str(run))
    except SnapshotSelectionError as err:  # e.g. a kept run: the record keeps no snapshots
        raise StudyError(f"{run}: {err}") from None
    if (final_test and "sail" in final_test.get("policies", {}) and best["iteration"] == best["last_iteration"]
            and same_policy_file(run / "sail_best_policy.pt", run / "sail_policy.pt")):
        test = dict(final_test)
        for key in ("policies", "checkpoints"):
            if isinstance(test.get(key), dict) and "sail" in test[key]:
                test[key] = {"sail_best": test[key]["sail"]}
        if "sail" in test:  # the final run's training summary, under the policy's new name
            test["sail_best"] = test.pop("sail")
        test["copied_from"] = final_name
        _write_json(Path(out) / "results.json", test)
        print(f"best snapshot = the final iterate (iteration {best['iteration']}): its test copied to {out}")
        return
    walker_eval(runner, out, seed, eval_seed, ["sail_best"], {"sail_best": run / "sail_best_policy.pt"})


def materialize(dest: Path, entries: dict[str, dict]) -> Path:
    """Write each ``name -> results`` as ``dest/<name>/results.json`` (a fresh folder) for the aggregator."""
    dest = Path(dest)
    if dest.exists():
        shutil.rmtree(dest)
    for name, results in entries.items():
        _write_json(dest / name / "results.json", results)
    return dest


def with_test(run_results: dict, test: dict | None, test_name: str | None) -> dict:
    """A run's results with its final policies' metrics taken from ``test`` (see ``studies.with_test_eval``)."""
    from .with_test_eval import merge

    return merge(run_results, test, test_name)


# ------------------------------------------------------------------ the drivers' common options
def add_common_options(parser, study: str, runs_default: str) -> None:
    """The options every study driver takes: where runs go, where the record is, dry runs, frozen copies."""
    parser.add_argument("--runs", default=runs_default, type=Path,
                        help=f"folder of this study's run and test folders (ignored by git; default: %(default)s)")
    parser.add_argument("--record", default=RECORD / study, type=Path,
                        help="the study's record folder: kept runs, tests.json, manifest.json "
                             "(default: studies/%s)" % study)
    parser.add_argument("--inprogress", default=INPROGRESS, type=Path,
                        help="where an unfinished run's checkpoint waits to resume on another machine "
                             "(default: studies/_inprogress)")
    parser.add_argument("--dry-run", action="store_true",
                        help="print the commands and start none of them (kept runs are still restored into --runs)")
    parser.add_argument("--frozen", action="store_true",
                        help="run every command on a copy of the package made at the start (in runs/_frozen/), so "
                             "that editing the checkout cannot break a long chain of runs")


def main_guard(fn, argv=None) -> int:
    """Run a driver's main; a StudyError ends it with its message and exit status 2."""
    try:
        return fn(argv)
    except StudyError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
