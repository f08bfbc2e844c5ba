"""`vtbench calibrate`: Calibrate camera intrinsics from checkerboard or ChArUco views."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from vtbench.cli.console import make_console, progress_bar
from vtbench.errors import VtbenchError


def register(app: typer.Typer) -> None:
    @app.command("calibrate", help="Calibrate camera intrinsics from checkerboard or ChArUco views.")
    def calibrate_cmd(
        src: Path = typer.Argument(..., help="A folder of images or a video file of the board."),
        pattern: str = typer.Option(..., "--pattern", help="checkerboard or charuco."),
        rows: int = typer.Option(..., "--rows", help="Squares down the board (a 9x6-inner-corner chessboard is 7 x 10)."),
        cols: int = typer.Option(..., "--cols", help="Squares across the board."),
        square_m: float = typer.Option(..., "--square-m", help="Square edge in metres."),
        marker_m: float = typer.Option(None, "--marker-m", help="ChArUco marker edge in metres."),
        dictionary: str = typer.Option("DICT_5X5_100", "--dictionary", help="ChArUco ArUco dictionary."),
        out: Path = typer.Option(..., "--out", help="Calibration JSON to write."),
        every: int = typer.Option(1, "--every", min=1, help="Use every N-th image/frame."),
        max_views: int = typer.Option(0, "--max-views", min=0, help="Stop after this many views (0: all)."),
        fps: float = typer.Option(None, "--fps", help="Frame rate to record (default: the video's, else 30)."),
        fix_k3: bool = typer.Option(False, "--fix-k3", help="Fix k3 = 0 (few or central views)."),
        as_json: bool = typer.Option(False, "--json", help="Print the calibration JSON."),
    ) -> None:
        """Fit K and [k1, k2, p1, p2, k3] with cv2.calibrateCamera; report the RMS error."""
        from rich.progress import SpinnerColumn, TextColumn

        from vtbench.groundtruth.calibrate import (
            Pattern,
            calibrate,
            read_views,
            save_calibration,
            video_fps,
        )
        from vtbench.io.atomic import check_writable_file
        from vtbench.record.inputs import check_rate

        if fps is not None:
            check_rate(fps)
        pat = Pattern(pattern, rows, cols, square_m, marker_m, dictionary)
        check_writable_file(out, "--out")  # before detecting anything
        rate = fps or video_fps(src) or 30.0
        with progress_bar(SpinnerColumn(), TextColumn("{task.description}"), console=make_console(stderr=True),
                      transient=True) as prog:
            task = prog.add_task("detecting the board", total=None)
            try:
                res = calibrate(read_views(src, every=every, max_views=max_views or None), pat, fps=rate,
                                fix_k3=fix_k3,
                                progress=lambda k: prog.update(task, description=f"detecting the board: view {k}"))
            except VtbenchError as e:  # about the views as a whole (too few with the board): name them
                if e.path is None:
                    raise VtbenchError(e.message, src) from None
                raise
        save_calibration(res, out)
        if as_json:
            typer.echo(json.dumps(res.to_json(), indent=2))
            return
        K = res.camera.K
        typer.echo(f"{res.n_views} views used ({len(res.views_rejected)} without the board); RMS {res.rms_px:.3f} px")
        typer.echo(f"fx {K[0, 0]:.2f}  fy {K[1, 1]:.2f}  cx {K[0, 2]:.2f}  cy {K[1, 2]:.2f}  "
                   f"dist {[round(float(d), 5) for d in res.camera.dist]}")
        typer.echo(f"wrote {out}")
