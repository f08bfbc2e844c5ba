"""`vtbench sweep`: evaluate a grid of parameter settings; one table of errors and run times."""

from __future__ import annotations

from pathlib import Path

import typer

from vtbench.cli.cmd_eval import ESTIMATORS_HELP, parse_estimators
from vtbench.cli.console import MAX_RUNS


def register(app: typer.Typer) -> None:
    @app.command("sweep", help="Evaluate a grid of settings (e.g. --param tactile.n_particles=100,300,1000) and "
                 "write one table of errors and run times per setting, with a plot of error against cost.")
    def sweep_cmd(
        dataset: Path = typer.Argument(..., help="Trials to evaluate (dataset folder or trial)."),
        param: list[str] = typer.Option(..., "--param", "-p", help="section.key=v1,v2,... (repeatable: grid)."),
        out: Path = typer.Option(Path("reports/sweep"), "--out", "-o", help="Folder for sweep.csv, costs.csv, plot."),
        estimators: str = typer.Option("default", "--estimators", "-e", help=ESTIMATORS_HELP),
        runs: int = typer.Option(1, "--runs", min=1, max=MAX_RUNS),
        seed: int = typer.Option(0, "--seed", min=0),
        config: Path | None = typer.Option(None, "--config"),
        overrides: list[str] = typer.Option([], "--set", help="Fixed override for every setting."),
        workers: int = typer.Option(1, "--workers", min=1, help="Local worker processes."),
        dask: str | None = typer.Option(None, "--dask", help="Dask scheduler address."),
    ) -> None:
        from rich.console import Console
        from rich.table import Table

        from vtbench.evaluation.sweep import plot_error_vs_cost, sweep
        from vtbench.io import atomic
        from vtbench.io.lock import derived_locks
        from vtbench.io.trial import check_out_not_raw, find_trials

        atomic.check_writable_dir(out, "--out")  # before computing anything
        trials = find_trials(dataset)
        check_out_not_raw(out, trials)
        with derived_locks(trials, "sweep"):  # sweep writes missing ground truth
            table, cost = sweep(trials, param, config_path=config, overrides=overrides,
                                estimators=parse_estimators(estimators), runs=runs, seed=seed, workers=workers,
                                dask_address=dask)
        out.mkdir(parents=True, exist_ok=True)
        atomic.write_with(out / "sweep.csv", lambda p: table.to_csv(p, index=False, float_format="%.6f"))
        atomic.write_with(out / "costs.csv", lambda p: cost.to_csv(p, index=False, float_format="%.4f"))
        plot_error_vs_cost(table, cost, out / "error_vs_cost.png")
        t = Table(title="sweep: errors vs AprilTag ground truth")
        for c in ("setting", "estimator", "pos cm", "rot deg", "frames", "s / trial run"):
            t.add_column(c)
        secs = dict(zip(cost["setting"], cost["seconds_per_trial_run"]))
        for r in table.itertuples():
            t.add_row(r.setting, r.estimator, f"{r.pos_mean_cm:.2f}", f"{r.rot_mean_deg:.2f}", str(r.n_frames),
                      f"{secs[r.setting]:.2f}")
        Console().print(t)
        typer.echo(f"wrote {out / 'sweep.csv'}, {out / 'costs.csv'}, {out / 'error_vs_cost.png'}")
