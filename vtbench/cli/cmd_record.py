"""`vtbench record`: Record a trial on a rig: camera + ReFlex hand bridge, crash-safe."""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    @app.command("record", help=(
        "Record a trial on a rig: camera + ReFlex hand bridge, crash-safe. "
        "Or close a trial left by a killed recorder with --repair TRIAL. See docs/recording.md."
    ))
    def record_cmd(
        camera: str | None = typer.Option(None, "--camera", help="Device index, /dev/videoN, video file, stream URL or image folder."),
        hand: str | None = typer.Option(None, "--hand", help="udp://HOST:PORT, tcp://HOST:PORT, or replay://TRIAL (synthetic rig)."),
        calibration: Path | None = typer.Option(None, "--calibration", help="Intrinsics JSON from 'vtbench calibrate'."),
        object_name: str | None = typer.Option(None, "--object", help="Object name in the registry ('vtbench objects')."),
        object_dir: Path | None = typer.Option(None, "--object-dir", help="Or a model folder (YCB layouts, one OBJ, glTF or PLY) or mesh file: your own scan."),
        tags: Path | None = typer.Option(None, "--tags", help="Tag layout JSON/TOML (list of TagSpec)."),
        out: Path | None = typer.Option(None, "--out", help="New trial folder (never overwritten)."),
        close_after: float | None = typer.Option(None, "--close-after", help="Send 'close' S seconds after the start."),
        open_after: float | None = typer.Option(None, "--open-after", help="Send 'open' S seconds after the close command."),
        duration: float | None = typer.Option(None, "--duration", help="Stop after S seconds (default: Ctrl-C or end of a file source)."),
        keys: bool = typer.Option(False, "--keys", help="Enter in the terminal triggers the next protocol step (close, then open)."),
        width: int = typer.Option(640, "--width", help="Requested camera width."),
        height: int = typer.Option(480, "--height", help="Requested camera height."),
        fps: float = typer.Option(30.0, "--fps", help="Requested camera rate (and the rate image folders play at)."),
        contact_threshold: float = typer.Option(20.0, "--contact-threshold", help="Palm contact = pressure > this (if the bridge sends no palm_contact)."),
        stall_abort: float = typer.Option(5.0, "--stall-abort", help="Stop if the camera delivers nothing for S seconds."),
        png_level: int = typer.Option(1, "--png-level", help="PNG compression 0-9 of the frames (0: stored, fastest, 1.8x larger; 1: fast run-length coding; 2-9: zlib's full search, slower)."),
        encoders: int = typer.Option(2, "--encoders", help="PNG encoder threads (a noisy 640x480 frame costs ~45 ms CPU at level 1)."),
        no_realtime: bool = typer.Option(False, "--no-realtime", help="Play file sources as fast as possible instead of at their frame rate."),
        repair: Path | None = typer.Option(None, "--repair", help="Close a trial left by a killed recorder and exit."),
    ) -> None:
        import signal
        import sys
        import threading

        from rich.console import Console

        from vtbench.errors import VtbenchError

        console = Console(stderr=True)
        if repair is not None:
            from vtbench.record.recorder import repair as do_repair

            rep = do_repair(repair)
            trial = rep.trial
            if rep.was_open:
                added = rep.frames_unlisted_added + rep.frames_tmp_added + rep.frames_from_spool
                state = (f"repaired and closed ({added} frames listed from disk, {rep.frames_dropped} half-written"
                         f" dropped, stop event added)")
            else:
                state = "was already complete"
            sim = ""
            if rep.truth_frames >= 0:  # a synthetic trial: its truth re-planned from its scenario and seed
                k = trial.meta.extra.get("interrupted")
                sim = ("; the truth of its frames and hand samples re-planned from its scenario and seed"
                       + (f" (cut short: {k['frames']} of {k['frames_planned']} frames; run vtbench sim again for"
                          " the whole trial)" if isinstance(k, dict) else " (whole)"))
            console.print(f"{repair}: {state}: {trial.n_frames} frames, {len(trial.hand)} hand samples,"
                          f" {len(trial.events)} events{sim}", highlight=False, soft_wrap=True)
            return
        missing = [n for n, v in (("--camera", camera), ("--hand", hand), ("--calibration", calibration),
                                  ("--object", object_name or object_dir), ("--tags", tags), ("--out", out)) if v is None]
        if missing:
            raise VtbenchError(f"vtbench record needs {', '.join(missing)} (or --repair TRIAL)")
        from vtbench.io.atomic import check_writable_dir

        check_writable_dir(Path(str(out)), "--out")

        from rich.live import Live
        from rich.table import Table

        from vtbench.record.recorder import Recorder, RecordOptions, RecordStatus

        opts = RecordOptions(
            camera=str(camera), hand=str(hand), calibration=Path(str(calibration)), object_name=object_name or "",
            object_dir=object_dir,
            out=Path(str(out)), tags=tags, close_after_s=close_after, open_after_s=open_after, duration_s=duration,
            keys=keys, width=width, height=height, fps=fps, contact_threshold=contact_threshold,
            stall_abort_s=stall_abort, realtime=not no_realtime, png_level=png_level, encode_threads=encoders,
        )
        rec = Recorder(opts)

        def on_signal(signum: int, _frame: object) -> None:
            # the first Ctrl-C / SIGTERM asks for a clean stop (every frame and sample given so far
            # is written); a second Ctrl-C aborts the drain (the spool keeps the rest for --repair)
            if rec.stop.is_set() and signum == signal.SIGINT:
                raise KeyboardInterrupt
            rec.stop.set()

        prev = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGTERM, signal.SIGINT)}
        if keys and sys.stdin.isatty():
            def read_keys() -> None:
                for _ in sys.stdin:
                    rec.protocol.key()
            threading.Thread(target=read_keys, daemon=True).start()

        def table(s: RecordStatus) -> Table:
            t = Table(title=f"recording {opts.out}", show_header=False, box=None)
            t.add_row("elapsed", f"{s.elapsed_s:7.1f} s", "protocol", s.protocol_state)
            t.add_row("frames", f"{s.n_frames} ({s.frame_hz:4.1f} Hz)", "dropped", str(s.dropped_frames))
            if s.backlog:
                t.add_row("encoding", f"{s.backlog} frames behind", "", "")
            t.add_row("hand", f"{s.n_hand} ({s.hand_hz:4.1f} Hz)", "contacts", str(s.n_contacts))
            b = s.bridge
            t.add_row("bridge bad", str(b.n_bad), "lost (seq)", str(b.seq_gaps))
            if b.last_bad:
                t.add_row("last bad", b.last_bad[:60], "", "")
            if s.camera_stalled_s:
                t.add_row("[red]CAMERA", f"[red]no frame for {s.camera_stalled_s:.1f} s", "", "")
            for w in s.warnings:
                t.add_row("[yellow]warning", w[:70], "", "")
            return t

        live = console.is_terminal
        try:
            if live:
                with Live(console=console, refresh_per_second=4, transient=False) as lv:
                    result = rec.run(on_status=lambda s: lv.update(table(s)))
            else:
                last = [0.0]

                def line(s: RecordStatus) -> None:
                    if s.elapsed_s - last[0] >= 1.0:
                        last[0] = s.elapsed_s
                        console.print(f"{s.elapsed_s:6.1f} s  frames {s.n_frames} ({s.frame_hz:.1f} Hz)  hand {s.n_hand}"
                                      f" ({s.hand_hz:.1f} Hz)  contacts {s.n_contacts}  dropped {s.dropped_frames}"
                                      f"  bad {s.bridge.n_bad}  backlog {s.backlog}", highlight=False)
                result = rec.run(on_status=line)
        finally:
            for sig, handler in prev.items():
                signal.signal(sig, handler)
        b = result.bridge
        console.print(
            f"{result.trial}: {result.n_frames} frames ({result.frame_hz:.1f} Hz), {result.n_hand} hand samples"
            f" ({result.hand_hz:.1f} Hz) in {result.duration_s:.1f} s; ended by {result.ended_by};"
            f" dropped frames {result.dropped_frames}; bad bridge messages {b.n_bad}"
            + (f" ({', '.join(f'{k} {v}' for k, v in b.bad.items() if v)})" if b.n_bad else ""),
            highlight=False,
        )
        for w in result.warnings:
            console.print(f"[yellow]warning:[/] {w}")
