"""Local worker processes that never outlive the command that started them.

Every process pool vtbench starts (``eval``/``tune``/``demo --workers``, ``sweep --workers``,
``sim --workers``) runs :func:`init_worker` in each worker: the worker

- dies with its parent (Linux: the kernel's parent-death signal, SIGKILL), so a command killed
  by SIGTERM or SIGKILL leaves no worker computing on, and none holding the ``derived/`` lock it
  inherited with the parent's open files (which refused the next run, naming the dead pid);
- ignores SIGINT: Ctrl-C reaches the whole foreground process group, and only the parent acts on
  it (:func:`stop_pool` ends the workers), instead of each worker's task failing and the pool
  going on with the rest.
"""

from __future__ import annotations

import ctypes
import os
import signal
from typing import Any

PR_SET_PDEATHSIG = 1


def init_worker(parent_pid: int, then: Any = None, *args: Any) -> None:
    """Pool initializer: tie this worker to ``parent_pid``, then call ``then(*args)``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: workers end at their next result instead
        pass
    if os.getppid() != parent_pid:  # the parent died before the signal was armed
        os._exit(1)
    if then is not None:
        then(*args)


def stop_pool(processes: Any) -> None:
    """Terminate a pool's worker processes (an interrupted command must not wait for their tasks)."""
    for p in list(processes or ()):
        try:
            p.terminate()
        except (OSError, AttributeError, ValueError):
            pass
