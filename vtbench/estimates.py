"""The result every estimator returns: a time series of object poses in the wrist frame.

Vision, tactile, both fusions and imported estimators all produce an :class:`EstimateTrack`;
metrics and reports consume nothing else. Stored as
``derived/estimates/<estimator>/run_<k>.csv`` (see ``docs/trial-format.md``).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from vtbench import pose
from vtbench.errors import VtbenchError
from vtbench.io import atomic
from vtbench.io.trial import ends_with_newline, pose_columns

POSE_COLS = pose_columns("T_wrist_object")
COV_COLS = [f"cov_{i}{j}" for i in range(6) for j in range(6)]
BASE_COLS = ["t_ns", "valid", *POSE_COLS, "confidence", "mode"]
#: the newest sample of a track stays in force for this many of its sample intervals, however
#: slow the stream (``EstimateTrack.index_at``); 1.5 tolerates the timing jitter of a sample
HOLD_INTERVALS = 1.5


# pandas 3 parses every float exactly by default (and deprecates the option); pandas 2 needs it
_EXACT_FLOATS: dict[str, Any] = {} if int(pd.__version__.split(".")[0]) >= 3 else {"float_precision": "round_trip"}


@dataclass
class EstimateTrack:
    """Per-sample estimates of ``T_wrist_object``.

    Shapes: N samples. Rows with ``valid == False`` carry NaN poses: an estimator with no pose
    says so and never repeats a stale pose as fresh. ``cov`` is the 6x6 covariance in the
    tangent space ``[tx, ty, tz, rx, ry, rz]`` of ``docs/conventions.md`` (NaN if unknown).
    ``extra`` holds further per-sample float columns (e.g. ``ess``, ``reliability``).
    ``diagnostics``: what the estimator reports about the run as a whole (JSON-ready; e.g.
    ``warning``: one line saying why it gave no pose); not stored in the CSV, the evaluation
    writes it to ``metrics.json`` and, with ``provenance`` (what the run read,
    :mod:`vtbench.evaluation.provenance`), to the track's sidecar JSON.
    """

    estimator: str
    t_ns: NDArray[np.int64]  # (N,)
    T_wrist_object: NDArray[np.float64]  # (N, 4, 4)
    valid: NDArray[np.bool_]  # (N,)
    # None in the constructor -> filled in __post_init__ (NaN covariance, 1/0 confidence, ok/lost)
    cov: NDArray[np.float64] = None  # type: ignore[assignment]  # (N, 6, 6)
    confidence: NDArray[np.float64] = None  # type: ignore[assignment]  # (N,)
    mode: list[str] = None  # type: ignore[assignment]  # (N,) "detected", "tracked", "lost", "contact", "fused"
    extra: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    diagnostics: dict[str, Any] = field(default_factory=dict)
    provenance: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.t_ns)
        self.t_ns = np.asarray(self.t_ns, dtype=np.int64)
        self.T_wrist_object = np.asarray(self.T_wrist_object, dtype=float).reshape(n, 4, 4)
        self.valid = np.asarray(self.valid, dtype=bool)
        if self.valid.shape != (n,):
            raise ValueError("valid must have one entry per sample")
        if self.cov is None:
            self.cov = np.full((n, 6, 6), np.nan)
        if self.confidence is None:
            self.confidence = np.where(self.valid, 1.0, 0.0)
        if self.mode is None:
            self.mode = ["ok" if v else "lost" for v in self.valid]
        for k, v in self.extra.items():
            if len(v) != n:
                raise ValueError(f"extra column {k!r} has {len(v)} values for {n} samples")

    def __len__(self) -> int:
        return len(self.t_ns)

    @staticmethod
    def empty(estimator: str, warning: str = "") -> EstimateTrack:
        """A track without samples; ``warning``: why (kept in ``diagnostics``)."""
        return EstimateTrack(estimator, np.zeros(0, np.int64), np.zeros((0, 4, 4)), np.zeros(0, bool),
                             diagnostics={"warning": warning} if warning else {})

    def to_frame(self) -> pd.DataFrame:
        n = len(self)
        vec = np.full((n, 7), np.nan)
        if n and self.valid.any():
            vec[self.valid] = pose.to_vec7(self.T_wrist_object[self.valid])
        df = pd.DataFrame({"t_ns": self.t_ns, "valid": self.valid.astype(int)})
        for i, c in enumerate(POSE_COLS):
            df[c] = vec[:, i]
        df["confidence"] = self.confidence
        df["mode"] = self.mode
        cov = np.asarray(self.cov).reshape(n, 36)
        for i, c in enumerate(COV_COLS):
            df[c] = cov[:, i]
        for k, v in self.extra.items():
            df[k] = np.asarray(v, dtype=float)
        return df

    def digest(self) -> str:
        """Digest of the content (times, validity, the poses of valid rows, covariances,
        confidence, modes, extra columns; every NaN alike, -0.0 as 0.0): the same for a track and
        its stored copy (``DerivedStore.load_stored``); diagnostics and provenance left out."""
        def floats(a: NDArray[np.float64]) -> bytes:
            x = np.ascontiguousarray(a, dtype=np.float64) + 0.0
            x[np.isnan(x)] = np.nan
            return x.tobytes()

        h = hashlib.sha256()
        h.update(np.ascontiguousarray(self.t_ns, dtype=np.int64).tobytes())
        h.update(np.ascontiguousarray(self.valid, dtype=bool).tobytes())
        h.update(floats(self.T_wrist_object[self.valid]))  # invalid rows carry no pose
        h.update(floats(self.cov))
        h.update(floats(self.confidence))
        h.update("\n".join(self.mode).encode())
        for k in sorted(self.extra):
            h.update(k.encode() + b"\0")
            h.update(floats(self.extra[k]))
        return h.hexdigest()[:24]

    def save(self, path: str | Path) -> None:
        """Write atomically as CSV (17 significant digits: every float reads back exactly; the
        poses through their 7-vectors, which the derived store keeps exactly beside it)."""
        df = self.to_frame()
        atomic.write_with(path, lambda tmp: df.to_csv(tmp, index=False, float_format="%.17g"))

    @staticmethod
    def load(path: str | Path, estimator: str | None = None) -> EstimateTrack:
        path = Path(path)
        if not path.is_file():
            raise VtbenchError("estimate file is missing", path)
        fix = "; the file is damaged (an interrupted copy?): re-run `vtbench eval --force`"
        if not ends_with_newline(path):
            raise VtbenchError("the last line is cut short (no newline at the end)" + fix, path)
        try:
            df = pd.read_csv(path, keep_default_na=True, **_EXACT_FLOATS)
        except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as e:
            raise VtbenchError(f"cannot parse estimate CSV: {e}{fix}", path) from None
        missing = [c for c in BASE_COLS if c not in df.columns]
        if missing:
            raise VtbenchError(f"wrong columns: missing {missing}", path)
        try:
            return EstimateTrack._from_frame(df, path, estimator)
        except (ValueError, TypeError) as e:  # a word or an empty field where a number belongs
            raise VtbenchError(f"cannot parse estimate CSV: {e}"[:200] + fix, path) from None

    @staticmethod
    def _from_frame(df: pd.DataFrame, path: Path, estimator: str | None) -> EstimateTrack:
        n = len(df)
        valid = df["valid"].to_numpy().astype(bool)
        T = np.full((n, 4, 4), np.nan)
        if valid.any():
            vec = df.loc[valid, POSE_COLS].to_numpy(dtype=float)
            if not np.all(np.isfinite(vec)):
                raise VtbenchError("a row marked valid has a NaN pose", path)
            T[valid] = pose.from_vec7(vec)
        cov = df[COV_COLS].to_numpy(dtype=float).reshape(n, 6, 6) if all(c in df for c in COV_COLS) else np.full((n, 6, 6), np.nan)
        known = set(BASE_COLS) | set(COV_COLS)
        extra = {c: df[c].to_numpy(dtype=float) for c in df.columns if c not in known}
        t = df["t_ns"].to_numpy(dtype=np.int64)
        if n > 1 and np.any(np.diff(t) < 0):
            raise VtbenchError("t_ns is not in time order", path)
        return EstimateTrack(
            estimator=estimator or path.parent.name,
            t_ns=t,
            T_wrist_object=T,
            valid=valid,
            cov=cov,
            confidence=df["confidence"].to_numpy(dtype=float),
            mode=[str(m) for m in df["mode"].fillna("")],
            extra=extra,
        )

    def sample_interval_ns(self) -> float:
        """The track's own sampling interval: the median spacing of its rows (ns; 0 with fewer
        than two distinct times). Vision's is the camera's frame interval, tactile's the hand's."""
        d = np.diff(self.t_ns)
        d = d[d > 0]
        return float(np.median(d)) if len(d) else 0.0

    def index_at(self, query_t_ns: NDArray[np.int64], max_age_ns: int | None = None) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
        """Row (M,) of the latest valid estimate at or before each query time and a validity
        mask (M,) (rows where it is False are meaningless); with ``max_age_ns`` an estimate
        older than that is not used, except the stream's newest one: when the track's latest
        row at or before the query time is valid, it is in force for up to ``HOLD_INTERVALS``
        of the track's sample intervals (:meth:`sample_interval_ns`) even where that is longer
        than ``max_age_ns``. So a stream slower than ``1 / max_age`` (a 10 Hz hand against the
        0.05 s of ``vtbench eval``) has no pose missing between two of its samples, while a
        missed or invalid sample still leaves a gap after ``max_age_ns``."""
        q = np.asarray(query_t_ns, dtype=np.int64)
        rows = np.flatnonzero(self.valid)
        if len(rows) == 0:
            return np.zeros(len(q), np.int64), np.zeros(len(q), bool)
        vt = self.t_ns[rows]
        idx = np.searchsorted(vt, q, side="right") - 1
        ok = idx >= 0
        found = rows[np.clip(idx, 0, None)]
        if max_age_ns is not None:
            age = q - vt[np.clip(idx, 0, None)]
            newest = found == np.searchsorted(self.t_ns, q, side="right") - 1
            hold = HOLD_INTERVALS * self.sample_interval_ns()
            ok &= (age <= max_age_ns) | (newest & (age <= hold))
        return found, ok

    def at(self, query_t_ns: NDArray[np.int64], max_age_ns: int | None = None) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Latest valid estimate at or before each query time (sample-and-hold, no
        interpolation). Returns poses (M, 4, 4) (NaN where none) and a validity mask (M,);
        with ``max_age_ns`` an estimate older than that is not used."""
        idx, ok = self.index_at(query_t_ns, max_age_ns)
        out = np.full((len(idx), 4, 4), np.nan)
        out[ok] = self.T_wrist_object[idx[ok]]
        return out, ok
