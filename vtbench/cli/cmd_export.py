"""`vtbench export`: Export trials to other formats (BOP, TUM trajectories for evo)."""

from __future__ import annotations

from pathlib import Path

import typer

from vtbench.cli.console import make_console, progress_bar


def register(app: typer.Typer) -> None:
    sub = typer.Typer(help="Export trials to other formats (BOP, TUM trajectories for evo).", no_args_is_help=True)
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
        results: bool = typer.Option(False, "--results", help="Also write vtbench's own estimators (every stored "
                                     "run) as BOP result CSVs in OUT/results/, for the BOP toolkit to score."),
        bop_name: str = typer.Option(None, "--bop-name", help="With --results: the BOP dataset name in the result "
                                     "file names (default: the --out folder name; letters and digits)."),
        max_age_s: float = typer.Option(0.05, "--max-age-s", help="With --results: an estimate older than this at "
                                        "a frame gives no result line (vtbench eval's default)."),
    ) -> None:
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            TextColumn,
            TimeElapsedColumn,
        )

        from vtbench.estimates import EstimateTrack
        from vtbench.io.atomic import check_writable_dir
        from vtbench.io.bop import export_bop as run
        from vtbench.io.bop_results import check_dataset_name, write_estimator_results
        from vtbench.io.trial import (
            check_frames_readable,
            check_out_not_raw,
            find_trials,
            load_trial,
        )
        from vtbench.io.tum import stored_runs

        if results:  # refuse a name the BOP toolkit cannot parse before writing anything
            check_dataset_name(bop_name if bop_name is not None else out.resolve().name)
        trials = find_trials(dataset)
        check_out_not_raw(out, trials)
        check_writable_dir(out, "--out")
        for p in trials:  # PNG frames are copied byte for byte: check every chunk's CRC first
            t = check_frames_readable(load_trial(p), crc=True)
            if results:  # a damaged estimate track is refused before the export writes anything
                for est, _, f in stored_runs(t):
                    EstimateTrack.load(f, est)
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
        if results:
            rr = write_estimator_results(out, dataset_name=bop_name, max_age_s=max_age_s)
            for p, n in rr.files.items():
                c.print(f"results: {p.name}: {n} poses", highlight=False, soft_wrap=True)
        typer.echo(f"{out}: BOP dataset with {len(res.scenes)} scenes, {res.n_images} images, "
                   f"{len(res.objects)} objects (mapping in {out / 'vtbench_bop.json'})"
                   + (f"; {len(rr.files)} result files in {out / 'results'}" if results else ""))

    @sub.command("tum", help="Write per trial the ground truth and every estimator run as TUM trajectories "
                 "(timestamp s, tx ty tz qx qy qz qw; T_wrist_object) for evo_ape / evo_rpe / evo_traj.")
    def export_tum(
        dataset: Path = typer.Argument(..., help="A trial folder or a dataset folder of annotated trials."),
        out: Path = typer.Option(..., "--out", "-o", help="Folder to write (one sub-folder per trial)."),
        sampling: str = typer.Option("native", "--sampling", help="native: every valid estimator sample; gt: the "
                                     "estimate in force at each ground-truth frame (what vtbench scores)."),
        max_age_s: float = typer.Option(0.05, "--max-age-s", help="With --sampling gt: an estimate older than "
                                        "this at a ground-truth frame is left out (vtbench eval's default)."),
    ) -> None:
        from vtbench.io.atomic import check_writable_dir
        from vtbench.io.trial import check_out_not_raw, find_trials
        from vtbench.io.tum import export_tum as run

        trials = find_trials(dataset)
        check_out_not_raw(out, trials)
        check_writable_dir(out, "--out")
        res = run(trials, out, sampling=sampling, max_age_s=max_age_s)
        n = sum(len(f) for f in res.files.values())
        typer.echo(f"{out}: {n} TUM files for {len(res.files)} trial(s) (sampling {sampling}); "
                   f"e.g. evo_ape tum {out}/<trial>/groundtruth.tum {out}/<trial>/vision_run0.tum")
