"""Every fenced ``python`` block of README.md and docs/**/*.md runs as written.

The blocks of one page run in order in one fresh namespace (a later block may use an earlier
one's names), in a temporary working directory. A failure names the page and the line of the
block's opening fence, and the traceback gives the page's own line numbers. Shell commands belong in ``bash`` / ``console`` blocks, which are not run.

Skip with ``-m "not slow"``.
"""

from __future__ import annotations

import os
import re
import traceback
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_FENCE = re.compile(r"^(?P<indent>[ \t]*)(?P<fence>`{3,}|~{3,})\s*(?P<info>[^`\n]*)$")


def python_blocks(text: str) -> list[tuple[int, str]]:
    """``(line of the opening fence, code)`` of each fenced block whose info string is ``python``.

    A fence closes on a line of the same character at least as long, as in CommonMark; a
    longer outer fence (e.g. a block showing Markdown) hides the blocks inside it.

    Examples:
        >>> python_blocks("x\\n```python\\na = 1\\n```\\n```bash\\nls\\n```\\n")
        [(2, 'a = 1\\n')]
    """
    blocks, lines, i = [], text.splitlines(keepends=True), 0
    while i < len(lines):
        m = _FENCE.match(lines[i].rstrip("\n"))
        if m is None:
            i += 1
            continue
        fence, indent = m["fence"], len(m["indent"])
        info = m["info"].strip().split()
        start, body, i = i + 1, [], i + 1
        while i < len(lines):
            close = lines[i].strip()
            if close and set(close) == {fence[0]} and len(close) >= len(fence):
                break
            body.append(lines[i][indent:] if lines[i][:indent].strip() == "" else lines[i])
            i += 1
        i += 1
        if info and info[0] in ("python", "py", "python3"):
            blocks.append((start, "".join(body)))
    return blocks


def _pages() -> list[Path]:
    pages = [ROOT / "README.md"] + sorted((ROOT / "docs").rglob("*.md"))
    skip = {"_build", "generated", "gallery"}
    return [p for p in pages if p.exists() and not skip.intersection(p.relative_to(ROOT).parts)]


PAGES = [p for p in _pages() if python_blocks(p.read_text())]


@pytest.mark.slow
@pytest.mark.parametrize("page", PAGES, ids=[str(p.relative_to(ROOT)) for p in PAGES])
def test_python_blocks_run(page: Path, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    namespace = {"__name__": "__docs__"}
    rel = page.relative_to(ROOT)
    for line, code in python_blocks(page.read_text()):
        where = f"{rel}:{line}"
        try:  # padded so that the traceback's line numbers are the page's
            exec(compile("\n" * line + code, str(rel), "exec"), namespace)
        except Exception:  # noqa: BLE001 - report any failure with its page and line
            failure = traceback.format_exc()
        else:
            continue
        pytest.fail(f"the python block at {where} failed:\n{failure}", pytrace=False)


def test_pages_found():
    """The scan sees the README and the docs pages (a moved docs folder would pass silently)."""
    assert ROOT / "README.md" in _pages()
    assert any(p.parent.name == "docs" for p in _pages()), os.listdir(ROOT / "docs")
