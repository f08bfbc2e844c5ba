"""Helpers of the CLI tests that read what a command printed."""

from __future__ import annotations

from pathlib import Path

from vtbench.cli.main import main


def printed_lines(text: str) -> list[str]:
    """The non-blank lines of a command's output."""
    return [ln for ln in text.splitlines() if ln.strip()]


def set_args(settings: list[str]) -> list[str]:
    """``--set`` options for each ``section.key=value`` of ``settings``."""
    return [a for s in settings for a in ("--set", s)]


def info_lines(path: Path, capsys, monkeypatch) -> list[str]:
    """``vtbench info PATH`` (exit 0 asserted), its table unabridged: the lines it printed."""
    monkeypatch.setenv("COLUMNS", "300")
    assert main(["info", str(path)]) == 0
    return printed_lines(capsys.readouterr().out)
