"""The one exception type vtbench raises for bad input or an impossible request.

The CLI turns every :class:`VtbenchError` into a one-line message and exit status 2.
Messages name the file (or value) at fault, quote the bad value and, where there is one,
say the fix.
"""

from __future__ import annotations

from pathlib import Path


class VtbenchError(Exception):
    """A user-facing error: bad input file, bad option, missing data, unknown object."""

    def __init__(self, message: str, path: str | Path | None = None) -> None:
        self.message = message  # without the path
        self.path = Path(path) if path is not None else None
        super().__init__(f"{path}: {message}" if path is not None else message)
