"""Same-frames and per-phase NEES tables against hand-made per-frame errors."""

from types import SimpleNamespace

import numpy as np
import pandas as pd
from scipy.stats import chi2

from vtbench.report import consistency as cs


def _rows(est, frames, pos_cm, nees, phase="grasp"):
    return pd.DataFrame({"estimator": est, "run": 0, "reference": "truth", "frame": frames, "t_ns": frames,
                         "phase": phase, "has_ref": True, "has_est": ~np.isnan(pos_cm), "pos_err_m": np.asarray(pos_cm) / 100,
                         "rot_err_deg": 1.0, "ex_m": 0.0, "ey_m": 0.0, "ez_m": 0.0, "rx_rad": 0.0, "ry_rad": 0.0,
                         "rz_rad": 0.0, "nees": nees})


def _trial(df):
    return SimpleNamespace(trial=SimpleNamespace(meta=SimpleNamespace(object=SimpleNamespace(name="o")), trial_id="t"),
                           errors=df)


def test_common_window_uses_only_frames_where_all_have_a_pose():
    f = np.arange(4)
    df = pd.concat([_rows("vision", f, [1.0, 1.0, 3.0, 3.0], np.full(4, 6.0)),
                    _rows("tactile", f, [np.nan, np.nan, 1.0, 1.0], np.full(4, 6.0))])
    t = cs.same_frames_table([_trial(df)], "truth")
    get = lambda w, e: t[(t.window == w) & (t.estimator == e)].iloc[0]  # noqa: E731
    assert np.isclose(get("trial", "vision").pos_mean_cm, 2.0)
    assert np.isclose(get("common", "vision").pos_mean_cm, 3.0)  # frames 2, 3 only
    assert get("common", "tactile").n_frames == 2 and np.isclose(get("trial", "tactile").coverage, 0.5)


def test_nees_band_of_the_mean():
    assert np.allclose(cs.nees_band(1), chi2.ppf([0.025, 0.975], 6))
    lo, hi = cs.nees_band(100)
    assert lo < 6 < hi and np.isclose(lo, chi2.ppf(0.025, 600) / 100)
    v = np.full(100, 6.0)
    v[:10] = 40.0  # 10 % of frames outside the per-frame interval
    t = cs.nees_table([_trial(_rows("fusion-adaptive", np.arange(100), np.ones(100), v))], "truth")
    row = t[t.window == "trial"].iloc[0]
    assert np.isclose(row.frames_in_95pct, 0.9) and not row.in_band and np.isclose(row.mean_nees, 9.4)


def test_autocorrelation_time_of_white_and_of_ar1_series():
    """White noise: tau ~ 1; an AR(1) series x_k = a x_(k-1) + e: tau = (1 + a) / (1 - a)."""
    rng = np.random.default_rng(0)
    assert abs(cs.autocorrelation_time(rng.normal(size=20000)) - 1.0) < 0.1
    a = 0.9
    e = rng.normal(size=200000)
    x = np.empty_like(e)
    x[0] = e[0]
    for k in range(1, len(e)):
        x[k] = a * x[k - 1] + e[k]
    assert abs(cs.autocorrelation_time(x) / ((1 + a) / (1 - a)) - 1) < 0.15
    assert cs.autocorrelation_time(np.ones(10)) == 1.0


def test_effective_band_is_wider_for_autocorrelated_nees():
    """The same NEES values in blocks of 20 equal frames: n_eff well below n, and a wider band."""
    rng = np.random.default_rng(1)
    v = np.repeat(rng.chisquare(6, 20), 20)
    t = cs.nees_table([_trial(_rows("fusion-adaptive", np.arange(400), np.ones(400), v))], "truth")
    row = t[t.window == "trial"].iloc[0]
    assert row.n_eff < 400 / 5
    assert row.band_eff_lo < row.band_lo and row.band_eff_hi > row.band_hi
    assert np.allclose(cs.nees_band(row.n_eff), (row.band_eff_lo, row.band_eff_hi))
