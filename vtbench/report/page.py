"""The report page a person reads (``index.html``), laid out like the paper: Table 3 with trials
as rows and estimators as columns (mean ± std, the best cell of each row marked), the phase
table pivoted the same way, one summary figure of the error per estimator and trial at the top,
and each trial's Fig. 5 linked from its row. Built from the long-format tables of
:mod:`vtbench.report.tables` (which stay the CSV/Markdown/LaTeX outputs)."""

from __future__ import annotations

import html
import time
from pathlib import Path
from typing import Any
from urllib.parse import quote

import numpy as np
import pandas as pd

from vtbench.evaluation import registry
from vtbench.report.figures import save_figure, style

CSS = (
    "body{font-family:system-ui,sans-serif;max-width:1200px;margin:auto;padding:1em;color:#222}"
    "h1{margin-bottom:.2em}h2{margin-top:1.6em;border-bottom:1px solid #ccc;padding-bottom:.2em}"
    "p.note{color:#555;font-size:13px;margin-top:.3em}"
    "table.t{border-collapse:collapse;font-size:13px;margin:.5em 0 .3em}"
    "table.t td,table.t th{padding:3px 6px;border-bottom:1px solid #ddd;text-align:right;white-space:nowrap}"
    "div.w{overflow-x:auto;max-width:100%}"
    "table.t th{background:#f4f4f4}table.t td.k,table.t th.k{text-align:left}"
    "table.t tr.sep td{border-top:2px solid #999}"
    "td.best{font-weight:bold;background:#e3f2e3}"
    "img{max-width:100%;border:1px solid #eee}nav a{margin-right:1em}"
)


def _num(v: Any, nd: int = 2) -> str:
    return "-" if v is None or not np.isfinite(float(v)) else f"{float(v):.{nd}f}"


def _best(values: dict[str, float]) -> set[str]:
    """Estimators whose value is the smallest finite one of the row (ties all marked)."""
    fin = {k: v for k, v in values.items() if v is not None and np.isfinite(v)}
    if len(fin) < 2:
        return set()
    m = min(fin.values())
    return {k for k, v in fin.items() if np.isclose(v, m, rtol=0, atol=5e-3)}


def fig_anchor(trial_id: str) -> str:
    return "fig5-" + "".join(c if c.isalnum() or c in "-_" else "-" for c in str(trial_id))


def _head(lead: tuple[str, ...], ests: list[str]) -> str:
    return ("<tr>" + "".join(f"<th class='k'>{c}</th>" for c in lead)
            + "".join(f"<th>{html.escape(e)}</th>" for e in ests) + "</tr>")


def _cell(text: str, best: bool) -> str:
    return f"<td class='best'>{text}</td>" if best else f"<td>{text}</td>"


def table3_pivot_html(t3: pd.DataFrame, fig_links: dict[str, str] | None = None) -> str:
    """Table 3 as in the paper: one row per object/trial, per estimator position (cm) and
    orientation (deg) as mean ± std; the smallest mean of each quantity in a row is marked."""
    ests = registry.ordered(t3["estimator"].unique())
    head1 = "<tr><th class='k' rowspan='2'>object</th><th class='k' rowspan='2'>trial</th>" + "".join(
        f"<th colspan='2'>{html.escape(e)}</th>" for e in ests) + ("<th rowspan='2'>plot</th>" if fig_links else "") + "</tr>"
    head2 = "<tr>" + "<th>pos. cm</th><th>orient. °</th>" * len(ests) + "</tr>"
    rows = []
    for (obj, trial), g in t3.groupby(["object", "trial"], sort=False):
        by = {r.estimator: r for r in g.itertuples()}
        bp = _best({e: by[e].pos_mean_cm for e in by})
        br = _best({e: by[e].rot_mean_deg for e in by})
        cells = []
        for e in ests:
            r = by.get(e)
            if r is None:
                cells += ["<td>-</td>", "<td>-</td>"]
                continue
            cells.append(_cell(f"{_num(r.pos_mean_cm)} ± {_num(r.pos_std_cm)}", e in bp))
            cells.append(_cell(f"{_num(r.rot_mean_deg)} ± {_num(r.rot_std_deg)}", e in br))
        link = ""
        if fig_links is not None:
            href = fig_links.get(str(trial))
            link = f"<td><a href='{html.escape(href)}'>Fig. 5</a></td>" if href else "<td>-</td>"
        rows.append(f"<tr><td class='k'>{html.escape(str(obj))}</td><td class='k'>{html.escape(str(trial))}</td>"
                    + "".join(cells) + link + "</tr>")
    return "<div class='w'><table class='t table3'>" + head1 + head2 + "".join(rows) + "</table></div>"


def phase_pivot_html(ph: pd.DataFrame, by: str = "phase") -> str:
    """Per-phase (or per-``by`` window) mean errors: one row per trial and phase, per estimator
    ``pos cm / rot °`` and the share of ground-truth frames it had a pose for; the smallest
    position error marked."""
    if ph.empty:
        return f"<p>no {by}s</p>"
    ests = registry.ordered(ph["estimator"].unique())
    head = _head(("object", "trial", by), ests)
    table_cls = "phases" if by == "phase" else f"{by}s"
    rows = []
    for (obj, trial), g in ph.groupby(["object", "trial"], sort=False):
        first = True
        for phase, gp in g.groupby(by, sort=False):
            cell_of = {r.estimator: r for r in gp.itertuples()}
            bp = _best({e: cell_of[e].pos_mean_cm for e in cell_of})
            cells = []
            for e in ests:
                r = cell_of.get(e)
                if r is None or not r.n_frames:
                    cells.append("<td>-</td>")
                    continue
                cov = f" <small>({r.coverage * 100:.0f}%)</small>" if np.isfinite(r.coverage) and r.coverage < 0.995 else ""
                cells.append(_cell(f"{_num(r.pos_mean_cm)} cm / {_num(r.rot_mean_deg)}°{cov}", e in bp))
            cls = " class='sep'" if first else ""
            rows.append(f"<tr{cls}><td class='k'>{html.escape(str(obj)) if first else ''}</td>"
                        f"<td class='k'>{html.escape(str(trial)) if first else ''}</td>"
                        f"<td class='k'>{html.escape(str(phase))}</td>" + "".join(cells) + "</tr>")
            first = False
    return f"<table class='t {table_cls}'>" + head + "".join(rows) + "</table>"


def nees_pivot_html(ne: pd.DataFrame) -> str:
    """Mean NEES per trial and estimator (6 is consistent), with the share inside the 95% band."""
    if ne.empty:
        return "<p>no covariances to check</p>"
    ests = registry.ordered(ne["estimator"].unique())
    head = _head(("object", "trial"), ests)
    rows = []
    for (obj, trial), g in ne.groupby(["object", "trial"], sort=False):
        by = {r.estimator: r for r in g.itertuples()}
        cells = []
        for e in ests:
            r = by.get(e)
            cells.append("<td>-</td>" if r is None or not r.n_frames else
                         f"<td>{_num(r.mean_nees, 1)} <small>({_num(r.in_95pct * 100, 0)}% in 95% band)</small></td>")
        rows.append(f"<tr><td class='k'>{html.escape(str(obj))}</td><td class='k'>{html.escape(str(trial))}</td>"
                    + "".join(cells) + "</tr>")
    return "<table class='t nees'>" + head + "".join(rows) + "</table>"


def nees_window_pivot_html(nw: pd.DataFrame) -> str:
    """Mean NEES per trial and window (rows) and estimator (columns) with the 95 % band of the
    mean (and, ``eff``, the band for the effective number of independent frames); a mean
    inside the (naive) band is marked."""
    if nw.empty:
        return "<p>no covariances to check</p>"
    ests = registry.ordered(nw["estimator"].unique())
    rows = []
    for (obj, trial), g in nw.groupby(["object", "trial"], sort=False):
        first = True
        for win, gw in g.groupby("window", sort=False):
            by = {r.estimator: r for r in gw.itertuples()}
            cells = [("<td>-</td>" if e not in by else
                      _cell(f"{_num(by[e].mean_nees, 1)} <small>[{_num(by[e].band_lo, 1)}, {_num(by[e].band_hi, 1)}]"
                            + (f" eff [{_num(by[e].band_eff_lo, 1)}, {_num(by[e].band_eff_hi, 1)}]"
                               if hasattr(by[e], "band_eff_lo") else "")
                            + "</small>", bool(by[e].in_band))) for e in ests]
            cls = " class='sep'" if first else ""
            rows.append(f"<tr{cls}><td class='k'>{html.escape(str(obj)) if first else ''}</td>"
                        f"<td class='k'>{html.escape(str(trial)) if first else ''}</td>"
                        f"<td class='k'>{html.escape(str(win))}</td>" + "".join(cells) + "</tr>")
            first = False
    return "<table class='t nees_windows'>" + _head(("object", "trial", "window"), ests) + "".join(rows) + "</table>"


def _plain_html(df: pd.DataFrame) -> str:
    return df.to_html(index=False, float_format=lambda v: f"{v:.2f}", na_rep="-", border=0, classes="t")


def summary_figure(t3: pd.DataFrame, out_dir: Path) -> list[Path]:
    """One figure of the error per estimator and trial: grouped bars of the mean position (cm)
    and orientation (deg) error with ±1 std whiskers, estimators in the paper's colours.
    Writes ``summary.png`` and ``summary.pdf`` in ``out_dir``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ests = registry.ordered(t3["estimator"].unique())
    keys = list(dict.fromkeys(zip(t3["object"], t3["trial"])))
    n, m = len(keys), max(len(ests), 1)
    width = 0.8 / m
    fig, axes = plt.subplots(1, 2, figsize=(min(16.0, max(7.0, 1.2 + 1.1 * n * 2)), 3.4), constrained_layout=True)
    x = np.arange(n)
    for ax, (mean, std, unit, title) in zip(axes, (("pos_mean_cm", "pos_std_cm", "cm", "position error"),
                                                   ("rot_mean_deg", "rot_std_deg", "deg", "orientation error"))):
        for j, e in enumerate(ests):
            sub = t3[t3["estimator"] == e].set_index(["object", "trial"])
            y = np.array([sub[mean].get(k, np.nan) for k in keys], dtype=float)
            s = np.array([sub[std].get(k, np.nan) for k in keys], dtype=float)
            st = style(e)
            ax.bar(x - 0.4 + width * (j + 0.5), y, width, yerr=s, capsize=2, color=st.get("color", f"C{j}"),
                   label=st.get("label", e), error_kw={"lw": 0.8})
        ax.set_xticks(x, [f"{o}\n{t}" for o, t in keys], fontsize=7)
        ax.set_ylabel(unit, fontsize=8)
        ax.set_title(f"{title} (mean ± std)", fontsize=9)
        ax.tick_params(labelsize=7)
        ax.grid(axis="y", alpha=0.3, lw=0.5)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=len(ests), fontsize=7, frameon=False)
    paths = save_figure(fig, out_dir, "summary", dpi=150)
    plt.close(fig)
    return paths


def render_page(rep: Any, title: str) -> str:  # rep: vtbench.report.build.Report
    """The HTML text of ``index.html`` (every link relative to the report folder)."""
    out = rep.out_dir
    figs = {p.stem.removeprefix("fig5_"): p for p in rep.figures}
    fig_links = {t: f"#{fig_anchor(t)}" for t in figs} if figs else None
    n_trials = rep.table2.shape[0]
    # a file's link: percent-encoded (a trial id may hold '#', '%' or '?', which a URL reads as syntax)
    rel = lambda p: html.escape(quote(Path(p).relative_to(out).as_posix()))  # noqa: E731
    parts = [
        f"<!doctype html><html lang='en'><head><meta charset='utf-8'><title>{html.escape(title)}</title>",
        f"<style>{CSS}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
        f"<p class='note'>Generated {time.strftime('%Y-%m-%d %H:%M:%S')} from {n_trials} trial(s). Errors of "
        "<code>T_wrist_object</code> against the AprilTag ground truth: position in cm, orientation in degrees; "
        "vision and the fusions over the whole grasping action, tactile only while in contact (as in the paper). "
        "Bold green: the smallest error of the row.</p>",
        "<nav><a href='#table3'>Table 3</a><a href='#phases'>phases</a><a href='#table2'>Table 2</a>"
        "<a href='#nees'>NEES</a>" + ("<a href='#truth'>vs truth</a>" if rep.truth_table3 is not None else "")
        + ("<a href='#figures'>Fig. 5</a>" if figs else "") + "</nav>",
    ]
    warns = getattr(rep, "warnings", None)
    if warns:  # what eval said of the inputs and of estimators without a pose, before any table
        parts += ["<h2 id='warnings'>Warnings</h2><ul>"] + [
            f"<li><b>{html.escape(t)}</b>: {html.escape(w)}</li>" for t, w in warns] + ["</ul>"]
    if rep.summary_figure is not None:
        parts += ["<h2 id='summary'>Error per estimator and trial</h2>",
                  f"<a href='{rel(rep.summary_figure.with_suffix('.pdf'))}'><img src='{rel(rep.summary_figure)}' "
                  "alt='mean position and orientation error per estimator and trial'></a>"]
    parts += [
        "<h2 id='table3'>Table 3: mean ± standard deviation of the pose errors</h2>",
        table3_pivot_html(rep.table3, fig_links),
        "<p class='note'>Files: <a href='table3.csv'>table3.csv</a> (long format, with frame and run counts), "
        "<a href='table3.md'>.md</a>, <a href='table3.tex'>.tex</a>.</p>",
        "<h2 id='phases'>Errors per grasp phase (mean position / orientation error)</h2>",
        phase_pivot_html(rep.phases),
        "<p class='note'>Pre-grasp: before the first contact; grasp: until the open command; release: after it. "
        "In brackets: the share of ground-truth frames with a pose, where below 100%. "
        "<a href='phases.csv'>phases.csv</a>.</p>",
        "<h2 id='table2'>Table 2: error of the initial visual estimate</h2>", _plain_html(rep.table2),
        "<p class='note'><a href='table2.csv'>table2.csv</a>, <a href='table2.md'>.md</a>, "
        "<a href='table2.tex'>.tex</a>.</p>",
        "<h2 id='nees'>Consistency of the covariances (mean NEES against the ground truth; 6 is consistent)</h2>",
        nees_pivot_html(rep.nees), "<p class='note'><a href='nees.csv'>nees.csv</a>.</p>",
    ]
    same = getattr(rep, "same_frames", None)
    if same is not None and not same.empty:
        parts += ["<h2 id='same'>Estimators on the same frames (mean position / orientation error)</h2>",
                  phase_pivot_html(same, by="window"),
                  "<p class='note'>Windows: the whole trial, each phase, and <i>common</i>: the frames where every "
                  "estimator has a pose. <a href='same_frames.csv'>same_frames.csv</a>.</p>"]
    nees_ph = getattr(rep, "nees_phases", None)
    if nees_ph is not None and not nees_ph.empty:
        parts += ["<h2 id='nees-windows'>NEES per window, with the 95 % band of the mean "
                  "(chi2.ppf([.025, .975], 6n) / n)</h2>", nees_window_pivot_html(nees_ph),
                  "<p class='note'>Marked: the mean lies inside its band. <a href='nees_phases.csv'>nees_phases.csv"
                  "</a>.</p>"]
    if rep.truth_table3 is not None:
        parts += ["<h2 id='truth'>Table 3 against the synthetic rig's exact truth</h2>",
                  table3_pivot_html(rep.truth_table3),
                  "<p class='note'><a href='table3_vs_truth.csv'>table3_vs_truth.csv</a>.</p>"]
    if rep.annotate_truth:
        parts += ["<h2>Ground truth (AprilTags) against the synthetic rig's exact truth</h2>",
                  _plain_html(pd.DataFrame(rep.annotate_truth))]
    if figs:
        parts.append("<h2 id='figures'>Fig. 5: displacement and orientation error over time, per trial</h2>")
        for t, p in figs.items():
            parts.append(f"<h3 id='{fig_anchor(t)}'>{html.escape(t)}</h3>"
                         f"<a href='{rel(p.with_suffix('.pdf'))}'><img src='{rel(p)}' alt='Fig. 5 of {html.escape(t)}'></a>")
    parts.append("<p class='note'>YCB object models (where used) are CC BY 4.0, Calli et al., "
                 "The YCB object and model set.</p>")
    parts.append("</body></html>")
    return "\n".join(parts)
