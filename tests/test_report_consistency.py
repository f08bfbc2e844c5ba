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
