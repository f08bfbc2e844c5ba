"""The paper's tables from evaluated trials: Table 3 (errors per estimator), Table 2 (initial
visual estimate), a per-phase breakdown and the fusion's consistency (NEES).

Everything is recomputed from the trials' per-frame files (``derived/errors.csv`` and the
estimates, read through each trial's :class:`~vtbench.io.derived.DerivedStore`), so a table
cell is exactly the summary of the frames it covers. Rows and columns follow the estimator
registry's order (imported estimators last).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy.stats import chi2

from vtbench import metrics
from vtbench.errors import VtbenchError
from vtbench.evaluation import errors as err
from vtbench.evaluation import registry
from vtbench.evaluation.config import stamped_rules
from vtbench.evaluation.context import TrialContext, load_context
from vtbench.hand.events import PHASES
from vtbench.io.derived import DerivedStore
from vtbench.io.trial import Trial, load_trial

TABLE3_COLUMNS = ["object", "trial", "estimator", "pos_mean_cm", "pos_std_cm", "rot_mean_deg", "rot_std_deg",
                  "n_frames", "n_runs"]
TABLE2_COLUMNS = ["object", "trial", "pos_cm", "rot_deg"]


@dataclass
class EvaluatedTrial:
    """An evaluated trial: its context, its metrics and its per-frame errors."""

    ctx: TrialContext
    metrics: dict[str, Any]
    errors: pd.DataFrame

    @property
    def trial(self) -> Trial:
        return self.ctx.trial


def load_evaluated(trial_dirs: list[Path]) -> list[EvaluatedTrial]:
    """The evaluated trials among ``trial_dirs``; an unevaluated one is an error naming it."""
    out = []
    for p in trial_dirs:
        trial = load_trial(p)
        store = DerivedStore.of(trial)
        if not store.has_metrics() or not store.has_errors():
            raise VtbenchError("trial has not been evaluated: run `vtbench eval` on it first", trial.path)
        ctx = load_context(trial)
        metrics = ctx.store.read_metrics()
        stamp = metrics.get("stamp", {})
        if "contact" in stamp and "events" in stamp:  # the rules the metrics were computed with
            ctx = ctx.with_rules(*stamped_rules(stamp["contact"], stamp["events"], trial.meta.hand.contact_threshold,
                                                trial.hand.t_ns))
        errors = ctx.store.read_errors()
        for est in errors["estimator"].unique():  # every stored track reads (a damaged one fails here,
            ctx.store.load_tracks(str(est))      # before the report writes anything)
        out.append(EvaluatedTrial(ctx, metrics, errors))
    if not out:
        raise VtbenchError("no evaluated trials to report on")
    return out


def _ordered(estimators: Iterable[str]) -> list[str]:
    return registry.ordered(estimators)


def table3(trials: list[EvaluatedTrial], reference: str = "gt") -> pd.DataFrame:
    """Mean and std of position (cm) and orientation (deg) error per object, trial and
    estimator, pooled over frames and runs, in each estimator's error window."""
    rows = []
    for et in trials:
        df = et.errors[et.errors["reference"] == reference]
        for est in _ordered(df["estimator"].unique()):
            sub = registry.get(est).in_window(df[df["estimator"] == est])
            s = err.summarize(sub)
            rows.append({
                "object": et.trial.meta.object.name, "trial": et.trial.trial_id, "estimator": est,
                "pos_mean_cm": s["pos_mean_cm"], "pos_std_cm": s["pos_std_cm"],
                "rot_mean_deg": s["rot_mean_deg"], "rot_std_deg": s["rot_std_deg"],
                "n_frames": s["n_frames"], "n_runs": int(sub["run"].nunique()),
            })
    return pd.DataFrame(rows, columns=TABLE3_COLUMNS)


def table2(trials: list[EvaluatedTrial]) -> pd.DataFrame:
    """Error of the initial visual estimate (first vision pose) per trial, averaged over runs."""
    rows = []
    for et in trials:
        init = [d for d in et.metrics.get("initial_detection", []) if d.get("pos_cm") is not None]
        rows.append({
            "object": et.trial.meta.object.name, "trial": et.trial.trial_id,
            "pos_cm": float(np.mean([d["pos_cm"] for d in init])) if init else float("nan"),
            "rot_deg": float(np.mean([d["rot_deg"] for d in init])) if init else float("nan"),
        })
    return pd.DataFrame(rows, columns=TABLE2_COLUMNS)


def phase_table(trials: list[EvaluatedTrial], reference: str = "gt") -> pd.DataFrame:
    """Per-phase (pre-grasp / grasp / release) mean errors per trial and estimator."""
    rows = []
    for et in trials:
        df = et.errors[et.errors["reference"] == reference]
        for est in _ordered(df["estimator"].unique()):
            sub = registry.get(est).in_window(df[df["estimator"] == est])
            for ph in PHASES:
                s = err.summarize(sub[sub["phase"] == ph])
                rows.append({"object": et.trial.meta.object.name, "trial": et.trial.trial_id, "estimator": est,
                             "phase": ph, "pos_mean_cm": s["pos_mean_cm"], "rot_mean_deg": s["rot_mean_deg"],
                             "n_frames": s["n_frames"], "coverage": s["coverage"]})
    return pd.DataFrame(rows)


def nees_table(trials: list[EvaluatedTrial], reference: str = "gt") -> pd.DataFrame:
    """Consistency of the fusions' covariances: mean NEES against the reference (6 for a
    consistent 6-D estimate) and the share of frames inside the two-sided 95% chi-square(6)
    interval. Estimators marked ``nees`` in the registry."""
    lo, hi = chi2.ppf(0.025, 6), chi2.ppf(0.975, 6)
    rows = []
    for et in trials:
        refs = [r for r in et.ctx.references if r.name == reference]
        if not refs:
            continue
        ref_t, ref_T, ok = refs[0].frame_t_ns, refs[0].T_wrist_object, refs[0].ok
        for est in [e.name for e in registry.REGISTRY if e.nees]:
            runs = et.ctx.store.load_tracks(est)
            if not runs:
                continue
            vals = []
            for _, tr_ in runs:
                if len(tr_) == 0:
                    continue
                idx = np.searchsorted(tr_.t_ns, ref_t, side="right") - 1
                good = (idx >= 0) & ok
                idx = np.clip(idx, 0, None)
                good &= tr_.valid[idx]
                if good.any():
                    vals.append(metrics.nees(tr_.T_wrist_object[idx[good]], tr_.cov[idx[good]], ref_T[good]))
            v = np.concatenate(vals) if vals else np.array([])
            v = v[np.isfinite(v)]
            rows.append({"object": et.trial.meta.object.name, "trial": et.trial.trial_id, "estimator": est,
                         "mean_nees": float(v.mean()) if len(v) else float("nan"),
                         "median_nees": float(np.median(v)) if len(v) else float("nan"),
                         "in_95pct": float(((v >= lo) & (v <= hi)).mean()) if len(v) else float("nan"),
                         "n_frames": int(len(v))})
    return pd.DataFrame(rows)


# -- formatting --------------------------------------------------------------------------------


def _fmt(v: float | np.floating | None, nd: int = 2) -> str:
    return "-" if v is None or not np.isfinite(v) else f"{v:.{nd}f}"


def _md(s: object) -> str:
    """``s`` as a Markdown table cell: a ``|`` in it (a trial id may hold one) escaped."""
    return str(s).replace("|", "\\|")


def table3_markdown(t3: pd.DataFrame) -> str:
    """Laid out like the paper's Table 3: one row per object/trial and quantity, mu and sigma
    per estimator."""
    ests = _ordered(t3["estimator"].unique())
    head = "| Object | Trial | | " + " | ".join(f"{e} µ | {e} σ" for e in ests) + " |"
    sep = "|---|---|---|" + "---|---|" * len(ests)
    lines = [head, sep]
    for (obj, trial), g in t3.groupby(["object", "trial"], sort=False):
        by = {r.estimator: r for r in g.itertuples()}
        pos = [f"{_fmt(by[e].pos_mean_cm)} cm | {_fmt(by[e].pos_std_cm)}" if e in by else "- | -" for e in ests]
        rot = [f"{_fmt(by[e].rot_mean_deg)}° | {_fmt(by[e].rot_std_deg)}" if e in by else "- | -" for e in ests]
        lines.append(f"| {_md(obj)} | {_md(trial)} | position | " + " | ".join(pos) + " |")
        lines.append("| | | orientation | " + " | ".join(rot) + " |")
    return "\n".join(lines) + "\n"


def table3_latex(t3: pd.DataFrame) -> str:
    ests = _ordered(t3["estimator"].unique())
    cols = "ll" + "rr" * len(ests)
    out = [r"\begin{tabular}{" + cols + "}", r"\toprule"]
    out.append("Object & Trial & " + " & ".join(rf"\multicolumn{{2}}{{c}}{{{e}}}" for e in ests) + r" \\")
    out.append(" & ".join([""] * 2 + [r"$\mu$ & $\sigma$"] * len(ests)) + r" \\")
    out.append(r"\midrule")
    for (obj, trial), g in t3.groupby(["object", "trial"], sort=False):
        by = {r.estimator: r for r in g.itertuples()}
        pos = [f"{_fmt(by[e].pos_mean_cm)}cm & {_fmt(by[e].pos_std_cm)}" if e in by else "- & -" for e in ests]
        rot = [rf"{_fmt(by[e].rot_mean_deg)}$^\circ$ & {_fmt(by[e].rot_std_deg)}" if e in by else "- & -" for e in ests]
        out.append(f"{latex_escape(obj)} & {latex_escape(trial)} & " + " & ".join(pos) + r" \\")
        out.append(" & & " + " & ".join(rot) + r" \\")
    out += [r"\bottomrule", r"\end{tabular}"]
    return "\n".join(out) + "\n"


def simple_markdown(df: pd.DataFrame, nd: int = 2) -> str:
    head = "| " + " | ".join(df.columns) + " |"
    sep = "|" + "---|" * len(df.columns)
    rows = ["| " + " | ".join(_fmt(v, nd) if isinstance(v, (float, np.floating)) else _md(v) for v in r) + " |"
            for r in df.itertuples(index=False)]
    return "\n".join([head, sep, *rows]) + "\n"


#: LaTeX's special characters and what typesets each as itself (a trial id may hold any of them)
_LATEX_SPECIAL = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
                  "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}",
                  "<": r"\textless{}", ">": r"\textgreater{}"}


def latex_escape(s: object) -> str:
    """``s`` as LaTeX text: its special characters (``& % $ # _ { } ~ ^ \\``) typeset as themselves
    (a trial id ``box #3 & 50%`` would end a table cell and comment out the rest of the row)."""
    return "".join(_LATEX_SPECIAL.get(c, c) for c in str(s))


def simple_latex(df: pd.DataFrame, nd: int = 2) -> str:
    esc = latex_escape
    out = [r"\begin{tabular}{" + "l" * 2 + "r" * (len(df.columns) - 2) + "}", r"\toprule",
           " & ".join(esc(c) for c in df.columns) + r" \\", r"\midrule"]
    for r in df.itertuples(index=False):
        out.append(" & ".join(_fmt(v, nd) if isinstance(v, (float, np.floating)) else esc(v) for v in r) + r" \\")
    out += [r"\bottomrule", r"\end{tabular}"]
    return "\n".join(out) + "\n"


def compare_table3(new: pd.DataFrame, old: pd.DataFrame) -> pd.DataFrame:
    """Change of every Table-3 cell (new - old), matched on object, trial and estimator."""
    key = ["object", "trial", "estimator"]
    m = new.merge(old, on=key, how="outer", suffixes=("", "_old"))
    for c in ("pos_mean_cm", "pos_std_cm", "rot_mean_deg", "rot_std_deg"):
        m[f"d_{c}"] = m[c] - m[f"{c}_old"]
    return m[key + ["pos_mean_cm", "d_pos_mean_cm", "pos_std_cm", "d_pos_std_cm", "rot_mean_deg", "d_rot_mean_deg",
                    "rot_std_deg", "d_rot_std_deg"]]
