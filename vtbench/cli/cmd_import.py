"""`vtbench import`: Import data recorded by other tools (ROS bags, videos, image folders, BOP results)."""

from __future__ import annotations

from pathlib import Path

import typer

from vtbench.cli.console import make_console, progress_bar


def _progress(description: str):
    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn

    return progress_bar(TextColumn(description), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), transient=True)


def register(app: typer.Typer) -> None:
    sub = typer.Typer(help="Import data recorded by other tools (ROS bags, videos, image folders, BOP results).", no_args_is_help=True)
    app.add_typer(sub, name="import")

    @sub.command("rosbag", help="Import a ROS 1 .bag or ROS 2 bag (Image/CompressedImage, reflex_msgs/Hand, palm, CameraInfo) as a trial folder.")
    def import_rosbag(
        bag: Path = typer.Argument(..., help="ROS 1 .bag file or ROS 2 bag folder."),
        out: Path = typer.Option(..., "--out", help="New trial folder (never overwritten)."),
        object_name: str | None = typer.Option(None, "--object", help="Object name in the registry ('vtbench objects list')."),
        object_dir: Path | None = typer.Option(None, "--object-dir", help="Or a model folder (YCB layouts, one OBJ, glTF or PLY) or mesh file: your own scan."),
        tags: Path | None = typer.Option(None, "--tags", help="Tag layout JSON/TOML."),
        calibration: Path | None = typer.Option(None, "--calibration", help="Intrinsics JSON (default: the bag's CameraInfo)."),
        image_topic: str | None = typer.Option(None, "--image-topic", help="Image or CompressedImage topic."),
        hand_topic: str | None = typer.Option(None, "--hand-topic", help="reflex_msgs/Hand topic."),
        palm_topic: str | None = typer.Option(None, "--palm-topic", help="Palm pressures topic (11 values, e.g. Float32MultiArray)."),
        info_topic: str | None = typer.Option(None, "--info-topic", help="sensor_msgs/CameraInfo topic."),
        stamp: str = typer.Option("bag", "--stamp", help="'bag' (receive times, one clock) or 'header' (image header stamps)."),
        msg_dir: list[Path] = typer.Option([], "--msg-dir", help="Folder with PKG/msg/*.msg definitions (repeatable)."),
        contact_threshold: float = typer.Option(20.0, "--contact-threshold", help="Palm contact = pressure > this."),
        events: Path | None = typer.Option(None, "--events", help="Grasp events CSV (t_ns,event as a trial's events.csv; default: inferred from the hand stream at eval)."),
    ) -> None:
        from vtbench.io.atomic import check_writable_dir
        from vtbench.record.rosbag import import_rosbag as run

        check_writable_dir(out, "--out")
        with _progress("importing bag") as prog:
            task = prog.add_task("bag", total=None)
            trial = run(bag, out, object_name=object_name, object_dir=object_dir, tags=tags, calibration=calibration, image_topic=image_topic,
                        hand_topic=hand_topic, palm_topic=palm_topic, info_topic=info_topic, stamp=stamp,
                        msg_dirs=msg_dir, contact_threshold=contact_threshold, events=events,
                        progress=lambda i, n: prog.update(task, completed=i, total=n))
        topics = trial.meta.extra["import"]["topics"]
        make_console(stderr=True).print(f"{out}: {trial.n_frames} frames, {len(trial.hand)} hand samples from {bag}"
                                   f" (topics: {', '.join(f'{k}={v}' for k, v in topics.items() if v)})", highlight=False)

    @sub.command("frames", help="Import an image folder or a video (+ intrinsics, optional hand CSV) as a trial folder.")
    def import_frames(
        src: Path = typer.Argument(..., help="Image folder or video file."),
        intrinsics: Path = typer.Option(..., "--intrinsics", help="Intrinsics JSON (vtbench calibrate format)."),
        out: Path = typer.Option(..., "--out", help="New trial folder (never overwritten)."),
        object_name: str | None = typer.Option(None, "--object", help="Object name in the registry ('vtbench objects list')."),
        object_dir: Path | None = typer.Option(None, "--object-dir", help="Or a model folder (YCB layouts, one OBJ, glTF or PLY) or mesh file: your own scan."),
        tags: Path | None = typer.Option(None, "--tags", help="Tag layout JSON/TOML."),
        hand: Path | None = typer.Option(None, "--hand", help="Hand CSV (t_ns or t_s, joints, p_* [, c_*])."),
        timestamps: Path | None = typer.Option(None, "--timestamps", help="CSV of per-frame t_ns or t_s."),
        fps: float | None = typer.Option(None, "--fps", help="Frame rate when there are no timestamps (default: video rate, 30 for folders)."),
        t0_ns: int = typer.Option(0, "--t0-ns", help="Time of the first frame when computed from --fps."),
        contact_threshold: float = typer.Option(20.0, "--contact-threshold", help="Contact = pressure > this when the CSV has no c_* columns."),
        events: Path | None = typer.Option(None, "--events", help="Grasp events CSV (t_ns,event as a trial's events.csv; default: inferred from the hand stream at eval)."),
    ) -> None:
        from vtbench.io.atomic import check_writable_dir
        from vtbench.record.frames import import_frames as run

        check_writable_dir(out, "--out")
        with _progress("importing frames") as prog:
            task = prog.add_task("frames", total=None)
            trial = run(src, out, intrinsics=intrinsics, object_name=object_name, object_dir=object_dir, tags=tags, hand_csv=hand,
                        timestamps=timestamps, fps=fps, t0_ns=t0_ns, contact_threshold=contact_threshold, events=events,
                        progress=lambda i, n: prog.update(task, completed=i, total=n))
        make_console(stderr=True).print(f"{out}: {trial.n_frames} frames, {len(trial.hand)} hand samples from {src}", highlight=False)

    @sub.command("bop", help="Import BOP-format pose results (scene_id,im_id,obj_id,score,R,t,time) for a "
                 "`vtbench export bop` folder as an extra estimator in Table 3.")
    def import_bop(
        results: Path = typer.Argument(..., help="BOP challenge results CSV (R row-major, t in mm)."),
        dataset: Path = typer.Option(..., "--dataset", help="The BOP folder written by `vtbench export bop`."),
        name: str | None = typer.Option(None, "--name", help="Estimator name (default: METHOD of METHOD_DATASET-SPLIT.csv)."),
        run: int = typer.Option(0, "--run", help="Store as run K (import several result files as runs)."),
        trials: Path | None = typer.Option(None, "--trials", help="Where the trials are now, if they moved since the export."),
        max_age_s: float = typer.Option(0.0, "--max-age-s", help="Hold a pose this long for frames without a result."),
    ) -> None:
        from vtbench.errors import VtbenchError
        from vtbench.io.bop import import_bop_results

        if not results.is_file():
            raise VtbenchError("results file is missing", results)
        res = import_bop_results(results, dataset, name=name, run=run, trials_root=trials, max_age_s=max_age_s)
        c = make_console(stderr=True)
        for p, s in res.trials.items():
            c.print(f"{p}: {s['valid']}/{s['frames']} frames with a pose ({s['results']} result rows,"
                    f" {s['no_hand_pose']} without a hand pose)", highlight=False, soft_wrap=True)
        if res.n_other_objects:
            c.print(f"ignored {res.n_other_objects} rows for objects not in their scene", highlight=False, soft_wrap=True)
        typer.echo(f"imported {res.n_rows} rows as estimator {res.name!r} run {res.run} into {len(res.trials)} trials"
                   " (derived/estimates and derived/errors.csv)")
