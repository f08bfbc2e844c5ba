"""TUM trajectory files of vtbench's tracks, for evo (``evo_ape``, ``evo_rpe``, ``evo_traj``) and
the TUM RGB-D benchmark scripts.

One pose per line, space-separated, ``timestamp tx ty tz qx qy qz qw``: timestamp in seconds on
the trial clock (written from the integer nanoseconds with 9 decimals, so it is exact),
translation in metres, unit quaternion with the scalar last and ``qw >= 0``. Lines starting with
``#`` are comments (evo and the TUM scripts skip them). The pose is ``T_wrist_object`` (the
object in the wrist frame, ``docs/conventions.md``), the frame every vtbench error is computed
in; frames or samples without a pose are left out (TUM files have no "no pose" row).

:func:`export_tum` writes, per trial, ``<trial_id>/groundtruth.tum`` (the AprilTag ground truth at
its ``ok`` frames), ``truth.tum`` (the synthetic rig's exact truth, sim trials only) and
``<estimator>_run<k>.tum`` per stored estimate track (``derived/estimates/<estimator>/run_<k>.csv``,
imported estimators too). ``sampling="native"`` writes each valid sample the estimator produced
(vision at the camera rate, tactile at the hand rate); ``sampling="gt"`` writes the estimate in
force at each ground-truth frame (the last valid one not older than ``max_age_s``), which is
exactly the pose vtbench scores, so ``evo_ape`` with exact association and no alignment gives
vtbench's own position errors.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from decimal import Decimal, InvalidOperation
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from vtbench import pose
from vtbench.errors import VtbenchError
from vtbench.estimates import EstimateTrack
from vtbench.groundtruth.io import load_groundtruth
from vtbench.io import atomic
from vtbench.io.trial import load_trial, load_truth

SAMPLINGS = ("native", "gt")
GT_FILE = "groundtruth.tum"
TRUTH_FILE = "truth.tum"
_RUN_RE = re.compile(r"run_(\d+)\.csv")
_TUM_RUN_RE = re.compile(r".+_run\d+\.tum")


def stamp_s(t_ns: int) -> str:
    """Integer nanoseconds as exact decimal seconds (``1234567890123`` -> ``"1234.567890123"``)."""
    t = int(t_ns)
    sign = "-" if t < 0 else ""
    q, r = divmod(abs(t), 1_000_000_000)
    return f"{sign}{q}.{r:09d}"


def tum_text(t_ns: NDArray[np.int64], T: NDArray[np.float64], header: str = "") -> str:
    """TUM lines of poses ``T`` (N, 4, 4) at times ``t_ns`` (N,); rows with a NaN pose are skipped."""
    t_ns = np.asarray(t_ns, dtype=np.int64)
    T = np.asarray(T, dtype=float).reshape(len(t_ns), 4, 4)
    ok = np.all(np.isfinite(T.reshape(len(t_ns), 16)), axis=1)
    lines = [f"# {h}" for h in header.splitlines() if h] + ["# timestamp tx ty tz qx qy qz qw"]
    if ok.any():
        vec = pose.to_vec7(T[ok])  # qx qy qz qw tx ty tz, qw >= 0
        for t, v in zip(t_ns[ok], vec):
            lines.append(stamp_s(t) + " " + " ".join(f"{x:.9f}" for x in (*v[4:], *v[:4])))
    return "\n".join(lines) + "\n"


def write_tum(path: str | Path, t_ns: NDArray[np.int64], T: NDArray[np.float64], header: str = "") -> int:
    """Write a TUM file atomically; returns the number of poses written."""
    text = tum_text(t_ns, T, header)
    atomic.write_text(path, text)
    return sum(1 for line in text.splitlines() if not line.startswith("#"))


def read_tum(path: str | Path) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Times (N,) in ns and poses (N, 4, 4) of a TUM file; a malformed line is an error naming it."""
    path = Path(path)
    if not path.is_file():
        raise VtbenchError("TUM file is missing", path)
    ts: list[int] = []
    vecs: list[list[float]] = []
    for lineno, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.split()
        if len(parts) != 8:
            raise VtbenchError(f"line {lineno} has {len(parts)} values, expected 8 (timestamp tx ty tz qx qy qz qw)",
                               path)
        try:
            ts.append(int((Decimal(parts[0]) * 1_000_000_000).to_integral_value()))
            x = [float(p) for p in parts[1:]]
        except (ValueError, InvalidOperation):
            raise VtbenchError(f"line {lineno}: non-number", path) from None
        vecs.append([*x[3:], *x[:3]])  # -> qx qy qz qw tx ty tz
    if not vecs:
        return np.zeros(0, np.int64), np.zeros((0, 4, 4))
    return np.asarray(ts, dtype=np.int64), pose.from_vec7(np.asarray(vecs))


@dataclass
class TumExport:
    """What :func:`export_tum` wrote: per trial id, file name -> number of poses."""

    out: Path
    sampling: str
    files: dict[str, dict[str, int]] = field(default_factory=dict)


def stored_runs(trial) -> list[tuple[str, int, Path]]:  # trial: Trial
    """(estimator, run, path) of every stored estimate track
    (``derived/estimates/<estimator>/run_<k>.csv``), in name and run order."""
    root = trial.derived_dir / "estimates"
    out = []
    # a file where eval writes a folder is damage, not "no runs" (the export would leave them out)
    bad = root if root.exists() and not root.is_dir() else None
    if bad is None and root.is_dir():
        bad = next((p for p in sorted(root.iterdir()) if not p.is_dir() and not p.name.startswith(".")), None)
    if bad is not None:
        raise VtbenchError("is a file, not a folder of estimate runs (derived/estimates/<estimator>/run_<k>.csv):"
                           " remove it and re-run `vtbench eval --force`", bad)
    if root.is_dir():
        for d in sorted(p for p in root.iterdir() if p.is_dir()):
            for f in d.glob("run_*.csv"):
                m = _RUN_RE.fullmatch(f.name)
                if m:
                    out.append((d.name, int(m.group(1)), f))
    return sorted(out, key=lambda x: (x[0], x[1]))


def export_tum(trial_dirs: list[Path], out: str | Path, *, sampling: str = "native",
               max_age_s: float = 0.05) -> TumExport:
    """Write the TUM files of the trials (each with ground truth from ``vtbench annotate``; the
    estimate tracks of ``vtbench eval`` / ``vtbench import bop`` where present) under ``out``."""
    if sampling not in SAMPLINGS:
        raise VtbenchError(f"--sampling must be one of {', '.join(SAMPLINGS)}, got {sampling!r}")
    if not (max_age_s >= 0 and np.isfinite(max_age_s)):
        raise VtbenchError(f"--max-age-s must be >= 0, got {max_age_s}")
    if not trial_dirs:
        raise VtbenchError("no trials to export")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise VtbenchError("--out must be a folder", out)
    trials = [load_trial(p, check_frames=False) for p in trial_dirs]
    seen: dict[str, Path] = {}
    for t in trials:
        if t.trial_id in seen:
            raise VtbenchError(f"two trials have the id {t.trial_id!r} ({seen[t.trial_id]}); export them separately",
                               t.path)
        seen[t.trial_id] = t.path
    gts = [load_groundtruth(t) for t in trials]  # "run vtbench annotate" when missing
    # everything read (and a damaged file refused) before the first file is written
    truths = [load_truth(t) for t in trials]
    runs = [[(est, k, EstimateTrack.load(f, est)) for est, k, f in stored_runs(t)] for t in trials]
    res = TumExport(out, sampling)
    for t, gt, truth, tracks in zip(trials, gts, truths, runs):
        d = out / t.trial_id
        files: dict[str, int] = {}
        what = f"trial {t.trial_id} ({t.meta.object.name}), {t.path}"
        T_gt = np.where(gt.ok[:, None, None], gt.T_wrist_object, np.nan)
        files[GT_FILE] = write_tum(d / GT_FILE, gt.frame_t_ns, T_gt,
                                   f"vtbench ground truth T_wrist_object (AprilTags, quality ok), {what}")
        if truth is not None:
            files[TRUTH_FILE] = write_tum(d / TRUTH_FILE, truth.frame_t_ns, truth.T_wrist_object,
                                          f"synthetic rig's exact T_wrist_object, {what}")
        for est, k, tr in tracks:
            if sampling == "gt":
                T, has = tr.at(gt.frame_t_ns, max_age_ns=int(round(max_age_s * 1e9)))
                T = np.where((has & gt.ok)[:, None, None], T, np.nan)
                ts = gt.frame_t_ns
                how = f"estimate in force at each ground-truth frame (max age {max_age_s} s)"
            else:
                T = np.where(tr.valid[:, None, None], tr.T_wrist_object, np.nan)
                ts = tr.t_ns
                how = "every valid sample of the estimator"
            name = f"{est}_run{k}.tum"
            files[name] = write_tum(d / name, ts, T, f"vtbench {est} run {k} T_wrist_object, {how}, {what}")
        for f in d.glob("*.tum"):  # ours from an earlier export that this one did not write again
            if f.name not in files and (_TUM_RUN_RE.fullmatch(f.name) or f.name in (GT_FILE, TRUTH_FILE)):
                f.unlink()
        res.files[t.trial_id] = files
    return res
