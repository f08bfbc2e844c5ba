"""`vtbench sim`: Generate synthetic trial folders with known truth (the synthetic rig)."""

from __future__ import annotations

from pathlib import Path

import typer

from vtbench.cli.console import make_console, progress_bar

DEFAULT_OUT = Path("datasets/_generated")


def register(app: typer.Typer) -> None:
    @app.command("sim", help="Generate synthetic trial folders with known truth (the synthetic rig).")
    def sim_cmd(
        object_name: str = typer.Option(None, "--object", help="Object registry name (default: the scenario's object)."),
        object_dir: Path = typer.Option(None, "--object-dir", help="A model folder (YCB layouts, one OBJ, glTF or PLY) or mesh file to use as the object."),
        scenario: str = typer.Option("side-grasp", "--scenario", help="Built-in scenario name or a scenario .toml file."),
        dataset: str = typer.Option(None, "--dataset", help="Generate every trial of a dataset manifest (name under datasets/ or a manifest.toml)."),
        seed: int = typer.Option(0, "--seed", min=0, help="Seed of every random choice of the trial."),
        out: Path = typer.Option(None, "--out", help=f"Output trial folder (one trial) or dataset folder (default under {DEFAULT_OUT}/)."),
        duration: float = typer.Option(None, "--duration", help="Trial length in seconds (overrides timing.duration_s; the timeline is scaled to fit)."),
        set_: list[str] = typer.Option([], "--set", help="Override a scenario knob: section.key=value (repeatable)."),
        workers: int = typer.Option(1, "--workers", help="Rendering processes."),
        contact_sheet: Path = typer.Option(None, "--contact-sheet", help="Also save a contact sheet PNG here; with no generation options, the positional TRIAL is read instead."),
        trial: Path = typer.Argument(None, help="With --contact-sheet only: an existing trial folder to make the sheet of."),
        list_: bool = typer.Option(False, "--list", help="List the built-in scenarios and exit."),
        clean: bool = typer.Option(False, "--clean", help="With --dataset: leave the manifest's realism block off (the clean rig, to compare against)."),
    ) -> None:

        from vtbench.errors import VtbenchError
        from vtbench.io.atomic import check_writable_dir, check_writable_file
        from vtbench.sim import scenario as scn

        console = make_console(stderr=True)
        if contact_sheet is not None:
            check_writable_file(contact_sheet, "--contact-sheet")
        if list_:
            for name in scn.builtin_scenarios():
                sc = scn.load_scenario(name)
                typer.echo(f"{name:18s} {sc.object:14s} {sc.description}")
            return
        if trial is not None:
            if contact_sheet is None:
                raise VtbenchError("a positional TRIAL is only used with --contact-sheet OUT.png")
            from vtbench.io.trial import check_out_not_raw, load_trial
            from vtbench.sim.contact_sheet import save_contact_sheet

            check_out_not_raw(contact_sheet, [trial], "--contact-sheet")  # e.g. into its camera/frames/
            load_trial(trial)  # validates the trial, its frames included
            p = save_contact_sheet(trial, contact_sheet)
            typer.echo(str(p))
            return
        if workers < 1:
            raise VtbenchError(f"--workers must be >= 1, got {workers}")
        if clean and dataset is None:
            raise VtbenchError("--clean leaves a dataset manifest's realism block off; it needs --dataset"
                               " (a single trial is clean unless its --set turns realism knobs on)")

        from vtbench.sim.dataset import generate_dataset, resolve_dataset

        progress_cols = _progress_columns()

        if dataset is not None:
            manifest = resolve_dataset(dataset)
            out_dir = out or DEFAULT_OUT / manifest.parent.name
            check_writable_dir(out_dir, "--out")
            try:
                with progress_bar(*progress_cols, console=console, transient=True) as prog:
                    paths = generate_dataset(manifest, out_dir, workers=workers, extra_overrides=list(set_),
                                             duration=duration, progress=prog, clean=clean)
            except KeyboardInterrupt as e:
                raise _interrupted(e, f"; the trials before it are whole, the rest not generated, and {out_dir}"
                                   "/manifest.toml was not written") from None
            for p in paths:
                typer.echo(str(p))
            if contact_sheet is not None and paths:
                from vtbench.sim.contact_sheet import save_contact_sheet

                save_contact_sheet(paths[0], contact_sheet)
            return

        from vtbench.sim.rig import generate_trial

        overrides = list(set_)
        sc = scn.load_scenario(scenario, overrides)
        if duration is not None:
            sc = scn.with_duration(sc, duration)
        name = object_name or sc.object
        obj = name
        if object_dir is not None:
            from vtbench.objects import get_object

            # loaded once; named by the loader unless --object names it: the YCB id for a YCB
            # folder (004_sugar_box/google_16k -> 004_sugar_box), never the layout folder
            obj = get_object(object_name or "", model_dir=object_dir)
            name = obj.name
        out_dir = out or DEFAULT_OUT / f"{name}-{sc.name}-seed{seed}"
        check_writable_dir(out_dir, "--out")
        if object_dir is None:
            from vtbench.objects import get_object

            get_object(name)  # an unknown object is bad input, before any progress line
        try:
            with progress_bar(*progress_cols, console=console, transient=True) as prog:
                task = prog.add_task(f"{out_dir.name}", total=None)
                path = generate_trial(
                    sc, obj, seed, out_dir, workers=workers, model_dir=object_dir,
                    progress=lambda done, total: prog.update(task, completed=done, total=total),
                )
        except KeyboardInterrupt as e:
            raise _interrupted(e) from None
        if contact_sheet is not None:
            from vtbench.sim.contact_sheet import save_contact_sheet

            save_contact_sheet(path, contact_sheet)
        typer.echo(str(path))


def _interrupted(e: KeyboardInterrupt, more: str = ""):
    """Ctrl-C during generation -> :class:`vtbench.errors.Interrupted` (one line, exit status
    130) saying what was kept: a trial cut short is closed with its frames so far and their
    truth, marked ``extra.ended_by: interrupt`` (``vtbench info`` lists it as such)."""
    from vtbench.errors import Interrupted
    from vtbench.sim.rig import SimInterrupted

    if not isinstance(e, SimInterrupted):  # before the trial folder was made (planning, rendering setup)
        return Interrupted(f"interrupted before the first frame was written; nothing was kept{more}")
    if e.whole:
        return Interrupted(f"interrupted: {e.path} had been written whole ({e.frames} frames){more}")
    if not e.frames:
        return Interrupted(f"interrupted before the first frame of {e.path} was written; nothing was kept{more}")
    return Interrupted(f"interrupted: {e.path} keeps its first {e.frames} of {e.frames_planned} frames and their"
                       " truth (meta.json extra.ended_by: interrupt); run vtbench sim again into a new --out for"
                       f" the whole trial{more}")


def _progress_columns():
    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeRemainingColumn

    return (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("frames"),
            TimeRemainingColumn())
