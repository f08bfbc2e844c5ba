"""The one owner of a trial's ``derived/`` folder: estimates, per-frame errors, metrics and the
ground truth, all written atomically (``vtbench.io.atomic``); raw recordings are never touched.

Layout (see ``docs/trial-format.md``)::

    derived/estimates/<estimator>/run_<k>.csv   EstimateTrack per estimator and run
    derived/estimates/<estimator>/run_<k>.json  its provenance and diagnostics (evaluation.provenance)
    derived/estimates/<estimator>/run_<k>.poses.npy  its poses exactly (the CSV's quaternions to ~1e-16)
    derived/errors.csv                          per-frame errors (estimator, run, reference, ...)
    derived/metrics.json                        the evaluation summary (written last)
    derived/groundtruth/                        vtbench annotate (vtbench.groundtruth.io)

Every other module reaches these files through a :class:`DerivedStore`.
"""

from __future__ import annotations

import io
import json
import re
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vtbench.errors import VtbenchError
from vtbench.estimates import EstimateTrack
from vtbench.groundtruth import io as gt_io
from vtbench.io import atomic
from vtbench.io.trial import DERIVED_DIR, Trial, ends_with_newline, read_json

METRICS_FILE = "metrics.json"
ERRORS_FILE = "errors.csv"
# how many rows errors.csv was written with: a file cut at a line boundary still parses
ERRORS_ROWS_FILE = "errors.rows.json"
ESTIMATES_DIR = "estimates"
_RUN_RE = re.compile(r"run_(\d+)\.csv")
# how to get past a damaged errors.csv: `eval --force` rewrites only its own estimators' rows
# and keeps the others' (imported BOP results), so it has to read the file too
DAMAGED_ERRORS = ("; the file is damaged: delete it and re-run `vtbench eval --force` (and `vtbench import bop`"
                  " for imported results)")


ERRORS_CORE_COLUMNS = ("estimator", "run", "reference", "frame", "t_ns", "phase", "has_ref", "has_est", "pos_err_m",
                       "rot_err_deg")


def _check_errors_table(df: pd.DataFrame, path: Path) -> None:
    """The columns every ``errors.csv`` has had are there (older ones lack ``nees``), and the
    numeric ones hold numbers (NaN where a frame has no estimate or reference); a VtbenchError
    quoting the first bad value otherwise."""
    from vtbench.evaluation.errors import ERRORS_CSV_COLUMNS

    missing = [c for c in ERRORS_CORE_COLUMNS if c not in df.columns]
    if missing:
        raise VtbenchError(f"per-frame errors lack the columns {missing[:5]}{DAMAGED_ERRORS}", path)
    for c in ERRORS_CSV_COLUMNS:
        if c not in df.columns or c in ("estimator", "reference", "phase") or pd.api.types.is_numeric_dtype(df[c]):
            continue  # (booleans are numeric)
        bad = pd.to_numeric(df[c], errors="coerce").isna() & df[c].notna()
        if c in ("has_ref", "has_est"):
            bad = ~df[c].astype(str).isin(["True", "False", "0", "1"])
        if bad.any():
            i = int(np.flatnonzero(bad.to_numpy())[0])
            raise VtbenchError(f"column {c!r} has {str(df[c].iloc[i])[:40]!r} at data row {i + 1}, not a number"
                               f"{DAMAGED_ERRORS}", path)
    from vtbench.hand.events import PHASES

    # the text columns hold their few names, and an error is finite and >= 0 (NaN: no estimate or
    # reference at the frame); anything else is a damaged or edited file, never a table cell
    known = {"estimator": None, "reference": ("gt", "truth"), "phase": PHASES}
    for c, names in known.items():
        v = df[c]
        bad = v.isna() | (v.astype(str).str.strip() == "") if names is None else ~v.astype(str).isin(names)
        if bad.any():
            i = int(np.flatnonzero(bad.to_numpy())[0])
            want = "an estimator's name" if names is None else " or ".join(repr(n) for n in names)
            raise VtbenchError(f"column {c!r} has {str(v.iloc[i])[:40]!r} at data row {i + 1}, not {want}"
                               f"{DAMAGED_ERRORS}", path)
    for c in ("pos_err_m", "rot_err_deg", "ex_m", "ey_m", "ez_m", "rx_rad", "ry_rad", "rz_rad"):
        if c not in df.columns:
            continue
        x = pd.to_numeric(df[c], errors="coerce").to_numpy(float)
        bad = np.isinf(x) | ((x < 0) if c in ("pos_err_m", "rot_err_deg") else np.zeros(len(x), bool))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise VtbenchError(f"column {c!r} has {str(df[c].iloc[i])[:40]!r} at data row {i + 1}, not a finite"
                               f"{' non-negative' if c in ('pos_err_m', 'rot_err_deg') else ''} error"
                               f"{DAMAGED_ERRORS}", path)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _metrics_problem(m: dict[str, Any]) -> str | None:
    """Why the fields of ``metrics.json`` that ``report`` and ``eval`` read do not have the types
    ``eval`` writes them with (a string for a list would be read a character at a time), quoting
    the value; None if they do."""
    def shown(v: Any) -> str:
        return f"{type(v).__name__} {json.dumps(v, default=str)[:40]}"

    for key, ok, want in (
        ("trial_id", lambda v: isinstance(v, str), "a string"),
        ("stamp", lambda v: isinstance(v, dict), "an object"),
        ("estimators", lambda v: isinstance(v, dict), "an object"),
        ("warnings", lambda v: isinstance(v, list) and all(isinstance(w, str) for w in v), "a list of strings"),
        ("initial_detection", lambda v: isinstance(v, list) and all(
            isinstance(d, dict) and all(d.get(k) is None or _is_number(d[k]) for k in ("pos_cm", "rot_deg"))
            for d in v), "a list of objects with numbers pos_cm and rot_deg"),
        ("first_contact_ns", lambda v: v is None or (isinstance(v, int) and not isinstance(v, bool)),
         "integer nanoseconds or null"),
        ("open_command_ns", lambda v: v is None or (isinstance(v, int) and not isinstance(v, bool)),
         "integer nanoseconds or null"),
    ):
        if key in m and not (key in ("warnings", "initial_detection") and m[key] is None) and not ok(m[key]):
            return f"metrics file: {key} must be {want}, got {shown(m[key])}"
    return None


class DerivedStore:
    """Reads and writes the ``derived/`` files of the trial at ``trial_dir``."""

    def __init__(self, trial_dir: str | Path) -> None:
        self.trial_dir = Path(trial_dir)
        self.root = self.trial_dir / DERIVED_DIR

    @staticmethod
    def of(trial: Trial) -> DerivedStore:
        return DerivedStore(trial.path)

    # -- estimates -----------------------------------------------------------------------------
    def estimate_path(self, estimator: str, run: int) -> Path:
        return self.root / ESTIMATES_DIR / estimator / f"run_{int(run)}.csv"

    def sidecar_path(self, estimator: str, run: int) -> Path:
        """``run_<k>.json`` next to the track: its provenance and diagnostics."""
        return self.estimate_path(estimator, run).with_suffix(".json")

    def save_track(self, estimator: str, run: int, track: EstimateTrack) -> None:
        """Write the track, then its sidecar (the old sidecar removed first: a write cut short
        leaves a track without one, which is computed again, never a sidecar that describes
        another track)."""
        side, exact = self.sidecar_path(estimator, run), self.exact_poses_path(estimator, run)
        side.unlink(missing_ok=True)
        exact.unlink(missing_ok=True)
        track.save(self.estimate_path(estimator, run))
        if track.provenance:
            buf = io.BytesIO()
            np.save(buf, np.asarray(track.T_wrist_object, np.float64), allow_pickle=False)
            atomic.write_bytes(exact, buf.getvalue())
            atomic.write_text(side, json.dumps({"provenance": track.provenance, "diagnostics": track.diagnostics},
                                               indent=1, sort_keys=True, default=str) + "\n")

    def exact_poses_path(self, estimator: str, run: int) -> Path:
        """``run_<k>.poses.npy``: the track's poses (N, 4, 4) exactly as computed (the CSV's
        quaternions give them back to about 1e-16 only)."""
        return self.estimate_path(estimator, run).with_suffix(".poses.npy")

    def runs(self, estimator: str) -> list[int]:
        """The stored run indices of ``estimator``, ascending."""
        d = self.root / ESTIMATES_DIR / estimator
        if not d.is_dir():
            return []
        return sorted(int(m.group(1)) for f in d.iterdir() if (m := _RUN_RE.fullmatch(f.name)))

    def has_track(self, estimator: str, run: int) -> bool:
        return self.estimate_path(estimator, run).is_file()

    def load_stored(self, estimator: str, run: int) -> EstimateTrack | None:
        """The stored run as it was computed, with its provenance and diagnostics, when its
        sidecar, its exact poses and its CSV agree (the content digest the sidecar recorded);
        None otherwise (no track or sidecar, a damaged or edited file): then it is computed again."""
        side = self.sidecar_path(estimator, run)
        if not (side.is_file() and self.has_track(estimator, run) and self.exact_poses_path(estimator, run).is_file()):
            return None
        try:
            d = json.loads(side.read_text(encoding="utf-8"))
            track = EstimateTrack.load(self.estimate_path(estimator, run), estimator)
            T = np.load(self.exact_poses_path(estimator, run), allow_pickle=False)
        except (json.JSONDecodeError, UnicodeDecodeError, OSError, ValueError, VtbenchError):
            return None
        prov = d.get("provenance") if isinstance(d, dict) else None
        diag = d.get("diagnostics") if isinstance(d, dict) else None
        if not (isinstance(prov, dict) and isinstance(prov.get("key"), str) and isinstance(diag, dict)):
            return None
        v = track.valid
        if T.shape != track.T_wrist_object.shape or T.dtype != np.float64 or \
                not np.allclose(T[v], track.T_wrist_object[v], rtol=0.0, atol=1e-9):  # the CSV's poses
            return None
        T = np.array(T)
        T[~v] = np.nan
        track = replace(track, T_wrist_object=T, provenance=prov, diagnostics=diag)
        return track if track.digest() == prov.get("digest") else None

    def load_track(self, estimator: str, run: int) -> EstimateTrack:
        return EstimateTrack.load(self.estimate_path(estimator, run), estimator)

    def load_tracks(self, estimator: str) -> list[tuple[int, EstimateTrack]]:
        """Every stored run of ``estimator`` as (run, track), by run."""
        return [(k, self.load_track(estimator, k)) for k in self.runs(estimator)]

    # -- per-frame errors ----------------------------------------------------------------------
    @property
    def errors_path(self) -> Path:
        return self.root / ERRORS_FILE

    def has_errors(self) -> bool:
        return self.errors_path.is_file()

    def read_errors(self) -> pd.DataFrame:
        path = self.errors_path
        if not path.is_file():
            raise VtbenchError("trial has not been evaluated: run `vtbench eval` on it first", self.trial_dir)
        if not ends_with_newline(path):
            raise VtbenchError(f"the last line is cut short (no newline at the end){DAMAGED_ERRORS}", path)
        try:
            df = pd.read_csv(path)
        except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as e:
            raise VtbenchError(f"cannot parse per-frame errors ({e}){DAMAGED_ERRORS}", path) from None
        if "estimator" not in df.columns:
            raise VtbenchError(f"per-frame errors have no 'estimator' column{DAMAGED_ERRORS}", path)
        _check_errors_table(df, path)
        rows_path = self.root / ERRORS_ROWS_FILE
        if rows_path.is_file():  # evaluations before this record have none
            rec = read_json(rows_path, damaged="re-run `vtbench eval --force`")
            n = rec.get("rows") if isinstance(rec, dict) else None
            if n != len(df):
                raise VtbenchError(f"has {len(df)} rows but was written with {n} (cut short at a line end, edited,"
                                   f" or rewritten by a vtbench older than {ERRORS_ROWS_FILE}){DAMAGED_ERRORS}", path)
        return df

    def replace_errors(self, frames: pd.DataFrame, estimators: list[str]) -> pd.DataFrame:
        """Rewrite ``errors.csv`` with the rows of ``estimators`` replaced by ``frames`` and every
        other estimator's rows (e.g. an imported BOP result) kept; returns the merged table."""
        merged = frames
        if self.errors_path.is_file():
            old = self.read_errors()
            keep = old[~old["estimator"].isin(list(estimators))]
            if len(keep):
                merged = pd.concat([frames, keep], ignore_index=True) if len(frames) else keep
        atomic.write_with(self.errors_path, lambda p: merged.to_csv(p, index=False, float_format="%.9g"))
        atomic.write_json(self.root / ERRORS_ROWS_FILE, {"rows": int(len(merged))})
        return merged

    # -- metrics -------------------------------------------------------------------------------
    @property
    def metrics_path(self) -> Path:
        return self.root / METRICS_FILE

    def has_metrics(self) -> bool:
        return self.metrics_path.is_file()

    def read_metrics(self) -> dict[str, Any]:
        m = read_json(self.metrics_path, damaged="re-run `vtbench eval --force`")
        if not isinstance(m, dict):
            raise VtbenchError("metrics file is not a JSON object; re-run `vtbench eval --force`", self.metrics_path)
        missing = [k for k in ("trial_id", "stamp", "estimators") if k not in m]
        if missing:
            raise VtbenchError(f"metrics file lacks {', '.join(missing)} (not written by vtbench eval);"
                               " re-run `vtbench eval --force`", self.metrics_path)
        why = _metrics_problem(m)
        if why:
            raise VtbenchError(f"{why} (an edited or damaged file); re-run `vtbench eval --force`", self.metrics_path)
        return m

    def write_metrics(self, metrics: dict[str, Any]) -> None:
        atomic.write_json(self.metrics_path, metrics)

    # -- ground truth (files of vtbench.groundtruth.io) ----------------------------------------
    def has_groundtruth(self) -> bool:
        return (self.root / gt_io.GT_DIR / gt_io.GROUNDTRUTH_FILE).is_file()

    def load_groundtruth(self, trial: Trial) -> gt_io.GroundTruth:
        return gt_io.load_groundtruth(trial)

    def groundtruth_summary(self) -> dict[str, Any] | None:
        p = self.root / gt_io.GT_DIR / gt_io.SUMMARY_FILE
        if not p.is_file():
            return None
        s = read_json(p, damaged="re-run `vtbench annotate --force`")
        te = s.get("truth_error") if isinstance(s, dict) else None
        if not isinstance(s, dict) or not (te is None or isinstance(te, dict)):
            what, v = ("the summary", s) if not isinstance(s, dict) else ("its truth_error", te)
            raise VtbenchError(f"{what} must be a JSON object, got {type(v).__name__} {str(v)[:40]!r}: the file is"
                               " damaged; re-run `vtbench annotate --force`", p)
        return s
