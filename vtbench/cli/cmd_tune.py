"""`vtbench tune`: the paper's offline noise study, writing the fusion's R into a config."""

from __future__ import annotations

from pathlib import Path

import typer

from vtbench.cli.console import MAX_RUNS


def register(app: typer.Typer) -> None:
    @app.command("tune", help="Offline noise study: run vision and tactile on training trials, measure "
                 "per-axis errors, and write the fusion's R (scale x mean error per axis) into a config for eval.")
    def tune_cmd(
        dataset: Path = typer.Argument(..., help="Training trials (a dataset folder or a trial)."),
        out: Path = typer.Option(..., "--out", "-o", help="Config TOML to write."),
        runs: int = typer.Option(1, "--runs", min=1, max=MAX_RUNS, help="Runs of each estimator per trial."),
        seed: int = typer.Option(1000, "--seed", min=0, help="Base seed (keep it apart from the evaluation seed)."),
        scale: float = typer.Option(0.01, "--scale", help="R sigma = scale x mean |error| per axis (paper: 1/100)."),
        config: Path | None = typer.Option(None, "--config", help="Start from this config."),
        overrides: list[str] = typer.Option([], "--set", help="Override a setting: section.key=value."),
        workers: int = typer.Option(1, "--workers", min=1, help="Evaluate trials in N local processes."),
    ) -> None:
        import numpy as np
        from rich.console import Console
        from rich.table import Table

        from vtbench.errors import VtbenchError
        from vtbench.evaluation.config import load_config, write_config
        from vtbench.evaluation.pipeline import evaluate_many
        from vtbench.evaluation.tune import AXES, check_scale, noise_study, tuned_config
        from vtbench.io.atomic import check_writable_file
        from vtbench.io.trial import check_out_not_raw, find_trials

        check_scale(scale)  # before computing anything
        check_writable_file(out, "--out")
        cfg = load_config(config, overrides)
        trials = find_trials(dataset)
        check_out_not_raw(out, trials)  # e.g. a trial's meta.json
        errors: list[str] = []
        evaluate_many(trials, cfg=cfg, estimators=["vision", "tactile"], runs=runs, seed=seed, force=False,
                      workers=workers, on_done=lambda p, r, e: errors.append(e) if e else None)
        if errors:
            raise VtbenchError(errors[0])
        study = noise_study(trials)
        tuned = tuned_config(cfg, study, scale)
        write_config(out, tuned, header=f"# written by vtbench tune on {len(trials)} trial(s) of {dataset}, "
                     f"runs={runs}, seed={seed}, scale={scale}")
        table = Table(title="noise study: mean |error| per wrist axis (cm, deg)")
        table.add_column("estimator")
        for a in AXES:
            table.add_column(a.split("_")[0])
        for est, s in study.items():
            conv = [100, 100, 100, np.degrees(1), np.degrees(1), np.degrees(1)]
            table.add_row(est, *[f"{v * c:.2f}" for v, c in zip(s["mean_abs"], conv)])
        Console().print(table)
        typer.echo(f"wrote {out}")
