"""`vtbench info [PATH]`: versions and config in force; with a PATH, validate trial folders."""

from __future__ import annotations

from pathlib import Path

import typer


def _versions() -> None:
    import importlib.metadata as md
    import platform

    from rich.console import Console
    from rich.table import Table

    from vtbench import __version__
    from vtbench.config import vtbench_home

    table = Table(title="vtbench info", show_header=True)
    table.add_column("item")
    table.add_column("value")
    table.add_row("vtbench", __version__)
    table.add_row("python", platform.python_version())
    for dist in (
        "numpy", "scipy", "pandas", "opencv-contrib-python-headless", "pupil-apriltags",
        "trimesh", "python-fcl", "filterpy", "matplotlib", "open3d", "typer", "rich", "rosbags",
    ):
        try:
            v = md.version(dist)
        except md.PackageNotFoundError:
            v = "not installed"
        table.add_row(dist, v)
    table.add_row("VTBENCH_HOME (cache)", str(vtbench_home()))
    Console().print(table)


def _trials(path: Path) -> None:
    from rich.console import Console
    from rich.table import Table

    from vtbench.io.trial import check_frames_readable, check_trial_object, find_trials, load_trial

    table = Table(title=f"trials under {path}")
    for col in ("trial", "object", "source", "frames", "hand samples", "duration s", "events", "truth", "derived"):
        table.add_column(col)
    for p in find_trials(path):
        t = load_trial(p)  # validates; a defect raises VtbenchError naming the file
        check_trial_object(t)
        check_frames_readable(t, crc=True)  # every frame's every chunk: the validator reads it all
        dur = (max(t.frame_t_ns[-1], t.hand.t_ns[-1] if len(t.hand) else 0) - t.frame_t_ns[0]) / 1e9
        table.add_row(
            t.trial_id, t.meta.object.name, t.meta.source, str(t.n_frames), str(len(t.hand)), f"{dur:.1f}",
            ", ".join(e.name for e in t.events), "yes" if t.has_truth else "no",
            ", ".join(sorted(d.name for d in t.derived_dir.iterdir())) if t.derived_dir.is_dir() else "",
        )
    Console().print(table)
    typer.echo("all trials valid")


def register(app: typer.Typer) -> None:
    @app.command("info", help="Versions of vtbench and its key libraries and the config in force; "
                 "with PATH, validate the trial folder(s) there and summarise them.")
    def info_cmd(path: Path | None = typer.Argument(None, help="A trial folder or dataset folder to validate.")) -> None:
        if path is None:
            _versions()
        else:
            _trials(path)
