"""Write a report folder: Tables 2 and 3 (Markdown, LaTeX, CSV), per-phase and NEES tables,
a Fig. 5 per trial, a summary figure, and an ``index.html`` that shows them together in the
paper's layout (:mod:`vtbench.report.page`; openable from disk)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from vtbench.errors import VtbenchError
from vtbench.io import atomic
from vtbench.report import consistency as cs
from vtbench.report import tables as tb
from vtbench.report.figures import fig5
from vtbench.report.page import render_page, summary_figure


@dataclass
class Report:
    out_dir: Path
    table3: pd.DataFrame
    table2: pd.DataFrame
    phases: pd.DataFrame
    nees: pd.DataFrame
    truth_table3: pd.DataFrame | None
    same_frames: pd.DataFrame | None = None
    nees_phases: pd.DataFrame | None = None
    figures: list[Path] = field(default_factory=list)
    annotate_truth: list[dict] = field(default_factory=list)
    summary_figure: Path | None = None  # figures/summary.png
    warnings: list[tuple[str, str]] = field(default_factory=list)  # (trial id, line) from each metrics.json


def _csv(path: Path, df: pd.DataFrame) -> None:
    atomic.write_with(path, lambda p: df.to_csv(p, index=False, float_format="%.4f"))


def build_report(trial_dirs: list[Path], out_dir: Path, *, figures: bool = True, title: str = "vtbench report") -> Report:
    """Write the report into ``out_dir`` (other files there are left alone). Everything is
    built in a staging folder beside it and moved in only once all of it is written, so a
    failure on the way leaves ``out_dir`` as it was."""
    import shutil
    import tempfile

    trials = tb.load_evaluated(trial_dirs)
    out_dir = Path(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.partial-", dir=out_dir.parent))
    try:
        rep = _write_report(trials, stage, figures=figures, title=title)
        out_dir.mkdir(exist_ok=True)
        for src in sorted(stage.rglob("*")):
            if src.is_file():
                dst = out_dir / src.relative_to(stage)
                dst.parent.mkdir(parents=True, exist_ok=True)
                src.replace(dst)  # same filesystem: each file replaced atomically
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    moved = lambda q: out_dir / q.relative_to(stage)  # noqa: E731
    rep.out_dir, rep.figures = out_dir, [moved(q) for q in rep.figures]
    rep.summary_figure = moved(rep.summary_figure) if rep.summary_figure is not None else None
    return rep


def _write_report(trials: list, out_dir: Path, *, figures: bool, title: str) -> Report:
    t3 = tb.table3(trials)
    t2 = tb.table2(trials)
    ph = tb.phase_table(trials)
    ne = tb.nees_table(trials)
    has_truth = any(et.trial.has_truth for et in trials)
    t3_truth = tb.table3([et for et in trials if et.trial.has_truth], reference="truth") if has_truth else None
    ref = "truth" if has_truth else "gt"
    same = cs.same_frames_table(trials, ref)
    nees_ph = cs.nees_table(trials, ref)
    _csv(out_dir / "same_frames.csv", same)
    atomic.write_text(out_dir / "same_frames.md", tb.simple_markdown(same))
    _csv(out_dir / "nees_phases.csv", nees_ph)
    atomic.write_text(out_dir / "nees_phases.md", tb.simple_markdown(nees_ph))

    _csv(out_dir / "table3.csv", t3)
    atomic.write_text(out_dir / "table3.md", tb.table3_markdown(t3))
    atomic.write_text(out_dir / "table3.tex", tb.table3_latex(t3))
    _csv(out_dir / "table2.csv", t2)
    atomic.write_text(out_dir / "table2.md", tb.simple_markdown(t2))
    atomic.write_text(out_dir / "table2.tex", tb.simple_latex(t2))
    _csv(out_dir / "phases.csv", ph)
    atomic.write_text(out_dir / "phases.md", tb.simple_markdown(ph))
    _csv(out_dir / "nees.csv", ne)
    atomic.write_text(out_dir / "nees.md", tb.simple_markdown(ne))
    if t3_truth is not None:
        _csv(out_dir / "table3_vs_truth.csv", t3_truth)
        atomic.write_text(out_dir / "table3_vs_truth.md", tb.table3_markdown(t3_truth))

    annot = []
    for et in trials:
        s = et.ctx.store.groundtruth_summary()
        if s:
            te = s.get("truth_error")
            if te:
                annot.append({"trial": et.trial.trial_id, **te})

    warns = [(et.trial.trial_id, str(w)) for et in trials for w in et.metrics.get("warnings") or []]
    rep = Report(out_dir, t3, t2, ph, ne, t3_truth, same, nees_ph, annotate_truth=annot, warnings=warns)
    if figures:
        rep.summary_figure = next(p for p in summary_figure(t3, out_dir / "figures") if p.suffix == ".png")
        for et in trials:
            rep.figures += [p for p in fig5(et, out_dir / "figures") if p.suffix == ".png"]
    atomic.write_text(out_dir / "index.html", render_page(rep, title))
    return rep


def read_table3(report_dir: Path) -> pd.DataFrame:
    """The ``table3.csv`` of the report folder ``report_dir`` (an earlier report, for
    ``--compare``), checked: every column of :data:`~vtbench.report.tables.TABLE3_COLUMNS` there,
    numbers where numbers belong; a VtbenchError naming the file otherwise."""
    path = report_dir / "table3.csv"
    if not path.is_file():
        raise VtbenchError("no table3.csv in this report folder", report_dir)
    try:
        df = pd.read_csv(path)
    except (ValueError, UnicodeDecodeError) as e:  # pandas' ParserError and EmptyDataError are ValueErrors
        raise VtbenchError(f"not a report's table: {' '.join(str(e).split())[:120]}", path) from None
    missing = [c for c in tb.TABLE3_COLUMNS if c not in df.columns]
    if missing:
        raise VtbenchError(f"lacks the columns {missing[:5]} of a vtbench report's Table 3: give a folder written by"
                           " `vtbench report`", path)
    for c in tb.TABLE3_COLUMNS[3:]:
        bad = pd.to_numeric(df[c], errors="coerce").isna() & df[c].notna()
        if bad.any():
            i = int(np.flatnonzero(bad.to_numpy())[0])
            raise VtbenchError(f"column {c!r} has {str(df[c].iloc[i])[:40]!r} at data row {i + 1}, not a number", path)
        df[c] = pd.to_numeric(df[c], errors="coerce")
    return df


def compare_reports(new_dir: Path, old_dir: Path) -> pd.DataFrame:
    return tb.compare_table3(read_table3(new_dir), read_table3(old_dir))
