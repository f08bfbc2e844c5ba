"""`vtbench annotate`: Detect AprilTags and write per-frame ground truth T_wrist_object."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer

from vtbench.cli.console import make_console, progress_bar


def _fmt_truth(te: dict[str, Any] | None) -> str:
    if not te or not te.get("frames"):
        return ""
    return (f"  truth error: median {te['median_mm']:.2f} mm / {te['median_deg']:.3f} deg,"
            f" max {te['max_mm']:.2f} mm / {te['max_deg']:.3f} deg over {te['frames']} frames")


def _pooled_truth(trials: list[Path]) -> dict[str, Any] | None:
    """truth_error over all measured frames of all synthetic trials (per-frame errors)."""
    import numpy as np

    from vtbench.groundtruth.annotate import truth_errors
    from vtbench.groundtruth.io import load_groundtruth
    from vtbench.io.trial import load_trial, load_truth

    est, true = [], []
    for p in trials:
        t = load_trial(p, check_frames=False)
        truth = load_truth(t)
        if truth is None:
            continue
        gt = load_groundtruth(t)
        m = gt.measured
        est.append(gt.T_wrist_object[m])
        true.append(truth.T_wrist_object[m])
    if not est:
        return None
    return truth_errors(np.concatenate(est), np.concatenate(true))


def register(app: typer.Typer) -> None:
    @app.command("annotate", help="Detect AprilTags and write per-frame ground truth T_wrist_object.")
    def annotate_cmd(
        path: Path = typer.Argument(..., help="A trial folder or a dataset folder of trials."),
        overlay: bool = typer.Option(False, "--overlay", help="Also write a review overlay image sequence."),
        as_json: bool = typer.Option(False, "--json", help="Print the JSON summary (with truth_error on synthetic trials)."),
        interpolate_gaps: int = typer.Option(0, "--interpolate-gaps", min=0, metavar="N",
                                             help="Fill gaps of at most N frames by slerp, flagged 'interpolated'."),
        force: bool = typer.Option(False, "--force", help="Recompute even if the stored result is up to date."),
        decimate: float = typer.Option(1.0, "--decimate", min=1.0, help="pupil-apriltags quad_decimate (speed vs range)."),
        wrist: Path | None = typer.Option(None, "--wrist", help="T_cam_wrist from a file instead of the hand tags: a timed"
                                          " .csv track (robot kinematics, motion capture) or a fixed .toml/.json transform."),
    ) -> None:
        """Annotate ground truth from the hand and object AprilTags."""
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            TaskID,
            TextColumn,
            TimeRemainingColumn,
        )

        from vtbench.errors import VtbenchError
        from vtbench.groundtruth.annotate import AnnotateOptions, annotate_and_save
        from vtbench.groundtruth.overlay import write_overlay
        from vtbench.io.lock import derived_lock
        from vtbench.io.trial import (
            check_frames_readable,
            check_trial_object,
            find_trials,
            is_trial_dir,
            load_trial,
        )

        options = AnnotateOptions(interpolate_gaps=interpolate_gaps, quad_decimate=decimate,
                                  wrist_file=str(wrist.resolve()) if wrist is not None else "")
        trials = find_trials(path)
        err = make_console(stderr=True)
        summaries: list[dict[str, Any]] = []
        done: list[Path] = []
        failures: list[str] = []
        with progress_bar(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                      console=err, transient=True) as prog:
            for p in trials:
                task = prog.add_task(f"annotate {p.name}", total=None)

                def tick(done: int, total: int, task: TaskID = task) -> None:
                    prog.update(task, completed=done, total=total)

                try:
                    trial = load_trial(p)
                    check_trial_object(trial)
                    check_frames_readable(trial, crc=True)  # every frame, before any work
                    with derived_lock(p, "annotate"):
                        summary, computed = annotate_and_save(trial, options, force=force, progress=tick)
                        if overlay:
                            prog.update(task, description=f"overlay {p.name}", completed=0)
                            write_overlay(trial, progress=tick)
                except VtbenchError as e:
                    if len(trials) == 1:
                        raise
                    failures.append(f"{p.name}: {e}")
                    prog.remove_task(task)
                    continue
                prog.remove_task(task)
                summaries.append(summary)
                done.append(p)
                if not as_json:
                    q = summary["quality"]
                    state = "annotated" if computed else "up to date"
                    typer.echo(f"{summary['trial_id']}: {state}, {summary['ok_frames']}/{summary['n_frames']} frames ok"
                               f" ({', '.join(f'{k} {v}' for k, v in q.items())})" + _fmt_truth(summary.get("truth_error")))
                    for w in summary.get("warnings", []):
                        err.print(f"{summary['trial_id']}: warning: {w}", highlight=False, soft_wrap=True)
        if as_json:
            if is_trial_dir(path) and len(summaries) == 1:
                typer.echo(json.dumps(summaries[0], indent=2))
            else:
                out: dict[str, Any] = {"trials": summaries, "failed": failures}
                pooled = _pooled_truth(done) if done else None
                if pooled is not None:
                    out["truth_error"] = pooled
                typer.echo(json.dumps(out, indent=2))
        if failures:
            for f in failures:
                err.print(f"[red]failed[/red] {f}", highlight=False)
            raise VtbenchError(f"{len(failures)} of {len(trials)} trials failed to annotate; first: {failures[0]}")
