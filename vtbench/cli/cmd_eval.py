"""`vtbench eval`: run the registered estimators (by default vision, tactile and both fusions)
over a trial or a dataset."""

from __future__ import annotations

from pathlib import Path

import typer

from vtbench.cli.console import MAX_RUNS, make_console, progress_bar

# the CLI stays light to import: the estimator registry is imported when a command runs
ESTIMATORS_HELP = ("Comma list of registered estimators (vtbench/evaluation/registry.py; an unknown name lists "
                   "them), 'default' (the paper's: vision, tactile and both fusions) or 'all'.")


def parse_estimators(text: str) -> list[str]:
    from vtbench.evaluation import registry

    return registry.parse(text)


def register(app: typer.Typer) -> None:
    @app.command("eval", help="Run vision, tactile and both fusions over a trial or dataset; writes estimates, "
                 "per-frame errors and metrics under each trial's derived/ (raw data is never touched).")
    def eval_cmd(
        path: Path = typer.Argument(..., help="A trial folder or a dataset folder of trials."),
        estimators: str = typer.Option("default", "--estimators", "-e", help=ESTIMATORS_HELP),
        runs: int = typer.Option(5, "--runs", min=1, max=MAX_RUNS, help="Repetitions of the stochastic parts (the paper: 5)."),
        seed: int = typer.Option(0, "--seed", min=0, help="Base seed; run k of a trial derives its own."),
        config: Path | None = typer.Option(None, "--config", help="TOML config (e.g. written by vtbench tune)."),
        overrides: list[str] = typer.Option([], "--set", help="Override a setting: section.key=value (repeatable)."),
        sdf_backend: str | None = typer.Option(None, "--sdf-backend",
                                               help="Signed distances of the tactile filter: grid, open3d or fcl "
                                               "(= --set tactile.sdf_backend=...)."),
        force: bool = typer.Option(False, "--force", help="Re-evaluate trials already evaluated with these settings, computing every estimate"
                                   " again (without it, a stored run made with the same code, inputs, settings and"
                                   " seed is taken: its provenance, docs/trial-format.md)."),
        workers: int = typer.Option(1, "--workers", min=1,
                                    help="Run the units (per trial: ground truth, each run of each estimator, "
                                    "errors) in N local processes."),
        dask: str | None = typer.Option(None, "--dask", help="Run the units as tasks on the Dask scheduler at ADDRESS."),
        json_out: bool = typer.Option(False, "--json", help="Print the metrics as JSON."),
        reuse_upstream: bool = typer.Option(False, "--reuse-upstream",
                                            help="Take vision and tactile tracks from an earlier eval's "
                                            "derived/estimates/ (same seed and runs); re-run only the fusions."),
    ) -> None:
        import json

        from rich.progress import BarColumn, TextColumn, TimeElapsedColumn

        from vtbench.errors import VtbenchError
        from vtbench.evaluation.config import load_config
        from vtbench.evaluation.pipeline import evaluate_many
        from vtbench.io.trial import find_trials

        names = parse_estimators(estimators)  # validated here
        if sdf_backend is not None:
            both = [o for o in overrides if o.split("=", 1)[0].strip() == "tactile.sdf_backend"]
            if both:  # one would silently win over the other (and a bad value go unchecked)
                raise VtbenchError(f"--sdf-backend {sdf_backend} and --set {both[0]} both choose the tactile"
                                   " filter's signed distances; give one of them")
            overrides = [*overrides, f'tactile.sdf_backend="{sdf_backend}"']
        cfg = load_config(config, overrides)
        trials = find_trials(path)
        console = make_console(stderr=True)
        failures: list[str] = []
        with progress_bar(TextColumn("{task.description}"), BarColumn(), TimeElapsedColumn(), console=console,
                      transient=True, disable=json_out) as bar:
            overall = bar.add_task(f"eval {len(trials)} trial(s)", total=len(trials))
            stage_task = bar.add_task("", total=1.0)

            def progress_for(p: Path):
                def cb(stage: str, frac: float) -> None:
                    bar.update(stage_task, description=f"  {p.name}: {stage}", completed=frac)
                return cb

            def on_done(p: Path, res, error: str | None) -> None:
                bar.advance(overall)
                if error:
                    failures.append(error)

            results = evaluate_many(trials, cfg=cfg, estimators=names, runs=runs, seed=seed, force=force,
                                    workers=workers, dask_address=dask, on_done=on_done, progress=progress_for,
                                    reuse_upstream=reuse_upstream)
        if failures and not results:  # nothing evaluated: the reason, in one line, and no empty table
            raise VtbenchError(failures[0] if len(failures) == 1 else
                               f"all {len(failures)} trials failed; first: {failures[0]}")
        if json_out:
            typer.echo(json.dumps({str(p): m for p, m in results.items()}, indent=2))
        else:
            _print_table(results)
        from rich.markup import escape

        for _, m in sorted(results.items(), key=lambda kv: str(kv[0])):
            for w in m.get("warnings") or []:
                console.print(f"[yellow]warning:[/yellow] {escape(m['trial_id'])}: {escape(w)}", highlight=False)
        for f in failures:
            console.print(f"[red]failed:[/red] {f}", highlight=False)
        if failures:
            raise VtbenchError(f"{len(failures)} of {len(trials)} trials failed to evaluate; first: {failures[0]}")


def _print_table(results) -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(title="errors against AprilTag ground truth (mean +- std over frames and runs)")
    for c in ("trial", "estimator", "position cm", "orientation deg", "frames", "coverage", "vs truth cm / deg"):
        t.add_column(c)
    for _, m in sorted(results.items(), key=lambda kv: str(kv[0])):
        for est, entry in m["estimators"].items():
            g = entry.get("vs_gt", {})
            tr = entry.get("vs_truth")

            def fmt(a, b):
                return "-" if a is None else f"{a:.2f} +- {b:.2f}"
            truth = "-" if not tr or tr["pos_mean_cm"] is None else f"{tr['pos_mean_cm']:.2f} / {tr['rot_mean_deg']:.2f}"
            cov = g.get("coverage")
            t.add_row(m["trial_id"], est, fmt(g.get("pos_mean_cm"), g.get("pos_std_cm")),
                      fmt(g.get("rot_mean_deg"), g.get("rot_std_deg")), str(g.get("n_frames", 0)),
                      "-" if cov is None else f"{cov:.0%}", truth)
    Console().print(t)
