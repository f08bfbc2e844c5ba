"""Entry point and the one error boundary of the CLI."""

from __future__ import annotations

import logging
import os
import signal
import sys
import threading
import traceback
from typing import Any

import typer

from vtbench import __version__
from vtbench.cli import (
    cmd_annotate,
    cmd_bench,
    cmd_calibrate,
    cmd_demo,
    cmd_eval,
    cmd_export,
    cmd_import,
    cmd_info,
    cmd_objects,
    cmd_record,
    cmd_report,
    cmd_sim,
    cmd_sweep,
    cmd_tune,
)
from vtbench.errors import VtbenchError

# ffmpeg's own console lines (e.g. "[mjpeg @ 0x...] overread 8" on a truncated video) must not
# reach the console: vtbench reports the problem itself, in one line. OpenCV reads this when cv2
# is imported, which the commands do after this module is loaded.
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # AV_LOG_QUIET

app = typer.Typer(
    name="vtbench",
    help=(
        "Evaluation and dataset toolkit for visuo-tactile in-hand 6D object pose estimation.\n\n"
        "Pipeline: sim/record/import -> trial folder -> annotate -> eval (vision, tactile,"
        " fusion) -> report."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"vtbench {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version."),
    debug: bool = typer.Option(False, "--debug", help="Show full tracebacks on errors."),
    verbose: int = typer.Option(0, "--verbose", "-v", count=True,
                                help="Show diagnostics (fallbacks, skipped work) on stderr; -vv for debug detail."),
) -> None:
    """vtbench: visuo-tactile in-hand pose estimation benchmark."""
    setup_logging(verbose)


def setup_logging(verbose: int) -> None:
    """vtbench's diagnostics (the ``vtbench`` loggers) on stderr: none by default (the package
    logger has only a NullHandler; results and errors are printed by the commands), info and up
    with ``-v``, everything with ``-vv``. Records still propagate (to pytest's caplog, say)."""
    logger = logging.getLogger("vtbench")
    for h in [h for h in logger.handlers if getattr(h, "_vtbench_cli", False)]:
        logger.removeHandler(h)
    if verbose <= 0:
        logger.setLevel(logging.NOTSET)
        return
    h = logging.StreamHandler(sys.stderr)
    h.setFormatter(logging.Formatter("vtbench: %(levelname)s: %(name)s: %(message)s"))
    h._vtbench_cli = True  # type: ignore[attr-defined]
    logger.addHandler(h)
    logger.setLevel(logging.INFO if verbose == 1 else logging.DEBUG)


for _module in (
    cmd_sim,
    cmd_record,
    cmd_import,
    cmd_annotate,
    cmd_calibrate,
    cmd_eval,
    cmd_tune,
    cmd_report,
    cmd_export,
    cmd_demo,
    cmd_bench,
    cmd_sweep,
    cmd_objects,
    cmd_info,
):
    _module.register(app)


def _err(msg: str) -> None:
    sys.stderr.write(f"vtbench: error: {msg}\n")
    sys.stderr.flush()


def _usage_error(e: typer.TyperException) -> int:
    """A command-line usage error -> one line naming the command, exit status 2.

    typer (0.29) carries its own copy of click, so its exceptions are ``typer.TyperException``,
    not ``click.ClickException``; ``typer>=0.29,<0.30`` is pinned in pyproject.toml and
    ``tests/test_cli_exit.py`` checks the exit codes.
    """
    ctx = getattr(e, "ctx", None)
    command = ctx.command_path if ctx is not None else "vtbench"
    if type(e).__name__ == "NoArgsIsHelpError" and ctx is not None:
        sys.stdout.write(ctx.get_help() + "\n")  # bare `vtbench`/group: help, like click 8.2
        return 2
    fmt = getattr(e, "format_message", None)
    message = fmt() if callable(fmt) else str(e)
    first = " ".join(message.split()) or type(e).__name__
    _err(f"{command}: {first} (see '{command} --help')")
    return 2


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; VtbenchError -> one line on stderr and exit status 2."""
    args = sys.argv[1:] if argv is None else list(argv)
    debug = "--debug" in args or bool(os.environ.get("VTBENCH_DEBUG"))
    interrupted: list[int] = []  # typer turns Ctrl-C into a silent Exit(130): note it to say so
    prev = signal.getsignal(signal.SIGINT)
    if prev is signal.default_int_handler and threading.current_thread() is threading.main_thread():
        def on_sigint(signum: int, frame: Any) -> None:
            interrupted.append(signum)
            signal.default_int_handler(signum, frame)

        signal.signal(signal.SIGINT, on_sigint)
    try:
        rv = app(args=args, prog_name="vtbench", standalone_mode=False)
        if interrupted and rv == 130:
            _err("interrupted")
        return int(rv) if isinstance(rv, int) else 0
    except VtbenchError as e:
        if debug:
            traceback.print_exc()
        _err(str(e).splitlines()[0] if str(e) else type(e).__name__)
        return e.exit_code  # 2; 130 for an Interrupted command
    except typer.Exit as e:
        return e.exit_code
    except typer.Abort:
        _err("interrupted")
        return 130
    except KeyboardInterrupt:
        _err("interrupted")
        return 130
    except typer.TyperException as e:  # typer's own click: usage errors, bad parameters
        return _usage_error(e)
    except Exception as e:  # a bug, not bad input: still one line unless --debug
        if debug:
            traceback.print_exc()
        _err(f"internal error: {type(e).__name__}: {e} (run with --debug for the traceback)")
        return 1
    finally:
        if signal.getsignal(signal.SIGINT) is not prev:
            signal.signal(signal.SIGINT, prev)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
