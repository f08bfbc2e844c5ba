"""`vtbench demo`: the main job on the embedded synthetic dataset, ending in a report."""

from __future__ import annotations

from pathlib import Path

import typer

from vtbench.cli.console import MAX_RUNS, make_console, progress_bar


def register(app: typer.Typer) -> None:
    @app.command("demo", help="Run the main job with no rig and no download: generate the paper-sim dataset "
                 "with the synthetic rig, annotate, tune, evaluate every estimator (5 runs) and write the report.")
    def demo_cmd(
        out: Path = typer.Option(Path("reports/demo"), "--out", "-o", help="Report folder (the data goes to OUT/dataset)."),
        quick: bool = typer.Option(False, "--quick", help="One short trial per object, one run: a first look."),
        workers: int = typer.Option(2, "--workers", min=1, help="Processes for rendering and evaluation."),
        runs: int | None = typer.Option(None, "--runs", min=1, max=MAX_RUNS, help="Runs per trial (default 5, quick 1)."),
        seed: int = typer.Option(0, "--seed", min=0),
        clean: bool = typer.Option(False, "--clean", help="Generate the trials without the realism block (the clean rig; use a new --out)."),
    ) -> None:
        import time

        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            TextColumn,
            TimeElapsedColumn,
        )

        from vtbench.demo import run_demo
        from vtbench.io.atomic import check_writable_dir

        check_writable_dir(out, "--out")

        console = make_console(stderr=True)
        t0 = time.perf_counter()
        with progress_bar(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                      console=console, transient=True) as prog:
            res = run_demo(out, quick=quick, workers=workers, runs=runs, seed=seed, clean=clean,
                           say=lambda s: prog.console.print(s), sim_progress=prog)
        total = time.perf_counter() - t0
        stages = ", ".join(f"{k} {v:.0f} s" for k, v in res.seconds.items())
        typer.echo(f"demo finished in {total:.0f} s ({stages})")
        typer.echo(f"report: {(res.report_dir / 'index.html').resolve()}")
        if res.failures:
            raise typer.Exit(2)
