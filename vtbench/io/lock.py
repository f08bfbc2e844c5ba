"""An exclusive lock on a trial's ``derived/`` folder, held by whoever writes there.

Two ``vtbench eval`` runs with different settings on one trial would otherwise interleave
their files (``run_1.csv`` of one next to ``metrics.json`` of the other). The lock is an
``fcntl.flock`` on ``derived/.lock``: the kernel drops it when its holder exits, however it
exits, so a killed run never leaves a stale lock. A second writer does not wait: it fails at
once, before computing anything, with one line naming the folder and the holder (pid, command,
start time), which the holder writes into the lock file. See docs/trial-format.md.

    with derived_lock(trial_dir, "eval"):
        ...  # write under trial_dir/derived/
"""

from __future__ import annotations

import errno
import fcntl
import os
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import ExitStack, contextmanager
from functools import wraps
from pathlib import Path
from typing import Any, TypeVar

from vtbench.errors import VtbenchError
from vtbench.io.trial import DERIVED_DIR

LOCK_FILE = ".lock"
F = TypeVar("F", bound=Callable[..., Any])


def _derived(trial_dir: str | Path) -> Path:
    return Path(trial_dir) / DERIVED_DIR


@contextmanager
def derived_lock(trial_dir: str | Path, command: str) -> Iterator[Path]:
    """Hold the exclusive lock on ``trial_dir/derived/`` (created if missing); yields that folder.

    Raises :class:`VtbenchError` (naming the folder) if another process holds it, or if
    ``derived/`` cannot be created or written (a regular file in the way, a read-only disk).
    Not re-entrant: take it once, at the top of the command that writes.
    """
    d = _derived(trial_dir)
    if os.path.lexists(d) and not d.is_dir():
        raise VtbenchError(f"cannot write here: {d} is a regular file, not a folder", d)
    try:  # creating the lock file is also the check that derived/ can be written, before any work
        d.mkdir(exist_ok=True)
        fd = os.open(d / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as e:
        raise VtbenchError(f"cannot write here: {e.strerror}", d) from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            if e.errno not in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                raise VtbenchError(f"cannot lock: {e.strerror}", d / LOCK_FILE) from None
            holder = os.pread(fd, 200, 0).decode("utf-8", "replace").strip() or "another process"
            raise VtbenchError(f"in use by {holder}; wait for it to finish (one writer at a time)", d) from None
        stamp = time.strftime("%H:%M:%S UTC", time.gmtime())
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"vtbench {command} (pid {os.getpid()}, since {stamp})\n".encode(), 0)
        try:
            yield d
        finally:
            os.ftruncate(fd, 0)
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


@contextmanager
def derived_locks(trial_dirs: Iterable[str | Path], command: str) -> Iterator[None]:
    """Hold :func:`derived_lock` on every trial at once (all or none: a trial already locked
    fails the whole command before anything is computed)."""
    with ExitStack() as stack:
        for p in trial_dirs:
            stack.enter_context(derived_lock(p, command))
        yield


def locks_trials(command: str) -> Callable[[F], F]:
    """Decorate a function whose first argument is a list of trial folders so that it runs
    holding :func:`derived_locks` on all of them."""

    def deco(fn: F) -> F:
        @wraps(fn)
        def run(trial_dirs: Iterable[str | Path], *args: Any, **kw: Any) -> Any:
            trial_dirs = list(trial_dirs)
            with derived_locks(trial_dirs, command):
                return fn(trial_dirs, *args, **kw)

        return run  # type: ignore[return-value]

    return deco
