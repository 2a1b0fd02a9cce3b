"""Atomic writes: a crash mid-write never leaves a truncated result or checkpoint."""
from __future__ import annotations

import json
import os
import pickle
import tempfile
from typing import Any

import torch

__all__ = ["WriteError", "whole_archive_problem", "atomic_write_bytes", "atomic_torch_save", "atomic_json_dump", "remove_stale_temporaries",
           "load_format_file", "NOT_A_TENSOR_FILE", "unreadable_line"]


_TMP_PREFIX = ".tmp-"


class WriteError(OSError):
    """An atomic write failed; ``str()`` is one line naming the file and the OS error (the file as it was
    before the write, or absent, is left in place).

    A failed ``torch.save`` surfaces as a ``RuntimeError`` of its C++ writer whose cause, the
    ``OSError`` (a full disk, a file-size limit), is found in the exception's chain.

    Examples:
        >>> import errno
        >>> str(WriteError("run/checkpoint.pt", OSError(errno.EFBIG, "File too large")))
        'cannot write run/checkpoint.pt: [Errno 27] File too large'
    """

    def __init__(self, path: str, cause: BaseException) -> None:
        errno_ = getattr(cause, "errno", None)
        text = str(cause).strip()
        reason = getattr(cause, "strerror", None) or (text.splitlines()[0] if text else type(cause).__name__)
        super().__init__(errno_, reason)
        self.filename = path
        self.reason = f"[Errno {errno_}] {reason}" if errno_ is not None else reason

    def __str__(self) -> str:
        return f"cannot write {self.filename}: {self.reason}"


def _os_error_in(err: BaseException) -> OSError | None:
    """The first ``OSError`` in ``err``'s chain (itself, its cause, its context), or None."""
    seen = set()
    while err is not None and id(err) not in seen:
        if isinstance(err, OSError):
            return err
        seen.add(id(err))
        err = err.__cause__ or err.__context__
    return None


def _atomic(path: str, write) -> None:
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    try:
        os.makedirs(directory, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=directory, prefix=_TMP_PREFIX, suffix=os.path.basename(path))
    except OSError as err:
        raise WriteError(path, err) from err
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600 files; results are for everyone to read
        os.replace(tmp, path)
    except BaseException as err:
        if os.path.exists(tmp):
            os.unlink(tmp)
        cause = None if isinstance(err, WriteError) else _os_error_in(err)
        if cause is not None:
            raise WriteError(path, cause) from err
        raise


def atomic_write_bytes(path: str, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and ``os.replace``; an OS error is a
    :class:`WriteError` naming ``path``."""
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


NOT_A_TENSOR_FILE = "is not a tensor file this package wrote (or it holds objects other than tensors); it was not loaded"


TRUNCATED = "is truncated or damaged (not the whole zip archive torch.save writes); it was not loaded"


def whole_archive_problem(path) -> str | None:
    """Why ``path``, a zip archive as ``torch.save`` writes, is not whole (truncated or damaged), or None: also
    for a file that is no zip archive at all, which ``torch.load(weights_only=True)`` names. Reads only the
    zip directory at the end of the file and checks that every member lies inside the file, so it costs
    milliseconds whatever the file's size."""
    import zipfile

    try:
        with open(path, "rb") as fh:
            if fh.read(4) != b"PK\x03\x04":
                return None
        size = os.path.getsize(path)
        with zipfile.ZipFile(path) as archive:
            for info in archive.infolist():
                if info.header_offset + info.compress_size > size:
                    return TRUNCATED
    except (zipfile.BadZipFile, EOFError, ValueError):
        return TRUNCATED
    except OSError as err:
        return f"cannot be read: {err.strerror or err}"
    return None


def unreadable_line(path, err: BaseException) -> str:
    """One line for a file ``torch.load(weights_only=True)`` refused: a file the weights-only unpickler
    rejects (pickled code, random bytes) is named as not a tensor file, without torch's advice to unpickle it."""
    if isinstance(err, pickle.UnpicklingError):
        return f"{path} {NOT_A_TENSOR_FILE}"
    first = next((line.strip() for line in str(err).splitlines() if line.strip()), type(err).__name__)
    return f"cannot read {path}: {first}"


def load_format_file(path: str, fmt: str, error: type[Exception], what: str) -> dict:
    """The dict a file written with ``{"format": fmt, ...}`` holds, read with ``weights_only=True``; ``error``
    (e.g. a domain's checkpoint error) naming ``what`` when the file is missing, unreadable or another format."""
    if not os.path.exists(path):
        raise error(f"no {what} at {path}")
    try:
        ck = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as err:
        raise error(unreadable_line(path, err)) from None
    except Exception as err:  # noqa: BLE001 - a corrupt file of any kind
        raise error(f"cannot read {what} {path}: {str(err).splitlines()[0]}") from None
    if not isinstance(ck, dict) or ck.get("format") != fmt:
        raise error(f"{path} is not a {what} file (format {fmt!r})")
    return ck
