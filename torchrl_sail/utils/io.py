"""Atomic writes: a crash mid-write never leaves a truncated result or checkpoint."""
from __future__ import annotations

import json
import os
import tempfile
from typing import Any

import torch

__all__ = ["atomic_write_bytes", "atomic_torch_save", "atomic_json_dump", "remove_stale_temporaries",
           "load_format_file"]


_TMP_PREFIX = ".tmp-"


def _atomic(path: str, write) -> None:
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=_TMP_PREFIX, suffix=os.path.basename(path))
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600 files; results are for everyone to read
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_bytes(path: str, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and ``os.replace``."""
    _atomic(path, lambda fh: fh.write(data))


def atomic_torch_save(obj: Any, path: str) -> None:
    """``torch.save`` that is atomic on POSIX filesystems."""
    _atomic(path, lambda fh: torch.save(obj, fh))


def atomic_json_dump(obj: Any, path: str) -> None:
    """``json.dump`` (indented) that is atomic on POSIX filesystems."""
    atomic_write_bytes(path, (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode())


def remove_stale_temporaries(path: str) -> list[str]:
    """Delete the temporary files a killed writer of ``path`` left beside it; returns their names.

    A process killed (SIGKILL, power loss) inside an atomic write leaves its
    ``.tmp-*<name>`` file behind; ``path`` itself is intact. Call this only when no
    other process writes ``path`` (for example when a run resumes from it).
    """
    path = os.fspath(path)
    directory, name = os.path.split(os.path.abspath(path))
    if not os.path.isdir(directory):
        return []
    stale = [f for f in os.listdir(directory) if f.startswith(_TMP_PREFIX) and f.endswith(name)]
    for f in stale:
        os.unlink(os.path.join(directory, f))
    return stale


def load_format_file(path: str, fmt: str, error: type[Exception], what: str) -> dict:
    """The dict a file written with ``{"format": fmt, ...}`` holds, read with ``weights_only=True``; ``error``
    (e.g. a domain's checkpoint error) naming ``what`` when the file is missing, unreadable or another format."""
    if not os.path.exists(path):
        raise error(f"no {what} at {path}")
    try:
        ck = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 - a corrupt file of any kind
        raise error(f"cannot read {what} {path}: {str(err).splitlines()[0]}") from None
    if not isinstance(ck, dict) or ck.get("format") != fmt:
        raise error(f"{path} is not a {what} file (format {fmt!r})")
    return ck
