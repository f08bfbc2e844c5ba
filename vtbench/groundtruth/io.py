"""Derived ground-truth files under ``<trial>/derived/groundtruth/`` and their loader.

Files (written atomically by :func:`write_groundtruth`):

- ``detections.csv``: one row per tag detection; columns :data:`DETECTION_COLUMNS`.
  Corners ``c{k}_u, c{k}_v`` are in the raw (distorted) frame, OpenCV pixel convention (centre
  of the top-left pixel at (0, 0)), in pupil-apriltags' order (counter-clockwise from the tag's
  bottom-left). ``T_cam_tag_*`` is the chosen planar-pose solution, ``reproj_err_px`` its RMS
  corner reprojection error and ``alt_reproj_err_px`` that of the other IPPE solution.
- ``groundtruth.csv``: one row per camera frame; columns :data:`GROUNDTRUTH_COLUMNS`; poses are
  ``nan`` where unavailable.
- ``summary.json``: counts, settings, timing and (synthetic trials) ``truth_error``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from vtbench import pose
from vtbench.errors import VtbenchError
from vtbench.io import atomic
from vtbench.io.trial import DERIVED_DIR, Trial, load_trial, pose_columns, read_json

GT_DIR = "groundtruth"
DETECTIONS_FILE = "detections.csv"
GROUNDTRUTH_FILE = "groundtruth.csv"
SUMMARY_FILE = "summary.json"

QUALITIES = ("ok", "interpolated", "no_hand_tag", "no_object_tag", "unreliable", "unreadable")
"""Per-frame quality flags. ``ok``: both mounts measured from reliable tags. ``interpolated``:
filled by the optional named gap interpolation. ``no_hand_tag`` / ``no_object_tag``: that tag
was not detected (``no_hand_tag`` wins when both are missing). ``unreliable``: a tag was
detected but rejected (see :class:`vtbench.groundtruth.annotate.AnnotateOptions`).
``unreadable``: the frame file could not be decoded."""

CORNER_COLUMNS: tuple[str, ...] = tuple(f"c{k}_{a}" for k in range(4) for a in ("u", "v"))
DETECTION_COLUMNS: tuple[str, ...] = (
    ("frame", "t_ns", "tag_id", "family", "mount")
    + CORNER_COLUMNS
    + tuple(pose_columns("T_cam_tag"))
    + ("reproj_err_px", "alt_reproj_err_px", "decision_margin", "hamming", "side_px", "ambiguous",
       "reliable", "reason", "refined")
)
GROUNDTRUTH_COLUMNS: tuple[str, ...] = (
    ("frame", "t_ns", "quality", "n_hand_tags", "n_object_tags")
    + tuple(pose_columns("T_cam_wrist"))
    + tuple(pose_columns("T_cam_object"))
    + tuple(pose_columns("T_wrist_object"))
)


@dataclass
class GroundTruth:
    """Per-frame ground truth of a trial. Shapes: F camera frames.

    ``T_*`` are NaN where unavailable. ``ok`` is True where ``T_wrist_object`` is usable:
    quality ``"ok"`` (measured) or ``"interpolated"`` (only present when annotate ran with
    ``--interpolate-gaps``); ``measured`` is True for ``"ok"`` only.
    """

    frame_t_ns: NDArray[np.int64]  # (F,)
    T_cam_wrist: NDArray[np.float64]  # (F, 4, 4)
    T_cam_object: NDArray[np.float64]  # (F, 4, 4)
    T_wrist_object: NDArray[np.float64]  # (F, 4, 4)
    quality: NDArray[np.str_]  # (F,)
    summary: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> NDArray[np.bool_]:
        return np.isin(self.quality, ("ok", "interpolated")) & np.all(
            np.isfinite(self.T_wrist_object.reshape(len(self.quality), -1)), axis=1)

    @property
    def measured(self) -> NDArray[np.bool_]:
        return self.quality == "ok"

    @property
    def n_frames(self) -> int:
        return len(self.frame_t_ns)


def gt_dir(trial: Trial | str | Path) -> Path:
    root = trial.path if isinstance(trial, Trial) else Path(trial)
    return root / DERIVED_DIR / GT_DIR


def _vec7_or_nan(T: NDArray[np.float64]) -> NDArray[np.float64]:
    """(F, 4, 4) with NaN rows -> (F, 7) with NaN rows."""
    out = np.full((len(T), 7), np.nan)
    good = np.all(np.isfinite(T.reshape(len(T), -1)), axis=1)
    if good.any():
        out[good] = pose.to_vec7(T[good])
    return out


def _from_vec7_or_nan(x: NDArray[np.float64]) -> NDArray[np.float64]:
    out = np.full((len(x), 4, 4), np.nan)
    good = np.all(np.isfinite(x), axis=1)
    if good.any():
        out[good] = pose.from_vec7(x[good])
    return out


def groundtruth_frame(gt: GroundTruth, n_hand: NDArray[np.int64], n_object: NDArray[np.int64]) -> pd.DataFrame:
    """The ``groundtruth.csv`` table of ``gt``."""
    df = pd.DataFrame({
        "frame": np.arange(gt.n_frames),
        "t_ns": gt.frame_t_ns.astype(np.int64),
        "quality": gt.quality,
        "n_hand_tags": n_hand,
        "n_object_tags": n_object,
    })
    for prefix, T in (("T_cam_wrist", gt.T_cam_wrist), ("T_cam_object", gt.T_cam_object),
                      ("T_wrist_object", gt.T_wrist_object)):
        v = _vec7_or_nan(T)
        for k, c in enumerate(pose_columns(prefix)):
            df[c] = v[:, k]
    return df[list(GROUNDTRUTH_COLUMNS)]


def write_groundtruth(trial: Trial, detections: pd.DataFrame, table: pd.DataFrame, summary: dict[str, Any]) -> Path:
    """Write the three files atomically (summary last: its presence marks a finished run)."""
    out = gt_dir(trial)
    out.mkdir(parents=True, exist_ok=True)
    atomic.write_with(out / DETECTIONS_FILE,
                      lambda p: detections[list(DETECTION_COLUMNS)].to_csv(p, index=False, float_format="%.9g"))
    atomic.write_with(out / GROUNDTRUTH_FILE, lambda p: table.to_csv(p, index=False, float_format="%.10g"))
    atomic.write_json(out / SUMMARY_FILE, summary)
    return out


def load_detections(trial: Trial | str | Path) -> pd.DataFrame:
    """``detections.csv`` as a DataFrame (columns :data:`DETECTION_COLUMNS`)."""
    p = gt_dir(trial) / DETECTIONS_FILE
    if not p.is_file():
        raise VtbenchError("no tag detections: run `vtbench annotate` on this trial first", p)
    df = pd.read_csv(p, keep_default_na=False, na_values=["nan"])
    missing = [c for c in DETECTION_COLUMNS if c not in df.columns]
    if missing:
        raise VtbenchError(f"wrong columns: missing {missing[:5]}; re-run `vtbench annotate --force`", p)
    return df


def load_groundtruth(trial: Trial | str | Path) -> GroundTruth:
    """Ground truth written by ``vtbench annotate`` for ``trial`` (a :class:`Trial` or its path)."""
    if not isinstance(trial, Trial):
        trial = load_trial(trial, check_frames=False)
    d = gt_dir(trial)
    p = d / GROUNDTRUTH_FILE
    sp = d / SUMMARY_FILE
    if not p.is_file() or not sp.is_file():
        raise VtbenchError(f"no ground truth: run `vtbench annotate {trial.path}` first", d)
    summary = read_json(sp, damaged="re-run `vtbench annotate --force`")
    fix = "; the file is damaged: re-run `vtbench annotate --force`"
    if not isinstance(summary, dict):
        raise VtbenchError(f"the summary must be a JSON object, got {type(summary).__name__} {str(summary)[:40]!r}{fix}",
                           sp)
    try:
        df = pd.read_csv(p, keep_default_na=False, na_values=["nan", "NaN", ""])
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as e:
        raise VtbenchError(f"unreadable CSV ({e}){fix}", p) from None
    missing = [c for c in GROUNDTRUTH_COLUMNS if c not in df.columns]
    if missing:
        raise VtbenchError(f"wrong columns: missing {missing[:5]}{fix}", p)
    for c in ("frame", "t_ns", "n_hand_tags", "n_object_tags"):
        if not pd.api.types.is_integer_dtype(df[c]):  # a word, an empty field, nan or 1.5: read as float or text
            bad = [str(v) for v in df[c] if not str(v).lstrip("+-").isdigit()]
            shown = f": {bad[0][:40]!r}" if bad else ""
            raise VtbenchError(f"column {c!r} must hold integers{' (nanoseconds)' if c == 't_ns' else ''}, got a"
                               f" non-integer{shown}{fix}", p)
    t = df["t_ns"].to_numpy(np.int64)
    if len(t) != trial.n_frames or not np.array_equal(t, trial.frame_t_ns):
        raise VtbenchError(
            f"ground truth has {len(t)} frames but the trial has {trial.n_frames} (or times differ): stale file;"
            " re-run `vtbench annotate --force`", p)
    q = df["quality"].astype(str).to_numpy()
    bad = sorted(set(q) - set(QUALITIES))
    if bad:
        raise VtbenchError(f"unknown quality flags {bad}; expected {QUALITIES}", p)

    usable = np.isin(q, ("ok", "interpolated"))

    def poses(prefix: str) -> NDArray[np.float64]:
        try:
            x = df[pose_columns(prefix)].to_numpy(float)
        except (ValueError, TypeError) as e:  # a word
            raise VtbenchError(f"cannot read the {prefix} poses ({e})"[:200] + fix, p) from None
        # a pose is 7 numbers or 7 empty fields (none); inf, a half-empty row or a quaternion that
        # is not unit (groundtruth.csv is written with 10 digits) is damage, not "no ground truth"
        some, every = np.any(~np.isnan(x), axis=1), np.all(np.isfinite(x), axis=1)
        norm = np.linalg.norm(np.where(np.isfinite(x[:, :4]), x[:, :4], 0.0), axis=1)
        bad = (some & ~every) | (every & ~(np.abs(norm - 1) < 1e-3))
        if prefix == "T_wrist_object":
            bad |= usable & ~every
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            why = (f"a quaternion of norm {norm[i]:.6g}, not a unit one" if every[i] else
                   f"quality {q[i]!r} but no pose" if not some[i] else
                   "a non-finite or empty value among its 7")
            raise VtbenchError(f"{prefix} poses: frame {i} (data row {i + 1}) has {why}: {[str(v) for v in x[i]]}"[:300]
                               + fix, p)
        return _from_vec7_or_nan(x)

    return GroundTruth(
        frame_t_ns=t,
        T_cam_wrist=poses("T_cam_wrist"),
        T_cam_object=poses("T_cam_object"),
        T_wrist_object=poses("T_wrist_object"),
        quality=q.astype(str),
        summary=summary,
    )
