"""The paper's tables from evaluated trials: Table 3 (errors per estimator), Table 2 (initial
visual estimate), a per-phase breakdown and the fusion's consistency (NEES).

Everything is recomputed from the trials' per-frame files (``derived/errors.csv`` and the
estimates), so a table cell is exactly the summary of the frames it covers.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from vtbench.errors import VtbenchError
from vtbench.evaluation import errors as err
from vtbench.evaluation.pipeline import ERRORS_FILE, METRICS_FILE
from vtbench.io.trial import Trial, load_trial, read_json

ESTIMATOR_ORDER = ("vision", "tactile", "fusion", "fusion-adaptive", "fusion-smoothed")
TABLE3_COLUMNS = ["object", "trial", "estimator", "pos_mean_cm", "pos_std_cm", "rot_mean_deg", "rot_std_deg",
                  "n_frames", "n_runs"]
TABLE2_COLUMNS = ["object", "trial", "pos_cm", "rot_deg"]


@dataclass
class EvaluatedTrial:
    trial: Trial
    metrics: dict
    errors: pd.DataFrame


def load_evaluated(trial_dirs: list[Path]) -> list[EvaluatedTrial]:
    """The evaluated trials among ``trial_dirs``; an unevaluated one is an error naming it."""
    out = []
    for p in trial_dirs:
        t = load_trial(p)
        mpath = t.derived_dir / METRICS_FILE
        epath = t.derived_dir / ERRORS_FILE
        if not mpath.is_file() or not epath.is_file():
            raise VtbenchError("trial has not been evaluated: run `vtbench eval` on it first", t.path)
        try:
            df = pd.read_csv(epath)
        except (pd.errors.ParserError, pd.errors.EmptyDataError) as e:
            raise VtbenchError(f"cannot parse per-frame errors: {e}", epath) from None
        out.append(EvaluatedTrial(t, read_json(mpath), df))
    if not out:
        raise VtbenchError("no evaluated trials to report on")
    return out


def _ordered(estimators) -> list[str]:
    known = [e for e in ESTIMATOR_ORDER if e in estimators]
    return known + sorted(e for e in estimators if e not in ESTIMATOR_ORDER)


def table3(trials: list[EvaluatedTrial], reference: str = "gt") -> pd.DataFrame:
    """Mean and std of position (cm) and orientation (deg) error per object, trial and
    estimator, pooled over frames and runs, in each estimator's error window."""
    rows = []
    for et in trials:
        df = et.errors[et.errors["reference"] == reference]
        for est in _ordered(df["estimator"].unique()):
            sub = err.window(df[df["estimator"] == est], est)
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
            sub = err.window(df[df["estimator"] == est], est)
            for ph in err.PHASES:
                s = err.summarize(sub[sub["phase"] == ph])
                rows.append({"object": et.trial.meta.object.name, "trial": et.trial.trial_id, "estimator": est,
                             "phase": ph, "pos_mean_cm": s["pos_mean_cm"], "rot_mean_deg": s["rot_mean_deg"],
                             "n_frames": s["n_frames"], "coverage": s["coverage"]})
    return pd.DataFrame(rows)


def nees_table(trials: list[EvaluatedTrial], reference: str = "gt") -> pd.DataFrame:
    """Consistency of the fusions' covariances: mean NEES against the reference (6 for a
    consistent 6-D estimate) and the share of frames inside the two-sided 95% chi-square(6)
    interval."""
    from scipy.stats import chi2

    from vtbench import metrics
    from vtbench.estimates import EstimateTrack
    from vtbench.groundtruth.io import load_groundtruth
    from vtbench.io.trial import load_truth

    lo, hi = chi2.ppf(0.025, 6), chi2.ppf(0.975, 6)
    rows = []
    for et in trials:
        if reference == "truth":
            tr = load_truth(et.trial)
            if tr is None:
                continue
            ref_t, ref_T, ok = tr.frame_t_ns, tr.T_wrist_object, np.ones(len(tr.frame_t_ns), bool)
        else:
            gt = load_groundtruth(et.trial)
            ref_t, ref_T, ok = gt.frame_t_ns, gt.T_wrist_object, gt.ok
        for est in ("fusion", "fusion-adaptive", "tactile"):
            d = et.trial.derived_dir / "estimates" / est
            if not d.is_dir():
                continue
            vals = []
            for f in sorted(d.glob("run_*.csv")):
                tr_ = EstimateTrack.load(f, est)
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


def _fmt(v: float, nd: int = 2) -> str:
    return "-" if v is None or not np.isfinite(v) else f"{v:.{nd}f}"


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
        lines.append(f"| {obj} | {trial} | position | " + " | ".join(pos) + " |")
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
        esc = lambda s: str(s).replace("_", r"\_")  # noqa: E731
        out.append(f"{esc(obj)} & {esc(trial)} & " + " & ".join(pos) + r" \\")
        out.append(" & & " + " & ".join(rot) + r" \\")
    out += [r"\bottomrule", r"\end{tabular}"]
    return "\n".join(out) + "\n"


def simple_markdown(df: pd.DataFrame, nd: int = 2) -> str:
    head = "| " + " | ".join(df.columns) + " |"
    sep = "|" + "---|" * len(df.columns)
    rows = ["| " + " | ".join(_fmt(v, nd) if isinstance(v, (float, np.floating)) else str(v) for v in r) + " |"
            for r in df.itertuples(index=False)]
    return "\n".join([head, sep, *rows]) + "\n"


def simple_latex(df: pd.DataFrame, nd: int = 2) -> str:
    esc = lambda s: str(s).replace("_", r"\_")  # noqa: E731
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
