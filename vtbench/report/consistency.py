"""Estimators on the same frames, and the consistency of their covariances (NEES) per phase.

Both tables come from the per-frame errors (``derived/errors.csv``, column ``nees`` = ``e^T P^-1 e``
of the 6-D tangent error against the reference, with the estimate's own covariance).

- :func:`same_frames_table`: per trial, window (``trial``, each grasp phase, and ``common``:
  the frames where every estimator of the trial has a pose) and estimator, the mean errors over
  the frames of the window where the estimator has a pose, and their coverage. In ``common``
  every estimator is averaged over exactly the same frames (per run).
- :func:`nees_table`: per trial, window and estimator, the mean NEES with the 95 % band of the
  mean of ``n`` independent 6-DOF NEES values, ``chi2.ppf([0.025, 0.975], 6 n) / n``, and the
  share of frames inside the per-frame two-sided 95 % interval ``chi2.ppf([0.025, 0.975], 6)``.
  Frame errors are autocorrelated, so that band of the mean is a strict test; the table also
  gives the band for the effective number of independent frames (:func:`autocorrelation_time`).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from vtbench.evaluation import errors as err
from vtbench.evaluation import registry
from vtbench.hand.events import PHASES

WINDOWS = ("trial", *PHASES, "common")


def _ordered(names) -> list[str]:
    return registry.ordered(names)


def _common_mask(df: pd.DataFrame, estimators: list[str]) -> pd.Series:
    """Per (run, frame): True where every estimator has a pose and the reference exists."""
    ok = df["has_ref"].astype(bool) & df["has_est"].astype(bool)
    piv = pd.DataFrame({"run": df["run"], "frame": df["frame"], "estimator": df["estimator"], "ok": ok})
    wide = piv.pivot_table(index=["run", "frame"], columns="estimator", values="ok", aggfunc="max")
    wide = wide.reindex(columns=estimators).fillna(False).astype(bool)
    return wide.all(axis=1)


def _windows(df: pd.DataFrame, estimators: list[str]) -> dict[str, pd.DataFrame]:
    common = _common_mask(df, estimators)
    keys = pd.MultiIndex.from_arrays([df["run"], df["frame"]])
    in_common = common.reindex(keys).fillna(False).to_numpy(bool)
    out = {"trial": df}
    for ph in PHASES:
        out[ph] = df[df["phase"] == ph]
    out["common"] = df[in_common]
    return out


def same_frames_table(trials, reference: str = "gt") -> pd.DataFrame:  # trials: list[EvaluatedTrial]
    """Mean position (cm) / orientation (deg) error per trial, window and estimator."""
    rows = []
    for et in trials:
        df = et.errors[et.errors["reference"] == reference]
        if df.empty:
            continue
        ests = _ordered(df["estimator"].unique())
        for win, sub in _windows(df, ests).items():
            for est in ests:
                s = err.summarize(sub[sub["estimator"] == est])
                rows.append({"object": et.trial.meta.object.name, "trial": et.trial.trial_id, "window": win,
                             "estimator": est, "pos_mean_cm": s["pos_mean_cm"], "rot_mean_deg": s["rot_mean_deg"],
                             "n_frames": s["n_frames"], "coverage": s["coverage"]})
    return pd.DataFrame(rows, columns=["object", "trial", "window", "estimator", "pos_mean_cm", "rot_mean_deg",
                                       "n_frames", "coverage"])


def nees_band(n: float, dof: int = 6) -> tuple[float, float]:
    """The two-sided 95 % band of the mean of ``n`` independent chi-square(dof) values (``n``
    may be an effective, non-integer number of samples)."""
    from scipy.stats import chi2

    if not n > 0:
        return float("nan"), float("nan")
    lo, hi = chi2.ppf([0.025, 0.975], dof * n) / n
    return float(lo), float(hi)


def autocorrelation_time(x: np.ndarray) -> float:
    """The integrated autocorrelation time ``tau = 1 + 2 sum_k rho_k`` of a series (n,), the sum
    over the lags before the autocorrelation first drops to <= 0 (Geyer's initial positive
    sequence, simplified); 1 for a series too short or constant. ``n / tau`` is the effective
    number of independent samples of its mean."""
    x = np.asarray(x, float)
    n = len(x)
    if n < 3 or np.var(x) <= 0:
        return 1.0
    d = x - x.mean()
    f = np.fft.rfft(d, 2 * n)
    acf = np.fft.irfft(f * np.conj(f))[:n]
    rho = acf / acf[0]
    tau = 1.0
    for k in range(1, n):
        if rho[k] <= 0:
            break
        tau += 2.0 * rho[k]
    return float(min(max(tau, 1.0), n))


def nees_table(trials, reference: str = "gt") -> pd.DataFrame:  # trials: list[EvaluatedTrial]
    """Mean NEES per trial, window and estimator, against its 95 % band; share of frames in
    the per-frame 95 % interval. The band assumes independent frames; ``n_eff`` (the frames
    divided by the NEES series' autocorrelation time, per run, summed) gives the band of the
    mean of ``n_eff`` independent values, ``band_eff_lo``/``band_eff_hi``, the one that holds
    for autocorrelated frames."""
    from scipy.stats import chi2

    f_lo, f_hi = chi2.ppf([0.025, 0.975], 6)
    rows = []
    for et in trials:
        df = et.errors[et.errors["reference"] == reference]
        if df.empty or "nees" not in df:
            continue
        ests = _ordered(df["estimator"].unique())
        for win, sub in _windows(df, ests).items():
            for est in ests:
                e = sub[sub["estimator"] == est].sort_values(["run", "frame"])
                e = e[np.isfinite(e["nees"].to_numpy(float))]
                v = e["nees"].to_numpy(float)
                if len(v) == 0:
                    continue
                lo, hi = nees_band(len(v))
                n_eff = sum(len(g) / autocorrelation_time(g["nees"].to_numpy(float)) for _, g in e.groupby("run"))
                elo, ehi = nees_band(n_eff)
                m = float(v.mean())
                rows.append({"object": et.trial.meta.object.name, "trial": et.trial.trial_id, "window": win,
                             "estimator": est, "mean_nees": m, "band_lo": lo, "band_hi": hi,
                             "in_band": bool(lo <= m <= hi), "n_eff": float(n_eff), "band_eff_lo": elo,
                             "band_eff_hi": ehi, "in_band_eff": bool(elo <= m <= ehi), "median_nees": float(np.median(v)),
                             "frames_in_95pct": float(((v >= f_lo) & (v <= f_hi)).mean()), "n_frames": int(len(v))})
    return pd.DataFrame(rows, columns=["object", "trial", "window", "estimator", "mean_nees", "band_lo", "band_hi",
                                       "in_band", "n_eff", "band_eff_lo", "band_eff_hi", "in_band_eff", "median_nees",
                                       "frames_in_95pct", "n_frames"])

