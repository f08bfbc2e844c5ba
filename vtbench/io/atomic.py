"""Atomic writes for derived files: write to a temporary sibling, fsync, then rename."""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from vtbench.errors import VtbenchError


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path in the same folder; on success it replaces ``path`` atomically.

    On an exception the temporary file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp" + path.suffix, dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        with open(tmp_path, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_bytes(path: str | Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_text(path: str | Path, text: str) -> None:
    write_bytes(path, text.encode("utf-8"))


def write_json(path: str | Path, obj: Any) -> None:
    write_text(path, json.dumps(obj, indent=2, sort_keys=False, allow_nan=False) + "\n")


def write_with(path: str | Path, writer: Callable[[Path], None]) -> None:
    """Call ``writer(tmp_path)`` and move the result into place atomically
    (e.g. ``write_with(p, lambda t: df.to_csv(t, index=False))``)."""
    with atomic_path(path) as tmp:
        writer(tmp)


def _existing_ancestor(path: Path) -> Path:
    """The nearest existing path at or above ``path`` (a file or a folder)."""
    p = path
    while not os.path.lexists(p) and p != p.parent:
        p = p.parent
    return p


def check_writable_dir(path: str | Path, what: str = "") -> Path:
    """Check, before any work, that folder ``path`` exists or can be created and can hold new
    files; a :class:`~vtbench.errors.VtbenchError` naming the path otherwise.

    Permission bits alone do not decide (root ignores them; ``/proc`` refuses new files even
    to root), so a temporary file is created and removed in the nearest existing folder.
    """
    path = Path(path)
    label = f"{what} " if what else ""
    base = _existing_ancestor(path.absolute())
    if not base.is_dir():
        raise VtbenchError(f"cannot write {label}here: {base} is a regular file, not a folder", path)
    try:
        fd, probe = tempfile.mkstemp(prefix=".vtbench-probe-", dir=base)
    except OSError as e:
        raise VtbenchError(f"cannot write {label}here: {base} does not accept new files ({e.strerror})", path) from None
    os.close(fd)
    os.unlink(probe)
    return path


def check_writable_file(path: str | Path, what: str = "") -> Path:
    """Like :func:`check_writable_dir` for a file to be written at ``path`` (which must not be
    a folder)."""
    path = Path(path)
    if path.is_dir():
        label = f"{what} " if what else ""
        raise VtbenchError(f"{label}is a folder; give a file name", path)
    check_writable_dir(path.parent, what)
    return path
