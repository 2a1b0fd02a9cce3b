"""The losses stand alone: ``torchrl_sail.objectives`` imports nothing from the updaters, the trainer,
the domains or the app (checked on the source and in a fresh interpreter)."""
from __future__ import annotations

import ast
import pathlib
import subprocess
import sys

import torchrl_sail

PACKAGE = pathlib.Path(torchrl_sail.__file__).parent
FORBIDDEN = ("updaters", "trainer", "domains", "app", "experiments", "algorithms", "verify", "config")


def _imported_modules(path: pathlib.Path) -> list[str]:
    """Every module a file imports, resolved to a ``torchrl_sail.*`` name where relative."""
    tree = ast.parse(path.read_text())
    here = path.relative_to(PACKAGE.parent).with_suffix("").parts[:-1]  # the file's package
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = list(here[: len(here) - node.level + 1])
                mod = ".".join(base + ([node.module] if node.module else []))
                names += [mod] + [f"{mod}.{a.name}" for a in node.names]
            else:
                names.append(node.module)
    return names


def test_objectives_source_imports_nothing_from_updaters_trainer_domains_or_app():
    files = sorted((PACKAGE / "objectives").glob("*.py"))
    assert files
    bad = [(f.name, m) for f in files for m in _imported_modules(f)
           if any(m == f"torchrl_sail.{x}" or m.startswith(f"torchrl_sail.{x}.") for x in FORBIDDEN)]
    assert not bad, bad


def test_importing_objectives_loads_none_of_them():
    code = ("import sys, torchrl_sail.objectives; "
            f"print(sorted(m for m in sys.modules if m.split('.')[:2][-1] in {FORBIDDEN!r} "
            "and m.startswith('torchrl_sail.')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=PACKAGE.parent)
    assert out.stdout.strip() == "[]", out.stdout


def test_loss_names_follow_torchrl():
    """TorchRL names its losses ``XLoss``: ``SAILLoss``, with no old name left behind."""
    import torchrl_sail.objectives as objectives

    assert objectives.__all__ == ["SAILLoss", "StateDistGradLoss"]
    assert torchrl_sail.SAILLoss is objectives.SAILLoss
    assert not hasattr(objectives, "SAILObjective") and "SAILObjective" not in torchrl_sail.__all__
