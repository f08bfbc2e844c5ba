"""Local worker processes that never outlive the command that started them.

Every process pool vtbench starts (``eval``/``tune``/``demo --workers``, ``sweep --workers``,
``sim --workers``) runs :func:`init_worker` in each worker: the worker

- dies with its parent (Linux: the kernel's parent-death signal, SIGKILL), so a command killed
  by SIGTERM or SIGKILL leaves no worker computing on, and none holding the ``derived/`` lock it
  inherited with the parent's open files (which refused the next run, naming the dead pid);
- ignores SIGINT: Ctrl-C reaches the whole foreground process group, and only the parent acts on
  it (:func:`stop_pool` ends the workers), instead of each worker's task failing and the pool
  going on with the rest.

The workers must be direct children of the command (the ``fork`` or ``spawn`` start method;
not ``forkserver``, whose workers are children of the fork server).
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
from collections.abc import Callable, Iterable
from typing import Any

PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
PR_GET_PDEATHSIG = 2


def set_parent_death_signal(sig: int = signal.SIGKILL) -> bool:
    """Have the kernel send ``sig`` to this process when its parent dies (Linux ``prctl``);
    False where that is not available (other systems: a worker then ends at its next result,
    when it finds the pipe to its parent closed).

    The "parent" is the parent *thread*: the signal fires when the thread that forked this
    process ends, even if the rest of the parent process goes on. vtbench creates its pools
    from the thread that runs the command (the main thread), which lives as long as the
    command, so this is the command's death. A pool started from a short-lived thread would see
    its workers killed when that thread ends.
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return int(libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0)) == 0
    except (OSError, AttributeError):
        return False


def parent_death_signal() -> int:
    """The parent-death signal armed for this process (0: none, or not Linux)."""
    if not sys.platform.startswith("linux"):
        return 0
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        out = ctypes.c_int(0)
        if libc.prctl(PR_GET_PDEATHSIG, ctypes.byref(out), 0, 0, 0) != 0:
            return 0
        return out.value
    except (OSError, AttributeError):
        return 0


def init_worker(parent_pid: int, then: Callable[..., Any] | None = None, *args: Any) -> None:
    """Pool initializer: tie this worker to ``parent_pid`` (the pid of the process creating the
    pool, taken there: ``initargs=(os.getpid(), ...)``), then call ``then(*args)``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    set_parent_death_signal(signal.SIGKILL)
    # The parent may have died between the fork and the prctl above: the signal is armed only
    # for a death still to come, so a worker already orphaned (re-parented to init or a
    # subreaper) would compute on. It leaves now, without running its tasks.
    if os.getppid() != parent_pid:
        os._exit(1)
    if then is not None:
        then(*args)


def stop_pool(processes: Iterable[Any] | None) -> None:
    """Terminate a pool's worker processes (an interrupted command must not wait for their tasks)."""
    for p in list(processes or ()):
        try:
            p.terminate()
        except (OSError, AttributeError, ValueError):
            pass
