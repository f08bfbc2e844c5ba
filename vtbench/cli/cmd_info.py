"""`vtbench info [PATH]`: versions and config in force; with a PATH, validate trial folders."""

from __future__ import annotations

from pathlib import Path
from typing import Any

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


def _config(config: Path | None, overrides: list[str]) -> None:
    """The evaluation configuration `vtbench eval` would use with the same --config/--set:
    every key, its value and where it came from."""
    from rich.console import Console
    from rich.table import Table

    from vtbench.config import read_toml
    from vtbench.evaluation.config import default_config, load_config

    cfg = load_config(config, overrides)  # validates exactly as eval does
    defaults = default_config()
    from_file = read_toml(config) if config is not None else {}
    set_keys = {tuple(o.split("=", 1)[0].strip().split(".")) for o in overrides}
    src = f"{config}" if config is not None else "defaults"
    table = Table(title=f"configuration in force ({src}{', --set' if overrides else ''}; digest {cfg.digest()})")
    for col in ("section", "key", "value", "from"):
        table.add_column(col)
    for sec, vals in cfg.to_dict().items():
        for k, v in vals.items():
            where = ("--set" if (sec, k) in set_keys else "file" if k in from_file.get(sec, {}) else
                     "default" if defaults[sec].get(k) == v else "derived")
            table.add_row(sec, k, repr(v) if isinstance(v, str) else str(v), where)
    console = Console()
    Console(width=max(console.width, 110)).print(table)  # keys and values unabridged off a terminal too


# a closed trial of the synthetic rig without truth/ (closed by an older vtbench's Ctrl-C or
# --repair, or truth/ removed): valid as a trial (truth is optional), but not what the rig writes
NO_TRUTH = ("warning: synthetic trial without truth/ (every trial vtbench sim closes has one): eval and report"
            " score it against its tag ground truth only; run vtbench sim again for a trial with its truth")


def unclosed_reason(t) -> str | None:  # t: Trial
    """Why a recorded trial is not a closed recording (docs/recording.md), or None: the recorder
    still marked it ``recording`` (killed), or it has no ``stop`` event, or no ``ended_by``."""
    if t.meta.status == "recording" and t.meta.rig_written():
        return ("unclosed synthetic trial (status 'recording', no truth/: its vtbench sim was killed or failed);"
                " run vtbench record --repair to close it with the truth of its frames (re-planned from its"
                " scenario and seed), or vtbench sim again for the whole trial")
    if t.meta.status == "recording":
        return "unclosed recording (status 'recording': the recorder was killed); run vtbench record --repair"
    if t.meta.source != "record":
        return None
    why = []
    if t.event_t_ns("stop") is None:
        why.append("no stop event")
    if t.meta.extra.get("ended_by") is None:
        why.append("ended_by is null")
    if not why:
        return None
    return "unclosed recording (" + ", ".join(why) + (", repaired" if t.meta.extra.get("repaired") else "") + ")"


def _trials(path: Path, cfg: Any) -> None:  # cfg: EvalConfig, whose [contact] / [events] rules find the events
    from rich.console import Console
    from rich.table import Table

    from vtbench.errors import VtbenchError
    from vtbench.hand.events import grasp_events, input_warnings
    from vtbench.io.trial import (
        check_frames_readable,
        check_trial_object,
        find_trials,
        load_trial,
        load_truth,
    )

    table = Table(title=f"trials under {path}")
    for col in ("trial", "object", "source", "frames", "hand samples", "duration s", "events", "grasp events",
                "truth", "derived", "closed"):
        table.add_column(col)
    unclosed: list[str] = []
    interrupted: list[str] = []
    no_truth: list[str] = []
    invalid: list[str] = []
    timing: list[str] = []
    trials = find_trials(path)
    for p in trials:
        try:
            t = load_trial(p)  # validates; a defect raises VtbenchError naming the file
            check_trial_object(t)
            check_frames_readable(t, crc=True)  # every frame's every chunk: the validator reads it all
            load_truth(t)  # a synthetic trial's truth files too (eval and export read them)
        except VtbenchError as e:
            if len(trials) == 1:
                raise
            invalid.append(str(e))  # every trial of a dataset is checked, as annotate and eval do
            continue
        timing += [f"{t.trial_id}: warning: {w}" for w in input_warnings(t)]
        why = unclosed_reason(t)
        if why:
            unclosed.append(f"{t.path}: {why}")
        cut = t.meta.interrupted_synthetic()  # closed, but a part of its scenario only
        if cut:
            interrupted.append(f"{t.path}: {cut}")
        if not why and t.meta.rig_written() and not t.has_truth:
            no_truth.append(f"{t.path}: {NO_TRUTH}")
        dur = (max(t.frame_t_ns[-1], t.hand.t_ns[-1] if len(t.hand) else 0) - t.frame_t_ns[0]) / 1e9
        ge, _ = grasp_events(t.hand, t.events, *cfg.grasp_rules(t.meta.hand.contact_threshold))
        found = [n for n, v in (("close", ge.close_command_ns), ("contact", ge.first_contact_ns),
                                ("open", ge.open_command_ns)) if v is not None]
        table.add_row(
            t.trial_id, t.meta.object.name, t.meta.source, str(t.n_frames), str(len(t.hand)), f"{dur:.1f}",
            ", ".join(e.name for e in t.events), f"{ge.source}: {', '.join(found) or 'none'}",
            "yes" if t.has_truth else "no",
            ", ".join(sorted(d.name for d in t.derived_dir.iterdir())) if t.derived_dir.is_dir() else "",
            "NO" if why else "interrupted" if cut else "yes",
        )
    if table.rows:
        Console().print(table)
    for u in unclosed + interrupted + no_truth:
        typer.echo(u)
    for w in timing:
        typer.echo(w)
    if invalid:
        err = Console(stderr=True)
        for line in invalid:
            err.print(f"[red]invalid[/red] {line}", highlight=False, soft_wrap=True)
        raise VtbenchError(f"{len(invalid)} of {len(trials)} trials invalid; first: {invalid[0]}")
    typer.echo("all trials valid" + (f"; {len(unclosed)} unclosed recording(s)" if unclosed else "")
               + (f"; {len(interrupted)} interrupted synthetic trial(s), cut short" if interrupted else "")
               + (f"; {len(no_truth)} synthetic trial(s) without their truth" if no_truth else ""))


def register(app: typer.Typer) -> None:
    @app.command("info", help="Versions of vtbench and its key libraries and the config in force; "
                 "with PATH, validate the trial folder(s) there and summarise them.")
    def info_cmd(
        path: Path | None = typer.Argument(None, help="A trial folder or dataset folder to validate."),
        config: Path | None = typer.Option(None, "--config", help="Show the configuration this TOML file gives "
                                           "(as vtbench eval --config would use it)."),
        overrides: list[str] = typer.Option([], "--set", help="section.key=value, as for vtbench eval (repeatable)."),
    ) -> None:
        from vtbench.evaluation.config import load_config

        cfg = load_config(config, overrides)  # a bad --config/--set is one line, before any table
        if path is None:
            _versions()
            _config(config, overrides)
        else:
            _trials(path, cfg)
            if config is not None or overrides:
                _config(config, overrides)
