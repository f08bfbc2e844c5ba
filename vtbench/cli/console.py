"""rich output that stays one line per message when the console is not a terminal.

Off a terminal (a log, a pipe, a test) rich would hard-wrap text at 80 columns and a
``Progress`` would print a blank line when it stops; messages here are never wrapped and
progress bars are not drawn at all.
"""

from __future__ import annotations

from typing import Any

from rich.console import Console
from rich.progress import Progress, ProgressColumn

#: the most ``--runs`` a command takes (the paper: 5): a larger count is a typo, and 1e9 runs
#: filled the memory with their work units before the first one started
MAX_RUNS = 1000


def make_console(stderr: bool = False) -> Console:
    """A rich Console that does not hard-wrap text when it is not a terminal."""
    c = Console(stderr=stderr)
    if not c.is_terminal:
        c.soft_wrap = True
    return c


def progress_bar(*columns: str | ProgressColumn, console: Console | None = None, disable: bool = False,
                 **kw: Any) -> Progress:
    """``rich.progress.Progress``, disabled (silent) when its console is not a terminal."""
    con = console or Console()
    return Progress(*columns, console=con, disable=disable or not con.is_terminal, **kw)
