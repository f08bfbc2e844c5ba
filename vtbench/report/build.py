"""Write a report folder: Tables 2 and 3 (Markdown, LaTeX, CSV), per-phase and NEES tables,
a Fig. 5 per trial, and an ``index.html`` that shows them together (openable from disk)."""

from __future__ import annotations

import html
import time
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from vtbench.errors import VtbenchError
from vtbench.io import atomic
from vtbench.report import consistency as cs
from vtbench.report import tables as tb
from vtbench.report.figures import fig5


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


def _csv(path: Path, df: pd.DataFrame) -> None:
    atomic.write_with(path, lambda p: df.to_csv(p, index=False, float_format="%.4f"))


def build_report(trial_dirs: list[Path], out_dir: Path, *, figures: bool = True, title: str = "vtbench report") -> Report:
    trials = tb.load_evaluated(trial_dirs)
    out_dir.mkdir(parents=True, exist_ok=True)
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

    rep = Report(out_dir, t3, t2, ph, ne, t3_truth, same, nees_ph, annotate_truth=annot)
    if figures:
        for et in trials:
            rep.figures += [p for p in fig5(et, out_dir / "figures") if p.suffix == ".png"]
    atomic.write_text(out_dir / "index.html", _html(rep, title))
    return rep


def _df_html(df: pd.DataFrame) -> str:
    return df.to_html(index=False, float_format=lambda v: f"{v:.2f}", na_rep="-", border=0, classes="t")


def _html(rep: Report, title: str) -> str:
    t3 = rep.table3.copy()
    parts = [
        f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>",
        "<style>body{font-family:sans-serif;max-width:1200px;margin:auto;padding:1em}"
        "table.t{border-collapse:collapse;font-size:13px;margin-bottom:1.5em}"
        "table.t td,table.t th{padding:3px 8px;border-bottom:1px solid #ddd;text-align:right}"
        "img{max-width:100%;border:1px solid #eee}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
        f"<p>Generated {time.strftime('%Y-%m-%d %H:%M:%S')} from {rep.table2.shape[0]} trial(s). "
        "Errors against the AprilTag ground truth: position in cm, orientation in degrees; vision and "
        "fusion over the whole grasping action, tactile only while in contact (as in the paper). "
        "Files: <a href='table3.csv'>table3.csv</a>, <a href='table3.md'>.md</a>, "
        "<a href='table3.tex'>.tex</a>; <a href='table2.csv'>table2.csv</a>.</p>",
        "<h2>Table 3: mean and standard deviation of the pose errors</h2>", _df_html(t3),
        "<h2>Table 2: error of the initial visual estimate</h2>", _df_html(rep.table2),
        "<h2>Errors per grasp phase</h2>", _df_html(rep.phases),
        "<h2>Consistency of the covariances (NEES vs ground truth; 6 is consistent)</h2>", _df_html(rep.nees),
    ]
    if rep.same_frames is not None:
        parts += ["<h2>Estimators on the same frames (whole trial, each phase, and <i>common</i>: the frames "
                  "where all have a pose)</h2>", _df_html(rep.same_frames)]
    if rep.nees_phases is not None:
        parts += ["<h2>NEES per phase with the 95 % band of the mean (chi2.ppf([.025, .975], 6n) / n)</h2>",
                  _df_html(rep.nees_phases)]
    if rep.truth_table3 is not None:
        parts += ["<h2>Table 3 against the synthetic rig's exact truth</h2>", _df_html(rep.truth_table3)]
    if rep.annotate_truth:
        parts += ["<h2>Ground truth (AprilTags) against the synthetic rig's exact truth</h2>",
                  _df_html(pd.DataFrame(rep.annotate_truth))]
    for p in rep.figures:
        rel = p.relative_to(rep.out_dir)
        parts.append(f"<h3>Fig. 5: {html.escape(p.stem.removeprefix('fig5_'))}</h3>"
                     f"<a href='{rel.with_suffix('.pdf')}'><img src='{rel}'></a>")
    parts.append("<p>YCB object models (where used) are CC BY 4.0, Calli et al., The YCB object and model set.</p>")
    parts.append("</body></html>")
    return "\n".join(parts)


def compare_reports(new_dir: Path, old_dir: Path) -> pd.DataFrame:
    for d in (new_dir, old_dir):
        if not (d / "table3.csv").is_file():
            raise VtbenchError("no table3.csv in this report folder", d)
    return tb.compare_table3(pd.read_csv(new_dir / "table3.csv"), pd.read_csv(old_dir / "table3.csv"))
