"""The one exception type vtbench raises for bad input or an impossible request.

The CLI turns every :class:`VtbenchError` into a one-line message and exit status 2
(:class:`Interrupted`: 130, the shell's status for a process stopped by SIGINT).
Messages name the file (or value) at fault, quote the bad value and, where there is one,
say the fix.
"""

from __future__ import annotations

from pathlib import Path


class VtbenchError(Exception):
    """A user-facing error: bad input file, bad option, missing data, unknown object."""

    exit_code = 2  # the CLI's exit status for it

    def __init__(self, message: str, path: str | Path | None = None) -> None:
        self.message = message  # without the path
        self.path = Path(path) if path is not None else None
        super().__init__(f"{path}: {message}" if path is not None else message)


class Interrupted(VtbenchError):
    """Ctrl-C (SIGINT) stopped a command that says in its message what it kept: one line on
    stderr and exit status 130 (128 + SIGINT), as for any other interrupted command."""

    exit_code = 130
