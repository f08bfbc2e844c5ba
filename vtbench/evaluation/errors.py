"""Per-frame errors of an estimate track against a reference (AprilTag ground truth or the
synthetic rig's truth), and their summaries as in the paper's Table 3.

The paper's error windows: vision and fusion over the whole grasping action (every frame with a
reference pose); tactile only while the hand is in effective contact (frames where the tactile
estimate is valid). Frames where an estimator has no pose are counted (``coverage``) but carry
no error.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from vtbench import metrics
from vtbench.estimates import EstimateTrack

if TYPE_CHECKING:
    from vtbench.evaluation.context import TrialContext

ERROR_COLUMNS = [
    "frame", "t_ns", "phase", "has_ref", "has_est", "pos_err_m", "rot_err_deg",
    "ex_m", "ey_m", "ez_m", "rx_rad", "ry_rad", "rz_rad", "nees",
]
ERRORS_CSV_COLUMNS = ["estimator", "run", "reference", *ERROR_COLUMNS]


def frame_errors(
    track: EstimateTrack,
    ref_t_ns: NDArray[np.int64],
    ref_T: NDArray[np.float64],
    ref_ok: NDArray[np.bool_],
    *,
    max_age_ns: int,
    phases: NDArray[np.str_],
    nees_cov: NDArray[np.float64] | None = None,
) -> pd.DataFrame:
    """One row per reference frame (F rows): the estimate in force at the frame time (the last
    valid one not older than ``max_age_ns``), its error and NEES (NaN without a covariance)
    with ``nees_cov`` (N, 6, 6) per track row, default the track's own. Shapes: ``ref_T`` (F, 4, 4)."""
    idx, has_est = track.index_at(ref_t_ns, max_age_ns=max_age_ns)
    n = len(ref_t_ns)
    # a track without rows (e.g. the tactile estimator on a trial without hand samples) has no
    # estimate anywhere: has_est is all False and the poses are never read
    T_est = track.T_wrist_object[idx] if len(track.t_ns) else np.full((n, 4, 4), np.nan)
    both = has_est & ref_ok
    e6 = np.full((n, 6), np.nan)
    pos = np.full(n, np.nan)
    rot = np.full(n, np.nan)
    nees = np.full(n, np.nan)
    if both.any():
        e6[both] = metrics.per_axis_errors(T_est[both], ref_T[both])
        pos[both] = metrics.translation_error(T_est[both], ref_T[both])
        rot[both] = metrics.rotation_error_deg(T_est[both], ref_T[both])
        cov = track.cov if nees_cov is None else nees_cov
        nees[both] = metrics.nees(T_est[both], cov[idx[both]], ref_T[both])
    return pd.DataFrame(
        {
            "frame": np.arange(n),
            "t_ns": ref_t_ns,
            "phase": phases,
            "has_ref": ref_ok.astype(bool),
            "has_est": has_est.astype(bool),
            "pos_err_m": pos,
            "rot_err_deg": rot,
            "ex_m": e6[:, 0],
            "ey_m": e6[:, 1],
            "ez_m": e6[:, 2],
            "rx_rad": e6[:, 3],
            "ry_rad": e6[:, 4],
            "rz_rad": e6[:, 5],
            "nees": nees,
        }
    )


def error_frames(
    ctx: TrialContext,
    tracks: Mapping[str, Sequence[tuple[int, EstimateTrack]]],
    max_age_s: Mapping[str, float],
    nees_cov: Mapping[str, Callable[[EstimateTrack], NDArray[np.float64]]] | None = None,
) -> pd.DataFrame:
    """The rows of ``derived/errors.csv`` for ``tracks[estimator] = [(run, track), ...]``: per
    estimator, run and reference (ground truth, then the synthetic truth when present), one row
    per reference frame (:func:`frame_errors` with that estimator's ``max_age_s``; its NEES with
    ``nees_cov[estimator](track)`` where given)."""
    parts = []
    for name, runs in tracks.items():
        age_ns = int(round(max_age_s[name] * 1e9))
        cov_of = (nees_cov or {}).get(name)
        for k, tr in runs:
            cov = cov_of(tr) if cov_of is not None and len(tr) else None
            for ref in ctx.references:
                df = frame_errors(tr, ref.frame_t_ns, ref.T_wrist_object, ref.ok, max_age_ns=age_ns,
                                  phases=ctx.phases, nees_cov=cov)
                df.insert(0, "reference", ref.name)
                df.insert(0, "run", k)
                df.insert(0, "estimator", name)
                parts.append(df)
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(columns=ERRORS_CSV_COLUMNS)


def summarize(df: pd.DataFrame) -> dict[str, float | int]:
    """Table-3 cell from per-frame errors: mean/std of position error (cm) and orientation
    error (deg) over frames with both a reference and an estimate; frame counts; coverage =
    share of reference frames in the window that had an estimate."""
    ok = df["has_ref"].to_numpy(bool) & df["has_est"].to_numpy(bool)
    n_ref = int(df["has_ref"].sum())
    p = df.loc[ok, "pos_err_m"].to_numpy(float) * 100.0
    r = df.loc[ok, "rot_err_deg"].to_numpy(float)
    axes = df.loc[ok, ["ex_m", "ey_m", "ez_m", "rx_rad", "ry_rad", "rz_rad"]].to_numpy(float)
    out: dict[str, float | int] = {
        "pos_mean_cm": float(p.mean()) if len(p) else float("nan"),
        "pos_std_cm": float(p.std()) if len(p) else float("nan"),
        "rot_mean_deg": float(r.mean()) if len(r) else float("nan"),
        "rot_std_deg": float(r.std()) if len(r) else float("nan"),
        "n_frames": int(ok.sum()),
        "n_ref_frames": n_ref,
        "coverage": float(ok.sum() / n_ref) if n_ref else float("nan"),
    }
    names = ["x_cm", "y_cm", "z_cm", "roll_deg", "pitch_deg", "yaw_deg"]
    scale = [100, 100, 100, np.degrees(1), np.degrees(1), np.degrees(1)]
    for k, (nm, s) in enumerate(zip(names, scale)):
        out[f"mean_abs_{nm}"] = float(np.abs(axes[:, k]).mean() * s) if len(axes) else float("nan")
        out[f"bias_{nm}"] = float(axes[:, k].mean() * s) if len(axes) else float("nan")
    return out
