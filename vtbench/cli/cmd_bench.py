"""`vtbench bench`: benchmark the estimators, renderer and eval; prints figures with baselines."""

from __future__ import annotations

import os
from pathlib import Path

import typer

THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS")


def register(app: typer.Typer) -> None:
    @app.command("bench", help="Benchmark the particle filter (per signed-distance backend), vision, renderer and "
                 "eval in one run on one core, each figure with its baseline; --json FILE saves the figures.")
    def bench_cmd(
        json_path: Path | None = typer.Option(None, "--json", help="Write the figures to this JSON file."),
        quick: bool = typer.Option(False, "--quick", help="Fast smoke run (small N, few frames, 4 s trial)."),
        only: str | None = typer.Option(None, "--only", help="Comma list of sections: pf, vision, render, eval, "
                                        "hand, objects, bop, record, sim, annotate (default all); memory (peak RSS of "
                                        "eval on the trial and on one 10x as long) only when named."),
        duration: float = typer.Option(30.0, "--duration", help="Length of the synthetic eval trial (s)."),
        trial: Path | None = typer.Option(None, "--trial", help="Measure eval on (a copy of) this trial instead."),
        seed: int = typer.Option(0, "--seed", min=0),
        no_pin: bool = typer.Option(False, "--no-pin", help="Do not pin the process to one CPU."),
    ) -> None:
        # one BLAS/OpenMP thread: only effective if numpy is not loaded yet (it is not in the CLI)
        for var in THREAD_ENV:
            os.environ.setdefault(var, "1")
        from rich.console import Console

        from vtbench.bench.run import parse_sections, run_bench
        from vtbench.io import atomic
        from vtbench.io.trial import load_trial

        sections = parse_sections(only)
        from vtbench.sim.scenario import check_duration

        check_duration(duration)  # here, not in the eval section after the others ran
        if json_path is not None:
            atomic.check_writable_file(json_path, "--json")  # before measuring anything
        if trial is not None:
            load_trial(trial)  # a bad --trial is bad input, not an "unavailable" section
        err = Console(stderr=True)
        with err.status("bench") as status:
            res = run_bench(quick=quick, sections=sections, pin=not no_pin, seed=seed, duration_s=duration,
                            trial=trial, progress=lambda msg: status.update(f"bench: {msg}"))
        print_result(res)
        if json_path is not None:
            atomic.write_json(json_path, res.to_json())
            typer.echo(f"wrote {json_path}")


def _fmt(x: float | None) -> str:
    if x is None:
        return "-"
    a = abs(x)
    return f"{x:.3g}" if a < 10 else f"{x:.1f}" if a < 1000 else f"{x:,.0f}"


def print_result(res) -> None:  # res: vtbench.bench.run.BenchResult
    from rich.console import Console
    from rich.table import Table

    from vtbench.bench.run import BACKENDS, TARGETS, target_met

    con = Console()
    f = res.figures
    m = res.machine
    con.print(f"[bold]vtbench bench[/bold] {'(quick smoke run: not figures to quote) ' if res.settings['quick'] else ''}"
              f"on {m.get('cpu_model')} ({m.get('cpus_allowed')} CPUs allowed), measured on "
              f"{'one pinned core' if res.settings['pin_one_core'] else 'unpinned'}; load "
              f"{m.get('loadavg_1_5_15')} -> {m.get('loadavg_1_5_15_end')}; commit "
              f"{(m.get('git_commit') or '?')[:10]}{' (dirty)' if m.get('git_dirty') else ''}")

    ns = sorted({int(k.split(".")[2]) for k in f if k.startswith("pf.") and k.split(".")[1] in BACKENDS
                 and len(k.split(".")) == 3})
    if ns:
        t = Table(title="particle filter steps/s (ratio to fcl in the same run)")
        t.add_column("N", justify="right")
        for b in BACKENDS:
            t.add_column(b, justify="right")
        for n in ns:
            cells = []
            for b in BACKENDS:
                v, r = f.get(f"pf.{b}.{n}"), f.get(f"pf.{b}.{n}.ratio_to_fcl")
                cells.append("-" if v is None else f"{_fmt(v)}" + ("" if b == "fcl" or r is None else f" (x{r:.1f})"))
            t.add_row(str(n), *cells)
        con.print(t)

    t = Table(title="headline figures")
    t.add_column("figure")
    t.add_column("value", justify="right")
    t.add_column("baseline (same run)")
    t.add_column("target")
    targets = {k: (txt, target_met(f, k)) for k, _, _, txt in TARGETS}

    def tgt(key: str) -> str:
        if key not in targets:
            return ""
        txt, ok = targets[key]
        return f"{txt}: " + ("[green]met[/green]" if ok else "[red]not met[/red]" if ok is False else "n/a")

    def row(label: str, key: str, baseline: str = "") -> None:
        if key in f:
            t.add_row(label, _fmt(f[key]), baseline, tgt(key))

    row("PF steps/s, N=1000, grid", "pf.grid.1000",
        f"fcl {_fmt(f.get('pf.fcl.1000'))} steps/s" if "pf.fcl.1000" in f else "")
    for n in (1000, 10000):
        row(f"PF CPU steps/s, N={n}, grid (fused)", f"pf.grid.{n}.cpu",
            f"generic path {_fmt(f.get(f'pf.grid-generic.{n}.cpu'))}" if f"pf.grid-generic.{n}.cpu" in f else "")
    row("vision detection ms (640x480)", "vision.detect_ms",
        f"in an ROI: {_fmt(f.get('vision.detect_roi_ms'))} ms" if "vision.detect_roi_ms" in f else "")
    row("vision tracking frames/s (640x480)", "vision.track_fps",
        f"DIS medium: {_fmt(f.get('vision.track_medium_fps'))} fps" if "vision.track_medium_fps" in f else "")
    row("render frames/s (16k tris, 640x480)", "render_fps",
        f"full frame {_fmt(f.get('render.baseline_full_frame_fps'))} fps, rebuild "
        f"{_fmt(f.get('render.baseline_rebuild_fps'))} fps" if "render_fps" in f else "")
    row("render 12-body scene frames/s", "render.scene12_fps")
    row("eval real-time factor (all estimators)", "eval_rtf",
        f"{_fmt(f.get('eval.duration_s'))} s trial; CPU time: {_fmt(f.get('eval_rtf_cpu'))}")
    for k in sorted(k for k in f if k.startswith("eval_rtf.")):
        cpu = f.get("eval_rtf_cpu." + k.split(".", 1)[1])
        row(f"  eval RTF: {k.split('.', 1)[1]}", k, "" if cpu is None else f"CPU time: {_fmt(cpu)}")
    row("eval CPU real-time factor (all estimators)", "eval_rtf_cpu")
    row("annotation CPU real-time factor", "eval_rtf_cpu.annotate",
        f"whole-frame search: {_fmt(f.get('eval_rtf_cpu.annotate_baseline'))}"
        if "eval_rtf_cpu.annotate_baseline" in f else "")
    row("peak RSS MB", "peak_rss_mb")
    con.print(t)

    shown = {"pf.", "render_fps", "eval_rtf", "peak_rss_mb"}
    rest = {k: v for k, v in f.items() if not any(k.startswith(s) for s in shown)
            and k not in ("vision.detect_ms", "vision.track_fps")}
    if rest:
        t = Table(title="other figures")
        t.add_column("figure")
        t.add_column("value", justify="right")
        for k in sorted(rest):
            t.add_row(k, _fmt(rest[k]))
        con.print(t)
    for name, note in res.notes.items():
        con.print(f"[dim]{name}: {note}[/dim]")
    for name, why in res.unavailable.items():
        con.print(f"[yellow]unavailable[/yellow] {name}: {why}")

