"""`vtbench report`: Table-2/Table-3 style error tables and Fig.-5 style plots."""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    @app.command("report", help="Write Table 3 and Table 2 (Markdown, LaTeX, CSV), per-phase and NEES tables, "
                 "a Fig. 5 per trial and index.html from evaluated trials.")
    def report_cmd(
        dataset: Path = typer.Argument(..., help="Evaluated trials (a dataset folder or one trial)."),
        out: Path = typer.Option(Path("reports/latest"), "--out", "-o", help="Report folder to write."),
        compare: Path | None = typer.Option(None, "--compare", help="An earlier report folder: print the change "
                                            "of every Table-3 cell."),
        no_figures: bool = typer.Option(False, "--no-figures", help="Tables only."),
        title: str = typer.Option("vtbench report", "--title"),
    ) -> None:
        from rich.console import Console
        from rich.table import Table

        from vtbench.errors import VtbenchError
        from vtbench.io.atomic import check_writable_dir
        from vtbench.io.trial import check_out_not_raw, find_trials
        from vtbench.report.build import build_report, compare_reports, read_table3

        if compare is not None:  # checked before writing anything
            if not (compare / "table3.csv").is_file():
                raise VtbenchError("no table3.csv here: --compare takes an earlier report folder", compare)
            read_table3(compare)
        trials = find_trials(dataset)
        check_out_not_raw(out, trials)
        check_writable_dir(out, "--out")
        rep = build_report(trials, out, figures=not no_figures, title=title)
        console = Console()
        t = Table(title="Table 3 (vs AprilTag ground truth)")
        for c in ("object", "trial", "estimator", "position cm", "orientation deg", "frames", "runs"):
            t.add_column(c)
        for r in rep.table3.itertuples():
            t.add_row(r.object, r.trial, r.estimator, f"{r.pos_mean_cm:.2f} ± {r.pos_std_cm:.2f}",
                      f"{r.rot_mean_deg:.2f} ± {r.rot_std_deg:.2f}", str(r.n_frames), str(r.n_runs))
        console.print(t)
        if compare is not None:
            d = compare_reports(out, compare)
            ct = Table(title=f"change against {compare}")
            for col in ("object", "trial", "estimator", "Δ pos mean cm", "Δ pos std cm", "Δ rot mean deg",
                        "Δ rot std deg"):
                ct.add_column(col)
            for r in d.itertuples():
                ct.add_row(str(r.object), str(r.trial), str(r.estimator), f"{r.d_pos_mean_cm:+.2f}",
                          f"{r.d_pos_std_cm:+.2f}", f"{r.d_rot_mean_deg:+.2f}", f"{r.d_rot_std_deg:+.2f}")
            console.print(ct)
        typer.echo(f"report written to {out / 'index.html'}")
