"""`vtbench export`: Export trials to other formats (BOP)."""

from __future__ import annotations

from pathlib import Path

import typer

from vtbench.cli.console import make_console, progress_bar


def register(app: typer.Typer) -> None:
    sub = typer.Typer(help="Export trials to other formats (BOP).", no_args_is_help=True)
    app.add_typer(sub, name="export")

    @sub.command("bop", help="Export annotated trials as a BOP dataset: one scene per trial (rgb/, scene_camera.json, "
                 "scene_gt.json in mm), models/ with models_info.json, camera.json and a scene/object mapping.")
    def export_bop(
        dataset: Path = typer.Argument(..., help="A trial folder or a dataset folder of annotated trials."),
        out: Path = typer.Option(..., "--out", "-o", help="BOP dataset folder to write."),
        split: str = typer.Option("test", "--split", help="BOP split folder name (test, val, ...)."),
        all_frames: bool = typer.Option(False, "--all-frames", help="Export every frame, not only those with "
                                        "ground-truth quality 'ok' (the others get an empty annotation list)."),
        masks: bool = typer.Option(True, "--masks/--no-masks", help="Render mask/, mask_visib/ and scene_gt_info.json "
                                   "(object silhouette, part not hidden by the hand model)."),
        force: bool = typer.Option(False, "--force", help="Replace an earlier BOP export in --out."),
    ) -> None:
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            TextColumn,
            TimeElapsedColumn,
        )

        from vtbench.io.atomic import check_writable_dir
        from vtbench.io.bop import export_bop as run
        from vtbench.io.trial import check_frames_readable, find_trials, load_trial

        trials = find_trials(dataset)
        check_writable_dir(out, "--out")
        for p in trials:  # PNG frames are copied byte for byte: check every chunk's CRC first
            check_frames_readable(load_trial(p), crc=True)
        with progress_bar(TextColumn("exporting frames"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                      transient=True) as prog:
            task = prog.add_task("frames", total=None)
            res = run(trials, out, split=split, all_frames=all_frames, masks=masks, force=force,
                      progress=lambda i, n: prog.update(task, completed=i, total=n))
        c = make_console(stderr=True)
        for sid, s in res.scenes.items():
            c.print(f"scene {sid:06d}: {s['trial_id']} ({s['object']}, obj {s['obj_id']}): {s['n_images']} images,"
                    f" {s['omitted_frames']['count']} omitted" + (", undistorted" if s["undistorted"] else ""),
                    highlight=False, soft_wrap=True)
        typer.echo(f"{out}: BOP dataset with {len(res.scenes)} scenes, {res.n_images} images, "
                   f"{len(res.objects)} objects (mapping in {out / 'vtbench_bop.json'})")
